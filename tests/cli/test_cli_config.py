"""A run's config.toml reproduces it bit for bit, and the command line overrides a config file."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest
import torch
from conftest import read_record, run_cli, run_dirs

from agents.checkpoint import load_checkpoint
from vmap_cli.store.logread import read_log

pytestmark = pytest.mark.slow  # trains, or starts processes

OPTIONS = ("--seed", "3", "--error-rate", "0.05", "--lr", "0.0005", "--num-envs", "4", "--no-lr-anneal")
OPTIONS += ("--reward-clip", "none", "--boxes", "4,1")
BUDGET = ("--steps", "480", "--checkpoints", "2", "--eval-steps", "200", "--quiet")


def train(runs_dir: Path, *args: str) -> Path:
    before = set(run_dirs(runs_dir))
    result = run_cli("train", *args, "--runs-dir", runs_dir)
    assert result.exit_code == 0, result.output
    (new,) = set(run_dirs(runs_dir)) - before
    return new


def test_a_recorded_config_reproduces_its_run(tmp_path: Path) -> None:
    runs_dir = tmp_path / "runs"
    first = train(runs_dir, *OPTIONS, *BUDGET)
    recorded = tomllib.loads((first / "config.toml").read_text())
    assert recorded["learner"]["seed"] == 3 and recorded["learner"]["lr"] == 0.0005
    assert recorded["learner"]["lr_anneal"] is False and recorded["learner"]["num_envs"] == 4
    assert recorded["game"]["error_rate"] == 0.05 and recorded["game"]["comm_map"] == "holder"
    assert recorded["learner"]["mode"] == "sync" and recorded["learner"]["total_steps"] == 480
    assert recorded["learner"]["reward_clip"] == "none" and recorded["game"]["boxes"] == [[4, 1]]

    second = train(runs_dir, "--config", first / "config.toml", "--quiet")
    assert second != first
    assert (second / "config.toml").read_bytes() == (first / "config.toml").read_bytes()
    a, b = read_record(first), read_record(second)
    seed_er = [(r["config"]["learner"]["seed"], r["config"]["game"]["error_rate"]) for r in (a, b)]
    assert a["config"] == b["config"] and seed_er[0] == seed_er[1] == (3, 0.05)
    assert [c["step"] for c in a["checkpoints"]] == [c["step"] for c in b["checkpoints"]] == [240, 480]

    evals_a, evals_b = (read_log(run).metrics["/eval"] for run in (first, second))
    keys = ("step", "mean", "stderr", "episode_rewards", "agent_means")
    assert [{k: m[k] for k in keys} for m in evals_a] == [{k: m[k] for k in keys} for m in evals_b]
    assert a["best_mean"] == b["best_mean"]

    for entry_a, entry_b in zip(a["checkpoints"], b["checkpoints"], strict=True):
        state_a = load_checkpoint(first / entry_a["path"])
        state_b = load_checkpoint(second / entry_b["path"])
        assert state_a["model"].keys() == state_b["model"].keys()
        for name, tensor in state_a["model"].items():
            assert torch.equal(tensor, state_b["model"][name]), f"{name} differs at step {entry_a['step']}"
        assert (state_a["step"], state_a["updates"]) == (state_b["step"], state_b["updates"])


def test_the_command_line_overrides_the_config_file(tmp_path: Path) -> None:
    config = tmp_path / "mine.toml"
    config.write_text(
        "[run]\nalgo = 'a3c'\neval_steps = 400\n"
        "[game]\nerror_rate = 0.03\nobservation = 'grid'\n"
        "[learner]\nseed = 5\nlr = 0.002\nlr_anneal = false\nnum_envs = 2\ntotal_steps = 1000000\ncheckpoints = 1\n"
    )
    runs_dir = tmp_path / "runs"
    run = train(
        runs_dir, "--config", config, "--seed", "7", "--steps", "40", "--lr-anneal", "--eval-steps", "200", "--quiet"
    )
    record = read_record(run)
    record |= {"seed": record["config"]["learner"]["seed"], "error_rate": record["config"]["game"]["error_rate"]}
    record["algo"] = record["config"]["run"]["algo"]  # run.json holds them once, in its config
    config_now = tomllib.loads((run / "config.toml").read_text())
    learner, game, run_section = config_now["learner"], config_now["game"], config_now["run"]
    # From the command line:
    assert learner["seed"] == record["seed"] == 7
    assert learner["total_steps"] == 40 and record["steps"] == 40
    assert learner["lr_anneal"] is True
    assert run_section["eval_steps"] == 200
    # From the file, where the command line says nothing:
    assert learner["lr"] == 0.002 and learner["num_envs"] == 2 and learner["checkpoints"] == 1
    assert game["error_rate"] == record["error_rate"] == 0.03 and game["observation"] == "grid"
    assert run_section["algo"] == record["algo"] == "a3c" and game["comm_map"] == "none"  # the file's algo's map
    # Defaults, where neither says anything:
    assert learner["gamma"] == 0.99 and run_section["preset"] == "two-agent"
    assert record["config"] == {"run": run_section, "game": game, "learner": learner}
    assert len(read_log(run).metrics["/eval"]) == 1


def test_the_command_line_algo_overrides_the_file_algo(tmp_path: Path) -> None:
    config = tmp_path / "mine.toml"
    config.write_text("[run]\nalgo = 'vma3c'\n[game]\ncomm_map = 'separate'\nobservation = 'grid'\n")
    runs_dir = tmp_path / "runs"
    budget = ("--steps", "40", "--num-envs", "2", "--checkpoints", "1", "--eval-steps", "200", "--quiet")
    result = run_cli("train", "--config", config, "--algo", "a3c", *budget, "--runs-dir", runs_dir)
    # a3c with the file's map 'separate' is a contradiction the user must settle: refused, nothing left
    assert result.exit_code == 2 and "comm_map='separate'" in result.stderr and "Traceback" not in result.output
    assert run_dirs(runs_dir) == []
    run = train(runs_dir, "--config", config, "--comm-map", "holder", *budget)
    assert tomllib.loads((run / "config.toml").read_text())["game"]["comm_map"] == "holder"


def test_a_run_in_bf16_on_a_machine_without_it_is_told_why_it_is_slow(tmp_path: Path, monkeypatch) -> None:
    """A sweep's cell names its precision on the command line: the notice is not for --config alone."""
    import agents.precision

    budget = ("--observation", "grid", "--steps", "40", "--checkpoints", "1", "--eval-steps", "200", "--num-envs", "4")
    monkeypatch.setattr(agents.precision, "hardware_bf16", lambda device: False)
    emulated = run_cli("train", *budget, "--precision", "bf16", "--quiet", "--runs-dir", tmp_path / "runs")
    assert emulated.exit_code == 0, emulated.output
    assert "Notice: the run trains in bf16 and this machine has no bf16 hardware" in emulated.stderr
    assert "--precision auto trains in fp32 here" in emulated.stderr
    plain = run_cli("train", *budget, "--precision", "fp32", "--quiet", "--runs-dir", tmp_path / "runs")
    assert plain.exit_code == 0 and "Notice" not in plain.stderr
    monkeypatch.setattr(agents.precision, "hardware_bf16", lambda device: True)
    native = run_cli("train", *budget, "--precision", "bf16", "--quiet", "--runs-dir", tmp_path / "runs")
    assert native.exit_code == 0 and "Notice" not in native.stderr
