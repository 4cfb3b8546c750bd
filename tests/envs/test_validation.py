"""Every bad parameter is a ValueError whose message names the bad value."""

from __future__ import annotations

import re
import warnings

import gymnasium
import numpy as np
import pytest

import envs
from envs.config import make_config


@pytest.mark.parametrize(
    ("overrides", "named"),
    [
        (dict(error_rate=-0.1), "-0.1"),
        (dict(error_rate=1.5), "1.5"),
        (dict(n_pickup=0), "n_pickup=0"),
        (dict(boxes=((0, 2),)), "(0, 2)"),  # the belt row
        (dict(boxes=((5, 2),)), "(5, 2)"),  # below the grid
        (dict(boxes=((4, 5),)), "(4, 5)"),  # right of the grid
        (dict(boxes=((4, -1),)), "(4, -1)"),
        (dict(n_pickup=20, n_mechanic=1), "21"),  # 21 robots, 20 floor tiles
        (dict(n_bottles=0), "n_bottles=0"),
        (dict(n_bottles=6), "n_bottles=6"),
        (dict(comm_map="both"), "'both'"),
        (dict(observation="rgb"), "'rgb'"),
        (dict(width=0), "width=0"),
        (dict(height=1), "height=1"),
        (dict(milk_period=0), "milk_period=0"),
        (dict(max_steps=0), "max_steps=0"),
        (dict(n_mechanic=-1), "n_mechanic=-1"),
        (dict(frame_size=10), "frame_size=10"),
        (dict(boxes=((4, 2), (4, 2))), "boxes"),
        (dict(boxes=()), "boxes"),
        (dict(width=2.5), "2.5"),
        (dict(error_rate="high"), "'high'"),
    ],
)
def test_bad_config_values(overrides, named):
    with pytest.raises(ValueError, match=re.escape(named)):
        make_config("two-agent", **overrides)
    with pytest.raises(ValueError, match=re.escape(named)):
        gymnasium.make("MilkFactory-v0", preset="two-agent", **overrides)


def test_unknown_preset():
    with pytest.raises(ValueError, match="'five-agent'"):
        make_config("five-agent")
    with pytest.raises(ValueError, match="'five-agent'"):
        gymnasium.make("MilkFactory-v0", preset="five-agent")
    with pytest.raises(ValueError, match="'five-agent'"):
        envs.parallel_env(preset="five-agent")
    with pytest.raises(ValueError, match="'five-agent'"):
        envs.make_vec(2, preset="five-agent")


def test_unknown_option_name():
    with pytest.raises(ValueError, match="'errror_rate'"):
        make_config("two-agent", errror_rate=0.1)
    with pytest.raises(ValueError, match="'errror_rate'"):
        gymnasium.make("MilkFactory-v0", errror_rate=0.1)
    with pytest.raises(ValueError, match="'errror_rate'"):
        envs.make_vec(2, errror_rate=0.1)


def test_unknown_option_name_with_a_whole_config():
    config = make_config("two-agent")
    with pytest.raises(ValueError, match="errror_rate"):
        gymnasium.make("MilkFactory-v0", config=config, errror_rate=0.1)
    with pytest.raises(ValueError, match="errror_rate"):
        config.replace(errror_rate=0.1)


def test_bad_value_with_a_whole_config():
    with pytest.raises(ValueError, match=re.escape("1.5")):
        gymnasium.make("MilkFactory-v0", config=make_config("two-agent"), error_rate=1.5)


def test_bad_render_mode():
    # (gymnasium.make itself wraps an rgb_array env for render_mode="human")
    with warnings.catch_warnings(), pytest.raises(ValueError, match="'ansi'"):
        warnings.simplefilter("ignore")  # gymnasium's own warning about the unknown mode
        gymnasium.make("MilkFactory-v0", render_mode="ansi")
    with pytest.raises(ValueError, match="'human'"):
        envs.MilkFactoryEnv(render_mode="human")
    with pytest.raises(ValueError, match="'human'"):
        envs.make_vec(2, render_mode="human")


@pytest.mark.parametrize(("action", "named"), [([5, 0], "5"), ([0, -1], "-1"), ([0, 0, 0], "[0, 0, 0]"), ([1], "[1]")])
def test_bad_actions_to_the_gymnasium_env(action, named):
    env = gymnasium.make("MilkFactory-v0", preset="two-agent").unwrapped
    env.reset(seed=0)
    with pytest.raises(ValueError, match=re.escape(named)):
        env.step(np.array(action))


def test_bad_actions_to_the_parallel_env():
    env = envs.parallel_env(preset="two-agent")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="5"):
        env.step({"pickup_0": 5, "mechanic_0": 0})
    with pytest.raises(ValueError, match="mechanic_0"):
        env.step({"pickup_0": 0})


@pytest.mark.parametrize(
    ("actions", "named"),
    [(np.full((2, 2), 5), "(2, 2)"), (np.zeros((3, 2), dtype=int), "(3, 2)"), (np.zeros(4, dtype=int), "(4,)")],
)
def test_bad_actions_to_the_vector_env(actions, named):
    vec = envs.make_vec(2, preset="two-agent")
    vec.reset(seed=0)
    with pytest.raises(ValueError, match=re.escape(named)):
        vec.step(actions)


@pytest.mark.parametrize("num_envs", [0, -3])
def test_vector_env_needs_a_game(num_envs):
    with pytest.raises(ValueError, match=f"num_envs={num_envs}"):
        envs.make_vec(num_envs)


def test_bad_autoreset_mode():
    with pytest.raises(ValueError, match="'sometimes'"):
        envs.make_vec(2, autoreset_mode="sometimes")


def test_bad_reset_mask():
    vec = envs.make_vec(2)
    with pytest.raises(ValueError, match=re.escape("(3,)")):
        vec.reset(seed=0, options={"reset_mask": np.ones(3, dtype=bool)})


def test_engine_needs_a_game():
    with pytest.raises(ValueError, match="num_games=0"):
        envs.MilkFactoryEngine(make_config("two-agent"), num_games=0)
