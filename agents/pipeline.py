"""Pipelined sync updates: the next rollout is played while the last one is learned from.

Played then learned (``--pipeline off``), the games and their batched predictions take turns
with the training pass, and neither keeps two cores busy: on these 2-core CPUs a training
pass on two threads is far from twice as fast as on one. Pipelined, a second Python thread
plays rollout k+1 with one torch thread while the main thread learns from rollout k with
the other (torch releases the GIL inside its kernels, so the two truly overlap;
``bench/train_speed.py`` measures the gain). The price is a policy lag of one update: rollout
k+1 is played by the weights before update k, as GA3C's predictors lag its trainers, and
the values that continue a time-limit truncation inside it come from those weights too.
The bootstrap V(s_T) from the state after the rollout being learned is computed by the
acting thread too, first thing, while the learning thread runs the batch's forward pass:
the acting copy then holds exactly the learning weights, so it is the same value, rounded as
the acting copy rounds (bf16 weights in a bf16 run, fp32 in an fp32 one), and the learning
side is spared a prediction of its own (about an eighth of its time, sampled with py-spy).
The rollout's frames reach the training pass already converted (``ActorCritic.prepare``:
scaled, channels-last, bf16), the same numbers the pass would make of them, about a tenth of
the learning side's time: in a bf16 run the acting copy converted each step's frames for its
own prediction into the rollout's input buffer (``ActorLearner.training_inputs``); otherwise
the acting thread converts the whole rollout once it has played. An update's
``train/episode_reward`` is of the episodes that ended in the rollout played during it. The
numbers do not depend on timing: while the worker plays, it alone touches the games, the
action generator and the rollout it fills, and the main thread only the model, the
optimiser and the rollout it learns from; they meet at the end of every update, so a run is
bit-identical run after run and on resume (the rollout played ahead travels in the
checkpoint, about 2 MB at the defaults).
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import torch

from agents.learner import ActorLearner, state_value
from agents.network import ActorCritic
from agents.precision import compute_dtype
from agents.rollout import Rollout
from envs.observe import observation_shape

THREADS = 1
"""Torch threads of each side (acting, learning) while pipelined: one core each."""


def prepare(model: ActorCritic, rollout: Rollout, dtype: torch.dtype) -> None:
    """The played ``rollout``'s observations converted for ``model``'s next training pass, unless playing did."""
    if rollout.prepared is None:
        rollout.prepared = model.prepare(rollout.obs.flatten(0, 1), dtype)


class Pipeline:
    """Drives an :class:`ActorLearner` with one rollout always played ahead of learning."""

    def __init__(self, actor: ActorLearner) -> None:
        self.actor = actor
        cfg, game = actor.cfg, actor.game
        self.spare = Rollout(cfg.t_max, actor.env.num_envs, observation_shape(game), game.n_robots, actor.device)
        self.ahead = False
        """Whether ``actor.rollout`` holds a played rollout not yet learned from (and the games stand after it)."""
        self.player = ThreadPoolExecutor(
            1, thread_name_prefix="vmap-actor", initializer=torch.set_num_threads, initargs=(THREADS,)
        )

    @contextlib.contextmanager
    def threads(self) -> Iterator[None]:
        """One torch thread for the learning side while training; the caller's count back afterwards."""
        before = torch.get_num_threads()
        torch.set_num_threads(THREADS)
        try:
            yield
        finally:
            torch.set_num_threads(before)

    def update(self, model: torch.nn.Module, optimizer: torch.optim.Optimizer, step: int) -> dict[str, float]:
        """Update ``step``: learn from the rollout played ahead while the next one is played; its metrics."""
        actor = self.actor
        started = time.perf_counter()
        actor.acting.load_state_dict(model.state_dict())  # the weights before this update act next
        if not self.ahead:  # the first update of a run: nothing played yet
            actor.set_error_rate(step)
            actor.collect(actor.acting, actor.rollout, model)
        learned, last_obs = actor.rollout, actor.obs_tensor().clone()  # the games' buffer is reused: a copy
        actor.rollout, self.spare = self.spare, learned
        actor.set_error_rate(step + actor.cfg.steps_per_update)  # the next rollout's first step
        bootstrap = self.player.submit(state_value, actor.acting, last_obs)  # as the acting copy predicts
        playing = self.player.submit(actor.collect, actor.acting, actor.rollout, model)
        preparing = self.player.submit(prepare, model, actor.rollout, compute_dtype(actor.precision))
        try:
            record = actor.learn(model, optimizer, step, learned, bootstrap.result)
        finally:
            playing.result()  # the games stop before anything else reads them, even after an error
            preparing.result()
        self.ahead = True
        return actor.finish_record(record, started)

    def state_dict(self) -> dict[str, Any] | None:
        """The rollout played ahead (None before the first update)."""
        return self.actor.rollout.state_dict() if self.ahead else None

    def load_state_dict(self, state: dict[str, Any] | None) -> None:
        self.ahead = state is not None
        if state is not None:
            self.actor.rollout.load_state_dict(state)

    def close(self) -> None:
        self.player.shutdown(wait=True)
