"""A training job in a run folder: train to each checkpoint, save it, evaluate it, log it.

The runner (sync or async) only trains; this module adds the paper's protocol around it:
``checkpoints`` evenly spread over the budget, each saved atomically, registered with its
SHA-256 and evaluated over ``eval_steps``; metrics, evaluations and some evaluation
episodes' frames go to the MCAP log. SIGINT and SIGTERM stop it at the next update
boundary: a checkpoint of that moment is written, the log closed, the run marked
``interrupted``, and ``vmap train --resume RUN`` continues from there (in sync mode
exactly as if nothing had happened).
"""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import torch

from agents.checkpoint import check_compatible, load_checkpoint, save_checkpoint
from agents.evaluate import EvalResult, evaluate, model_policy, scripted_policy
from agents.sync import SyncTrainer
from vmap_cli.config import ResolvedConfig
from vmap_cli.log import RunLog, read_log, segment_paths
from vmap_cli.registry import Registry, RunRecord

TRAIN_LOG_EVERY = 20
"""Updates averaged into one ``/train`` record (keeps a 4 M-step log small)."""


class Interrupted(Exception):
    """Training was asked to stop (SIGINT / SIGTERM)."""


def set_threads() -> int:
    """Torch threads: $VMAP_THREADS, else the cores this process may run on."""
    threads = int(os.environ.get("VMAP_THREADS", "0")) or len(os.sched_getaffinity(0))
    torch.set_num_threads(threads)
    return threads


def make_trainer(config: ResolvedConfig) -> Any:
    if config.learner.mode == "async":
        from agents.async_ import AsyncTrainer

        return AsyncTrainer(config.game, config.learner)
    return SyncTrainer(config.game, config.learner)


def checkpoint_steps(total: int, count: int) -> list[int]:
    """The steps of ``count`` checkpoints evenly spread over ``total`` steps (the last at ``total``)."""
    return sorted({max(1, round(total * k / count)) for k in range(1, count + 1)})


def checkpoint_payload(trainer: Any, config: ResolvedConfig) -> dict[str, Any]:
    data = config.to_dict()
    return {**trainer.state_dict(), "config": data, "game_config": data["game"]}


def evaluate_model(model: torch.nn.Module, device: torch.device, config: ResolvedConfig, record: bool) -> EvalResult:
    """A checkpoint's evaluation: the run's protocol (steps, greedy or not) on fixed games (seed 0)."""
    model.eval()
    try:
        return evaluate(
            config.game,
            lambda env: model_policy(model, device, config.run.eval_greedy, 0),
            steps=config.run.eval_steps,
            seed=0,
            record=record,
        )
    finally:
        model.train()


@contextmanager
def stop_on_signals() -> Iterator[Callable[[], bool]]:
    """Turn SIGINT and SIGTERM into a flag the training loop checks between updates."""
    asked: list[int] = []

    def handler(signum: int, frame: Any) -> None:
        asked.append(signum)

    previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield lambda: bool(asked)
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


class _TrainRecorder:
    """Averages update metrics into ``/train`` records and feeds the progress display."""

    def __init__(
        self, log: RunLog, progress: Callable[[int, dict[str, Any]], None] | None, stop_asked: Callable[[], bool]
    ) -> None:
        self.log, self.progress, self.stop_asked = log, progress, stop_asked
        self.buffer: list[dict[str, float]] = []
        self.last_time, self.last_step = time.perf_counter(), None

    def __call__(self, step: int, metrics: dict[str, Any]) -> None:
        self.buffer.append(metrics)
        if len(self.buffer) >= TRAIN_LOG_EVERY:
            self.flush(step)
        if self.progress is not None:
            self.progress(step, metrics)
        if self.stop_asked():
            raise Interrupted

    def flush(self, step: int) -> None:
        if not self.buffer:
            return
        keys = sorted({k for m in self.buffer for k in m})
        values = {k: float(np.mean([m[k] for m in self.buffer if k in m])) for k in keys if k != "train/worker"}
        now = time.perf_counter()
        if self.last_step is not None:
            values["train/sps"] = (step - self.last_step) / max(now - self.last_time, 1e-9)
        self.last_time, self.last_step = now, step
        self.log.metrics("/train", step, values)
        self.buffer = []


def log_evaluation(log: RunLog, step: int, result: EvalResult) -> None:
    """Frames first, the summary last: ``/eval`` flushes the log, so both survive a kill."""
    for t, (frame, obs) in enumerate(zip(result.frames, result.observations, strict=True)):
        log.image("/eval/frame", step, frame, frame_id="colour")
        log.image("/eval/observation", step, np.asarray(obs).reshape(-1, obs.shape[-1]), frame_id="observation")
        if t < len(result.actions):
            log.episode_step(step, 0, t, result.actions[t], result.statuses[t])
    log.evaluation(step, result.mean, result.stderr, result.episode_rewards, result.agent_means)


def latest_checkpoint(registry: Registry, record: RunRecord) -> dict[str, Any] | None:
    """The registered checkpoint with the highest step; a corrupt one (SHA-256 mismatch) is an error, not skipped."""
    entry = max(record.checkpoints, key=lambda e: e["step"], default=None)
    if entry is not None:
        registry.verify_checkpoint(record.id, entry["path"])
    return entry


def run_training(
    registry: Registry,
    record: RunRecord,
    config: ResolvedConfig,
    resume: bool,
    progress: Callable[[int, dict[str, Any]], None] | None = None,
    on_evaluation: Callable[[int, EvalResult], None] | None = None,
) -> RunRecord:
    """Train the run to its budget; returns its final record (status finished or interrupted)."""
    set_threads()
    started = time.time()
    best = record.best_mean
    trainer = None
    with stop_on_signals() as stop_asked:  # from the start: Ctrl-C during set-up is an interruption too
        try:
            trainer = make_trainer(config)
            log, evaluated = _open_log(registry, record, trainer, config, resume)
            with log:
                recorder = _TrainRecorder(log, progress, stop_asked)
                targets = checkpoint_steps(config.learner.total_steps, config.learner.checkpoints)
                try:
                    if stop_asked():  # asked during the set-up or the ceiling's evaluation
                        raise Interrupted
                    for index, target in enumerate(targets):
                        if target < trainer.step or target in evaluated:
                            continue
                        if target > trainer.step:  # == : resumed at a checkpoint never evaluated
                            trainer.train(target, recorder)
                            recorder.flush(trainer.step)
                            _save(registry, record, trainer, config)
                        record_frames = index % config.run.frames_every == 0 or index == len(targets) - 1
                        result = evaluate_model(trainer.model, trainer.device, config, record_frames)
                        log_evaluation(log, trainer.step, result)
                        best = result.mean if best is None else max(best, result.mean)
                        registry.update(record.id, steps=trainer.step, best_mean=best)
                        if on_evaluation is not None:
                            on_evaluation(trainer.step, result)
                except Interrupted:
                    recorder.flush(trainer.step)
                    if trainer.step > record.steps:  # a checkpoint of this moment, unless one exists
                        _save(registry, record, trainer, config)
                    return registry.update(
                        record.id, status="interrupted", steps=trainer.step, wall_time=_wall(record, started)
                    )
            return registry.update(record.id, status="finished", steps=trainer.step, wall_time=_wall(record, started))
        except BaseException:
            steps = trainer.step if trainer is not None else record.steps
            registry.update(record.id, status="failed", steps=steps, wall_time=_wall(record, started))
            raise
        finally:
            if trainer is not None:
                trainer.close()


def _open_log(
    registry: Registry, record: RunRecord, trainer: Any, config: ResolvedConfig, resume: bool
) -> tuple[RunLog, set[int]]:
    """A new log (with the scripted ceiling), or, resuming, the trainer restored and a new segment.

    Also returns the checkpoint steps whose evaluation is already logged: a run stopped
    between saving a checkpoint and logging its evaluation evaluates it when resumed.
    """
    if not resume:
        log = RunLog.open(record.path)
        _log_ceiling(log, config)
        return log, set()
    entry = latest_checkpoint(registry, record)
    if entry is not None:
        path = record.path / entry["path"]
        state = load_checkpoint(path, map_location="cpu")
        check_compatible(state, config.game.to_dict(), path)  # e.g. a checkpoint copied from another run
        trainer.load_state_dict(state)
    logged = read_log(record.path).metrics if segment_paths(record.path) else {}
    evaluated = {int(m["step"]) for m in logged.get("/eval", []) if int(m["step"]) <= trainer.step}
    log = RunLog.append(record.path, resume_step=trainer.step)
    if not logged.get("/ceiling"):
        _log_ceiling(log, config)
    return log, evaluated


def _log_ceiling(log: RunLog, config: ResolvedConfig) -> None:
    """The scripted policy's evaluation, logged at the start so that plots need nothing else."""
    try:
        ceiling = evaluate(config.game, scripted_policy, steps=config.run.eval_steps, seed=0)
        log.metrics("/ceiling", 0, {"mean": ceiling.mean, "stderr": ceiling.stderr, "policy": "scripted"})
    except BaseException:
        log.close()  # a complete file, footer included, whatever stopped us
        raise


def _wall(record: RunRecord, started: float) -> float:
    return (record.wall_time or 0.0) + time.time() - started


def _save(registry: Registry, record: RunRecord, trainer: Any, config: ResolvedConfig) -> Path:
    path = record.path / "checkpoints" / f"step-{trainer.step:09d}.pt"
    save_checkpoint(path, checkpoint_payload(trainer, config))
    registry.add_checkpoint(record.id, path, trainer.step)
    return path
