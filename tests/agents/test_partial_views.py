"""Learning from partial views (observation_radius): the per-robot network trains, learns a tiny game from grid
windows and from pixel ones, runs under `vmap train` with and without memory, and records from before it read as
whole views."""

from __future__ import annotations

import pytest
from conftest import read_record, run_cli, run_dirs
from helpers import TINY, learn_tiny_game

from agents.config import LearnerConfig
from agents.network import make_model


@pytest.mark.slow
@pytest.mark.usefixtures("one_thread")
def test_a_learner_with_a_partial_view_solves_a_tiny_game():
    """test_training's tiny-game settings, each robot seeing 3 x 3 around itself. Measured on the AMD EPYC (fp32,
    one thread, beside two training runs): 156.0 per 50-step episode in 13 s (155.5 seeing the whole game)."""
    game = TINY.replace(observation_radius=1)
    cfg = LearnerConfig(total_steps=40_000, num_envs=16, lr=5e-3, seed=1, precision="fp32")
    assert make_model(game).per_robot
    learned, ceiling, chance = learn_tiny_game(game, cfg, "radius 1")
    assert learned > 0.6 * ceiling, (learned, ceiling, chance)


@pytest.mark.slow
@pytest.mark.usefixtures("one_thread")
def test_a_learner_with_its_own_pixel_window_solves_a_tiny_game():
    """The same settings, each robot's 3 x 3 window drawn as its own 36 x 36 picture (the frame small for speed;
    the pixel torso needs 20 px or more). Measured on the AMD EPYC (fp32, one thread, beside two training runs):
    153.2 per 50-step episode in 51 s with seed 2, 128.5 with seed 1; 22.8-53.2 after 24,000 steps."""
    game = TINY.replace(observation="pixels", observation_radius=1, frame_size=36)
    cfg = LearnerConfig(total_steps=40_000, num_envs=16, lr=5e-3, seed=2, precision="fp32")
    assert make_model(game).per_robot
    learned, ceiling, chance = learn_tiny_game(game, cfg, "pixels, radius 1")
    assert learned > 0.6 * ceiling, (learned, ceiling, chance)


@pytest.mark.parametrize("observation", ["grid", "pixels"])
def test_vmap_train_takes_a_radius_with_and_without_memory(tmp_path, observation):
    runs_dir = tmp_path / "runs"
    budget = ("--steps", "160", "--checkpoints", "1", "--eval-steps", "200", "--num-envs", "4", "--quiet")
    view = ("--preset", "three-agent", "--observation", observation, "--observation-radius", "2")
    for memory in ("none", "lstm"):
        trained = run_cli("train", *view, "--memory", memory, *budget, "--runs-dir", runs_dir)
        assert trained.exit_code == 0, trained.output + trained.stderr
    records = [read_record(run) for run in run_dirs(runs_dir)]
    assert sorted(r["config"]["learner"]["memory"] for r in records) == ["lstm", "none"]
    assert all(r["config"]["game"]["observation_radius"] == 2 and r["status"] == "finished" for r in records)
    assert all(r["config"]["game"]["observation"] == observation for r in records)


def test_a_record_from_before_partial_views_reads_as_seeing_the_whole_factory():
    from vmap_cli.store.config import Config, resolve
    from vmap_cli.store.record import with_added_settings

    data = resolve(cli_values={"run": {"algo": "vma3c"}}).to_dict()
    del data["game"]["observation_radius"]
    assert Config.from_dict(with_added_settings(data)).game.observation_radius == 0
