"""PPO on the experiment machinery: `vmap train --algo vmappo` interrupted and resumed equals the whole run,
and a sweep over ppo and vmappo exports and reports like A3C's."""

from __future__ import annotations

import json
import signal
from pathlib import Path

import pytest
from conftest import read_record, run_cli, run_dirs, spawn_vmap, wait_for

from agents.checkpoint import load_checkpoint
from vmap_cli.store.logread import read_log
from vmap_cli.store.results import read_results

pytestmark = pytest.mark.slow

BUDGET = (
    "--algo", "vmappo", "--observation", "grid", "--steps", "4096", "--checkpoints", "4", "--eval-steps", "200",
    "--num-envs", "4", "--t-max", "32", "--ppo-minibatches", "2", "--seed", "5", "--precision", "fp32",
    "--threads", "1", "--keep-checkpoints", "last", "--quiet",
)  # fmt: skip
"""32 updates of 4 games x 32 steps, 4 checkpoints: a few seconds."""


def outcome(run_dir: Path) -> tuple[list, dict]:
    """A finished run's evaluations (step, every episode's total) and its final model's weights."""
    record = read_record(run_dir)
    assert record["status"] == "finished", record["status"]
    latest = max(record["checkpoints"], key=lambda c: c["step"])
    weights = load_checkpoint(run_dir / latest["path"])["model"]
    return [(e["step"], e["episode_rewards"]) for e in record["evaluations"]], weights


def stopped_by_ctrl_c(args: tuple[str, ...], runs_dir: Path, log: Path) -> Path:
    """`vmap train ARGS` as a process, stopped by SIGINT once it has a checkpoint: its run folder, interrupted."""
    proc = spawn_vmap("train", *args, "--runs-dir", runs_dir, log=log)
    wait_for(lambda: any(read_record(d)["checkpoints"] for d in run_dirs(runs_dir)), 120, "a checkpoint", proc)
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=120) == 130
    (run_dir,) = run_dirs(runs_dir)
    assert read_record(run_dir)["status"] == "interrupted"
    return run_dir


def test_an_interrupted_ppo_run_resumed_equals_the_whole_run(tmp_path: Path) -> None:
    whole = run_cli("train", *BUDGET, "--runs-dir", tmp_path / "whole")
    assert whole.exit_code == 0, whole.output + whole.stderr
    (whole_dir,) = run_dirs(tmp_path / "whole")
    assert read_record(whole_dir)["config"]["learner"]["learner"] == "ppo"
    log = read_log(whole_dir)
    assert log.incomplete == {} and len(log.metrics["/eval"]) == 4
    train = log.metrics["/train"]
    assert train and all({"train/approx_kl", "train/clip_fraction", "loss/policy", "train/lr"} <= set(r) for r in train)
    assert all(0.0 <= r["train/clip_fraction"] <= 1.0 for r in train)

    runs_dir = tmp_path / "stopped"
    run_dir = stopped_by_ctrl_c(BUDGET, runs_dir, tmp_path / "train.out")
    resumed = run_cli("train", "--resume", run_dir.name, "--runs-dir", runs_dir, "--quiet")
    assert resumed.exit_code == 0, resumed.output + resumed.stderr

    (evaluations, weights), (whole_evaluations, whole_weights) = outcome(run_dir), outcome(whole_dir)
    assert evaluations == whole_evaluations and [s for s, _ in evaluations] == [1024, 2048, 3072, 4096]
    assert weights.keys() == whole_weights.keys()
    assert all(weights[k].equal(whole_weights[k]) for k in weights)


def test_a_sweep_of_ppo_and_vmappo_exports_and_reports(tmp_path: Path) -> None:
    runs_dir, results, report = tmp_path / "runs", tmp_path / "results", tmp_path / "report"
    budget = ("--observation", "grid", "--steps", "1024", "--checkpoints", "2", "--eval-steps", "200")
    small = ("--num-envs", "4", "--t-max", "32", "--ppo-minibatches", "2", "--threads", "1")
    swept = run_cli(
        "sweep", "--name", "ppo", "--algo", "ppo,vmappo", "--er", "0.05", *budget, *small, "--runs-dir", runs_dir
    )
    assert swept.exit_code == 0, swept.output + swept.stderr
    assert run_cli("export", "ppo", "--out", results, "--runs-dir", runs_dir).exit_code == 0
    exported = sorted((r.row["algo"], r.row["comm_map"], r.config.learner.learner) for r in read_results(results))
    assert exported == [("ppo", "none", "ppo"), ("vmappo", "holder", "ppo")]
    reported = run_cli("report", str(results), "--out", report, "--json", "--runs-dir", runs_dir)
    assert reported.exit_code == 0, reported.stderr
    text = (report / "report.md").read_text()
    assert "| PPO " in text and "| VMAPPO " in text
    assert "### Does the map help PPO? VMAPPO (a) against PPO (b)" in text  # one seed a side: says nothing
    (asked,) = [q for q in json.loads(reported.stdout)["questions"] if q["question"] == "Does the map help PPO?"]
    assert asked["says"] == "too few seeds to say" and asked["seeds"] == {"a": 1, "b": 1}
