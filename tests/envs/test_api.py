"""Gymnasium's and PettingZoo's own checkers, for every preset, map and observation mode."""

from __future__ import annotations

import functools
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import parallel_api_test, parallel_seed_test

import envs

# The env's own lists, so that a new map or observation mode meets the checkers too; every map and
# observation on the paper's presets, and each bigger preset once with every map (pixels), the
# checkers being slow on ten robots.
PAPER_PRESETS = ["two-agent", "three-agent"]
COMM_MAPS = list(envs.COMM_MAPS)
OBSERVATIONS = list(envs.OBSERVATIONS)
PRESETS = list(envs.PRESETS)
CASES = [(p, m, o) for p in PAPER_PRESETS for m in COMM_MAPS for o in OBSERVATIONS]
CASES += [(p, m, "pixels") for p in PRESETS if p not in PAPER_PRESETS for m in ("holder", "vector")]


@pytest.mark.parametrize(("preset", "comm_map", "observation"), CASES)
def test_gymnasium_check_env(preset, comm_map, observation):
    env = gymnasium.make("MilkFactory-v0", preset=preset, comm_map=comm_map, observation=observation)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a checker warning is a failure too
        check_env(env.unwrapped, skip_render_check=True)


@pytest.mark.parametrize("preset", PRESETS)
def test_gymnasium_check_env_with_render(preset):
    env = gymnasium.make("MilkFactory-v0", preset=preset, render_mode="rgb_array")
    check_env(env.unwrapped)


@pytest.mark.parametrize(("preset", "comm_map", "observation"), CASES)
def test_pettingzoo_parallel_api(preset, comm_map, observation):
    env = envs.parallel_env(preset=preset, comm_map=comm_map, observation=observation)
    parallel_api_test(env, num_cycles=60)


@pytest.mark.parametrize("preset", PRESETS)
def test_pettingzoo_parallel_seed(preset):
    parallel_seed_test(functools.partial(envs.parallel_env, preset=preset, error_rate=0.05), num_cycles=60)


@pytest.mark.parametrize("observation", OBSERVATIONS)
@pytest.mark.parametrize("preset", ["three-agent", "four-agent"])
def test_pettingzoo_parallel_seed_with_each_agent_its_own_window(preset, observation):
    make = functools.partial(
        envs.parallel_env, preset=preset, error_rate=0.05, observation=observation, observation_radius=1
    )
    parallel_seed_test(make, num_cycles=60)


def test_pettingzoo_agents_and_spaces():
    env = envs.parallel_env(preset="three-agent")
    assert env.possible_agents == ["pickup_0", "pickup_1", "mechanic_0"]
    assert env.observation_space("pickup_0") is env.observation_space("pickup_0")
    assert env.action_space("mechanic_0").n == 5
    obs, infos = env.reset(seed=0)
    assert set(obs) == set(infos) == set(env.possible_agents)
    assert env.state().shape == env.observation_space("pickup_0").shape
    for _ in range(200):
        *_, truncations, _ = env.step({a: 4 for a in env.agents})
    assert all(truncations.values())
    assert env.agents == []


@pytest.mark.parametrize(
    ("comm_map", "observation", "shape"),
    [
        ("none", "pixels", (4, 84, 84)),
        ("holder", "pixels", (4, 84, 84)),
        ("separate", "pixels", (3, 4, 84, 84)),
        ("none", "grid", (4, 2 + 3, 5, 5)),
        ("holder", "grid", (4, 2 + 3 + 4, 5, 5)),
    ],
)
def test_observation_shapes(comm_map, observation, shape):
    env = gymnasium.make("MilkFactory-v0", preset="three-agent", comm_map=comm_map, observation=observation)
    assert env.observation_space.shape == shape
    obs, _ = env.reset(seed=0)
    assert obs.shape == shape and obs.dtype == np.uint8
    assert env.observation_space.contains(obs)


def test_gymnasium_make_vec_uses_the_numpy_vector_env():
    vec = gymnasium.make_vec("MilkFactory-v0", num_envs=3, vectorization_mode="vector_entry_point")
    assert isinstance(vec.unwrapped, envs.MilkFactoryVectorEnv)
    obs, _ = vec.reset(seed=0)
    assert obs.shape == (3, 4, 84, 84)
    obs, reward, terminated, truncated, _ = vec.step(vec.action_space.sample())
    assert reward.shape == terminated.shape == truncated.shape == (3,)
    assert vec.observation_space.contains(obs)
