"""The vector env's own behaviour: partial resets, autoreset modes, seeds, copies."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest

import envs

VIEWS = {
    "whole": {},
    "grid window": {"observation": "grid", "observation_radius": 1},
    "pixel window": {"observation_radius": 1},
}
"""The vector env's own behaviour holds for every view: the whole factory and each robot's window."""


def stack_frame(game_obs: np.ndarray, view: str, k: int) -> np.ndarray:
    """Frame ``k`` of a game's stack: the first axis of the whole view's observation, the second of a window's."""
    return game_obs[k] if view == "whole" else game_obs[:, k]


def played(num_envs=3, steps=5, **kwargs):
    vec = envs.make_vec(num_envs, preset="two-agent", error_rate=0.0, **kwargs)
    obs, _ = vec.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(steps):
        obs, *_ = vec.step(rng.integers(0, 5, size=(num_envs, 2)))
    return vec, obs


@pytest.mark.parametrize("view", VIEWS)
def test_reset_mask_resets_only_the_masked_games(view):
    vec, before = played(**VIEWS[view])
    state = vec.game.engine.pos.copy(), vec.game.engine.t.copy()
    obs, info = vec.reset(options={"reset_mask": np.array([False, True, False])})
    assert info["step"].tolist() == [5, 0, 5]
    np.testing.assert_array_equal(info["robots"][[0, 2]], state[0][[0, 2]])
    for k in range(1, 4):  # a fresh stack for the reset game
        np.testing.assert_array_equal(stack_frame(obs[1], view, k), stack_frame(obs[1], view, 0))
    assert not np.array_equal(stack_frame(before[1], view, 0), stack_frame(before[1], view, 3))


@pytest.mark.parametrize("view", VIEWS)
def test_reset_mask_leaves_the_other_stacks_alone(view):
    vec, before = played(**VIEWS[view])
    obs, _ = vec.reset(options={"reset_mask": np.array([False, True, False])})
    # Games 0 and 2 were not reset: their observation is the one the last step returned.
    np.testing.assert_array_equal(obs[0], before[0])
    np.testing.assert_array_equal(obs[2], before[2])


def test_copy_false_returns_the_internal_buffer():
    vec, _ = played(copy=False)
    a, *_ = vec.step(np.zeros((3, 2), dtype=int))
    b, *_ = vec.step(np.zeros((3, 2), dtype=int))
    assert a is b or np.shares_memory(a, b)
    vec, _ = played(copy=True)
    a, *_ = vec.step(np.zeros((3, 2), dtype=int))
    b, *_ = vec.step(np.zeros((3, 2), dtype=int))
    assert not np.shares_memory(a, b)


@pytest.mark.parametrize("view", VIEWS)
def test_same_step_final_obs_survives_the_reset(view):
    vec = envs.make_vec(2, preset="two-agent", autoreset_mode="same_step", max_steps=5, **VIEWS[view])
    vec.reset(seed=0)
    for _ in range(4):
        obs, *_ = vec.step(np.full((2, 2), 4))
    obs, reward, terminated, truncated, info = vec.step(np.full((2, 2), 4))
    assert truncated.tolist() == [True, True] and not terminated.any()
    assert info["_final_obs"].tolist() == [True, True]
    assert info["final_info"]["step"].tolist() == [5, 5]
    assert info["step"].tolist() == [0, 0]  # the new episodes
    twin = envs.make_vec(2, preset="two-agent", autoreset_mode="disabled", max_steps=5, **VIEWS[view])
    twin.reset(seed=0)
    for _ in range(5):
        last, *_ = twin.step(np.full((2, 2), 4))
    for game in range(2):  # the last step's observation, not the new episode's first
        np.testing.assert_array_equal(info["final_obs"][game], last[game])
        assert not np.array_equal(info["final_obs"][game], obs[game])


def test_next_step_mode_ignores_the_action_of_the_reset_step():
    after_reset = []
    for action in range(5):  # whatever the action, the reset step gives the reset state
        vec = envs.make_vec(1, preset="two-agent", autoreset_mode="next_step", max_steps=3, error_rate=0.0)
        vec.reset(seed=0)
        truncated = [vec.step(np.array([[4, 4]]))[3][0] for _ in range(3)]
        assert truncated == [False, False, True]
        obs, reward, terminated, truncated, info = vec.step(np.array([[action, action]]))
        assert reward[0] == 0.0 and not truncated[0] and not terminated[0] and info["step"][0] == 0
        after_reset.append((obs, info["robots"]))
    for obs, robots in after_reset[1:]:
        np.testing.assert_array_equal(obs, after_reset[0][0])
        np.testing.assert_array_equal(robots, after_reset[0][1])


def test_disabled_autoreset_keeps_counting():
    """No reset at the end: the step count goes on past max_steps, the episode stays truncated."""
    vec = envs.make_vec(1, preset="two-agent", autoreset_mode="disabled", max_steps=3)
    vec.reset(seed=0)
    flags = [bool(vec.step(np.array([[4, 4]]))[3][0]) for _ in range(3)]
    assert flags == [False, False, True]
    robots = vec.game.engine.pos.copy()
    for expected in (4, 5):
        *_, truncated, info = vec.step(np.array([[4, 4]]))  # 4: stay
        assert info["step"].tolist() == [expected] and truncated.tolist() == [True]
    np.testing.assert_array_equal(vec.game.engine.pos, robots)  # not put back at a start


def test_seed_list_matches_single_envs():
    vec = envs.make_vec(2, preset="three-agent")
    _, info = vec.reset(seed=[7, 3])
    for game, seed in enumerate([7, 3]):
        _, ref = gymnasium.make("MilkFactory-v0", preset="three-agent").reset(seed=seed)
        np.testing.assert_array_equal(info["robots"][game], ref["robots"])


@pytest.mark.parametrize("key", ["agent_rewards", "status", "carrying", "robots", "bottles", "boxes", "step", "score"])
def test_infos_are_arrays_with_masks(key):
    """Gymnasium's vector info: each key an array stacking the single envs' values, with its mask."""
    vec = envs.make_vec(3, preset="three-agent")
    seeds = [7, 3, 5]
    _, info = vec.reset(seed=seeds)
    singles = [gymnasium.make("MilkFactory-v0", preset="three-agent").reset(seed=s)[1] for s in seeds]
    np.testing.assert_array_equal(info[key], np.stack([np.asarray(single[key]) for single in singles]))
    assert isinstance(info[key], np.ndarray) and info[f"_{key}"].tolist() == [True, True, True]
