"""A registry run as an exported result: the row of runs.csv, its evaluations and its config.

The numbers a row adds to the record (the final performance, the random policy's level)
are computed here once; :mod:`vmap_cli.store.results` writes and reads the folder.
"""

from __future__ import annotations

from vmap_cli.analysis.stats import final_performance
from vmap_cli.experiment.reference import random_mean
from vmap_cli.store.evaluations import run_evaluations
from vmap_cli.store.record import RunRecord, machine_ids
from vmap_cli.store.results import RunResult


def result_of(record: RunRecord) -> tuple[RunResult, str | None]:
    """A registry run as a result (and what is wrong with its log, if anything)."""
    found = run_evaluations(record)
    evaluations = [
        {
            "step": int(e["step"]),
            "mean": e.get("mean"),
            "stderr": e.get("stderr"),
            "episodes": len(e.get("episode_rewards") or []),
            "agent_means": list(e.get("agent_means") or []),
            "episode_rewards": list(e.get("episode_rewards") or []),
        }
        for e in found.evaluations
    ]
    means = [e["mean"] for e in evaluations if e["mean"] is not None]
    config = record.config
    row = {
        "id": record.id,
        "preset": record.preset,
        "algo": record.algo,
        "comm_map": config.game.comm_map,
        "error_rate": record.error_rate,
        "seed": record.seed,
        "status": record.status,
        "total_steps": config.learner.total_steps,
        "steps": record.steps,
        "best_mean": record.best_mean,
        "final_mean": final_performance(means),
        "last_mean": means[-1] if means else None,
        "ceiling_mean": found.ceiling,
        "random_mean": random_mean(config.game, config.run.eval_steps),
        "agents": " ".join(config.game.agent_names),
        "wall_s": record.wall_time,
        "commit": record.code.get("commit"),
        "dirty": record.code.get("dirty"),
        "precision": config.learner.precision,
        "threads": config.learner.threads,
        "device": config.learner.device,
        "mode": config.learner.mode,
        "sweep": record.sweep,
        "machine": machine_ids(record),
        "machine_source": "recorded" if record.machines else None,
        "replay_of": None,
    }
    return RunResult(row, config, evaluations), found.damage
