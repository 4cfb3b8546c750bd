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
from agents.network import ActorCritic
from envs.config import GameConfig
from envs.engine import N_ACTIONS
from envs.scripted import ScriptedPolicy
from envs.validation import fail
from envs.vector import MilkFactoryVectorEnv

Policy = Callable[[np.ndarray, dict[str, Any]], np.ndarray]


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


def model_policy(model: ActorCritic, device: torch.device, greedy: bool, seed: int) -> Policy:
    """Actions from the network: sampled from its heads (the default) or their argmax.

    A recurrent network's memory starts empty at the first call and is carried from step to
    step: an evaluation's games each play one episode, from its first step (:class:`Evaluation`).
    """
    generator = torch.Generator().manual_seed(seed)
    memory: torch.Tensor | None = None

    @torch.no_grad()
    def act(obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        nonlocal memory
        x = torch.from_numpy(obs).to(device)
        if memory is None:
            memory = model.initial_state(x.shape[0], device)
        logits, _, memory = model.step(x, memory)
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


class Evaluation:
    """One evaluation, played a step of all its games at a time (:meth:`step`), so that it can change threads.

    ``steps // max_steps`` whole episodes run at once; ``record`` keeps game 0's episode. The
    steps are the same whichever thread plays each (see :mod:`vmap_cli.experiment.checkpoint_evals`).
    """

    def __init__(
        self,
        game: GameConfig,
        make_policy: Callable[[MilkFactoryVectorEnv], Policy],
        steps: int = 10_000,
        seed: int = 0,
        record: bool = False,
    ) -> None:
        if steps < game.max_steps:
            fail("steps", steps, f"at least one episode ({game.max_steps} steps) is needed")
        episodes = steps // game.max_steps
        self.game, self.record = game, record
        self.env = MilkFactoryVectorEnv(
            episodes, config=game, autoreset_mode="disabled", copy=False, render_mode="rgb_array" if record else None
        )
        self.policy = make_policy(self.env)
        self.obs, self.info = self.env.reset(seed=seed)
        self.totals = np.zeros(episodes)
        self.per_robot = np.zeros((episodes, game.n_robots))
        self.played = 0
        self._result = EvalResult([], [])

    @property
    def done(self) -> bool:
        return self.played == self.game.max_steps

    def step(self) -> None:
        """One step of every game."""
        actions = np.asarray(self.policy(self.obs, self.info))
        if self.record:
            _record(self._result, self.env, self.obs, actions, self.info)
        self.obs, reward, _, _, self.info = self.env.step(actions)
        if self.record:
            self._result.rewards.append(float(reward[0]))
        self.totals += reward
        self.per_robot += self.info["agent_rewards"]
        self.played += 1

    def play(self) -> EvalResult:
        """Play the steps left; the result."""
        while not self.done:
            self.step()
        return self.result()

    def result(self) -> EvalResult:
        """The episodes' totals, once every step is played."""
        if not self.done:
            raise RuntimeError(f"the evaluation has played {self.played} of its {self.game.max_steps} steps")
        result = self._result
        if self.record and len(result.frames) == self.played:  # the last frame, after the last step
            _record(result, self.env, self.obs, None, self.info)
        result.episode_rewards = [float(v) for v in self.totals]
        result.agent_means = [float(v) for v in self.per_robot.mean(axis=0)]
        return result


def evaluate(
    game: GameConfig,
    make_policy: Callable[[MilkFactoryVectorEnv], Policy],
    steps: int = 10_000,
    seed: int = 0,
    record: bool = False,
) -> EvalResult:
    """Play ``steps // max_steps`` whole episodes at once; ``record`` keeps game 0's episode."""
    return Evaluation(game, make_policy, steps, seed, record).play()


def _record(
    result: EvalResult, env: MilkFactoryVectorEnv, obs: np.ndarray, actions: np.ndarray | None, info: dict[str, Any]
) -> None:
    result.frames.append(env.render_game(0))
    result.observations.append(obs[0].copy())
    result.statuses.append([str(s) for s in info["status"][0]])
    if actions is not None:
        result.actions.append([int(a) for a in actions[0]])
