"""A run's checkpoint evaluations: inline, or on a thread of their own beside the training.

Pipelined, the acting thread is idle about a fifth of the time and the learning thread waits
for it another 6 % (py-spy, docs/performance.md), while the 40 evaluations cost 14 % of a 1 M-step
run's wall-clock when the training stops for them. Beside the training, each evaluation
runs on one thread while the next checkpoint trains (RLlib's
``evaluation_parallel_to_training``), at the lowest scheduling priority on Linux so that it
takes the cores' idle time rather than the learning thread's; what is left of it when the
next checkpoint is reached, the run plays itself, its training stopped.

Where it runs changes no number: an evaluation plays on its own copy of the weights, taken
at its checkpoint, in its own games with its own generator, in fp32 NCHW (whose outputs do
not depend on the thread count: one thread and two give the same bits), and the training
reads nothing of it, so a sync run stays bit-identical and a checkpoint's evaluation is what
``vmap eval --checkpoint`` gives. At most one evaluation is outstanding and it is collected
before the next checkpoint is saved, so a run killed at any moment has evaluated every
checkpoint but its latest, which a resumed run evaluates.
"""

from __future__ import annotations

import os
import sys
import threading
import time
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass

import torch

from agents.evaluate import EvalResult, Evaluation, model_policy
from agents.network import ActorCritic, make_acting_model
from agents.pipeline import THREADS
from vmap_cli.store.config import Config

BESIDE_CHOICES = ("auto", "on", "off")
BACKGROUND_NICE = 19
"""The evaluation thread's nice value (Linux: per thread): it runs where a core would idle."""


@dataclass
class Evaluated:
    step: int
    result: EvalResult


def resolve_beside(beside: str, config: Config) -> bool:
    """``auto`` -> beside the training where the run is pipelined (it has idle time on its cores), else inline."""
    if beside == "auto":
        return config.learner.pipeline == "on"
    return beside == "on"


def evaluation_model(config: Config, model: ActorCritic, device: torch.device) -> ActorCritic:
    """An fp32 NCHW copy of ``model``'s weights now (the fp32 acting copy: the faster layout at 50 observations)."""
    acting = make_acting_model(config.game, torch.float32, config.learner.memory).to(device)
    acting.load_state_dict(model.state_dict())
    return acting.eval()


def _lower_this_threads_priority() -> None:
    """One torch thread, and the lowest priority where a thread has a nice value of its own (Linux)."""
    torch.set_num_threads(THREADS)
    if sys.platform.startswith("linux"):  # elsewhere the call would renice the whole process
        try:
            os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), BACKGROUND_NICE)
        except OSError:  # a sandbox that forbids it: the evaluation still runs, at normal priority
            pass


class CheckpointEvaluations:
    """Evaluates checkpoints under the run's protocol, one outstanding at a time.

    Beside the training, the thread plays the evaluation step by step and looks, before each
    step, whether the run has taken it over (:meth:`collect`): the lowest priority would
    starve it on a busy machine exactly when the run waits for it, so the run plays what is
    left itself, at its own priority and threads.
    """

    def __init__(self, config: Config, device: torch.device, beside: bool) -> None:
        self.config, self.device, self.beside = config, device, beside
        self.seconds_beside = 0.0
        """Seconds the evaluation thread spent evaluating (overlapping the training)."""
        self.steps_beside = 0
        """Evaluation steps the thread played (of ``max_steps`` an evaluation); the rest the run played itself."""
        self._executor = (
            ThreadPoolExecutor(1, thread_name_prefix="vmap-eval", initializer=_lower_this_threads_priority)
            if beside
            else None
        )
        self._pending: _Outstanding | None = None

    def submit(self, step: int, model: ActorCritic, record: bool) -> None:
        """Evaluate ``model`` as it is now, checkpoint ``step``: here and now inline, else started on the thread."""
        if self._pending is not None:
            raise RuntimeError("the previous checkpoint's evaluation is not collected")
        run = self.config.run
        acting = evaluation_model(self.config, model, self.device)
        evaluation = Evaluation(
            self.config.game,
            lambda env: model_policy(acting, self.device, run.eval_greedy, 0),
            steps=run.eval_steps,
            seed=0,
            record=record,
        )
        self._pending = _Outstanding(step, evaluation)
        if self._executor is None:
            evaluation.play()
        else:
            self._pending.thread = self._executor.submit(self._play_beside, self._pending)

    def collect(self) -> Evaluated | None:
        """The outstanding evaluation, finished here if the thread has not (its error raised here); None if none."""
        pending, self._pending = self._pending, None
        if pending is None:
            return None
        if pending.thread is not None:
            pending.taken = True
            pending.thread.result()  # returns after the step being played, if any
        return Evaluated(pending.step, pending.evaluation.play())

    def close(self) -> None:
        """Stop the thread; an outstanding evaluation is dropped (its checkpoint is evaluated when resumed)."""
        if self._pending is not None:
            self._pending.taken = True
            self._pending = None
        if self._executor is not None:
            self._executor.shutdown(wait=True, cancel_futures=True)

    def _play_beside(self, pending: _Outstanding) -> None:
        started = time.perf_counter()
        try:
            while not pending.taken and not pending.evaluation.done:
                pending.evaluation.step()
                self.steps_beside += 1
        finally:
            self.seconds_beside += time.perf_counter() - started


@dataclass
class _Outstanding:
    step: int
    evaluation: Evaluation
    thread: Future[None] | None = None
    taken: bool = False
    """Set by the run (read by the thread before each step): the run plays the rest."""
