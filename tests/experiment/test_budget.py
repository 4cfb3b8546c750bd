"""The memory budget: a size this machine cannot hold is refused in one line before anything starts, and the
estimate is an upper bound of what a real run of the biggest presets uses (its peak, measured in a fresh process)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import assert_nothing_registered, assert_user_error, run_cli, subprocess_env

from agents.config import PPO_DEFAULTS, LearnerConfig
from envs.config import make_config
from vmap_cli.experiment.budget import network_floats, training_bytes
from vmap_cli.store.config import Config, RunConfig


def test_a_size_this_machine_cannot_hold_is_refused_in_one_line_and_nothing_is_registered(tmp_path: Path) -> None:
    runs_dir = tmp_path / "runs"
    refused = run_cli("train", "--num-envs", "100000000", "--checkpoints", "1", "--runs-dir", runs_dir)
    assert_user_error(refused, "--num-envs", "training would need about", "GiB of memory")
    assert_nothing_registered(runs_dir)
    refused = run_cli("eval", "--policy", "scripted", "--steps", "1000000000000")
    assert_user_error(refused, "--steps", "the evaluation would need about")


def test_a_network_too_big_to_build_is_counted_without_being_built() -> None:
    """A 4,000-pixel frame's dense layer holds 2 billion weights (8 GB): counted on the meta device, not allocated."""
    weights, activations = network_floats(make_config("two-agent", frame_size=4000), "none")
    assert weights > 2 * 10**9 and activations > 10**8
    small_weights, _ = network_floats(make_config("two-agent"), "none")
    assert small_weights < 10**6


def test_a_network_past_torchs_sizes_is_more_than_any_machine_holds(tmp_path: Path) -> None:
    """A 10^12-pixel frame's sizes overflow torch's 64-bit sizes: counted as too big, refused in one line."""
    assert network_floats(make_config("two-agent", frame_size=10**12), "none") == (sys.maxsize, sys.maxsize)
    refused = run_cli("train", "--frame-size", "1000000000000", "--runs-dir", tmp_path / "runs")
    assert_user_error(refused, "--frame-size", "training would need about")
    assert_nothing_registered(tmp_path / "runs")


def test_the_count_follows_the_network_memory_and_views() -> None:
    whole, partial = (
        make_config("ten-agent", observation="grid"),
        make_config("ten-agent", observation="grid", observation_radius=2),
    )
    assert network_floats(whole, "lstm")[0] - network_floats(whole, "none")[0] == 4 * 256 * (256 + 256 + 2)
    assert network_floats(partial, "none")[1] > 4 * network_floats(whole, "none")[1]  # ten torsos on 5 x 5 windows


PEAK = """
import json, resource, sys
import psutil, torch
torch.set_num_threads(1)
from agents.config import LearnerConfig
from agents.sync import SyncTrainer
from envs.config import make_config
game, learner = make_config("ten-agent", **json.loads(sys.argv[1])), LearnerConfig(**json.loads(sys.argv[2]))
before = psutil.Process().memory_info().rss
SyncTrainer(game, learner).train(learner.steps_per_update * 3)
print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 - before)
"""

PPO = {**PPO_DEFAULTS, "total_steps": 10**9, "precision": "fp32"}


@pytest.mark.slow  # trains in a fresh process
@pytest.mark.parametrize(
    ("algo", "game", "learner"),
    [
        ("vma3c", {"comm_map": "separate", "map_all": True}, {"total_steps": 10**9, "precision": "fp32"}),
        ("vmappo", {"observation": "grid", "observation_radius": 2, "comm_map": "holder"}, {**PPO, "memory": "lstm"}),
        ("vma3c", {"observation_radius": 1, "comm_map": "holder"}, {"total_steps": 10**9, "precision": "fp32"}),
    ],
    ids=["ten-agent-separate-map-all-a2c", "ten-agent-radius-2-ppo-lstm", "ten-agent-pixel-windows-a2c"],
)
def test_the_estimate_bounds_what_a_run_of_the_biggest_preset_uses(algo: str, game: dict, learner: dict) -> None:
    config = Config(RunConfig(algo=algo), make_config("ten-agent", **game), LearnerConfig(**learner))
    done = subprocess.run(
        [sys.executable, "-c", PEAK, json.dumps(game), json.dumps(learner)],
        env=subprocess_env(),
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    )
    used, estimate = int(done.stdout.split()[-1]), training_bytes(config)
    assert used <= estimate < 3 * used, (used / 2**20, estimate / 2**20)
