"""Milk Factory as a PettingZoo ``ParallelEnv``: one agent per robot, each with its own reward.

=================  =================================================================
Agents             ``pickup_0`` .. ``pickup_{P-1}``, ``mechanic_0`` .. ``mechanic_{M-1}``
Action shape       ``Discrete(5)`` per agent (0 left, 1 right, 2 up, 3 down, 4 act)
Observation shape  the shared picture of ``MilkFactory-v0``, the same for every agent; with
                   ``observation_radius`` R > 0, agent i's own window, ``obs[i]`` of it
Rewards            each robot's own (+10 per pick, drop or repair)
Episode end        every agent truncated after ``max_steps``; no termination
=================  =================================================================

All robots see the same global picture (with the communication map): actor head i of
the shared network is what tells robot i apart, as in the paper. With a partial view each
agent observes only its own window (and the map, whole); ``state()`` is every window.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from envs.engine import N_ACTIONS
from envs.gym_env import MilkFactoryEnv


class MilkFactoryParallelEnv(ParallelEnv):
    """The PettingZoo face of the game; keyword arguments as for ``MilkFactory-v0``."""

    metadata = {"name": "milk_factory_v0", "render_modes": ["rgb_array"], "render_fps": 8, "is_parallelizable": True}

    def __init__(self, **kwargs: Any) -> None:
        self._env = MilkFactoryEnv(**kwargs)
        self.config = self._env.config
        self.render_mode = self._env.render_mode
        self.possible_agents = list(self.config.agent_names)
        self.agents: list[str] = []
        # PettingZoo wants the same space object on every call: built once per agent here.
        whole = self._env.observation_space
        own = spaces.Box(0, int(whole.high.max()), shape=whole.shape[1:], dtype=whole.dtype)
        self.observation_spaces = {a: own if self.config.partial_view else whole for a in self.possible_agents}
        self.action_spaces = {a: spaces.Discrete(N_ACTIONS) for a in self.possible_agents}

    def observation_space(self, agent: str) -> spaces.Box:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Discrete:
        return self.action_spaces[agent]

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self._env.reset(seed=seed, options=options)
        self.agents = self.possible_agents[:]
        return self._observations(obs, self.agents), self._per_agent(info)

    def step(self, actions: dict[str, int]):
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"missing actions for agents {missing}: one action in 0..4 per live agent")
        joint = np.array([actions[a] for a in self.possible_agents], dtype=np.int64)
        obs, _, _, truncated, info = self._env.step(joint)
        agents = self.agents
        rewards = {a: float(info["agent_rewards"][i]) for i, a in enumerate(self.possible_agents) if a in agents}
        observations = self._observations(obs, agents)
        infos = {a: v for a, v in self._per_agent(info).items() if a in agents}
        terminations = {a: False for a in agents}
        truncations = {a: truncated for a in agents}
        if truncated:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def _observations(self, obs: np.ndarray, agents: list[str]) -> dict[str, np.ndarray]:
        """The shared picture for every agent, or (partial views) each agent's own window."""
        if not self.config.partial_view:
            return {a: obs for a in agents}
        return {a: obs[i] for i, a in enumerate(self.possible_agents) if a in agents}

    def _per_agent(self, info: dict[str, Any]) -> dict[str, dict[str, Any]]:
        """Each agent's info holds its own status and reward, and the shared true state."""
        out = {}
        for i, agent in enumerate(self.possible_agents):
            own = {"status": str(info["status"][i]), "reward": float(info["agent_rewards"][i])}
            out[agent] = {**own, "state": info}
        return out

    def render(self) -> np.ndarray | None:
        return self._env.render()

    def close(self) -> None:
        self._env.close()

    def state(self) -> np.ndarray:
        """The global picture (what every agent sees); with partial views, every agent's window."""
        return self._env.game.observer.stack[0].copy()


def parallel_env(**kwargs: Any) -> MilkFactoryParallelEnv:
    """A PettingZoo ParallelEnv of Milk Factory; keyword arguments as for ``MilkFactory-v0``."""
    return MilkFactoryParallelEnv(**kwargs)
