"""What every runner is: the :class:`Trainer` protocol and its checkpoint layout (made by :mod:`agents.runners`).

A trainer's ``state_dict()`` alone is a loadable checkpoint (:mod:`agents.checkpoint`): it
holds the model, the optimiser, the step and update counts, torch's random state and the
config (game and learner) that built it; the sync runner adds its games and action
generator, so that it resumes exactly.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, Protocol

import torch

from agents.config import LearnerConfig
from agents.network import ActorCritic
from envs.config import GameConfig

UpdateHook = Callable[[int, dict[str, Any]], None]
"""Called after each update with the step count and that update's metrics."""
StopCheck = Callable[[], bool]
"""Asked between updates: True stops the training at that update boundary."""


class Trainer(Protocol):
    """Trains ``model`` on the game; :class:`agents.sync.SyncTrainer` and :class:`agents.async_.AsyncTrainer`."""

    model: ActorCritic
    device: torch.device
    updates: int

    @property
    def step(self) -> int:
        """Environment steps trained so far (summed over games)."""
        ...

    def train(self, until_step: int, on_update: UpdateHook | None = None, should_stop: StopCheck | None = None) -> None:
        """Update until ``until_step`` (capped at the budget) or until ``should_stop()`` says so."""
        ...

    def state_dict(self) -> dict[str, Any]: ...

    def load_state_dict(self, state: dict[str, Any]) -> None: ...

    def close(self) -> None: ...


def trainer_state(
    model: torch.nn.Module,
    optimizer: torch.optim.Optimizer,
    step: int,
    updates: int,
    game: GameConfig,
    cfg: LearnerConfig,
) -> dict[str, Any]:
    """The part of a checkpoint both runners write; the sync runner adds ``env`` and ``rng.actions``."""
    return {
        "model": model.state_dict(),
        "optimizer": optimizer.state_dict(),
        "step": step,
        "updates": updates,
        "rng": {"torch": torch.get_rng_state()},
        "config": checkpoint_config(game, cfg),
    }


def checkpoint_config(game: GameConfig, cfg: LearnerConfig) -> dict[str, Any]:
    """The config a checkpoint holds: the game and learner settings that built the trainer, every field."""
    return {"game": game.to_dict(), "learner": dataclasses.asdict(cfg)}
