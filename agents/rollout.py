"""Rollout storage: T_max steps of a batch of games, preallocated as (T, B, ...) tensors."""

from __future__ import annotations

import torch

from agents.loss import n_step_returns


class Rollout:
    """What one update learns from: observations, joint actions, team rewards, bootstraps."""

    def __init__(
        self, t_max: int, num_envs: int, obs_shape: tuple[int, ...], n_robots: int, device: torch.device
    ) -> None:
        self.t_max, self.num_envs = t_max, num_envs
        self.obs = torch.zeros((t_max, num_envs, *obs_shape), dtype=torch.uint8, device=device)
        self.actions = torch.zeros((t_max, num_envs, n_robots), dtype=torch.int64, device=device)
        self.rewards = torch.zeros((t_max, num_envs), dtype=torch.float32, device=device)
        # NaN: the episode goes on after this step; a number: the value to continue from.
        self.bootstrap = torch.full((t_max, num_envs), float("nan"), dtype=torch.float32, device=device)

    def returns(self, last_value: torch.Tensor, gamma: float) -> torch.Tensor:
        """(T, B) n-step returns, bootstrapped from ``last_value`` = V(s_T)."""
        return n_step_returns(self.rewards, self.bootstrap, last_value, gamma)

    def flat(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Observations (T*B, ...) and actions (T*B, N), time-major."""
        return self.obs.flatten(0, 1), self.actions.flatten(0, 1)
