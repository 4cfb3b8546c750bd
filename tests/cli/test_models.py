"""`vmap runs save-model`: a run's weights alone, with its config, evaluate as the run did; and the
shipped models/ play on a fresh clone."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from conftest import run_cli

pytestmark = pytest.mark.slow  # trains, or starts processes

ROOT = Path(__file__).resolve().parents[2]


def test_a_saved_model_evaluates_as_its_checkpoint(cli_trained, tmp_path: Path) -> None:
    out = tmp_path / "models" / "m.pt"
    result = run_cli("runs", "save-model", cli_trained.run_id, "--out", out, "--runs-dir", cli_trained.runs_dir)
    assert result.exit_code == 0, result.output
    assert out.with_suffix(".toml").read_text().startswith("[run]")
    state = torch.load(out, weights_only=True)
    assert isinstance(state, dict)
    run = ("eval", "--checkpoint", cli_trained.run_id, "--steps", "200", "--json", "--runs-dir", cli_trained.runs_dir)
    model = ("eval", "--checkpoint", out, "--steps", "200", "--json", "--runs-dir", cli_trained.runs_dir)
    a, b = json.loads(run_cli(*run).stdout), json.loads(run_cli(*model).stdout)
    assert a["episode_rewards"] == b["episode_rewards"] and a["agent_means"] == b["agent_means"]


def test_save_model_refuses_what_it_cannot_do(cli_trained, tmp_path: Path) -> None:
    bad_suffix = run_cli("runs", "save-model", cli_trained.run_id, "--out", tmp_path / "m.bin")
    assert bad_suffix.exit_code == 2 and ".pt" in bad_suffix.stderr
    a_file = run_cli("runs", "save-model", str(tmp_path / "x.pt"), "--out", tmp_path / "m.pt")
    assert a_file.exit_code == 2 and "RUN:STEP" in a_file.stderr


def test_the_shipped_two_agent_model_plays_a_trained_team(tmp_path: Path) -> None:
    """models/two-agent-vma3c.pt: the E1 VMA3C (seed 1, 1 M steps) scores far above the random 20.8."""
    model = ROOT / "models" / "two-agent-vma3c.pt"
    result = run_cli("eval", "--checkpoint", model, "--steps", "1000", "--json", "--runs-dir", tmp_path / "runs")
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["mean"] > 400


def test_the_shipped_three_agent_model_plays_a_trained_team(tmp_path: Path) -> None:
    """models/three-agent-vma3c.pt: the grid's three-agent VMA3C (ER 0.01, seed 1, 1 M steps; 722.8 over 50
    episodes) scores far above the random policy's 50.8."""
    model = ROOT / "models" / "three-agent-vma3c.pt"
    result = run_cli("eval", "--checkpoint", model, "--steps", "1000", "--json", "--runs-dir", tmp_path / "runs")
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["mean"] > 400
