"""A replay as a result (vmap_cli/analysis/replay.py): its row and config say what was replayed and how."""

from __future__ import annotations

from vmap_cli.analysis.replay import replayed
from vmap_cli.store.config import resolve
from vmap_cli.store.results import RunResult

TRAINING = {"seed": 1, "steps": 700, "machine": "amd-epyc-avx2", "wall_s": 9.0, "commit": "abc"}


def test_a_replay_keeps_its_runs_training_and_has_its_own_numbers() -> None:
    config = resolve(cli_values={"run": {"preset": "two-agent", "algo": "vma3c"}})
    source = RunResult({"id": "run-s1", **TRAINING, "best_mean": 90.0, "final_mean": 50.0, "replay_of": None}, config)
    evaluations = [{"step": step, "mean": float(step)} for step in (100, 200, 300, 400, 500, 600)]
    replay = replayed(source, evaluations, greedy=True)
    assert replay.id == "run-s1.replay-greedy" and replay.row["replay_of"] == "run-s1"
    assert replay.config.run.eval_greedy and replay.config.learner == config.learner
    assert (replay.row["best_mean"], replay.row["final_mean"], replay.row["last_mean"]) == (600.0, 400.0, 600.0)
    assert {k: replay.row[k] for k in TRAINING} == TRAINING  # the policy played is the run's
    assert replayed(source, evaluations, greedy=False).id == "run-s1.replay-sampled"
