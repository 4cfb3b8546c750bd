"""--memory lstm on the experiment machinery: `vmap train` interrupted and resumed equals the whole run (the
memory travels in the checkpoint), `vmap eval --checkpoint` plays it, and the report names the method apart."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from conftest import read_record, run_cli, run_dirs
from test_ppo_runs import outcome, stopped_by_ctrl_c

from agents.checkpoint import load_checkpoint

pytestmark = pytest.mark.slow

BUDGET = (
    "--algo", "vma3c", "--memory", "lstm", "--observation", "grid", "--steps", "2560", "--checkpoints", "4",
    "--eval-steps", "200", "--num-envs", "8", "--seed", "5", "--precision", "fp32", "--threads", "1",
    "--keep-checkpoints", "last", "--quiet",
)  # fmt: skip
"""64 updates of 8 games x 5 steps, 4 checkpoints: a few seconds."""


def test_an_interrupted_recurrent_run_resumed_equals_the_whole_run_and_evaluates(tmp_path: Path) -> None:
    whole = run_cli("train", *BUDGET, "--runs-dir", tmp_path / "whole")
    assert whole.exit_code == 0, whole.output + whole.stderr
    (whole_dir,) = run_dirs(tmp_path / "whole")
    record = read_record(whole_dir)
    assert record["config"]["learner"]["memory"] == "lstm" and record["config"]["learner"]["pipeline"] == "off"

    runs_dir = tmp_path / "stopped"
    run_dir = stopped_by_ctrl_c(BUDGET, runs_dir, tmp_path / "train.out")
    latest = max(read_record(run_dir)["checkpoints"], key=lambda c: c["step"])
    assert load_checkpoint(run_dir / latest["path"])["memory"].shape == (2, 8, 256)
    resumed = run_cli("train", "--resume", run_dir.name, "--runs-dir", runs_dir, "--quiet")
    assert resumed.exit_code == 0, resumed.output + resumed.stderr

    (evaluations, weights), (whole_evaluations, whole_weights) = outcome(run_dir), outcome(whole_dir)
    assert evaluations == whole_evaluations and [s for s, _ in evaluations] == [640, 1280, 1920, 2560]
    assert weights.keys() == whole_weights.keys() and any(k.startswith("core.") for k in weights)
    assert all(weights[k].equal(whole_weights[k]) for k in weights)

    final = max(read_record(run_dir)["checkpoints"], key=lambda c: c["step"])
    played = run_cli("eval", "--checkpoint", str(run_dir / final["path"]), "--steps", "200", "--json")
    assert played.exit_code == 0, played.output + played.stderr
    assert json.loads(played.stdout)["episode_rewards"] == whole_evaluations[-1][1]  # as training evaluated it
