"""One engine plus its observer and info: the batched game that all three env faces view.

The Gymnasium env is a batch of one, the vector env a batch of many; the PettingZoo env
wraps the Gymnasium one. Each face only translates this object's arrays into its API.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from envs.config import GameConfig
from envs.engine import STATUS_NAMES, MilkFactoryEngine
from envs.observe import Observer

# object dtype: the checkers of Gymnasium and PettingZoo compare infos with np.allclose,
# which refuses numpy string arrays but compares object arrays entry by entry.
_STATUS_NAMES = np.array(STATUS_NAMES, dtype=object)


class BatchedMilkFactory:
    """A batch of games with observations: ``reset_games`` and ``step`` return numpy arrays."""

    def __init__(self, config: GameConfig, num_games: int) -> None:
        self.config = config
        self.num_games = num_games
        self.engine = MilkFactoryEngine(config, num_games)
        self.observer = Observer(config, num_games)
        self._boxes = np.broadcast_to(np.array(config.boxes, dtype=np.int64), (num_games, len(config.boxes), 2))
        self._last_rewards = np.zeros((num_games, config.n_robots), dtype=np.float32)

    def reset_games(self, games: np.ndarray | list[int], rngs: list[np.random.Generator | None]) -> None:
        """Start new episodes in ``games``; a generator given for a game re-seeds it."""
        for game, rng in zip(games, rngs, strict=True):
            if rng is not None:
                self.engine.seed_game(int(game), rng)
            self.engine.reset_game(int(game))
        self._last_rewards[games] = 0.0
        self.observer.reset(games)

    def observe(self, fresh_only: bool = False) -> np.ndarray:
        """Push the current pictures onto the stacks; returns the internal (G, ...) buffer.

        ``fresh_only``: only the games reset since the last call get their (first) picture.
        """
        return self.observer.observe(self.engine, self.engine.status(), fresh_only=fresh_only)

    def step(self, actions: np.ndarray, active: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Advance the (active) games; returns per-robot rewards (G, N) and truncated (G,)."""
        rewards, truncated = self.engine.step(actions, active)
        self._last_rewards = rewards
        return rewards, truncated

    def state_dict(self) -> dict[str, Any]:
        return {
            "engine": self.engine.state_dict(),
            "observer": self.observer.state_dict(),
            "last_rewards": self._last_rewards.copy(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.engine.load_state_dict(state["engine"])
        self.observer.load_state_dict(state["observer"])
        self._last_rewards = np.asarray(state["last_rewards"], dtype=np.float32).copy()

    def info(self) -> dict[str, Any]:
        """The true state of every game, as arrays whose first axis is the game."""
        e = self.engine
        status = e.status()
        return {
            "agent_rewards": self._last_rewards.copy(),
            "status": _STATUS_NAMES[status],
            "carrying": e.carrying.copy(),
            "robots": e.pos.copy(),
            "bottles": e.bottles.copy(),
            "boxes": self._boxes.copy(),
            "step": e.t.copy(),
            "score": e.score.copy(),
        }
