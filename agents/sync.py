"""The synchronous runner (the default): one process, one batch of games, one model.

It predicts for the whole batch at once and updates after every T_max steps (A2C /
GA3C-style batching); pipelined (:mod:`agents.pipeline`, the default on 2+ CPU threads) it
plays the next T_max steps while it learns from the last. With the same seed and config it
is bit-identical on the CPU, run after run, and a run resumed from a checkpoint equals an uninterrupted one.
"""

from __future__ import annotations

import contextlib
from typing import Any

import torch

from agents.checkpoint import CheckpointError, require_full
from agents.config import LearnerConfig
from agents.devices import resolve_device
from agents.learner import ActorLearner, make_optimizer
from agents.network import ActorCritic, make_model
from agents.pipeline import Pipeline
from agents.ppo import PPOLearner
from agents.precision import resolve_pipeline
from agents.trainer import StopCheck, UpdateHook, trainer_state
from envs.config import GameConfig


class SyncTrainer:
    """``train(until_step)`` runs updates until the step count reaches ``until_step``."""

    def __init__(
        self, game: GameConfig, cfg: LearnerConfig, model: ActorCritic | None = None, acting: ActorCritic | None = None
    ) -> None:
        """``model`` (the learning network) and ``acting`` (the one that plays, see :class:`ActorLearner`) let
        bench/train_speed.py time other layouts than a run's; None: what a run trains with."""
        self.game, self.cfg = game, cfg
        self.device = resolve_device(cfg.device)
        torch.manual_seed(cfg.seed)
        self.model = (model if model is not None else make_model(game, memory=cfg.memory)).to(self.device)
        self.optimizer = make_optimizer(self.model.parameters(), cfg)
        learner_class = PPOLearner if cfg.learner == "ppo" else ActorLearner
        self.actor = learner_class(game, cfg, cfg.num_envs, cfg.seed, self.device, acting)
        threads = torch.get_num_threads()
        pipelined = resolve_pipeline(cfg.pipeline, self.device, cfg.mode, threads, cfg.learner, cfg.memory) == "on"
        if pipelined and self.actor.acting is self.model:
            raise ValueError("pipelining needs an acting copy: the worker would act with the weights being trained")
        self.pipeline = Pipeline(self.actor) if pipelined else None
        self.step = 0
        self.updates = 0

    def train(self, until_step: int, on_update: UpdateHook | None = None, should_stop: StopCheck | None = None) -> None:
        until_step = min(until_step, self.cfg.total_steps)
        update = self.pipeline.update if self.pipeline else self.actor.update
        with self.pipeline.threads() if self.pipeline else contextlib.nullcontext():
            while self.step < until_step:
                record = update(self.model, self.optimizer, self.step)
                self.step += self.cfg.steps_per_update
                self.updates += 1
                if on_update is not None:
                    on_update(self.step, record)
                if should_stop is not None and should_stop():
                    return

    def state_dict(self) -> dict[str, Any]:
        state = trainer_state(self.model, self.optimizer, self.step, self.updates, self.game, self.cfg)
        state["rng"].update(self.actor.rng_states())
        state["env"] = self.actor.env.state_dict()
        if self.actor.memory is not None:
            state["memory"] = self.actor.memory.cpu().clone()
        if self.pipeline:
            state["played_ahead"] = self.pipeline.state_dict()
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        require_full(state)
        self.model.load_state_dict(state["model"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.step, self.updates = int(state["step"]), int(state["updates"])
        torch.set_rng_state(state["rng"]["torch"].cpu())  # RNG states are CPU tensors whatever the device
        if self.actor.memory is not None and not isinstance(state.get("memory"), torch.Tensor):
            raise CheckpointError("this checkpoint holds no memory state for its recurrent network")
        self.actor.restore_games(state["env"], state["rng"], state.get("memory"))
        if self.pipeline:
            self.pipeline.load_state_dict(state.get("played_ahead"))
        elif state.get("played_ahead") is not None:  # its games stand a rollout past what was learned
            raise CheckpointError("this checkpoint is of a pipelined run: resume it with pipeline 'on'")

    def close(self) -> None:
        if self.pipeline:
            self.pipeline.close()
        self.actor.env.close()
