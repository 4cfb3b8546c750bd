"""A rollout of random frames, actions and rewards: what the benchmarks time the learner's training pass on.

``ActorLearner.learn`` takes any filled :class:`~agents.rollout.Rollout` and a bootstrap value,
so the benchmarks time the real training pass (returns, loss, backward, RMSProp) without
playing games; the numbers it learns are noise, its cost is an update's.
"""

from __future__ import annotations

import torch

from agents.config import LearnerConfig
from agents.rollout import Rollout
from envs.config import GameConfig
from envs.engine import N_ACTIONS
from envs.observe import observation_shape


def random_rollout(game: GameConfig, cfg: LearnerConfig, num_envs: int, seed: int = 0) -> Rollout:
    """T_max steps of ``num_envs`` games, filled at random (no episode ends in it)."""
    generator = torch.Generator().manual_seed(seed)
    rollout = Rollout(cfg.t_max, num_envs, observation_shape(game), game.n_robots, torch.device("cpu"))
    rollout.obs.copy_(torch.randint(0, 256, rollout.obs.shape, dtype=torch.uint8, generator=generator))
    rollout.actions.copy_(torch.randint(0, N_ACTIONS, rollout.actions.shape, generator=generator))
    rollout.rewards.copy_(torch.randn(rollout.rewards.shape, generator=generator))
    return rollout
