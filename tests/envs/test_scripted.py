"""ScriptedPolicy, the ceiling, and larger factories expressed by parameters alone."""

from __future__ import annotations

from pathlib import Path

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import envs
from agents.evaluate import evaluate, scripted_policy
from envs.config import make_config
from envs.engine import ACT, LEFT, RIGHT, UP
from envs.optimum import best_from

BIG = dict(width=7, height=6, n_pickup=3, n_mechanic=2, n_bottles=3, boxes=((5, 0), (5, 3), (5, 6)))


def play(env, policy, seed: int) -> float:
    _, info = env.reset(seed=seed)
    total, truncated = 0.0, False
    while not truncated:
        _, reward, terminated, truncated, info = env.step(policy.act(info))
        assert not terminated
        total += reward
    return total


@pytest.mark.parametrize("seed", range(6))
def test_scripted_two_agent_at_er_0_is_at_most_one_bottle_below_its_starts_optimum(seed):
    """Not optimal: from (1,1) and (2,0) it misses the early bottle the exact search catches (440 of 450)."""
    env = gymnasium.make("MilkFactory-v0", preset="two-agent", error_rate=0.0, observation="grid")
    _, info = env.reset(seed=seed)
    best = best_from(make_config("two-agent", error_rate=0.0), [tuple(info["robots"][0])])
    score = play(env, envs.ScriptedPolicy(env), seed)
    assert best - 10 <= score <= best, (info["robots"][0], score, best)


def test_scripted_two_agent_scores_450_when_it_starts_under_the_bottle():
    env = gymnasium.make("MilkFactory-v0", preset="two-agent", error_rate=0.0, observation="grid")
    policy = envs.ScriptedPolicy(env)
    for seed in range(200):
        _, info = env.reset(seed=seed)
        if tuple(info["robots"][0]) == (1, 0):
            break
    else:  # the seeding is deterministic: this start must exist, and a test that skips proves nothing
        pytest.fail("no seed below 200 starts the pick-up robot under the bottle")
    assert play(env, policy, seed) == 450.0


def test_scripted_two_agent_at_er_001_never_below_400():
    env = gymnasium.make("MilkFactory-v0", preset="two-agent", error_rate=0.01, observation="grid")
    policy = envs.ScriptedPolicy(env)
    scores = [play(env, policy, seed) for seed in range(5)]
    assert min(scores) >= 400.0, scores


@pytest.mark.slow  # plays 8 three-agent episodes
def test_scripted_three_agent_scores_near_its_documented_ceiling():
    """The README's scripted ceiling at ER 0.01 is 772.2 (10,000 steps); 8 episodes (measured: 782.5) stay near it."""
    env = gymnasium.make("MilkFactory-v0", preset="three-agent", error_rate=0.01, observation="grid")
    policy = envs.ScriptedPolicy(env)
    scores = [play(env, policy, seed) for seed in range(8)]
    assert abs(sum(scores) / len(scores) - 772.2) <= 30 and min(scores) >= 700, scores


def test_scripted_policy_needs_a_milk_factory_env():
    with pytest.raises(ValueError, match="env="):
        envs.ScriptedPolicy(gymnasium.make("CartPole-v1"))


def test_scripted_policy_works_on_the_parallel_env():
    env = envs.parallel_env(preset="two-agent", error_rate=0.0)
    policy = envs.ScriptedPolicy(env)
    _, infos = env.reset(seed=0)
    total = 0.0
    while env.agents:
        actions = policy.act(infos["pickup_0"]["state"])
        _, rewards, _, _, infos = env.step(dict(zip(env.agents, actions.tolist(), strict=True)))
        total += sum(rewards.values())
    assert total in (440.0, 450.0)


# -- a larger factory ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("comm_map", "observation"), [("holder", "pixels"), ("separate", "pixels"), ("holder", "grid")]
)
def test_big_factory_passes_check_env(comm_map, observation):
    env = gymnasium.make("MilkFactory-v0", preset=None, comm_map=comm_map, observation=observation, **BIG)
    check_env(env.unwrapped, skip_render_check=True)


def test_big_factory_shapes_and_rendering():
    env = gymnasium.make("MilkFactory-v0", preset=None, comm_map="separate", render_mode="rgb_array", **BIG)
    obs, info = env.reset(seed=0)
    assert obs.shape == (1 + 3, 4, 84, 84)
    assert env.action_space.nvec.tolist() == [5] * 5
    assert info["robots"].shape == (5, 2) and info["bottles"].tolist() == [0, 1, 2]
    assert env.render().shape[1] == 7 * 60
    par = envs.parallel_env(preset=None, **BIG)
    assert par.possible_agents == ["pickup_0", "pickup_1", "pickup_2", "mechanic_0", "mechanic_1"]


def test_big_factory_scripted_policy_scores():
    env = gymnasium.make("MilkFactory-v0", preset=None, observation="grid", error_rate=0.02, **BIG)
    info_rewards = np.zeros(5)
    policy = envs.ScriptedPolicy(env)
    _, info = env.reset(seed=0)
    truncated = False
    while not truncated:
        _, _, _, truncated, info = env.step(policy.act(info))
        info_rewards += info["agent_rewards"]
    # Measured (seeds 0-2): each pick-up robot 280-330 (14+ bottles picked and dropped), random 0-10.
    assert (info_rewards[:3] >= 200).all(), info_rewards  # every pick-up robot delivers, not just one
    assert info_rewards[3:].sum() >= 20, info_rewards  # the mechanics repair (ER 0.02 fails ~4 times each)


def test_big_factory_vector_env_runs():
    vec = envs.make_vec(4, preset=None, autoreset_mode="same_step", error_rate=0.05, **BIG)
    vec.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(210):
        obs, reward, _, truncated, info = vec.step(rng.integers(0, 5, size=(4, 5)))
    assert obs.shape == (4, 4, 84, 84)
    assert (info["step"] == 10).all()


# -- several mechanics and the bigger presets ------------------------------------------------------


def scripted_step(preset: str, pos, failed) -> np.ndarray:
    """The scripted joint action in a hand-built state of ``preset`` (robots at ``pos``, pick-up robots ``failed``)."""
    env = gymnasium.make("MilkFactory-v0", preset=preset, error_rate=0.0)
    _, info = env.reset(seed=0)
    c = env.unwrapped.config
    info = {
        **info,
        "robots": np.array(pos),
        "status": ["failed" if f else "idle" for f in failed] + ["idle"] * c.n_mechanic,
        "carrying": np.zeros(c.n_robots, dtype=bool),
    }
    return envs.ScriptedPolicy(env).act(info)


def test_two_mechanics_beside_one_failed_robot_repair_it_once():
    #           pick-ups 0-3                 mechanics 4, 5 on both sides of pick-up 0
    pos = [(2, 3), (1, 0), (1, 6), (3, 6), (2, 2), (2, 4)]
    actions = scripted_step("six-agent", pos, [True, False, False, False])
    assert (actions[4:] == ACT).sum() == 1, actions  # the second one does not act on the same robot


def test_two_mechanics_head_for_two_failed_robots_one_each():
    pos = [(1, 0), (1, 6), (3, 3), (2, 3), (4, 1), (4, 5)]  # pick-ups 0 and 1 failed at the two far corners
    actions = scripted_step("six-agent", pos, [True, True, False, False])
    left, right = actions[4], actions[5]
    assert left in (LEFT, UP) and right in (RIGHT, UP), actions


def documented_ceiling(preset: str, column: str) -> str:
    """The cell of docs/game.md's ceiling table (mean ± standard error) for ``preset`` under ``column``."""
    lines = (Path(__file__).parents[2] / "docs" / "game.md").read_text().splitlines()
    header = next(line for line in lines if line.startswith("| preset | ER 0 |"))
    columns = [cell.strip() for cell in header.strip("|").split("|")]
    row = next(line for line in lines if line.startswith(f"| {preset} |"))
    return [cell.strip() for cell in row.strip("|").split("|")][columns.index(column)]


@pytest.mark.slow
@pytest.mark.parametrize("preset", ["four-agent", "six-agent", "ten-agent"])
def test_the_bigger_presets_are_played_as_docs_game_says_every_robot_doing_its_part(preset):
    """At ER 0.05 over the protocol's 10,000 steps: the score docs/game.md gives (so a weaker scripted policy, or a
    stale table, fails), every pick-up robot delivering (the bottles' flow, not the robots, is the limit: the robot
    nearest the belt takes most) and the mechanics repairing."""
    cfg = make_config(preset, error_rate=0.05)
    result = evaluate(cfg, scripted_policy, steps=10_000, seed=0)
    assert f"{result.mean:.1f} ± {result.stderr:.1f}" == documented_ceiling(preset, "ER 0.05")
    pickups, mechanics = result.agent_means[: cfg.n_pickup], result.agent_means[cfg.n_pickup :]
    assert min(pickups) >= 20 and sum(mechanics) >= 50, result.agent_means
