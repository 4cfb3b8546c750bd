"""The synchronous runner (the default): one process, one batch of games, one model.

It predicts for the whole batch at once and updates after every T_max steps (A2C /
GA3C-style batching). With the same seed and config it is bit-identical on the CPU, run
after run, and a run resumed from a checkpoint equals an uninterrupted one.
"""

from __future__ import annotations

import time
from typing import Any

import torch

from agents.config import LearnerConfig
from agents.learner import (
    ActorLearner,
    UpdateHook,
    annealed_lr,
    apply_gradients,
    learner_state,
    make_model,
    make_optimizer,
    resolve_device,
    update_record,
)
from envs.config import GameConfig


class SyncTrainer:
    """``train(until_step)`` runs updates until the step count reaches ``until_step``."""

    def __init__(self, game: GameConfig, cfg: LearnerConfig) -> None:
        self.game, self.cfg = game, cfg
        self.device = resolve_device(cfg.device)
        torch.manual_seed(cfg.seed)
        self.model = make_model(game).to(self.device)
        self.optimizer = make_optimizer(self.model.parameters(), cfg)
        self.actor = ActorLearner(game, cfg, cfg.num_envs, cfg.seed, self.device)
        self.step = 0
        self.updates = 0

    def train(self, until_step: int, on_update: UpdateHook | None = None) -> None:
        until_step = min(until_step, self.cfg.total_steps)
        while self.step < until_step:
            started = time.perf_counter()
            lr = annealed_lr(self.cfg, self.step)
            for group in self.optimizer.param_groups:
                group["lr"] = lr
            self.actor.collect(self.model)
            loss, terms = self.actor.loss(self.model)
            norm = apply_gradients(self.model, self.optimizer, loss, self.cfg)
            self.step += self.cfg.steps_per_update
            self.updates += 1
            episodes = self.actor.take_episode_rewards()  # taken every update: the list stays short
            if on_update is not None:
                seconds = time.perf_counter() - started
                on_update(self.step, update_record(terms, norm, lr, seconds, episodes))

    def state_dict(self) -> dict[str, Any]:
        state = learner_state(self.model, self.optimizer, self.step, self.updates)
        state["rng"]["actions"] = self.actor.generator.get_state()
        state["env"] = self.actor.env.state_dict()
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.model.load_state_dict(state["model"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.step, self.updates = int(state["step"]), int(state["updates"])
        torch.set_rng_state(state["rng"]["torch"].cpu())  # RNG states are CPU tensors whatever the device
        self.actor.generator.set_state(state["rng"]["actions"].cpu())
        self.actor.env.load_state_dict(state["env"])

    def close(self) -> None:
        self.actor.env.close()
