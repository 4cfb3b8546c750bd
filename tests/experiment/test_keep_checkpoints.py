"""``--keep-checkpoints``: which checkpoints a run keeps (all full, the older ones model-only, or the last only)."""

from __future__ import annotations

import json
import os
import shutil
import signal
from pathlib import Path

import pytest
import torch
from conftest import (
    Trained,
    after_every_update,
    assert_nothing_registered,
    assert_user_error,
    read_record,
    run_cli,
    run_dirs,
)

from agents.checkpoint import CheckpointError, checkpoint_kind, load_checkpoint
from agents.config import LearnerConfig
from agents.policy import load_policy
from agents.sync import SyncTrainer
from envs.config import GameConfig
from vmap_cli.experiment import checkpoints
from vmap_cli.store.files import sha256_file
from vmap_cli.store.registry import Registry

pytestmark = pytest.mark.slow  # trains, or starts processes

BUDGET = ("--observation", "grid", "--num-envs", "4", "--steps", "800", "--checkpoints", "4", "--eval-steps", "200")
BUDGET += ("--quiet",)
SCHEDULE = [200, 400, 600, 800]
MODES = ("all", "last", "models")


def full_name(step: int) -> str:
    return f"step-{step:09d}.pt"


def model_name(step: int) -> str:
    return f"step-{step:09d}-model.pt"


def checkpoint_files(run_dir: Path) -> list[str]:
    return sorted(p.name for p in (run_dir / "checkpoints").iterdir())


def entries(run_dir: Path) -> list[tuple[int, str, str]]:
    """run.json's checkpoints as (step, kind, file name), each checked against its file's SHA-256 and size."""
    out = []
    for entry in read_record(run_dir)["checkpoints"]:
        file = run_dir / entry["path"]
        assert sha256_file(file) == entry["sha256"] and file.stat().st_size == entry["size"], entry
        out.append((entry["step"], entry["kind"], file.name))
    return out


def train(runs_dir: Path, *args: str) -> Path:
    result = run_cli("train", *BUDGET, *args, "--runs-dir", runs_dir)
    assert result.exit_code == 0, result.output
    (run_dir,) = run_dirs(runs_dir)
    return run_dir


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Trained]:
    """One tiny run per mode, same seed; ``models`` is the default, so its run is given no option."""
    runs = {}
    for mode in MODES:
        runs_dir = tmp_path_factory.mktemp(mode) / "runs"
        run_dir = train(runs_dir) if mode == "models" else train(runs_dir, "--keep-checkpoints", mode)
        runs[mode] = Trained(runs_dir, run_dir.name, "")
    return runs


def copy_of(run: Trained, tmp_path: Path) -> Trained:
    shutil.copytree(run.runs_dir, tmp_path / "runs")
    return Trained(tmp_path / "runs", run.run_id, "")


def test_all_keeps_every_checkpoint_full(trained: dict[str, Trained]) -> None:
    run_dir = trained["all"].run_dir
    assert read_record(run_dir)["config"]["run"]["keep_checkpoints"] == "all"
    assert entries(run_dir) == [(s, "full", full_name(s)) for s in SCHEDULE]
    assert checkpoint_files(run_dir) == [full_name(s) for s in SCHEDULE]


def test_last_keeps_only_the_latest_and_every_evaluation(trained: dict[str, Trained]) -> None:
    run_dir = trained["last"].run_dir
    assert entries(run_dir) == [(800, "full", full_name(800))]
    assert checkpoint_files(run_dir) == [full_name(800)]
    assert [e["step"] for e in read_record(run_dir)["evaluations"]] == SCHEDULE
    runs = ("--runs-dir", trained["last"].runs_dir, "--steps", "200")
    gone = run_cli("eval", "--checkpoint", f"{trained['last'].run_id}:400", *runs)
    assert_user_error(gone, "no checkpoint at step 400", "latest: 800")


def test_models_is_the_default_and_slims_all_but_the_latest(trained: dict[str, Trained]) -> None:
    run_dir = trained["models"].run_dir
    assert read_record(run_dir)["config"]["run"]["keep_checkpoints"] == "models"
    assert 'keep_checkpoints = "models"' in (run_dir / "config.toml").read_text()
    expected = [(s, "model", model_name(s)) for s in SCHEDULE[:-1]] + [(800, "full", full_name(800))]
    assert entries(run_dir) == expected
    assert checkpoint_files(run_dir) == sorted(name for _, _, name in expected)  # no full file left behind

    full_dir = trained["all"].run_dir / "checkpoints"
    for step in SCHEDULE[:-1]:
        slim = load_checkpoint(run_dir / "checkpoints" / model_name(step))
        full = load_checkpoint(full_dir / full_name(step))
        assert checkpoint_kind(slim) == "model" and checkpoint_kind(full) == "full"
        assert not {"optimizer", "env", "rng"} & slim.keys()
        assert (slim["step"], slim["updates"], slim["config"]) == (full["step"], full["updates"], full["config"])
        for name, tensor in full["model"].items():  # sync mode: the same weights as the all-mode run's, bit for bit
            assert torch.equal(slim["model"][name], tensor), (step, name)
        size = (run_dir / "checkpoints" / model_name(step)).stat().st_size
        assert size < 0.6 * (full_dir / full_name(step)).stat().st_size
    assert checkpoint_kind(load_checkpoint(run_dir / "checkpoints" / full_name(800))) == "full"


def test_the_mode_changes_no_result(trained: dict[str, Trained]) -> None:
    records = {mode: read_record(run.run_dir) for mode, run in trained.items()}
    assert records["all"]["evaluations"] == records["last"]["evaluations"] == records["models"]["evaluations"]


@pytest.mark.parametrize("step", [200, 800])
def test_eval_of_a_model_only_step_equals_the_full_ones(trained: dict[str, Trained], step: int) -> None:
    results = {}
    for mode in ("all", "models"):
        run = trained[mode]
        args = ("--checkpoint", f"{run.run_id}:{step}", "--steps", "400", "--seed", "3", "--json")
        result = run_cli("eval", *args, "--runs-dir", run.runs_dir)
        assert result.exit_code == 0, result.output
        results[mode] = json.loads(result.stdout)
        results[mode].pop("label")
    assert results["all"] == results["models"] and results["models"]["episodes"] == 2


def test_load_policy_reads_a_model_only_checkpoint(trained: dict[str, Trained]) -> None:
    policy = load_policy(trained["models"].run_dir / "checkpoints" / model_name(400))
    assert policy.step == 400 and policy.game.observation == "grid"


def test_a_trainer_refuses_to_resume_from_a_model_only_checkpoint(trained: dict[str, Trained]) -> None:
    state = load_checkpoint(trained["models"].run_dir / "checkpoints" / model_name(400))
    trainer = SyncTrainer(GameConfig.from_dict(state["config"]["game"]), LearnerConfig(**state["config"]["learner"]))
    try:
        with pytest.raises(CheckpointError, match="model-only"):
            trainer.load_state_dict(state)
    finally:
        trainer.close()


def test_resume_refuses_a_model_only_latest_checkpoint_in_one_line(trained: dict[str, Trained], tmp_path) -> None:
    """The latest is always full; one made model-only by hand is refused, the record left as it was."""
    run = copy_of(trained["models"], tmp_path)
    path = run.run_dir / "run.json"
    record = json.loads(path.read_text())
    (run.run_dir / "checkpoints" / full_name(800)).unlink()
    record["checkpoints"] = record["checkpoints"][:-1]
    record["status"] = "interrupted"
    path.write_text(json.dumps(record))
    result = run_cli("train", "--resume", run.run_id, "--runs-dir", run.runs_dir)
    line = assert_user_error(result, "cannot resume", model_name(600), "model-only")
    assert len(line.replace(str(run.run_dir / "checkpoints" / model_name(600)), "FILE")) < 150, line
    assert read_record(run.run_dir)["status"] == "interrupted"


@pytest.mark.parametrize("mode", ["models", "last"])
def test_resume_after_an_interruption(
    trained: dict[str, Trained], tmp_path: Path, monkeypatch: pytest.MonkeyPatch, mode: str
) -> None:
    """Stopped at 420 (after the checkpoints of 200 and 400): its checkpoint is full, the older ones thinned."""

    def stop_after_the_second_checkpoint(step: int) -> None:
        if step == 420:
            os.kill(os.getpid(), signal.SIGINT)

    after_every_update(monkeypatch, stop_after_the_second_checkpoint)
    runs_dir = tmp_path / "runs"
    stopped = run_cli("train", *BUDGET, "--keep-checkpoints", mode, "--runs-dir", runs_dir)
    assert stopped.exit_code == 130, stopped.output
    (run_dir,) = run_dirs(runs_dir)
    older = [(s, "model", model_name(s)) for s in (200, 400)] if mode == "models" else []
    assert entries(run_dir) == [*older, (420, "full", full_name(420))]
    assert read_record(run_dir)["status"] == "interrupted"

    monkeypatch.undo()
    resumed = run_cli("train", "--resume", run_dir.name, "--runs-dir", runs_dir, "--quiet")
    assert resumed.exit_code == 0, resumed.output
    record = read_record(run_dir)
    assert record["status"] == "finished" and [e["step"] for e in record["evaluations"]] == SCHEDULE
    older = [(s, "model", model_name(s)) for s in (200, 400, 420, 600)] if mode == "models" else []
    assert entries(run_dir) == [*older, (800, "full", full_name(800))]
    assert checkpoint_files(run_dir) == sorted(name for _, _, name in entries(run_dir))

    resumed_state = load_checkpoint(run_dir / "checkpoints" / full_name(800))
    straight = load_checkpoint(trained["all"].run_dir / "checkpoints" / full_name(800))  # sync: bit-identical
    for name, tensor in straight["model"].items():
        assert torch.equal(resumed_state["model"][name], tensor), name
    assert record["evaluations"] == read_record(trained["all"].run_dir)["evaluations"]


def test_a_crash_while_thinning_loses_no_step(trained: dict[str, Trained], tmp_path, monkeypatch) -> None:
    """Killed after the model-only file is registered but before the full one is deleted: the next pass deletes it."""
    run = copy_of(trained["all"], tmp_path)
    registry = Registry(run.runs_dir)

    def crash(*args, **kwargs):
        raise KeyboardInterrupt  # as a kill at that point

    monkeypatch.setattr(Registry, "_delete_checkpoint_file", crash)
    with pytest.raises(KeyboardInterrupt):
        checkpoints.keep_checkpoints(registry, run.run_id, "models")
    assert entries(run.run_dir)[:2] == [(200, "model", model_name(200)), (400, "full", full_name(400))]
    assert full_name(200) in checkpoint_files(run.run_dir)  # unregistered, still there
    monkeypatch.undo()

    real_save = checkpoints.save_checkpoint

    def crash_after_writing(path, payload):
        real_save(path, payload)
        raise KeyboardInterrupt  # written, not yet registered

    monkeypatch.setattr(checkpoints, "save_checkpoint", crash_after_writing)
    with pytest.raises(KeyboardInterrupt):
        checkpoints.keep_checkpoints(registry, run.run_id, "models")
    assert entries(run.run_dir)[1] == (400, "full", full_name(400))
    assert {full_name(400), model_name(400)} <= set(checkpoint_files(run.run_dir))
    monkeypatch.undo()

    checkpoints.keep_checkpoints(registry, run.run_id, "models")
    expected = [(s, "model", model_name(s)) for s in SCHEDULE[:-1]] + [(800, "full", full_name(800))]
    assert entries(run.run_dir) == expected
    assert checkpoint_files(run.run_dir) == sorted(name for _, _, name in expected)


def test_a_damaged_older_checkpoint_is_left_alone(trained: dict[str, Trained], tmp_path) -> None:
    run = copy_of(trained["all"], tmp_path)
    damaged = run.run_dir / "checkpoints" / full_name(400)
    data = bytearray(damaged.read_bytes())
    data[len(data) // 2] ^= 0xFF
    damaged.write_bytes(bytes(data))
    checkpoints.keep_checkpoints(Registry(run.runs_dir), run.run_id, "models")
    kinds = [(e["step"], e["kind"]) for e in read_record(run.run_dir)["checkpoints"]]
    assert kinds == [(200, "model"), (400, "full"), (600, "model"), (800, "full")]
    assert damaged.read_bytes() == bytes(data)  # for eval to report, not for this to hide


def test_a_record_written_before_the_setting_loads_as_all(trained: dict[str, Trained], tmp_path) -> None:
    run = copy_of(trained["all"], tmp_path)
    path = run.run_dir / "run.json"
    record = json.loads(path.read_text())
    for entry in record["checkpoints"]:
        del entry["kind"]  # nor did its entries have a kind
    del record["config"]["run"]["keep_checkpoints"]
    path.write_text(json.dumps(record))
    shown = run_cli("runs", "show", run.run_id, "--json", "--runs-dir", run.runs_dir)
    assert shown.exit_code == 0, shown.output
    assert json.loads(shown.stdout)["config"]["run"]["keep_checkpoints"] == "all"
    evaluated = run_cli("eval", "--checkpoint", f"{run.run_id}:400", "--steps", "200", "--runs-dir", run.runs_dir)
    assert evaluated.exit_code == 0, evaluated.output
    assert Registry(run.runs_dir).get(run.run_id).config.run.keep_checkpoints == "all"


def test_a_bad_value_is_one_line_and_creates_nothing(tmp_path: Path) -> None:
    runs_dir = tmp_path / "runs"
    line = assert_user_error(run_cli("train", *BUDGET, "--keep-checkpoints", "some", "--runs-dir", runs_dir), "some")
    assert "--keep-checkpoints" in line and "all" in line and "models" in line
    toml = tmp_path / "bad.toml"
    toml.write_text('[run]\nkeep_checkpoints = "none"\n')
    line = assert_user_error(run_cli("train", "--config", toml, "--runs-dir", runs_dir), "keep_checkpoints='none'")
    assert "models" in line
    assert_user_error(run_cli("sweep", "--er", "0.01", "--keep-checkpoints", "x", "--runs-dir", runs_dir), "'x'")
    assert_nothing_registered(runs_dir)
    shown = run_cli("train", "--help")
    assert "--keep-checkpoints [all|last|models]" in shown.output and "[default: models]" in shown.output
