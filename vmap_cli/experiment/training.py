"""A training job in a run folder: train to each checkpoint, save it, evaluate it, log it.

The trainer (sync or async) only trains; this module adds the paper's protocol around it:
``checkpoints`` evenly spread over the budget, each saved atomically, registered with its
SHA-256 and evaluated over ``eval_steps``; metrics, evaluations and some evaluation
episodes' frames go to the MCAP log, the scripted ceiling first. SIGINT and SIGTERM set a
flag that the trainer asks between updates: a checkpoint of that moment is written, the log
closed, the run marked ``interrupted``, and ``vmap train --resume RUN`` continues from there
(in sync mode exactly as if nothing had happened).

After each checkpoint is saved and registered, the older ones are kept as the run's
``keep_checkpoints`` says (:func:`keep_checkpoints`): all full, rewritten model-only, or deleted.
"""

from __future__ import annotations

import signal
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import torch

from agents.checkpoint import (
    CheckpointError,
    check_compatible,
    checkpoint_kind,
    load_checkpoint,
    model_only,
    require_full,
    save_checkpoint,
)
from agents.evaluate import EvalResult
from agents.network import ActorCritic, make_acting_model
from agents.precision import resolve_threads
from agents.runners import make_trainer
from agents.trainer import Trainer
from vmap_cli.experiment.checkpoint_evals import CheckpointEvaluations, resolve_beside
from vmap_cli.experiment.reference import scripted_ceiling
from vmap_cli.store.config import Config
from vmap_cli.store.log import RunLog
from vmap_cli.store.logformat import plain, segment_paths
from vmap_cli.store.logread import read_log
from vmap_cli.store.record import RegistryError, RunRecord
from vmap_cli.store.registry import Registry
from vmap_cli.store.schedule import checkpoint_steps, frames_recorded, unevaluated_checkpoints

TRAIN_LOG_EVERY = 20
"""Updates averaged into one ``/train`` record (keeps a 4 M-step log small)."""
ProgressHook = Callable[[int, dict[str, Any]], None]
EvaluationHook = Callable[[int, EvalResult], None]


def set_threads(config: Config) -> int:
    """Torch threads as the run's config says (a recorded run names its number; 0: the machine's)."""
    threads = resolve_threads(config.learner.threads)
    torch.set_num_threads(threads)
    return threads


@contextmanager
def stop_on_signals() -> Iterator[Callable[[], bool]]:
    """Turn SIGINT and SIGTERM into a flag the training loop asks between updates."""
    asked: list[int] = []

    def handler(signum: int, frame: Any) -> None:
        asked.append(signum)

    previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield lambda: bool(asked)
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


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


def log_evaluation(log: RunLog, step: int, result: EvalResult, wall_time: float) -> None:
    """Frames first, the summary last: ``/eval`` flushes the log, so both survive a kill."""
    for t, (frame, obs) in enumerate(zip(result.frames, result.observations, strict=True)):
        log.image("/eval/frame", step, frame, frame_id="colour")
        log.image("/eval/observation", step, np.asarray(obs).reshape(-1, obs.shape[-1]), frame_id="observation")
        if t < len(result.actions):
            log.episode_step(step, 0, t, result.actions[t], result.statuses[t], reward=result.rewards[t])
    log.evaluation(step, result.mean, result.stderr, result.episode_rewards, result.agent_means, wall_time=wall_time)


def evaluation_entry(step: int, result: EvalResult) -> dict[str, Any]:
    """An evaluation as run.json keeps it (non-finite numbers as null)."""
    return plain({"step": int(step), "mean": result.mean, "stderr": result.stderr, **_lists(result)})


def _lists(result: EvalResult) -> dict[str, list[float]]:
    return {"agent_means": result.agent_means, "episode_rewards": result.episode_rewards}


def log_ceiling(log: RunLog, ceiling: dict[str, Any]) -> None:
    log.metrics("/ceiling", 0, {**ceiling, "policy": "scripted"})


def relog_missing(log: RunLog, record: RunRecord, logged: set[int], has_ceiling: bool) -> None:
    """Write into the new segment what run.json holds and the log lost (a damaged or deleted file)."""
    if record.ceiling is not None and not has_ceiling:
        log_ceiling(log, record.ceiling)
    for e in record.evaluations:
        if e["step"] not in logged:
            log.evaluation(e["step"], e["mean"], e["stderr"], e.get("episode_rewards", []), e.get("agent_means", []))


def check_resumable(registry: Registry, run_id: str, config: Config) -> dict[str, Any] | None:
    """The run's latest checkpoint, loaded: its SHA-256, its seal and its game checked (None: it has none)."""
    found = registry.checkpoint(run_id)
    if found is None:
        return None
    path, _ = found
    state = load_checkpoint(path, map_location="cpu")
    require_full(state, path)  # the latest is always full; a model-only one was put there by hand
    check_compatible(state, config.game.to_dict(), path)  # e.g. a checkpoint copied from another run
    return state


def restore(registry: Registry, record: RunRecord, trainer: Trainer, config: Config) -> None:
    """Load the run's latest checkpoint into ``trainer``; nothing if it has none."""
    state = check_resumable(registry, record.id, config)
    if state is not None:
        trainer.load_state_dict(state)


def logged_so_far(record: RunRecord, step: int) -> tuple[set[int], bool]:
    """Checkpoint steps up to ``step`` whose evaluation the log holds, and whether it holds the ceiling."""
    logged = read_log(record.path).metrics if segment_paths(record.path) else {}
    evaluated = {int(m["step"]) for m in logged.get("/eval", []) if int(m["step"]) <= step}
    return evaluated, bool(logged.get("/ceiling"))


def checkpoint_model(registry: Registry, run_id: str, step: int, config: Config) -> ActorCritic:
    """The weights of the run's checkpoint at ``step`` (full or model-only), checked, in an fp32 model."""
    found = registry.checkpoint(run_id, step)
    if found is None:
        raise RegistryError(f"run {run_id} has no checkpoint at step {step:,}")
    state = load_checkpoint(found[0], map_location="cpu")
    check_compatible(state, config.game.to_dict(), found[0])
    model = make_acting_model(config.game, torch.float32)
    model.load_state_dict(state["model"])
    return model


def open_log(record: RunRecord, resume_step: int | None) -> RunLog:
    """The run's log: a new one, or the next segment of a resumed run's log."""
    return RunLog.open(record.path) if resume_step is None else RunLog.append(record.path, resume_step=resume_step)


def _save(registry: Registry, record: RunRecord, trainer: Trainer, keep: str) -> Path:
    """Save and register the trainer's checkpoint (full), then thin out the older ones as ``keep`` says."""
    path = record.path / "checkpoints" / f"step-{trainer.step:09d}.pt"
    save_checkpoint(path, trainer.state_dict())
    registry.add_checkpoint(record.id, path, trainer.step)
    keep_checkpoints(registry, record.id, keep)
    return path


def model_path(path: Path) -> Path:
    """Where the model-only rewrite of checkpoint ``path`` goes: ``step-000400000-model.pt`` beside it."""
    return path if path.stem.endswith("-model") else path.with_name(f"{path.stem}-model{path.suffix}")


def keep_checkpoints(registry: Registry, run_id: str, keep: str) -> None:
    """Keep the run's latest checkpoint full and its older ones as ``keep`` says.

    ``all``: as they are. ``last``: each older one is unregistered, then deleted. ``models``:
    each older full one is rewritten model-only into a new file, which is registered in its
    place before the full one is deleted. So a crash at any point leaves every step with a
    checkpoint, at worst one more full one (or an unregistered file, deleted by the next call).
    The latest is never touched: a resumption needs it, and it is written and registered
    before this is called. An older checkpoint that fails its SHA-256 or its seal is left as
    it is, to be reported where it is used.
    """
    if keep == "all":
        return
    entries = sorted(registry.get(run_id).checkpoints, key=lambda e: e["step"])
    for entry in entries[:-1]:
        if keep == "last":
            registry.drop_checkpoint(run_id, entry["step"])
        elif entry.get("kind", "full") == "full":
            try:
                found = registry.checkpoint(run_id, entry["step"])
                state = load_checkpoint(found[0]) if found is not None else None
            except (RegistryError, CheckpointError):
                continue
            if state is None or checkpoint_kind(state) != "full":
                continue
            slim = save_checkpoint(model_path(found[0]), model_only(state))
            registry.replace_checkpoint(run_id, entry["step"], slim, "model")
    registry.drop_unregistered_checkpoints(run_id)


def run_training(
    registry: Registry,
    record: RunRecord,
    config: Config,
    resume: bool,
    progress: ProgressHook | None = None,
    on_evaluation: EvaluationHook | None = None,
    eval_beside: str = "auto",
) -> RunRecord:
    """Train the run to its budget; returns its final record (status finished or interrupted).

    ``eval_beside`` (auto, on, off): whether each checkpoint's evaluation runs on a thread of
    its own while the next checkpoint trains (:mod:`vmap_cli.experiment.checkpoint_evals`; auto: where
    the run is pipelined). It changes no number, so the run's config does not record it.
    """
    set_threads(config)
    started = time.time()

    def wall_time() -> float:
        return (record.wall_time or 0.0) + time.time() - started

    trainer: Trainer | None = None
    evaluations: CheckpointEvaluations | None = None
    clock = Stopwatch()
    with stop_on_signals() as stop_asked:  # from the start: Ctrl-C during set-up is an interruption too
        try:
            with clock("set-up"):
                trainer = make_trainer(config.game, config.learner)
                logged, has_ceiling = set(), False
                if resume:
                    restore(registry, record, trainer, config)
                    logged, has_ceiling = logged_so_far(record, trainer.step)
            # run.json's evaluations are the truth: a run stopped between saving a checkpoint and
            # storing its evaluation evaluates it when resumed
            evaluated = {e["step"] for e in record.evaluations if e["step"] <= trainer.step}
            best = record.best_mean
            with open_log(record, trainer.step if resume else None) as log:
                relog_missing(log, record, logged, has_ceiling)
                if record.ceiling is None and not has_ceiling:
                    with clock("ceiling"):
                        ceiling = scripted_ceiling(config)
                    log_ceiling(log, ceiling)
                    record = registry.update(record.id, ceiling=ceiling)
                recorder = TrainRecorder(log, progress, wall_time)
                evaluations = CheckpointEvaluations(config, trainer.device, resolve_beside(eval_beside, config))

                def log_outstanding_evaluation() -> None:
                    """Log and register the evaluation still running, if any (before the next checkpoint is saved)."""
                    nonlocal best
                    with clock("evaluations"):
                        done = evaluations.collect()
                    if done is None:
                        return
                    with clock("logging"):
                        log_evaluation(log, done.step, done.result, wall_time())
                    best = done.result.mean if best is None else max(best, done.result.mean)
                    entry = evaluation_entry(done.step, done.result)
                    steps = done.step if done.step > registry.get(record.id).steps else None  # a recovered one: earlier
                    registry.update(record.id, steps=steps, best_mean=best, evaluation=entry)
                    if on_evaluation is not None:
                        on_evaluation(done.step, done.result)

                targets = checkpoint_steps(config.learner.total_steps, config.learner.checkpoints)
                registered = [c["step"] for c in registry.get(record.id).checkpoints]
                # saved, then killed before its evaluation was stored: evaluated first, as it would have been
                for index, step in [] if stop_asked() else unevaluated_checkpoints(targets, registered, evaluated):
                    model = (
                        trainer.model if step == trainer.step else checkpoint_model(registry, record.id, step, config)
                    )
                    with clock("evaluations"):
                        evaluations.submit(step, model, frames_recorded(index, len(targets), config.run.frames_every))
                    log_outstanding_evaluation()
                    evaluated.add(step)
                finished = False
                # A stop asked during the set-up or the ceiling's evaluation: no training at all.
                # Asked later, the trainer stops at the next update boundary (one update at least).
                for index, target in enumerate([] if stop_asked() else targets):
                    if target < trainer.step or target in evaluated:
                        continue
                    if target > trainer.step:  # == : resumed at a checkpoint never evaluated
                        with clock("training"):
                            trainer.train(target, recorder, should_stop=stop_asked)
                            recorder.flush(trainer.step)
                        if trainer.step < target:  # stopped between two checkpoints
                            break
                        stopped_by_its_update = stop_asked()  # asked later: at the next update boundary
                        log_outstanding_evaluation()  # the previous checkpoint's: evaluated before this one is saved
                        with clock("checkpoints"):
                            _save(registry, record, trainer, config.run.keep_checkpoints)
                        if stopped_by_its_update:  # the update that reached it was stopped: evaluated on resume
                            break
                    with clock("evaluations"):
                        evaluations.submit(
                            trainer.step, trainer.model, frames_recorded(index, len(targets), config.run.frames_every)
                        )
                    if not evaluations.beside:
                        log_outstanding_evaluation()
                else:
                    finished = trainer.step >= targets[-1]
                log_outstanding_evaluation()
                finished = finished and not registry.get(record.id).unevaluated_checkpoints()
                if not finished and trainer.step > registry.get(record.id).steps:  # stopped: keep this moment
                    with clock("checkpoints"):
                        _save(registry, record, trainer, config.run.keep_checkpoints)
                timing = {f"seconds/{k}": v for k, v in clock.seconds.items()}
                if evaluations.beside:
                    timing["beside/evaluations"] = evaluations.seconds_beside
                    timing["beside/evaluation_steps"] = evaluations.steps_beside  # of max_steps each; the run the rest
                log.metrics("/timing", trainer.step, timing)
            status = "finished" if finished else "interrupted"  # after the log is closed, footer and all
            return registry.update(record.id, status=status, steps=trainer.step, wall_time=wall_time())
        except BaseException:
            # what the run reached stays recorded: a refused checkpoint leaves the trainer at 0
            steps = trainer.step if trainer is not None and trainer.step > record.steps else None
            registry.update(record.id, status="failed", steps=steps, wall_time=wall_time())
            raise
        finally:
            if evaluations is not None:
                evaluations.close()
            if trainer is not None:
                trainer.close()
