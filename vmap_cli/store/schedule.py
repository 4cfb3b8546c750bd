"""A run's checkpoint schedule, and which of its saved checkpoints still lack an evaluation.

The schedule's targets are evenly spread over the budget, but the step moves in whole
updates, so a checkpoint is saved at the first update boundary at or past its target
(target 1,000 saved at 1,040). A run killed after saving a checkpoint and before its
evaluation was stored has a registered checkpoint past its target and no evaluation for it;
the resumption evaluates it, and the run is not finished until every one has its evaluation.
"""

from __future__ import annotations

from collections.abc import Iterable


def checkpoint_steps(total: int, count: int) -> list[int]:
    """The steps of ``count`` checkpoints evenly spread over ``total`` steps (the last at ``total``)."""
    return sorted({max(1, round(total * k / count)) for k in range(1, count + 1)})


def unevaluated_checkpoints(
    targets: list[int], registered: Iterable[int], evaluated: Iterable[int]
) -> list[tuple[int, int]]:
    """``(target index, step)`` of each registered checkpoint that stands for a target and has no evaluation.

    The checkpoint of a target is the earliest step, saved or evaluated, at or past it: later
    ones between two targets are the moments a run was stopped at, which are never evaluated.
    One update past two targets stands for both; the first one's index is given.
    """
    registered, evaluated = set(registered), set(evaluated)
    known = sorted(registered | evaluated)
    missing: dict[int, int] = {}
    for index, target in enumerate(targets):
        step = next((s for s in known if s >= target), None)
        if step is not None and step in registered and step not in evaluated:
            missing.setdefault(step, index)
    return [(index, step) for step, index in missing.items()]


def frames_recorded(index: int, count: int, every: int) -> bool:
    """Whether checkpoint ``index`` (of ``count``) logs evaluation frames: every ``every``-th one, and the last."""
    return index % every == 0 or index == count - 1
