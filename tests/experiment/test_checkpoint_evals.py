"""Checkpoint evaluations beside the training: the same numbers as inline, handed over, stopped and resumed."""

from __future__ import annotations

import os
import signal
import threading
import time

import pytest
import torch
from conftest import read_record, run_cli, run_dirs

import vmap_cli.experiment.checkpoint_evals as checkpoint_evals
from agents.evaluate import evaluate, model_policy
from agents.network import make_model
from vmap_cli.experiment import training as train_module
from vmap_cli.experiment.checkpoint_evals import CheckpointEvaluations, resolve_beside
from vmap_cli.store.config import resolve
from vmap_cli.store.logread import read_log

pytestmark = pytest.mark.slow  # trains, or starts processes

torch.set_num_threads(1)
CPU = torch.device("cpu")
BUDGET = ("--steps", "800", "--checkpoints", "2", "--eval-steps", "200", "--num-envs", "4", "--quiet")


def config(run: dict | None = None, **learner):
    return resolve(cli_values={"run": run or {}, "game": {"observation": "grid"}, "learner": learner})


def train(runs_dir, *args: str):
    before = set(run_dirs(runs_dir))
    result = run_cli("train", *BUDGET, *args, "--runs-dir", runs_dir)
    assert result.exit_code == 0, result.output
    (new,) = set(run_dirs(runs_dir)) - before
    return new


def test_auto_evaluates_beside_the_training_where_the_run_is_pipelined():
    assert resolve_beside("auto", config(pipeline="on")) is True
    assert resolve_beside("auto", config(pipeline="off")) is False
    assert resolve_beside("on", config(pipeline="off")) is True
    assert resolve_beside("off", config(pipeline="on")) is False


def test_beside_or_inline_a_run_gives_the_same_checkpoints_and_evaluations(tmp_path):
    runs_dir = tmp_path / "runs"
    inline = train(runs_dir, "--seed", "2", "--pipeline", "on", "--eval-beside", "off")
    beside = train(runs_dir, "--seed", "2", "--pipeline", "on", "--eval-beside", "on")
    a, b = read_record(inline), read_record(beside)
    assert [(c["step"], c["sha256"]) for c in a["checkpoints"]] == [(c["step"], c["sha256"]) for c in b["checkpoints"]]
    assert a["evaluations"] == b["evaluations"] and [e["step"] for e in b["evaluations"]] == [400, 800]
    assert logged_evaluations(beside) == logged_evaluations(inline)
    timing = read_log(beside).metrics["/timing"][0]
    assert {"beside/evaluations", "beside/evaluation_steps"} <= set(timing)  # how much the thread played: below
    assert "beside/evaluations" not in read_log(inline).metrics["/timing"][0]


def test_a_thread_left_alone_plays_the_whole_evaluation_with_the_inline_numbers():
    cfg = config(run={"eval_steps": 400})
    model = make_model(cfg.game)
    inline = evaluate(cfg.game, lambda env: model_policy(model, CPU, False, 0), steps=cfg.run.eval_steps)
    evaluations = CheckpointEvaluations(cfg, CPU, beside=True)
    try:
        evaluations.submit(400, model, record=False)
        evaluations._pending.thread.result(timeout=300)  # the thread (nice 19: slow on a busy machine) finished
        done = evaluations.collect()
    finally:
        evaluations.close()
    assert evaluations.steps_beside == cfg.game.max_steps and evaluations.seconds_beside > 0  # batched steps
    assert done.result.episode_rewards == inline.episode_rewards and done.result.agent_means == inline.agent_means


def logged_evaluations(run_dir) -> list[dict]:
    """The log's evaluations, their clock times aside."""
    return [{k: v for k, v in e.items() if k not in CLOCK} for e in read_log(run_dir).metrics["/eval"]]


CLOCK = ("log_time", "wall_time")


def test_the_run_plays_what_the_thread_has_not_and_gets_the_inline_numbers(monkeypatch):
    """The thread is slow at its first step (a busy machine): the run takes over after it, with the same result."""
    cfg = config()
    model = make_model(cfg.game)
    inline = evaluate(cfg.game, lambda env: model_policy(model, CPU, False, 0), steps=cfg.run.eval_steps)
    started = threading.Event()

    def slow_off_the_main_thread(acting, device, greedy, seed):
        policy = model_policy(acting, device, greedy, seed)

        def act(obs, info):
            if threading.current_thread() is not threading.main_thread() and not started.is_set():
                started.set()
                time.sleep(0.5)
            return policy(obs, info)

        return act

    monkeypatch.setattr(checkpoint_evals, "model_policy", slow_off_the_main_thread)
    evaluations = CheckpointEvaluations(cfg, CPU, beside=True)
    try:
        evaluations.submit(400, model, record=False)
        assert started.wait(10)
        done = evaluations.collect()
    finally:
        evaluations.close()
    assert evaluations.steps_beside == 1 and done.step == 400
    assert done.result.episode_rewards == inline.episode_rewards and done.result.agent_means == inline.agent_means


def test_an_error_on_the_thread_is_raised_where_the_run_collects_it(monkeypatch):
    def broken(*args):
        policy = model_policy(*args)

        def act(obs, info):  # breaks on the thread alone: the run's own play of the rest would succeed
            if threading.current_thread() is not threading.main_thread():
                raise RuntimeError("the evaluation broke")
            return policy(obs, info)

        return act

    monkeypatch.setattr(checkpoint_evals, "model_policy", broken)
    cfg = config()
    evaluations = CheckpointEvaluations(cfg, CPU, beside=True)
    try:
        evaluations.submit(400, make_model(cfg.game), record=False)
        with pytest.raises(RuntimeError, match="the evaluation broke"):
            evaluations.collect()
        assert evaluations.collect() is None
    finally:
        evaluations.close()


def test_one_evaluation_is_outstanding_at_most():
    cfg = config()
    evaluations = CheckpointEvaluations(cfg, CPU, beside=True)
    try:
        evaluations.submit(400, make_model(cfg.game), record=False)
        with pytest.raises(RuntimeError, match="not collected"):
            evaluations.submit(800, make_model(cfg.game), record=False)
    finally:
        evaluations.close()


@pytest.mark.parametrize("stop_at", [600, 800], ids=["between checkpoints", "at a checkpoint"])
def test_a_stop_with_an_evaluation_outstanding_logs_it_and_resume_finishes(tmp_path, monkeypatch, stop_at):
    """SIGINT while checkpoint 400's evaluation runs beside the training (or 800's is about to be submitted)."""
    runs_dir, sent = tmp_path / "runs", []
    real = train_module.run_training

    def run_training(*args, progress=None, **kwargs):
        def on_update(step: int, metrics: dict) -> None:
            if step == stop_at and not sent:
                sent.append(step)
                os.kill(os.getpid(), signal.SIGINT)

        return real(*args, progress=on_update, **kwargs)

    monkeypatch.setattr(train_module, "run_training", run_training)
    budget = ("--steps", "1200", "--checkpoints", "3", "--eval-steps", "200", "--num-envs", "4", "--quiet")
    args = (*budget, "--observation", "grid", "--eval-beside", "on", "--runs-dir", runs_dir)
    stopped = run_cli("train", *args)
    assert stopped.exit_code == 130 and sent == [stop_at], stopped.output
    (run_dir,) = run_dirs(runs_dir)
    record = read_record(run_dir)
    assert record["status"] == "interrupted" and record["steps"] == stop_at
    assert [c["step"] for c in record["checkpoints"]] == ([400, 600] if stop_at == 600 else [400, 800])
    evaluated = [e["step"] for e in record["evaluations"]]
    assert evaluated == [400], "the outstanding evaluation of checkpoint 400 is lost"
    assert [e["step"] for e in read_log(run_dir).metrics["/eval"]] == [400]  # logged at the stop, not on resume

    monkeypatch.setattr(train_module, "run_training", real)
    resumed = run_cli("train", "--resume", run_dir.name, "--runs-dir", runs_dir, "--quiet")
    assert resumed.exit_code == 0, resumed.output
    record = read_record(run_dir)
    assert record["status"] == "finished" and [e["step"] for e in record["evaluations"]] == [400, 800, 1200]
    assert [e["step"] for e in read_log(run_dir).metrics["/eval"]] == [400, 800, 1200]
