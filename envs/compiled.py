"""Compiled loops for the game's hot path, compiled on their first call.

The rules (:func:`envs.engine._advance`), the tile codes and mosaic (:mod:`envs.render`) and the
planes and views (:mod:`envs.observe`) are loops over a few robots and tiles a game, which as
numpy calls on small arrays cost more in calls than in work; numba compiles them. Importing numba
takes over half a second (and loads scipy), so it happens on the first call, not at ``import envs``:
the commands that never step a game (``vmap runs list``, ``vmap --version``) stay light. The
machine code is cached beside the sources (numba's ``cache=True``), so a process after the first
loads it instead of compiling it again.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any


def compiled(function: Callable[..., None]) -> Callable[..., None]:
    """``function`` as numba's ``njit(cache=True)`` makes it, compiled when first called."""
    machine_code: list[Callable[..., None]] = []

    @functools.wraps(function)
    def call(*args: Any) -> None:
        if not machine_code:
            import numba

            machine_code.append(numba.njit(cache=True)(function))
        machine_code[0](*args)

    return call
