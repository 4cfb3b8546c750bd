"""Pipelined sync training: one update of policy lag, bit-identical run after run and on resume."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from helpers import assert_same_tree

from agents.checkpoint import load_checkpoint, save_checkpoint
from agents.config import LearnerConfig
from agents.network import make_acting_model, make_model
from agents.precision import resolve_pipeline
from agents.sync import SyncTrainer
from envs.config import make_config
from vmap_cli.store.config import resolve

pytestmark = pytest.mark.slow  # trains, or starts processes

torch.set_num_threads(1)

GAME = make_config("two-agent", comm_map="holder", error_rate=0.05)
CPU = torch.device("cpu")


def trainer(pipeline: str, **changes) -> SyncTrainer:
    cfg = LearnerConfig(total_steps=1200, num_envs=4, t_max=5, seed=3, pipeline=pipeline, **changes)
    return SyncTrainer(GAME, cfg)


def weights(t: SyncTrainer) -> dict[str, torch.Tensor]:
    return {k: v.clone() for k, v in t.model.state_dict().items()}


def test_auto_pipelines_a_sync_cpu_run_with_two_threads_and_nothing_else():
    assert resolve_pipeline("auto", CPU, "sync", 2) == "on"
    assert resolve_pipeline("auto", CPU, "sync", 1) == "off"  # one core: the halves would only take turns
    assert resolve_pipeline("auto", CPU, "async", 2) == "off"
    assert resolve_pipeline("auto", torch.device("cuda"), "sync", 2) == "off"
    assert resolve_pipeline("off", CPU, "sync", 2) == "off" and resolve_pipeline("on", CPU, "sync", 1) == "on"


def test_a_new_run_records_what_auto_chose():
    config = resolve(cli_values={"learner": {"threads": 2}}).for_this_machine()
    assert config.learner.pipeline == "on" and config.learner.threads == 2
    config = resolve(cli_values={"learner": {"threads": 1}}).for_this_machine()
    assert config.learner.pipeline == "off"


def test_async_mode_refuses_the_pipeline():
    with pytest.raises(ValueError, match="pipeline"):
        LearnerConfig(mode="async", pipeline="on")


def test_pipelined_runs_are_bit_identical_and_differ_from_play_then_learn():
    a, b, off = trainer("on"), trainer("on"), trainer("off")
    for t in (a, b, off):
        t.train(1200)
    assert a.step == off.step == 1200 and a.updates == off.updates == 60
    wa, wb, woff = weights(a), weights(b), weights(off)
    assert all(torch.equal(wa[k], wb[k]) for k in wa)
    assert not all(torch.equal(wa[k], woff[k]) for k in wa)  # the acting policy lags: other rollouts
    # the games stand one rollout (t_max steps) further than the steps learned from
    ahead, behind = (t.actor.env.state_dict()["game"]["engine"]["t"].tolist() for t in (a, off))
    assert ahead == [(t + 5) % GAME.max_steps for t in behind]
    for t in (a, b, off):
        t.close()


@pytest.mark.parametrize("precision", ["fp32", "bf16"])
def test_the_first_update_learns_from_the_same_rollout_as_play_then_learn(precision):
    """Update 0 plays with the initial weights either way: the weights after it are equal.

    Equal up to the bootstrap V(s_T), which the pipeline's acting copy computes (fp32 NCHW, or
    bf16 weights), and play-then-learn with the learning model under autocast: a rounding apart.
    """
    on, off = trainer("on", precision=precision), trainer("off", precision=precision)
    on.train(20)
    off.train(20)
    assert on.updates == off.updates == 1
    won, woff = weights(on), weights(off)
    for k in won:
        torch.testing.assert_close(won[k], woff[k], rtol=0, atol=1e-5)  # a step moves them ~1e-3
    initial = trainer("off", precision=precision).model.state_dict()
    assert not any(torch.equal(won[k], initial[k]) for k in won if k.endswith("weight"))  # it did learn
    on.close()
    off.close()


def test_the_bootstrap_comes_from_the_acting_copy_with_the_learning_weights(monkeypatch):
    """V(s_T) of the rollout learned is the acting copy's prediction on s_T, with the weights being learned."""
    t = trainer("on", precision="bf16")
    t.train(40)  # two updates: the second learns a rollout played ahead
    seen = {}
    learn = t.actor.learn

    def spy(model, optimizer, step, rollout, last_value, shared=None):
        seen["weights"] = {k: v.clone() for k, v in model.state_dict().items()}
        seen["value"] = last_value()
        return learn(model, optimizer, step, rollout, lambda: seen["value"], shared)

    monkeypatch.setattr(t.actor, "learn", spy)
    last_obs = t.actor.obs_tensor().clone()  # the state after the rollout played ahead
    t.train(60)
    before = make_model(GAME)
    before.load_state_dict(seen["weights"])
    acting = make_acting_model(GAME, torch.bfloat16)
    acting.load_state_dict(seen["weights"])
    with torch.no_grad():
        assert torch.equal(seen["value"], acting(last_obs)[1].float())
        with torch.autocast("cpu", dtype=torch.bfloat16):
            learning_side = before(last_obs)[1].float()
    torch.testing.assert_close(seen["value"], learning_side, rtol=0.02, atol=0.02)  # bf16 weights against autocast
    t.close()


@pytest.mark.parametrize("pipeline", ["on", "off"])
def test_frames_converted_while_playing_train_to_the_same_weights(pipeline, monkeypatch):
    """A bf16 run's acting copy converts each step's frames for the training pass too: the same numbers."""
    shared = trainer(pipeline, precision="bf16")
    shared.train(200)
    assert shared.actor.rollout.prepared is not None  # the played rollout brought its training input
    own = trainer(pipeline, precision="bf16")
    monkeypatch.setattr(own.actor, "training_inputs", lambda acting, rollout, learner: None)
    own.train(200)
    ws, wo = weights(shared), weights(own)
    assert all(torch.equal(ws[k], wo[k]) for k in ws)
    fp32 = trainer(pipeline, precision="fp32")  # its acting copy's input (NCHW fp32) is not the training pass's
    assert fp32.actor.training_inputs(fp32.actor.acting, fp32.actor.rollout, fp32.model) is None
    for t in (shared, own, fp32):
        t.close()


def test_a_pipelined_run_resumed_from_a_checkpoint_equals_an_uninterrupted_one(tmp_path):
    straight = trainer("on", er_schedule=((0, 0.01), (1200, 0.05)))
    straight.train(1200)

    first = trainer("on", er_schedule=((0, 0.01), (1200, 0.05)))
    first.train(600)
    path = save_checkpoint(tmp_path / "half.pt", first.state_dict())
    first.close()
    resumed = trainer("on", er_schedule=((0, 0.01), (1200, 0.05)))
    resumed.load_state_dict(load_checkpoint(path))
    resumed.train(1200)

    ws, wr = weights(straight), weights(resumed)
    assert all(torch.equal(ws[k], wr[k]) for k in ws)
    assert_same_tree(straight.optimizer.state_dict(), resumed.optimizer.state_dict())
    assert_same_tree(straight.actor.env.state_dict(), resumed.actor.env.state_dict())
    assert torch.equal(straight.actor.rollout.obs, resumed.actor.rollout.obs)
    assert np.array_equal(straight.actor.env.current_obs(), resumed.actor.env.current_obs())
    straight.close()
    resumed.close()


def playing_log(t: SyncTrainer) -> list[tuple[str, int, float]]:
    """Wrap the trainer's ``collect``: (thread name, torch threads, the games' error rate) of each rollout played."""
    import threading

    log: list[tuple[str, int, float]] = []
    collect = t.actor.collect

    def logged(model, rollout, learner=None):
        log.append((threading.current_thread().name, torch.get_num_threads(), t.actor.env.game.engine.error_rate))
        collect(model, rollout, learner)

    t.actor.collect = logged
    return log


def test_training_uses_one_thread_a_side_and_gives_the_callers_count_back():
    torch.set_num_threads(2)
    try:
        seen: list[int] = []
        t = trainer("on")
        played = playing_log(t)
        t.train(100, on_update=lambda step, record: seen.append(torch.get_num_threads()))
        assert seen and set(seen) == {1}  # the learning side
        assert {threads for _, threads, _ in played} == {1}  # the acting side
        assert {name.startswith("vmap-actor") for name, _, _ in played[1:]} == {True}  # after the first
        assert torch.get_num_threads() == 2
        t.close()
    finally:
        torch.set_num_threads(1)


def test_each_rollout_is_played_at_the_error_rate_of_its_first_step():
    """Under a schedule the rollouts get the rates they get played then learned, one update earlier."""
    schedule = ((0, 0.0), (1200, 1.0))
    on, off = trainer("on", er_schedule=schedule), trainer("off", er_schedule=schedule)
    played_on, played_off = playing_log(on), playing_log(off)
    on.train(1200)
    off.train(1200)
    rates_on, rates_off = [r for *_, r in played_on], [r for *_, r in played_off]
    assert len(rates_off) == 60 and len(rates_on) == 61  # pipelined: one rollout played ahead
    assert rates_on[:60] == rates_off and rates_on[60] == pytest.approx(1.0)
    assert len(set(rates_off)) == 60  # the schedule moves every update: a step off would show
    on.close()
    off.close()


def test_a_pipelined_checkpoint_is_refused_by_a_play_then_learn_trainer():
    from agents.checkpoint import CheckpointError

    on = trainer("on")
    on.train(100)
    state = on.state_dict()
    on.close()
    off = trainer("off")
    with pytest.raises(CheckpointError, match="pipelined"):
        off.load_state_dict(state)
    off.close()


def test_sweeps_play_then_learn_unless_told_and_old_exported_configs_mean_off(tmp_path):
    from click.testing import CliRunner

    from vmap_cli.cli.main import cli
    from vmap_cli.store.record import with_added_settings

    def listed(name: str, *extra: str) -> str:
        args = ["sweep", "--name", name, "--er", "0.01", "--algo", "vma3c", "--steps", "800", "--checkpoints", "2"]
        args.append("--list")
        result = CliRunner().invoke(cli, [*args, "--runs-dir", str(tmp_path), *extra])
        assert result.exit_code == 0, result.output
        return result.output

    plain = listed("plain")
    assert "--pipeline off" in plain and "--pipeline on" in listed("pipelined", "--pipeline", "on")
    assert listed("plain", "--pipeline", "off") == plain  # saying the default continues the sweep
    refused = CliRunner().invoke(cli, ["sweep", "--name", "plain", "--pipeline", "on", "--runs-dir", str(tmp_path)])
    assert refused.exit_code == 2 and "this sweep was made with" in refused.output
    old = {"run": {}, "game": {}, "learner": {"threads": 2}}
    assert with_added_settings(old)["learner"]["pipeline"] == "off"


def updates_with_an_episode_reward(pipeline: str) -> np.ndarray:
    """Per update of a 1200-step run: whether it logged train/episode_reward (an episode ended)."""
    t = trainer(pipeline)
    records: list[dict] = []
    t.train(1200, on_update=lambda step, record: records.append(record))
    t.close()
    return np.isfinite([r.get("train/episode_reward", np.nan) for r in records])


def test_each_update_logs_the_episodes_that_ended_while_it_played():
    """Update k plays rollout k + 1 (learning from k), so it logs the episodes a play-then-learn run logs at k + 1."""
    on, off = updates_with_an_episode_reward("on"), updates_with_an_episode_reward("off")
    assert len(on) == 60 and on.sum() >= 3  # 200-step episodes, 4 staggered games
    assert np.array_equal(on[:-1], off[1:])


def test_a_report_names_pipelined_runs_and_not_play_then_learn_ones():
    from vmap_cli.analysis.report import method_of
    from vmap_cli.store.results import RunResult

    def named(pipeline: str) -> str:
        config = resolve(cli_values={"run": {"algo": "vma3c"}, "learner": {"pipeline": pipeline}})
        return method_of(RunResult(row={"id": "x"}, config=config))

    assert named("off") == "VMA3C" and named("on") == "VMA3C pipeline=on"


def test_vmap_train_records_the_pipeline_and_its_config_retrains_the_run_to_the_bit(tmp_path):
    import tomllib

    from conftest import run_cli, run_dirs

    from agents.checkpoint import load_checkpoint

    runs_dir = tmp_path / "runs"
    budget = ("--steps", "480", "--checkpoints", "2", "--eval-steps", "200", "--num-envs", "4", "--quiet")

    def train(*args: str):
        before = set(run_dirs(runs_dir))
        result = run_cli("train", *args, *budget, "--runs-dir", runs_dir)
        assert result.exit_code == 0, result.output
        (new,) = set(run_dirs(runs_dir)) - before
        return new

    plain = train("--seed", "2")  # one thread (the tests' VMAP_THREADS=1): auto plays then learns
    assert tomllib.loads((plain / "config.toml").read_text())["learner"]["pipeline"] == "off"
    first = train("--seed", "2", "--pipeline", "on")
    assert tomllib.loads((first / "config.toml").read_text())["learner"]["pipeline"] == "on"
    second = train("--config", str(first / "config.toml"))
    last = "checkpoints/step-000000480.pt"
    a, b, c = (load_checkpoint(run / last)["model"] for run in (first, second, plain))
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not all(torch.equal(a[k], c[k]) for k in a)


def test_a_config_file_from_before_the_option_says_how_to_retrain_it_as_recorded(tmp_path):
    from conftest import run_cli, run_dirs

    runs_dir = tmp_path / "runs"
    budget = ("--steps", "160", "--checkpoints", "1", "--eval-steps", "200", "--num-envs", "4", "--quiet")
    assert run_cli("train", *budget, "--runs-dir", runs_dir).exit_code == 0
    (run,) = run_dirs(runs_dir)
    text = (run / "config.toml").read_text()
    old = tmp_path / "old.toml"  # as vmap wrote it before --pipeline: no such key, and a 2-thread run
    old.write_text(text.replace('pipeline = "off"\n', "").replace("threads = 1\n", "threads = 2\n"))
    assert "pipeline" not in old.read_text()
    result = run_cli("train", "--config", old, "--runs-dir", runs_dir)
    assert result.exit_code == 0, result.output
    assert 'add pipeline = "off" under [learner]' in result.stderr
    again = tmp_path / "again.toml"
    again.write_text(old.read_text().replace("[learner]\n", '[learner]\npipeline = "off"\n'))
    result = run_cli("train", "--config", again, "--runs-dir", runs_dir)
    assert result.exit_code == 0 and "pipeline" not in result.stderr
