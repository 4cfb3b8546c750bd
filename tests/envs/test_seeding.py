"""Seeds: the same seed replays the same episode; different seeds start differently."""

from __future__ import annotations

import gymnasium
import numpy as np

import envs


def episode(seed: int, preset: str = "three-agent", steps: int = 200, **kwargs) -> list:
    env = gymnasium.make("MilkFactory-v0", preset=preset, error_rate=0.05, **kwargs)
    obs, info = env.reset(seed=seed)
    actions = np.random.default_rng(123).integers(0, 5, size=(steps, env.unwrapped.config.n_robots))
    out = [(obs, 0.0, info)]
    for a in actions:
        obs, reward, _, _, info = env.step(a)
        out.append((obs, reward, info))
    return out


def assert_same_episode(a: list, b: list) -> None:
    assert len(a) == len(b)
    for t, ((obs_a, r_a, info_a), (obs_b, r_b, info_b)) in enumerate(zip(a, b, strict=True)):
        assert r_a == r_b, t
        assert np.array_equal(obs_a, obs_b), t
        for key in info_a:
            assert np.array_equal(info_a[key], info_b[key]), (t, key)


def test_same_seed_same_episode():
    first, second = episode(5), episode(5)
    assert_same_episode(first, second)
    assert any(str(s) == "failed" for _, _, info in first for s in info["status"])  # the failures replay too


def test_reseeding_the_same_env_replays_the_episode():
    env = gymnasium.make("MilkFactory-v0", preset="two-agent", error_rate=0.1, observation="grid")
    runs = []
    for _ in range(2):
        env.reset(seed=9)
        rng = np.random.default_rng(0)
        runs.append([env.step(rng.integers(0, 5, size=2))[4]["robots"].copy() for _ in range(50)])
    np.testing.assert_array_equal(runs[0], runs[1])


def test_different_seeds_different_start_positions():
    starts = set()
    for seed in range(10):
        _, info = gymnasium.make("MilkFactory-v0", preset="three-agent").reset(seed=seed)
        starts.add(tuple(map(tuple, info["robots"])))
    assert len(starts) > 5


def test_different_seeds_different_failures():
    a, b = episode(1, preset="two-agent"), episode(2, preset="two-agent")
    fails_a = [str(info["status"][0]) == "failed" for _, _, info in a]
    fails_b = [str(info["status"][0]) == "failed" for _, _, info in b]
    assert fails_a != fails_b


def test_start_positions_are_distinct_floor_tiles():
    vec = envs.make_vec(64, preset="three-agent")
    _, info = vec.reset(seed=0)
    robots = info["robots"]  # (G, N, 2)
    assert (robots[:, :, 0] >= 1).all()  # never on the belt
    flat = robots[:, :, 0] * 5 + robots[:, :, 1]
    assert all(len(set(row)) == 3 for row in flat.tolist())
    assert len({tuple(row) for row in flat.tolist()}) > 50


def starts_after_seed_3(unseeded: int) -> list[list]:
    env = gymnasium.make("MilkFactory-v0", preset="two-agent")
    starts = [env.reset(seed=3)[1]["robots"].tolist()]
    starts += [env.reset()[1]["robots"].tolist() for _ in range(unseeded)]
    return starts


def test_unseeded_episodes_continue_the_stream():
    """After reset(seed=3), unseeded resets draw new starts from that stream: the same on every env, not reseeded."""
    starts = starts_after_seed_3(6)
    assert starts == starts_after_seed_3(6)
    assert any(start != starts[0] for start in starts[1:])
