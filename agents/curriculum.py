"""The error-rate curriculum: train at a lower ER first, then rise to the run's own.

Why it exists: trained from scratch at ER 0.03 or more, VMA3C settles into repair farming
(the pick-up robot picks once and stands still, failing every ~20 steps, and the mechanic
beside it earns +10 a repair: about 100 a game at ER 0.05), while the policy it learns at
ER 0.01 scores about 450 at ER 0.05 without any further training. The map carries what the
task needs at every ER; what the high ER breaks is the learning, whose first rewards come
mostly from repairs. A schedule lets the team learn the job at a low ER and then meet the
failures it will be evaluated under.

A schedule is a tuple of ``(step, error_rate)`` points, piecewise linear between them in
training steps, held at the first value before the first point and at the last after it;
the last value must be the run's ``--error-rate`` (the ER every checkpoint is evaluated
at), which :class:`vmap_cli.store.config.Config` checks. On the command line the last point may
leave its ER out (``500000`` for ``500000:ER``): the run's own, so that one schedule serves
every cell of a sweep (:func:`vmap_cli.store.config.resolve` fills it in). The empty schedule (the
default) trains at the run's ER throughout, as the paper did.
"""

from __future__ import annotations

from typing import Any

from envs.config import check_error_rate
from envs.validation import fail

Schedule = tuple[tuple[int, float], ...]
OpenSchedule = tuple[tuple[int, float | None], ...]
"""A schedule as typed: its last ER may be None (the run's own, filled in by :func:`close_schedule`)."""
FORM = "STEP:ER points, e.g. '0:0.01,250000:0.01,500000:0.05' (a last STEP alone: the run's ER)"


def parse_schedule(text: str) -> OpenSchedule:
    """``'0:0.01,250000'`` -> ``((0, 0.01), (250000, None))``; the ranges are :func:`check_schedule`'s."""
    items = text.replace(" ", "").split(",")
    points: list[tuple[int, float | None]] = []
    for index, item in enumerate(items):
        step, sep, rate = item.partition(":")
        if not sep and index < len(items) - 1:
            fail("--er-schedule", text, f"give {FORM}")
        try:
            points.append((int(step.replace("_", "")), float(rate) if sep else None))
        except ValueError:
            fail("--er-schedule", text, f"give {FORM}")
    return tuple(points)


def close_schedule(points: Any, error_rate: float) -> Any:
    """Give an open last point (no ER) the run's ``error_rate``; anything else is returned as it is."""
    if isinstance(points, list | tuple) and points and isinstance(points[-1], list | tuple) and len(points[-1]) == 2:
        if points[-1][1] is None:
            return (*points[:-1], (points[-1][0], error_rate))
    return points


def schedule_text(schedule: OpenSchedule) -> str:
    """The command-line form of a schedule (the inverse of :func:`parse_schedule`)."""
    return ",".join(f"{step}" if rate is None else f"{step}:{rate:g}" for step, rate in schedule)


def check_schedule(name: str, points: Any) -> Schedule:
    """A schedule from a TOML/JSON list of pairs or a tuple: steps increasing from >= 0, ERs probabilities."""
    if not isinstance(points, list | tuple) or not all(isinstance(p, list | tuple) and len(p) == 2 for p in points):
        fail(name, points, f"must be a list of (step, error rate) pairs ({FORM})")
    for step, rate in points:
        if isinstance(step, bool) or not isinstance(step, int) or step < 0:
            fail(name, _shown(points), "steps must be integers >= 0")
        if isinstance(rate, bool) or not isinstance(rate, int | float):
            fail(name, _shown(points), "error rates must be numbers")
        check_error_rate(f"error rate in {name}", float(rate))
    steps = [step for step, _ in points]
    if any(b <= a for a, b in zip(steps, steps[1:], strict=False)):
        fail(name, _shown(points), "steps must increase from one point to the next")
    return tuple((int(step), float(rate)) for step, rate in points)


def _shown(points: Any) -> str:
    try:
        return schedule_text(points)
    except (TypeError, ValueError):
        return repr(points)


def error_rate_at(schedule: Schedule, step: int) -> float:
    """The ER at training step ``step``: linear between the points, held outside them."""
    if step <= schedule[0][0]:
        return schedule[0][1]
    for (s0, r0), (s1, r1) in zip(schedule, schedule[1:], strict=False):
        if step < s1:
            return r0 + (r1 - r0) * (step - s0) / (s1 - s0)
    return schedule[-1][1]
