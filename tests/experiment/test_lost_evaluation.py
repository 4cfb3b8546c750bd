"""A checkpoint saved but not evaluated (a kill between the two) is evaluated on resume, never lost.

The step moves in whole updates, so a checkpoint is saved past its target (900 steps, 2
checkpoints, 20 steps an update: targets 450 and 900, saved at 460 and 900).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from conftest import read_record, run_cli, run_dirs

from vmap_cli.experiment.checkpoint_evals import CheckpointEvaluations
from vmap_cli.store.logread import read_log
from vmap_cli.store.schedule import unevaluated_checkpoints

BUDGET = ("--steps", "900", "--checkpoints", "2", "--eval-steps", "200", "--num-envs", "4", "--quiet")


class Killed(BaseException):
    """Stands for SIGKILL: nothing after it runs in the process but its ``finally`` blocks."""


def train(runs_dir: Path, *extra: str) -> Path:
    result = run_cli("train", *BUDGET, "--observation", "grid", "--runs-dir", runs_dir, *extra)
    assert result.exit_code == 0, result.output + result.stderr
    (run_dir,) = run_dirs(runs_dir)
    return run_dir


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory: pytest.TempPathFactory) -> dict:
    return read_record(train(tmp_path_factory.mktemp("whole") / "runs", "--keep-checkpoints", "all"))


def evaluations_of(record: dict) -> list[tuple[int, list[float]]]:
    return [(e["step"], e["episode_rewards"]) for e in record["evaluations"]]


@pytest.mark.slow
def test_a_kill_after_saving_a_checkpoint_past_its_target_loses_no_evaluation(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, uninterrupted: dict
) -> None:
    real_submit = CheckpointEvaluations.submit

    def killed_at_the_first(self, step, model, record):
        raise Killed

    monkeypatch.setattr(CheckpointEvaluations, "submit", killed_at_the_first)
    runs_dir = tmp_path / "runs"
    with pytest.raises(Killed):
        run_cli("train", *BUDGET, "--observation", "grid", "--runs-dir", runs_dir)
    monkeypatch.setattr(CheckpointEvaluations, "submit", real_submit)
    (run_dir,) = run_dirs(runs_dir)
    killed = read_record(run_dir)
    assert [c["step"] for c in killed["checkpoints"]] == [460] and killed["evaluations"] == []

    shown = run_cli("runs", "show", run_dir.name, "--runs-dir", runs_dir)
    assert "checkpoints without an evaluation: 460" in shown.output
    assert json.loads(run_cli("runs", "show", run_dir.name, "--runs-dir", runs_dir, "--json").stdout)[
        "unevaluated_checkpoints"
    ] == [460]

    resumed = run_cli("train", "--resume", run_dir.name, "--runs-dir", runs_dir, "--quiet")
    assert resumed.exit_code == 0, resumed.output + resumed.stderr
    record = read_record(run_dir)
    assert record["status"] == "finished"
    assert evaluations_of(record) == evaluations_of(uninterrupted)  # the same numbers, to the bit
    assert [e["step"] for e in read_log(run_dir).metrics["/eval"]] == [460, 900]


@pytest.mark.slow
def test_a_finished_run_missing_an_evaluation_resumes_and_evaluates_it_from_its_file(
    tmp_path: Path, uninterrupted: dict
) -> None:
    """A run finished by an older vmap with one evaluation lost: resumable, and evaluated from the saved file."""
    runs_dir = tmp_path / "runs"
    run_dir = train(runs_dir, "--keep-checkpoints", "models")
    record = read_record(run_dir)
    record["evaluations"] = record["evaluations"][1:]
    (run_dir / "run.json").write_text(json.dumps(record))
    run_cli("runs", "reindex", "--runs-dir", runs_dir)

    resumed = run_cli("train", "--resume", run_dir.name, "--runs-dir", runs_dir, "--quiet")
    assert resumed.exit_code == 0, resumed.output + resumed.stderr
    again = read_record(run_dir)
    assert again["status"] == "finished" and again["steps"] == 900
    assert evaluations_of(again) == evaluations_of(uninterrupted)

    refused = run_cli("train", "--resume", run_dir.name, "--runs-dir", runs_dir, "--quiet")
    assert refused.exit_code == 2 and "nothing to resume" in refused.stderr


@pytest.mark.parametrize(
    ("registered", "evaluated", "missing"),
    [
        ([460], [], [(0, 460)]),  # killed after saving: the bug of the resume's `target < step` check
        ([460, 600], [460], []),  # 600: the moment a stop asked for, never evaluated
        ([600], [460], []),  # 460 deleted after its evaluation (--keep-checkpoints last)
        ([460, 900], [900], [(0, 460)]),  # finished, one lost
        ([920], [], [(0, 920)]),  # one update past both targets stands for both, once
        ([], [], []),
    ],
)
def test_which_checkpoints_lack_an_evaluation(registered, evaluated, missing) -> None:
    assert unevaluated_checkpoints([450, 900], registered, evaluated) == missing
