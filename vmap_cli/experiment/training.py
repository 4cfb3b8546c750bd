"""A training job in a run folder: train to each checkpoint, save it, evaluate it, log it.

The trainer (sync or async) only trains; this module adds the paper's protocol around it:
``checkpoints`` evenly spread over the budget (:mod:`vmap_cli.store.schedule`), each saved
atomically and registered with its SHA-256 (:mod:`vmap_cli.experiment.checkpoints`), then
evaluated over ``eval_steps`` and stored (:class:`~vmap_cli.experiment.recorder.EvaluationRecorder`);
the scripted ceiling first. SIGINT and SIGTERM set a flag that the trainer asks between
updates (:mod:`vmap_cli.experiment.signals`): a checkpoint of that moment is written, the
log closed, the run marked ``interrupted``, and ``vmap train --resume RUN`` continues from
there (in sync mode exactly as if nothing had happened).
"""

from __future__ import annotations

import time
from collections.abc import Callable

import torch

from agents.precision import resolve_threads
from agents.runners import make_trainer
from agents.trainer import Trainer
from vmap_cli.experiment.checkpoint_evals import CheckpointEvaluations, resolve_beside
from vmap_cli.experiment.checkpoints import checkpoint_model, restore, save
from vmap_cli.experiment.recorder import (
    EvaluationHook,
    EvaluationRecorder,
    ProgressHook,
    Stopwatch,
    TrainRecorder,
    log_ceiling,
    logged_so_far,
    open_log,
    relog_missing,
)
from vmap_cli.experiment.reference import scripted_ceiling
from vmap_cli.experiment.signals import stop_on_signals
from vmap_cli.store.config import Config
from vmap_cli.store.heartbeat import Heartbeat
from vmap_cli.store.record import RunRecord
from vmap_cli.store.registry import Registry
from vmap_cli.store.schedule import checkpoint_steps, unevaluated_checkpoints


def set_threads(config: Config) -> int:
    """Torch threads as the run's config says (a recorded run names its number; 0: the machine's)."""
    threads = resolve_threads(config.learner.threads)
    torch.set_num_threads(threads)
    return threads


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
    # from the start: Ctrl-C during set-up is an interruption too; the heartbeat tells other hosts it lives
    with stop_on_signals() as stop_asked, Heartbeat(record.path):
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
            with open_log(record, trainer.step if resume else None) as log:
                relog_missing(log, record, logged, has_ceiling)
                if record.ceiling is None and not has_ceiling:
                    with clock("ceiling"):
                        ceiling = scripted_ceiling(config)
                    log_ceiling(log, ceiling)
                    record = registry.update(record.id, ceiling=ceiling)
                targets = checkpoint_steps(config.learner.total_steps, config.learner.checkpoints)
                evaluations = CheckpointEvaluations(config, trainer.device, resolve_beside(eval_beside, config))
                recorder = EvaluationRecorder(
                    registry, record, config, log, evaluations, len(targets), clock, wall_time, on_evaluation
                )
                # A stop asked during the set-up or the ceiling's evaluation: no training at all.
                if not stop_asked():
                    evaluate_unevaluated(registry, record, config, trainer, recorder, targets, evaluated)
                finished = train_to_targets(
                    trainer, targets, evaluated, recorder, TrainRecorder(log, progress, wall_time), stop_asked,
                    lambda: save(registry, record, trainer, config.run.keep_checkpoints), clock,
                )  # fmt: skip
                recorder.collect()
                finished = finished and not registry.get(record.id).unevaluated_checkpoints()
                if not finished and trainer.step > recorder.steps:  # stopped: keep this moment
                    with clock("checkpoints"):
                        save(registry, record, trainer, config.run.keep_checkpoints)
                log.metrics("/timing", trainer.step, timing(clock, evaluations))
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


def evaluate_unevaluated(
    registry: Registry,
    record: RunRecord,
    config: Config,
    trainer: Trainer,
    recorder: EvaluationRecorder,
    targets: list[int],
    evaluated: set[int],
) -> None:
    """Evaluate the checkpoints saved, then killed before their evaluation was stored, as they would have been."""
    registered = [c["step"] for c in registry.get(record.id).checkpoints]
    for index, step in unevaluated_checkpoints(targets, registered, evaluated):
        model = trainer.model if step == trainer.step else checkpoint_model(registry, record.id, step, config)
        recorder.submit(index, step, model)
        recorder.collect()
        evaluated.add(step)


def train_to_targets(
    trainer: Trainer,
    targets: list[int],
    evaluated: set[int],
    recorder: EvaluationRecorder,
    train_recorder: TrainRecorder,
    stop_asked: Callable[[], bool],
    save_checkpoint: Callable[[], object],
    clock: Stopwatch,
) -> bool:
    """Train to each checkpoint target not yet evaluated, saving and evaluating each; True: the budget is reached.

    A stop asked before the first target trains nothing; asked later, the trainer stops at
    the next update boundary (one update at least) and False is returned. Each checkpoint's
    evaluation is stored before the next one is saved.
    """
    for index, target in enumerate([] if stop_asked() else targets):
        if target < trainer.step or target in evaluated:
            continue
        if target > trainer.step:  # == : resumed at a checkpoint never evaluated
            with clock("training"):
                trainer.train(target, train_recorder, should_stop=stop_asked)
                train_recorder.flush(trainer.step)
            if trainer.step < target:  # stopped between two checkpoints
                return False
            stopped_by_its_update = stop_asked()  # asked later: at the next update boundary
            recorder.collect()  # the previous checkpoint's: stored before this one is saved
            with clock("checkpoints"):
                save_checkpoint()
            if stopped_by_its_update:  # the update that reached it was stopped: evaluated on resume
                return False
        recorder.submit(index, trainer.step, trainer.model)
        if not recorder.evaluations.beside:
            recorder.collect()
    return trainer.step >= targets[-1]


def timing(clock: Stopwatch, evaluations: CheckpointEvaluations) -> dict[str, float]:
    """The ``/timing`` record: seconds per part, and what the evaluation thread did beside the training."""
    seconds = {f"seconds/{k}": v for k, v in clock.seconds.items()}
    if evaluations.beside:
        seconds["beside/evaluations"] = evaluations.seconds_beside
        seconds["beside/evaluation_steps"] = evaluations.steps_beside  # of max_steps each; the run the rest
    return seconds
