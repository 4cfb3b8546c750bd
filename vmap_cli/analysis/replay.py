"""Replays: a run's last checkpoints evaluated again, greedy or sampled, as a result of their own.

Training does not depend on how its checkpoints are evaluated: an evaluation plays games of its
own from seed 0 and never touches the learner's generators. So a run's checkpoints replayed
with the heads' argmax give exactly what the run trained with ``--eval-greedy`` would have
logged, for a fraction of the compute; replayed sampled, they give what it logged (which checks
the replay). A replay is a result like a trained run's (:class:`~vmap_cli.store.results.RunResult`):
an id of its own, ``replay_of`` naming its run and the config's ``eval_greedy`` its mode, so a
results folder holds it beside its run and ``vmap report`` names a greedy one apart
(``VMA3C (greedy)``, :func:`vmap_cli.analysis.report.method_of`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from agents.devices import resolve_device
from agents.evaluate import evaluate, model_policy
from agents.policy import load_policy
from vmap_cli.analysis.export import result_of
from vmap_cli.analysis.stats import final_performance
from vmap_cli.experiment.budget import check_memory, evaluation_bytes
from vmap_cli.store.config import Config
from vmap_cli.store.record import RegistryError, RunRecord
from vmap_cli.store.registry import Registry
from vmap_cli.store.results import RunResult


def replay_id(source: str, greedy: bool) -> str:
    """The id of ``source``'s replay: its run's and its mode, so the run and both replays fit one folder."""
    return f"{source}.replay-{'greedy' if greedy else 'sampled'}"


def replayed(source: RunResult, evaluations: list[dict[str, Any]], greedy: bool) -> RunResult:
    """``source`` as the result of its checkpoints evaluated again (``evaluations``, greedy or sampled).

    The row stays the source's where it describes the training (budget, steps, status, machine,
    commit, wall time: the policy played is the run's); the means are the replay's own.
    """
    config = dataclasses.replace(source.config, run=dataclasses.replace(source.config.run, eval_greedy=greedy))
    means = [float(e["mean"]) for e in evaluations]
    row = {**source.row, "id": replay_id(source.id, greedy), "replay_of": source.id}
    row |= {"best_mean": max(means), "final_mean": final_performance(means), "last_mean": means[-1]}
    return RunResult(row, config, evaluations)


def runs_named(registry: Registry, run_ids: Sequence[str], sweeps: Sequence[str]) -> list[RunRecord]:
    """The runs given and every run of the sweeps given, each once, in the order named; an unknown one is an error."""
    found: dict[str, RunRecord] = {}
    for run_id in run_ids:
        found.setdefault(run_id, registry.get(run_id))
    for sweep in sweeps:
        registry.get_sweep(sweep)  # an unknown sweep is named as such, not as a sweep without runs
        rows = registry.list(sweep=sweep)
        if not rows:
            raise RegistryError(f"sweep {sweep} has no runs yet in {registry.root}")
        for row in rows:
            found.setdefault(row.id, registry.get(row.id))
    return list(found.values())


@dataclass(frozen=True)
class Planned:
    """A run to replay: its result as exported, the checkpoint file of each step to play, the device to play on."""

    source: RunResult
    checkpoints: list[tuple[int, Path]]
    device: torch.device
    damage: str | None
    """What is wrong with the run's log, if anything (its run.json is what counts)."""


def plan(registry: Registry, records: Sequence[RunRecord], last: int, device: str | None) -> list[Planned]:
    """Each run's last ``last`` evaluated checkpoints (the window of its final performance): every file
    found and checked (SHA-256), the memory and the device looked at, before anything is played.

    ``device`` None: the run's own, on which its training evaluated.
    """
    planned = []
    for record in records:
        source, damage = result_of(record)
        steps = source.steps[-last:]
        if not steps:
            raise RegistryError(f"run {record.id} has no evaluated checkpoint to replay")
        config = record.config
        files = [(step, _checkpoint(registry, record, step, len(steps))) for step in steps]
        needed = evaluation_bytes(config.game, config.run.eval_steps, config.learner.memory)
        check_memory(f"the evaluation of run {record.id}", needed, "eval_steps")
        planned.append(Planned(source, files, resolve_device(device or config.learner.device), damage))
    return planned


def _checkpoint(registry: Registry, record: RunRecord, step: int, count: int) -> Path:
    """The file of the run's checkpoint at ``step``; a missing or changed one names the run and why it may be gone."""
    try:
        path, _ = registry.checkpoint(record.id, step)  # a step asked for: a file, or an error
    except RegistryError as exc:
        kept = " (it keeps its last checkpoint alone)" if record.config.run.keep_checkpoints == "last" else ""
        raise RegistryError(f"cannot replay run {record.id}'s last {count} checkpoints: {exc}{kept}") from None
    return path


@dataclass(frozen=True)
class Replay:
    """A run replayed: the result to write, its mean over the replayed checkpoints beside the mean the run
    logged there, and the steps where a sampled replay is not what the run logged."""

    result: RunResult
    mean: float
    logged_mean: float
    differs: list[int]


def replay(planned: Planned, greedy: bool) -> Replay:
    """Play each planned checkpoint, greedy or sampled, and say where a sampled replay differs from the log."""
    evaluations = [
        {"step": step, **_evaluation(path, planned.source.config, greedy, planned.device)}
        for step, path in planned.checkpoints
    ]
    logged = {e["step"]: e for e in planned.source.evaluations}
    differs = [] if greedy else [e["step"] for e in evaluations if not _same(e, logged[e["step"]])]
    means, logged_means = [e["mean"] for e in evaluations], [logged[e["step"]]["mean"] for e in evaluations]
    mean, logged_mean = sum(means) / len(means), sum(logged_means) / len(logged_means)
    return Replay(replayed(planned.source, evaluations, greedy), mean, logged_mean, differs)


def _evaluation(path: Path, config: Config, greedy: bool, device: torch.device) -> dict[str, Any]:
    """One checkpoint played as its run's training evaluated it: the run's game and eval steps, seed 0."""
    model = load_policy(path, device).model
    played = evaluate(config.game, lambda env: model_policy(model, device, greedy, 0), config.run.eval_steps, 0)
    return played.summary()


def _same(played: dict[str, Any], logged: dict[str, Any]) -> bool:
    """The replay gave what the run logged: every episode's total where the log kept them, else the mean."""
    if logged["episode_rewards"]:
        return list(played["episode_rewards"]) == list(logged["episode_rewards"])
    return played["mean"] == logged["mean"]
