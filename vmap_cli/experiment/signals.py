"""Signals, in one place: what SIGINT and SIGTERM do to a vmap command and to a training run.

A command (any of them, installed by the ``vmap`` group) takes SIGTERM as it takes Ctrl-C:
a scheduler stopping a job is an interruption, which ends in exit status 130 with whatever
the command does on an interruption (a sweep stops its runs, each with a checkpoint). A
training run turns both into a flag that the trainer asks between updates, so that the
update in progress ends and a checkpoint of that moment is written.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any


@contextmanager
def sigterm_interrupts() -> Iterator[None]:
    """SIGTERM raises KeyboardInterrupt while inside (the main thread only: elsewhere signals cannot be set)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, signal.default_int_handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


@contextmanager
def stop_on_signals() -> Iterator[Callable[[], bool]]:
    """Turn SIGINT and SIGTERM into a flag the training loop asks between updates."""
    asked: list[int] = []

    def handler(signum: int, frame: Any) -> None:
        asked.append(signum)

    previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield lambda: bool(asked)
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
