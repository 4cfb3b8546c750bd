"""The three faces (Gymnasium, PettingZoo, vector) play the same game, step for step.

Game i of a vector env reset with seed s is the Gymnasium env reset with seed s + i (and
the PettingZoo env reset with seed s + i), for the same actions, over several episodes:
later episodes are reset without a seed, so the generators carry on in every face.
"""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest

import envs

pytestmark = pytest.mark.slow  # plays every face of every preset step by step

SEED = 11
STEPS = 450  # more than two 200-step episodes
N_GAMES = 3
KWARGS = dict(error_rate=0.05)  # failures and repairs happen


def assert_same(actual, expected, where: str) -> None:
    """``assert_array_equal``, but paying for its message only when the arrays differ."""
    if not np.array_equal(actual, expected):
        np.testing.assert_array_equal(actual, expected, err_msg=where)


def assert_info_equal(single: dict, batched: dict, game: int, where: str) -> None:
    for key, value in single.items():
        assert_same(batched[key][game], value, f"{where}: info[{key!r}]")


def actions_for(preset: str) -> np.ndarray:
    n_robots = envs.make_config(preset).n_robots
    return np.random.default_rng(SEED).integers(0, 5, size=(STEPS, N_GAMES, n_robots))


def single_trajectory(preset: str, comm_map: str, game: int, actions: np.ndarray) -> list[tuple]:
    """(obs, reward, truncated, info, reset_obs, reset_info) per step of MilkFactory-v0."""
    env = gymnasium.make("MilkFactory-v0", preset=preset, comm_map=comm_map, **KWARGS)
    obs, info = env.reset(seed=SEED + game)
    out = [(obs, None, None, info, None, None)]
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        assert terminated is False
        reset = env.reset() if truncated else (None, None)
        out.append((obs, reward, truncated, info, *reset))
    return out


@pytest.fixture(scope="module", params=[("two-agent", "holder"), ("three-agent", "separate")], ids=str)
def case(request):
    preset, comm_map = request.param
    actions = actions_for(preset)
    singles = [single_trajectory(preset, comm_map, g, actions[:, g]) for g in range(N_GAMES)]
    return preset, comm_map, actions, singles


def test_the_trajectories_cover_failures_and_truncations(case):
    _, _, _, singles = case
    truncations = sum(bool(s[2]) for s in singles[0][1:])
    assert truncations == 2
    statuses = {str(v) for traj in singles for s in traj for v in s[3]["status"]}
    assert "failed" in statuses and "busy" in statuses
    assert any(s[1] for traj in singles for s in traj[1:])  # some reward was earned


def test_parallel_env_matches_gymnasium_env(case):
    preset, comm_map, actions, singles = case
    for game in range(N_GAMES):
        par = envs.parallel_env(preset=preset, comm_map=comm_map, **KWARGS)
        agents = par.possible_agents
        obs, infos = par.reset(seed=SEED + game)
        ref_obs, _, _, ref_info, _, _ = singles[game][0]
        for a in agents:
            assert_same(obs[a], ref_obs, "reset")
            assert_info_equal(ref_info, {k: [v] for k, v in infos[a]["state"].items()}, 0, "reset")
        for t in range(STEPS):
            obs, rewards, terms, truncs, infos = par.step({a: int(actions[t, game, i]) for i, a in enumerate(agents)})
            ref_obs, ref_reward, ref_trunc, ref_info, reset_obs, reset_info = singles[game][t + 1]
            where = f"game {game} step {t}"
            assert list(rewards) == agents
            assert [rewards[a] for a in agents] == ref_info["agent_rewards"].tolist(), where
            assert sum(rewards.values()) == ref_reward, where
            assert all(v is False for v in terms.values())
            assert all(v == ref_trunc for v in truncs.values()), where
            for i, a in enumerate(agents):
                assert_same(obs[a], ref_obs, where)
                assert_info_equal(ref_info, {k: [v] for k, v in infos[a]["state"].items()}, 0, where)
                assert infos[a]["status"] == str(ref_info["status"][i])
                assert infos[a]["reward"] == ref_info["agent_rewards"][i]
            if ref_trunc:
                assert par.agents == []
                obs, infos = par.reset()
                assert_same(obs[agents[0]], reset_obs, where)
                assert_info_equal(reset_info, {k: [v] for k, v in infos[agents[0]]["state"].items()}, 0, where)


def test_vector_env_same_step_matches_gymnasium_env(case):
    preset, comm_map, actions, singles = case
    vec = envs.make_vec(N_GAMES, preset=preset, comm_map=comm_map, autoreset_mode="same_step", **KWARGS)
    obs, info = vec.reset(seed=SEED)
    for g in range(N_GAMES):
        assert_same(obs[g], singles[g][0][0], "reset")
        assert_info_equal(singles[g][0][3], info, g, "reset")
    for t in range(STEPS):
        obs, reward, terminated, truncated, info = vec.step(actions[t])
        assert not terminated.any()
        for g in range(N_GAMES):
            ref_obs, ref_reward, ref_trunc, ref_info, reset_obs, reset_info = singles[g][t + 1]
            where = f"game {g} step {t}"
            assert reward[g] == ref_reward, where
            assert truncated[g] == ref_trunc, where
            if ref_trunc:
                assert info["_final_obs"][g] and info["_final_info"][g]
                assert_same(info["final_obs"][g], ref_obs, where)
                assert_info_equal(ref_info, info["final_info"], g, where)
                assert_same(obs[g], reset_obs, where)
                assert_info_equal(reset_info, info, g, where)
            else:
                assert "_final_obs" not in info or not info["_final_obs"][g]
                assert_same(obs[g], ref_obs, where)
                assert_info_equal(ref_info, info, g, where)


def test_vector_env_next_step_matches_gymnasium_env(case):
    """next_step: the step after a truncation resets that game, with reward 0, ignoring its action."""
    preset, comm_map, actions, _ = case
    vec = envs.make_vec(N_GAMES, preset=preset, comm_map=comm_map, autoreset_mode="next_step", **KWARGS)
    singles = [gymnasium.make("MilkFactory-v0", preset=preset, comm_map=comm_map, **KWARGS) for _ in range(N_GAMES)]
    obs, info = vec.reset(seed=SEED)
    for g, env in enumerate(singles):
        ref_obs, ref_info = env.reset(seed=SEED + g)
        assert_same(obs[g], ref_obs, "reset")
        assert_info_equal(ref_info, info, g, "reset")
    ended = [False] * N_GAMES
    resets = 0
    for t in range(STEPS):
        obs, reward, terminated, truncated, info = vec.step(actions[t])
        assert not terminated.any()
        for g, env in enumerate(singles):
            where = f"game {g} step {t}"
            if ended[g]:  # this step resets the game; its action is ignored
                ref_obs, ref_info = env.reset()
                ref_reward, ref_trunc = 0.0, False
                resets += 1
            else:
                ref_obs, ref_reward, _, ref_trunc, ref_info = env.step(actions[t, g])
            ended[g] = ref_trunc
            assert reward[g] == ref_reward, where
            assert truncated[g] == ref_trunc, where
            assert_same(obs[g], ref_obs, where)
            assert_info_equal(ref_info, info, g, where)
    assert resets == 2 * N_GAMES
