"""`vmap eval --run | --sweep --last N [--greedy] --out DIR`: runs' last checkpoints replayed into a results folder.

A sampled replay must be what the run logged, to the bit (evaluations play their own seed-0
games); a greedy one is a method of its own in `vmap report`; bad input is one line, exit 2,
nothing written.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from conftest import assert_user_error, run_cli, run_dirs

from vmap_cli.store.registry import Registry
from vmap_cli.store.results import EVAL_COLUMNS, RUN_COLUMNS, read_results

pytestmark = pytest.mark.slow  # trains

TRAIN = (
    "--preset", "two-agent", "--algo", "vma3c", "--observation", "grid",
    "--steps", "4000", "--checkpoints", "4", "--eval-steps", "400", "--num-envs", "4",
    "--precision", "fp32", "--threads", "1", "--mode", "sync", "--pipeline", "off", "--quiet",
)  # fmt: skip
"""The golden run's settings (tests/experiment/test_golden.py) but its seed, keeping every checkpoint's model."""


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    """A finished 4-checkpoint run (a few seconds), in a sweep of its own: its registry and its id."""
    runs_dir = tmp_path_factory.mktemp("replays") / "runs"
    result = run_cli("sweep", "--name", "rep", "--er", "0.01", *TRAIN, "--runs-dir", runs_dir)
    assert result.exit_code == 0, result.output + result.stderr
    (run_dir,) = run_dirs(runs_dir)
    return runs_dir, run_dir.name


def header(path: Path) -> tuple[str, ...]:
    return tuple(path.read_text().splitlines()[0].split(","))


def test_a_sampled_replay_is_what_the_run_logged(trained: tuple[Path, str], tmp_path: Path) -> None:
    runs_dir, run_id = trained
    out = tmp_path / "replays"
    result = run_cli("eval", "--run", run_id, "--last", "3", "--out", out, "--runs-dir", runs_dir)
    assert result.exit_code == 0, result.output + result.stderr
    assert "Warning" not in result.stderr and f"{out}: 1 replay written (1 added, 0 replaced)" in result.stdout
    assert header(out / "runs.csv") == RUN_COLUMNS and header(out / "evaluations.csv") == EVAL_COLUMNS
    logged = Registry(runs_dir).get(run_id).evaluations[-3:]
    (replay,) = read_results(out)
    assert replay.id == f"{run_id}.replay-sampled" and replay.row["replay_of"] == run_id
    assert not replay.config.run.eval_greedy and len(logged) == 3
    keys = ("step", "mean", "stderr", "agent_means", "episode_rewards")
    assert [{k: e[k] for k in keys} for e in replay.evaluations] == [{k: e[k] for k in keys} for e in logged]
    assert replay.row["final_mean"] == sum(e["mean"] for e in logged) / 3
    mean = sum(e["mean"] for e in logged) / 3
    assert f"3 checkpoints sampled, mean {mean:.1f} (the run logged {mean:.1f})" in result.stdout
    again = run_cli("eval", "--sweep", "rep", "--last", "3", "--out", out, "--runs-dir", runs_dir, "--json")
    assert json.loads(again.stdout)["replaced"] == 1 and len(read_results(out)) == 1  # merged, not added twice


def test_a_greedy_replay_is_a_method_vmap_report_names_apart(trained: tuple[Path, str], tmp_path: Path) -> None:
    runs_dir, run_id = trained
    out = tmp_path / "replays"
    result = run_cli("eval", "--sweep", "rep", "--greedy", "--out", out, "--runs-dir", runs_dir)
    assert result.exit_code == 0, result.output + result.stderr
    (replay,) = read_results(out)
    assert replay.id == f"{run_id}.replay-greedy" and replay.config.run.eval_greedy
    assert replay.steps == [e["step"] for e in Registry(runs_dir).get(run_id).evaluations][-5:]  # all 4 there are
    assert run_cli("export", run_id, "--out", out, "--runs-dir", runs_dir).exit_code == 0  # the run beside it
    report = run_cli("report", out, "--out", tmp_path / "report", "--json")
    assert report.exit_code == 0, report.output + report.stderr
    (experiment,) = json.loads(report.stdout)["experiments"]
    cells = {c["method"]: c["runs"] for c in experiment["cells"]}
    method = "VMA3C observation=grid num_envs=4 precision=fp32"
    assert cells == {method: [run_id], f"{method} (greedy)": [replay.id]}
    assert f"| {method} (greedy) | 0.01 | 1 |" in (tmp_path / "report" / "report.md").read_text()
    slug = method.lower().replace(" ", "_").replace("=", "-")
    figures = [p.name for p in (tmp_path / "report" / "figures").iterdir()]
    assert f"two-agent-4k-c4-e400-distribution-{slug}_greedy-er0.01.png" in figures  # a plain file name


@pytest.mark.parametrize(
    ("args", "needles"),
    [
        (("--run", "nosuch-run", "--out", "OUT"), ("unknown run 'nosuch-run'",)),
        (("--sweep", "nosuch", "--out", "OUT"), ("unknown sweep 'nosuch'",)),
        (("--run", "RUN", "--last", "0", "--out", "OUT"), ("--last", "0", ">= 1")),
        (("--run", "RUN", "--steps", "400", "--out", "OUT"), ("invalid --steps with --run or --sweep",)),
        (("--run", "RUN", "--checkpoint", "RUN", "--out", "OUT"), ("invalid --checkpoint with --run",)),
        (("--run", "RUN"), ("missing --out",)),
    ],
    ids=["unknown run", "unknown sweep", "last 0", "steps", "checkpoint", "no out"],
)
def test_bad_input_is_one_line_and_writes_nothing(
    trained: tuple[Path, str], tmp_path: Path, args: tuple[str, ...], needles: tuple[str, ...]
) -> None:
    runs_dir, run_id = trained
    out = tmp_path / "replays"
    given = [{"RUN": run_id, "OUT": str(out)}.get(a, a) for a in args]
    assert_user_error(run_cli("eval", *given, "--runs-dir", runs_dir), *needles)
    assert not out.exists()


def test_replay_options_without_a_run_are_refused() -> None:
    assert_user_error(run_cli("eval", "--policy", "scripted", "--last", "5"), "invalid --last without --run")


def test_a_folder_of_other_things_is_refused_and_kept(trained: tuple[Path, str], tmp_path: Path) -> None:
    runs_dir, run_id = trained
    out = tmp_path / "replays"
    out.mkdir()
    (out / "notes.md").write_text("mine\n")
    assert_user_error(run_cli("eval", "--run", run_id, "--out", out, "--runs-dir", runs_dir), "notes.md", "--force")
    assert [p.name for p in out.iterdir()] == ["notes.md"]
    forced = run_cli("eval", "--run", run_id, "--out", out, "--force", "--runs-dir", runs_dir)
    assert forced.exit_code == 0 and (out / "notes.md").read_text() == "mine\n" and len(read_results(out)) == 1


def test_a_run_that_kept_its_last_checkpoint_alone_is_refused(tmp_path: Path) -> None:
    runs_dir = tmp_path / "runs"
    trained = run_cli("train", *TRAIN, "--keep-checkpoints", "last", "--runs-dir", runs_dir)
    assert trained.exit_code == 0, trained.output
    (run_dir,) = run_dirs(runs_dir)
    refused = run_cli("eval", "--run", run_dir.name, "--out", tmp_path / "out", "--runs-dir", runs_dir)
    assert_user_error(refused, f"cannot replay run {run_dir.name}'s last 4 checkpoints", "keeps its last checkpoint")
    assert not (tmp_path / "out").exists()
    one = run_cli("eval", "--run", run_dir.name, "--last", "1", "--out", tmp_path / "out", "--runs-dir", runs_dir)
    assert one.exit_code == 0, one.output + one.stderr  # the last one is there
