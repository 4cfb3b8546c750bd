"""The paper's evaluation protocol: a policy plays 10,000 steps (50 episodes of 200).

All episodes run side by side in one vector env (one batched prediction per step); the
result is every episode's total (team) reward, their mean and standard error, and each
robot's mean reward per episode. A recorder can keep game 0's frames, actions and
statuses for videos and logs.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from agents.learner import sample_actions
from envs.config import GameConfig
from envs.engine import N_ACTIONS
from envs.scripted import ScriptedPolicy
from envs.validation import fail
from envs.vector import MilkFactoryVectorEnv

Policy = Callable[[np.ndarray, dict[str, Any]], np.ndarray]
POLICIES = ("model", "scripted", "random")


@dataclass
class EvalResult:
    episode_rewards: list[float]
    agent_means: list[float]
    frames: list[np.ndarray] = field(default_factory=list)
    observations: list[np.ndarray] = field(default_factory=list)
    actions: list[list[int]] = field(default_factory=list)
    statuses: list[list[str]] = field(default_factory=list)
    rewards: list[float] = field(default_factory=list)
    """Game 0's team reward of each recorded step (beside ``actions``)."""

    @property
    def episodes(self) -> int:
        return len(self.episode_rewards)

    @property
    def mean(self) -> float:
        return float(np.mean(self.episode_rewards))

    @property
    def stderr(self) -> float:
        n = len(self.episode_rewards)
        return float(np.std(self.episode_rewards, ddof=1) / math.sqrt(n)) if n > 1 else 0.0

    def summary(self) -> dict[str, Any]:
        return {
            "mean": self.mean,
            "stderr": self.stderr,
            "episodes": self.episodes,
            "agent_means": self.agent_means,
            "episode_rewards": self.episode_rewards,
        }


def model_policy(model: torch.nn.Module, device: torch.device, greedy: bool, seed: int) -> Policy:
    """Actions from the network: sampled from its heads (the default) or their argmax."""
    generator = torch.Generator().manual_seed(seed)

    @torch.no_grad()
    def act(obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        logits, _ = model(torch.from_numpy(obs).to(device))
        if greedy:
            return logits.argmax(dim=-1).cpu().numpy()
        return sample_actions(logits, generator).numpy()

    return act


def scripted_policy(env: MilkFactoryVectorEnv) -> Policy:
    """The hand-written ceiling, applied game by game."""
    script = ScriptedPolicy(env)

    def act(obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        return np.stack(
            [script.act({k: v[g] for k, v in info.items() if not k.startswith("_")}) for g in range(env.num_envs)]
        )

    return act


def random_policy(env: MilkFactoryVectorEnv, seed: int) -> Policy:
    rng = np.random.default_rng(seed)
    return lambda obs, info: rng.integers(0, N_ACTIONS, size=(env.num_envs, env.config.n_robots))


def evaluate(
    game: GameConfig,
    make_policy: Callable[[MilkFactoryVectorEnv], Policy],
    steps: int = 10_000,
    seed: int = 0,
    record: bool = False,
) -> EvalResult:
    """Play ``steps // max_steps`` whole episodes at once; ``record`` keeps game 0's episode."""
    if steps < game.max_steps:
        fail("steps", steps, f"at least one episode ({game.max_steps} steps) is needed")
    episodes = steps // game.max_steps
    env = MilkFactoryVectorEnv(
        episodes, config=game, autoreset_mode="disabled", copy=False, render_mode="rgb_array" if record else None
    )
    policy = make_policy(env)
    obs, info = env.reset(seed=seed)
    totals = np.zeros(episodes)
    per_robot = np.zeros((episodes, game.n_robots))
    result = EvalResult([], [])
    for _ in range(game.max_steps):
        actions = np.asarray(policy(obs, info))
        if record:
            _record(result, env, obs, actions, info)
        obs, reward, _, _, info = env.step(actions)
        if record:
            result.rewards.append(float(reward[0]))
        totals += reward
        per_robot += info["agent_rewards"]
    if record:
        _record(result, env, obs, None, info)
    result.episode_rewards = [float(v) for v in totals]
    result.agent_means = [float(v) for v in per_robot.mean(axis=0)]
    return result


def _record(
    result: EvalResult, env: MilkFactoryVectorEnv, obs: np.ndarray, actions: np.ndarray | None, info: dict[str, Any]
) -> None:
    result.frames.append(env.render_game(0))
    result.observations.append(obs[0].copy())
    result.statuses.append([str(s) for s in info["status"][0]])
    if actions is not None:
        result.actions.append([int(a) for a in actions[0]])
