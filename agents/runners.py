"""``make_trainer``: the runner a learner config asks for, sync (batched, bit-reproducible) or async (Hogwild)."""

from __future__ import annotations

from agents.config import LearnerConfig
from agents.trainer import Trainer
from envs.config import GameConfig


def make_trainer(game: GameConfig, cfg: LearnerConfig) -> Trainer:
    """The runner ``cfg.mode`` asks for."""
    if cfg.mode == "async":
        from agents.async_ import AsyncTrainer  # spawns processes: imported only when asked for

        return AsyncTrainer(game, cfg)
    from agents.sync import SyncTrainer

    return SyncTrainer(game, cfg)
