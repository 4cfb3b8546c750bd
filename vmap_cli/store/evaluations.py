"""A run's evaluations, as its record holds them, checked against its log.

run.json keeps every evaluation (and the scripted ceiling) so that one damaged log cannot
lose a result; the log keeps them too, for Foxglove and other MCAP tools. Readers take the
record's list and say when the log has lost some.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from vmap_cli.store.logformat import LogError, segment_paths
from vmap_cli.store.logread import read_log
from vmap_cli.store.record import RunRecord


@dataclass
class RunEvaluations:
    """Evaluations in step order (``step``, ``mean``, ``stderr``, ``agent_means``, ``episode_rewards``)."""

    evaluations: list[dict[str, Any]] = field(default_factory=list)
    ceiling: float | None = None
    damage: str | None = None
    """What is wrong with the log, if anything (the evaluations above are complete all the same)."""


def run_evaluations(record: RunRecord) -> RunEvaluations:
    out = RunEvaluations(list(record.evaluations), record.ceiling["mean"] if record.ceiling else None)
    if not segment_paths(record.path):
        if record.evaluations:
            out.damage = f"run {record.id} has no log file: its evaluations come from run.json"
        return out
    try:
        log = read_log(record.path)
    except LogError as exc:
        out.damage = str(exc)
        return out
    logged = log.metrics.get("/eval", [])
    lost = sorted({e["step"] for e in record.evaluations} - {int(m["step"]) for m in logged})
    problems = [f"{name}: {why}" for name, why in log.incomplete.items()]
    if lost:
        problems.append(f"{len(lost)} evaluation(s) missing from it (steps {', '.join(map(str, lost[:5]))})")
    if problems and not (record.status == "running" and not lost):  # a live writer's file has no footer yet
        out.damage = f"the log of run {record.id} is damaged: {'; '.join(problems)}"
    return out
