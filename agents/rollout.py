"""Rollout storage: T_max steps of a batch of games, preallocated as (T, B, ...) tensors."""

from __future__ import annotations

import torch


class Rollout:
    """What one update learns from: observations, joint actions, team rewards and how episodes ended."""

    def __init__(
        self, t_max: int, num_envs: int, obs_shape: tuple[int, ...], n_robots: int, device: torch.device
    ) -> None:
        self.t_max, self.num_envs = t_max, num_envs
        self.obs = torch.zeros((t_max, num_envs, *obs_shape), dtype=torch.uint8, device=device)
        self.actions = torch.zeros((t_max, num_envs, n_robots), dtype=torch.int64, device=device)
        self.rewards = torch.zeros((t_max, num_envs), dtype=torch.float32, device=device)
        self.ended = torch.zeros((t_max, num_envs), dtype=torch.bool, device=device)
        """The episode ended at this step (terminal or truncated): the return restarts from ``bootstrap``."""
        self.bootstrap = torch.zeros((t_max, num_envs), dtype=torch.float32, device=device)
        """Where ``ended``: the value to continue from, 0 at a terminal state, V(final obs) at a truncation."""
        self.initial_memory: torch.Tensor | None = None
        """A recurrent network's state before the rollout's first step (None without memory)."""
        self.prepared: torch.Tensor | None = None
        """The observations, flattened, as the training pass's input (``ActorCritic.prepare``), where the
        acting side prepared them; None: the network converts ``obs`` itself."""
        self._inputs: torch.Tensor | None = None
        self._channels_last = False

    def input_buffer(self, shape: tuple[int, ...], dtype: torch.dtype, channels_last: bool) -> torch.Tensor:
        """A (T, B, *shape) buffer for the training pass's input, each step's (B, *shape) in that layout; kept."""
        buffer = self._inputs
        if buffer is None or buffer.dtype != dtype or buffer.shape[2:] != shape or self._channels_last != channels_last:
            layout = torch.channels_last if channels_last else torch.contiguous_format
            flat = torch.empty((self.t_max * self.num_envs, *shape), dtype=dtype, device=self.obs.device)
            buffer = flat.contiguous(memory_format=layout).view(self.t_max, self.num_envs, *shape)
            self._inputs, self._channels_last = buffer, channels_last
        return buffer

    def start(self, memory: torch.Tensor | None = None) -> None:
        """A new rollout is played into the buffers, from a recurrent network's state ``memory``: no episode has
        ended in it and nothing is prepared."""
        self.initial_memory = memory
        self.ended.zero_()
        self.bootstrap.zero_()
        self.prepared = None

    def flat(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Observations (T*B, ...) and actions (T*B, N), time-major; the prepared observations if there are."""
        obs = self.prepared if self.prepared is not None else self.obs.flatten(0, 1)
        return obs, self.actions.flatten(0, 1)

    def state_dict(self) -> dict[str, torch.Tensor]:
        """The buffers (a rollout played but not yet learned from travels in a pipelined checkpoint)."""
        return {name: getattr(self, name).cpu().clone() for name in BUFFERS}

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        for name in BUFFERS:
            getattr(self, name).copy_(state[name])
        self.prepared = None  # derived from obs: the network converts them again, to the same numbers


BUFFERS = ("obs", "actions", "rewards", "ended", "bootstrap")
