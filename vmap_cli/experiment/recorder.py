"""What a training run writes as it goes: update metrics, each checkpoint's evaluation, the time per part.

Each evaluation is stored once where it is the truth: its numbers in run.json (which the
export and the report read), its curve point and some episodes' frames in the MCAP log
(which plots and Foxglove read). The log gets the frames first and the summary last, since
``/eval`` flushes it: a kill keeps both or neither.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np

from agents.evaluate import EvalResult
from agents.network import ActorCritic
from envs.config import GameConfig
from envs.observation_view import observation_picture
from vmap_cli.experiment.checkpoint_evals import CheckpointEvaluations
from vmap_cli.store.config import Config
from vmap_cli.store.log import RunLog
from vmap_cli.store.logformat import plain, segment_paths
from vmap_cli.store.logread import read_log
from vmap_cli.store.record import RunRecord
from vmap_cli.store.registry import Registry
from vmap_cli.store.schedule import frames_recorded

TRAIN_LOG_EVERY = 20
"""Updates averaged into one ``/train`` record (keeps a 4 M-step log small)."""
ProgressHook = Callable[[int, dict[str, Any]], None]
EvaluationHook = Callable[[int, EvalResult], None]


class Stopwatch:
    """Seconds spent per part of a run (set-up, ceiling, training, checkpoints, evaluations, logging)."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}

    @contextmanager
    def __call__(self, part: str) -> Iterator[None]:
        started = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[part] = self.seconds.get(part, 0.0) + time.perf_counter() - started


class TrainRecorder:
    """Averages update metrics into ``/train`` records (with the run time so far) and feeds the progress display."""

    def __init__(self, log: RunLog, progress: ProgressHook | None, wall_time: Callable[[], float]) -> None:
        self.log, self.progress, self.wall_time = log, progress, wall_time
        self.buffer: list[dict[str, float]] = []
        self.last_time, self.last_step = time.perf_counter(), None

    def __call__(self, step: int, metrics: dict[str, Any]) -> None:
        self.buffer.append(metrics)
        if len(self.buffer) >= TRAIN_LOG_EVERY:
            self.flush(step)
        if self.progress is not None:
            self.progress(step, metrics)

    def flush(self, step: int) -> None:
        if not self.buffer:
            return
        keys = sorted({k for m in self.buffer for k in m} - {"train/worker"})
        values = {k: float(np.mean([m[k] for m in self.buffer if k in m])) for k in keys}
        now = time.perf_counter()
        if self.last_step is not None:
            values["train/sps"] = (step - self.last_step) / max(now - self.last_time, 1e-9)
        self.last_time, self.last_step = now, step
        self.log.metrics("/train", step, values, wall_time=self.wall_time())
        self.buffer = []


class EvaluationRecorder:
    """Evaluates checkpoints under the run's protocol and stores each result once it is done.

    One evaluation is outstanding at a time (played inline, or beside the training on a
    thread): the run collects it before it saves the next checkpoint, so a kill loses at most
    the one in flight, whose checkpoint is registered without an evaluation and evaluated
    when the run is resumed.
    """

    def __init__(
        self,
        registry: Registry,
        record: RunRecord,
        config: Config,
        log: RunLog,
        evaluations: CheckpointEvaluations,
        checkpoints: int,
        clock: Stopwatch,
        wall_time: Callable[[], float],
        on_evaluation: EvaluationHook | None,
    ) -> None:
        self.registry, self.run_id, self.log, self.evaluations = registry, record.id, log, evaluations
        self.checkpoints, self.frames_every = checkpoints, config.run.frames_every
        self.clock, self.wall_time, self.on_evaluation = clock, wall_time, on_evaluation
        self.game = config.game
        self.best = record.best_mean
        self.steps = record.steps
        """The run's steps as run.json holds them (an evaluation recovered on resume is earlier: it leaves them)."""

    def submit(self, index: int, step: int, model: ActorCritic) -> None:
        """Start evaluating ``model`` as checkpoint ``index`` (at ``step``) of the schedule."""
        with self.clock("evaluations"):
            self.evaluations.submit(step, model, frames_recorded(index, self.checkpoints, self.frames_every))

    def collect(self) -> None:
        """Store the outstanding evaluation, if any: into the log, then into run.json (with the best so far)."""
        with self.clock("evaluations"):
            done = self.evaluations.collect()
        if done is None:
            return
        with self.clock("logging"):
            log_evaluation(self.log, self.game, done.step, done.result, self.wall_time())
        self.best = done.result.mean if self.best is None else max(self.best, done.result.mean)
        steps = done.step if done.step > self.steps else None
        self.steps = max(self.steps, done.step)
        self.registry.update(
            self.run_id, steps=steps, best_mean=self.best, evaluation=evaluation_entry(done.step, done.result)
        )
        if self.on_evaluation is not None:
            self.on_evaluation(done.step, done.result)


def log_evaluation(log: RunLog, game: GameConfig, step: int, result: EvalResult, wall_time: float) -> None:
    """Frames first, the summary last: ``/eval`` flushes the log, so both survive a kill."""
    for t, (frame, obs) in enumerate(zip(result.frames, result.observations, strict=True)):
        log.image("/eval/frame", step, frame, frame_id="colour")
        log.image("/eval/observation", step, observation_picture(game, obs), frame_id="observation")
        if t < len(result.actions):
            log.episode_step(step, 0, t, result.actions[t], result.statuses[t], reward=result.rewards[t])
    log.evaluation(step, result.mean, result.stderr, result.episode_rewards, result.agent_means, wall_time=wall_time)


def evaluation_entry(step: int, result: EvalResult) -> dict[str, Any]:
    """An evaluation as run.json keeps it (non-finite numbers as null)."""
    lists = {"agent_means": result.agent_means, "episode_rewards": result.episode_rewards}
    return plain({"step": int(step), "mean": result.mean, "stderr": result.stderr, **lists})


def log_ceiling(log: RunLog, ceiling: dict[str, Any]) -> None:
    log.metrics("/ceiling", 0, {**ceiling, "policy": "scripted"})


def relog_missing(log: RunLog, record: RunRecord, logged: set[int], has_ceiling: bool) -> None:
    """Write into the new segment what run.json holds and the log lost (a damaged or deleted file)."""
    if record.ceiling is not None and not has_ceiling:
        log_ceiling(log, record.ceiling)
    for e in record.evaluations:
        if e["step"] not in logged:
            log.evaluation(e["step"], e["mean"], e["stderr"], e.get("episode_rewards", []), e.get("agent_means", []))


def logged_so_far(record: RunRecord, step: int) -> tuple[set[int], bool]:
    """Checkpoint steps up to ``step`` whose evaluation the log holds, and whether it holds the ceiling."""
    logged = read_log(record.path).metrics if segment_paths(record.path) else {}
    evaluated = {int(m["step"]) for m in logged.get("/eval", []) if int(m["step"]) <= step}
    return evaluated, bool(logged.get("/ceiling"))


def open_log(record: RunRecord, resume_step: int | None) -> RunLog:
    """The run's log: a new one, or the next segment of a resumed run's log."""
    return RunLog.open(record.path) if resume_step is None else RunLog.append(record.path, resume_step=resume_step)
