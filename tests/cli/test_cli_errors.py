"""Bad input: exit status 2, one ``Error:`` line naming the problem, no traceback, nothing left behind."""

from __future__ import annotations

import json
import os
import shutil
import sqlite3
from pathlib import Path

import pytest
from conftest import Trained, assert_nothing_registered, assert_user_error, run_cli, run_dirs

pytestmark = pytest.mark.slow  # trains, or starts processes


def cases(*rows: tuple[tuple[str, ...], tuple[str, ...]]) -> list:
    """(args, needles) rows as pytest params named by their args."""
    return [pytest.param(args, needles, id=" ".join(args)) for args, needles in rows]


TRAIN = ("--steps", "80", "--checkpoints", "1", "--eval-steps", "200", "--num-envs", "4", "--observation", "grid")


@pytest.mark.parametrize(
    ("args", "needles"),
    cases(
        (("--error-rate", "1.5"), ("error_rate=1.5", "[0, 1]")),
        (("--error-rate", "abc"), ("--error-rate",)),
        (("--preset", "nope"), ("--preset", "nope")),
        (("--algo", "nope"), ("--algo", "nope")),
        (("--algo", "a3c", "--comm-map", "holder"), ("comm_map='holder'", "a3c")),
        (("--algo", "vma3c", "--comm-map", "none"), ("comm_map='none'", "vma3c")),
        (("--steps", "0"), ("total_steps=0",)),
        (("--checkpoints", "0"), ("checkpoints=0",)),
        (("--eval-steps", "0"), ("eval_steps=0",)),
        (("--lr", "-1"), ("lr=-1",)),
        (("--device", "tpu"), ("device='tpu'",)),
        (("--boxes", "9,9"), ("box",)),
        (("--sweep", "sweep-nope"), ("unknown sweep",)),  # fails inside create_run: its temporary folder goes
    ),
)
def test_train_rejects_bad_options_and_leaves_nothing(tmp_path: Path, args: tuple[str, ...], needles) -> None:
    runs_dir = tmp_path / "runs"
    result = run_cli("train", *TRAIN, *args, "--runs-dir", runs_dir)
    assert_user_error(result, *needles)
    assert_nothing_registered(runs_dir)


@pytest.mark.parametrize(
    ("text", "needles"),
    [
        (None, ("missing.toml", "no such file")),
        ("[learner\nlr = 1", ("bad.toml", "not valid TOML")),
        ("[learner]\nlearning_rate = 0.1\n", ("bad.toml", "learner.learning_rate", "allowed")),
        ("[optimiser]\nlr = 0.1\n", ("bad.toml", "[optimiser]")),
        ("[learner]\nlr = -0.5\n", ("lr=-0.5",)),
        ("[game]\nerror_rate = 2.0\n", ("error_rate=2.0",)),
        (b"\xff\xfe[learner]", ("bad.toml", "not valid TOML")),
    ],
    ids=["missing", "invalid-toml", "unknown-key", "unknown-section", "bad-value", "bad-er", "not-utf8"],
)
def test_train_rejects_bad_config_files(tmp_path: Path, text, needles) -> None:
    """A file that cannot be read names the file; a bad value in it names the value."""
    runs_dir, path = tmp_path / "runs", tmp_path / ("missing.toml" if text is None else "bad.toml")
    if isinstance(text, bytes):
        path.write_bytes(text)
    elif text is not None:
        path.write_text(text)
    result = run_cli("train", "--config", path, *TRAIN, "--runs-dir", runs_dir)
    assert_user_error(result, *needles)
    assert_nothing_registered(runs_dir)


def test_resume_errors(cli_trained_copy: Trained) -> None:
    runs = ("--runs-dir", cli_trained_copy.runs_dir)
    assert_user_error(run_cli("train", "--resume", "nope", *runs), "unknown run", "nope")
    assert_user_error(run_cli("train", "--resume", cli_trained_copy.run_id, *runs), "finished", "nothing to resume")
    with_options = run_cli("train", "--resume", cli_trained_copy.run_id, "--seed", "4", *runs)
    assert_user_error(with_options, "--resume with other settings")
    assert [p.name for p in run_dirs(cli_trained_copy.runs_dir)] == [cli_trained_copy.run_id]


@pytest.mark.parametrize(
    ("args", "needles"),
    cases(
        (("--er", "0.05..0.02"), ("0.05..0.02", "start <= end")),
        (("--er", "abc"), ("--er", "abc")),
        (("--er", "0.01..abc"), ("--er",)),
        (("--er", ","), ("--er",)),  # no error rate at all: not an empty sweep
        (("--er", "1.5"), ("1.5", "[0, 1]")),
        (("--er", "0..inf"), ("0..inf", "finite")),  # Decimal parses infinities and NaNs
        (("--er", "sNaN"), ("sNaN", "finite")),
        (("--er", "0..1e999999999"), ("0..1e999999999", "a range")),  # too large to step through
        (("--er", "0.01..0.02", "--step", "0"), ("--step",)),
        (("--er", "0.01", "--algo", "x"), ("--algo", "'x'")),
        (("--er", "0.01", "--algo", ","), ("--algo",)),
        (("--er", "0.01", "--preset", "two-agent,nope"), ("--preset", "nope")),
        (("--er", "0.01", "--seeds", "0"), ("--seeds",)),
        (("--er", "0.01", "--workers", "0"), ("--workers",)),
        (("--er", "0.01", "--steps", "0"), ("total_steps=0",)),
    ),
)
def test_sweep_rejects_bad_options_before_starting(tmp_path: Path, args, needles) -> None:
    runs_dir = tmp_path / "runs"
    result = run_cli("sweep", *args, "--runs-dir", runs_dir)
    assert_user_error(result, *needles)
    assert not (runs_dir / "sweeps").exists()
    assert_nothing_registered(runs_dir)


def test_eval_errors(cli_trained_copy: Trained, tmp_path: Path) -> None:
    runs = ("--runs-dir", cli_trained_copy.runs_dir, "--steps", "200")
    run_id = cli_trained_copy.run_id
    assert_user_error(run_cli("eval", "--checkpoint", "missing-run", *runs), "unknown run", "missing-run")
    assert_user_error(run_cli("eval", "--checkpoint", "../etc", *runs), "invalid run id")
    assert_user_error(run_cli("eval", "--checkpoint", f"{run_id}:123456", *runs), "no checkpoint at step 123456")
    assert_user_error(run_cli("eval", "--checkpoint", f"{run_id}:last", *runs), "invalid checkpoint step")
    assert_user_error(run_cli("eval", "--checkpoint", tmp_path / "nope.pt", *runs), "missing checkpoint", "nope.pt")
    assert_user_error(run_cli("eval", *runs), "missing --checkpoint")
    assert_user_error(run_cli("eval", "--checkpoint", run_id, "--steps", "0"), "--steps 0")
    assert_user_error(run_cli("eval", "--checkpoint", run_id, *runs, "--steps", "100"), "steps=100")
    assert_user_error(run_cli("eval", "--checkpoint", run_id, *runs, "--error-rate", "2"), "--error-rate 2")
    assert_user_error(run_cli("eval", "--policy", "scripted", "--checkpoint", run_id, *runs), "--policy scripted")

    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(os.urandom(4096))
    assert_user_error(run_cli("eval", "--checkpoint", corrupt, *runs), "corrupt checkpoint", "corrupt.pt")

    video = tmp_path / "out.webm"
    assert_user_error(run_cli("eval", "--policy", "scripted", "--video", video, *runs), "--video", ".mp4")
    assert not video.exists()


def test_eval_refuses_a_checkpoint_whose_bytes_changed(cli_trained_copy: Trained) -> None:
    runs = ("--runs-dir", cli_trained_copy.runs_dir, "--steps", "200")
    file = cli_trained_copy.run_dir / "checkpoints" / "step-000000800.pt"
    data = bytearray(file.read_bytes())
    data[len(data) // 2] ^= 0xFF  # one byte, inside the tensors: torch would still load it
    file.write_bytes(bytes(data))
    line = assert_user_error(run_cli("eval", "--checkpoint", cli_trained_copy.run_id, *runs), "corrupt checkpoint")
    assert "step-000000800.pt" in line and "SHA-256" in line
    assert_user_error(run_cli("eval", "--checkpoint", f"{cli_trained_copy.run_id}:800", *runs), "corrupt checkpoint")
    intact = run_cli("eval", "--checkpoint", f"{cli_trained_copy.run_id}:400", *runs)  # the other one is fine
    assert intact.exit_code == 0, intact.output

    file.unlink()
    assert_user_error(run_cli("eval", "--checkpoint", cli_trained_copy.run_id, *runs), "missing checkpoint")


def test_runs_and_plot_errors(cli_trained_copy: Trained, tmp_path: Path) -> None:
    runs = ("--runs-dir", cli_trained_copy.runs_dir)
    assert_user_error(run_cli("runs", "show", "nope", *runs), "unknown run", "nope")
    assert_user_error(run_cli("runs", "rm", "nope", "--yes", *runs), "unknown run", "nope")
    assert_user_error(run_cli("plot", "nope", "--out", tmp_path / "figures", *runs), "unknown run", "nope")
    assert not (tmp_path / "figures").exists()
    assert_user_error(run_cli("runs", "list", "--status", "done", *runs), "--status")

    (cli_trained_copy.run_dir / "run.json").write_text("{not json")
    assert_user_error(run_cli("runs", "show", cli_trained_copy.run_id, *runs), "corrupt run record")
    assert_user_error(run_cli("plot", cli_trained_copy.run_id, "--out", tmp_path / "f", *runs), "corrupt run record")


def test_plot_of_a_run_without_a_log(cli_trained_copy: Trained, tmp_path: Path) -> None:
    """Evaluations are results: run.json keeps them, so a lost or garbled log costs a warning, not the figure."""
    for log in cli_trained_copy.run_dir.glob("log*.mcap"):
        log.unlink()
    result = run_cli("plot", cli_trained_copy.run_id, "--out", tmp_path / "f", "--runs-dir", cli_trained_copy.runs_dir)
    assert result.exit_code == 0 and "Warning:" in result.stderr and "no log file" in result.stderr
    assert (tmp_path / "f" / "mean.png").is_file()
    (cli_trained_copy.run_dir / "log.mcap").write_bytes(b"not an mcap file at all")
    result = run_cli("plot", cli_trained_copy.run_id, "--out", tmp_path / "g", "--runs-dir", cli_trained_copy.runs_dir)
    assert result.exit_code == 0 and "corrupt log" in result.stderr and "not an MCAP file" in result.stderr
    record = json.loads((cli_trained_copy.run_dir / "run.json").read_text())
    record["evaluations"] = []  # run.json holds none, and the log is garbled: nothing to take them from
    (cli_trained_copy.run_dir / "run.json").write_text(json.dumps(record))
    result = run_cli("plot", cli_trained_copy.run_id, "--out", tmp_path / "h", "--runs-dir", cli_trained_copy.runs_dir)
    assert_user_error(result, "nothing to plot")


def test_an_internal_error_keeps_its_traceback(monkeypatch: pytest.MonkeyPatch) -> None:
    """Only vmap's own error types are usage errors: a bug's ValueError is not dressed up as one."""
    from vmap_cli.cli.commands import evaluate as evaluate_module

    def broken(*args, **kwargs):
        raise ValueError("an internal bug")

    monkeypatch.setattr(evaluate_module, "evaluate", broken)
    result = run_cli("eval", "--policy", "scripted", "--steps", "200")
    assert result.exit_code == 1 and isinstance(result.exception, ValueError)
    assert "Error: an internal bug" not in result.output


def test_a_record_of_another_layout_is_refused_in_one_line(cli_trained_copy: Trained) -> None:
    """vmap 0.1's layout names the command that rewrites it (tests/cli/test_cli_migrate.py); others are refused."""
    path = cli_trained_copy.run_dir / "run.json"
    record = json.loads(path.read_text())
    runs = ("--runs-dir", cli_trained_copy.runs_dir)
    record["record_version"] = 1
    path.write_text(json.dumps(record))
    assert_user_error(run_cli("runs", "show", cli_trained_copy.run_id, *runs), "written by vmap 0.1", "runs migrate")
    record["record_version"] = 7
    path.write_text(json.dumps(record))
    assert_user_error(run_cli("runs", "show", cli_trained_copy.run_id, *runs), "layout version 7", "reads 2")
    del record["record_version"]
    path.write_text(json.dumps(record))
    assert_user_error(run_cli("runs", "show", cli_trained_copy.run_id, *runs), "corrupt run record", "missing fields")
    record["record_version"], record["config"] = 2, {}
    path.write_text(json.dumps(record))
    assert_user_error(run_cli("runs", "show", cli_trained_copy.run_id, *runs), "corrupt run record", "config")


def test_a_rebuild_leaves_out_what_is_not_a_readable_run_and_says_so(cli_trained_copy: Trained) -> None:
    """A copied folder or a damaged run.json failed the first command after a rebuild, and no later one."""
    runs = ("--runs-dir", cli_trained_copy.runs_dir)
    shutil.copytree(cli_trained_copy.run_dir, cli_trained_copy.runs_dir / f"{cli_trained_copy.run_id} (copy)")
    damaged = cli_trained_copy.runs_dir / "20260101-000000-two-agent-a3c-er0.01-s9"
    damaged.mkdir()
    (damaged / "run.json").write_text("{not json")
    for name in ("index.sqlite", "index.sqlite-wal", "index.sqlite-shm"):
        (cli_trained_copy.runs_dir / name).unlink(missing_ok=True)
    for _ in range(2):  # the rebuild, then a command on the rebuilt index
        listed = run_cli("runs", "list", "--json", *runs)
        assert listed.exit_code == 0 and "Traceback" not in listed.output
        assert [r["id"] for r in json.loads(listed.stdout)] == [cli_trained_copy.run_id]
    rebuilt = run_cli("runs", "reindex", *runs)
    assert rebuilt.exit_code == 0 and "index rebuilt: 1 runs" in rebuilt.stdout
    assert "(copy)', its name is not a run id" in rebuilt.stderr and "corrupt run record" in rebuilt.stderr


def test_a_lost_or_damaged_index_is_rebuilt_from_the_run_folders(cli_trained_copy: Trained) -> None:
    runs = ("--runs-dir", cli_trained_copy.runs_dir)
    index = cli_trained_copy.runs_dir / "index.sqlite"
    for name in ("index.sqlite", "index.sqlite-wal", "index.sqlite-shm"):
        (cli_trained_copy.runs_dir / name).unlink(missing_ok=True)
    listed = run_cli("runs", "list", "--json", *runs)
    assert listed.exit_code == 0 and "was missing: rebuilt it from the run folders (1 runs)" in listed.stderr
    assert [r["id"] for r in json.loads(listed.stdout)] == [cli_trained_copy.run_id]

    index.write_bytes(b"this is not a database" * 100)
    listed = run_cli("runs", "list", "--json", *runs)
    assert listed.exit_code == 0 and "was unreadable" in listed.stderr and "Traceback" not in listed.output
    assert [r["id"] for r in json.loads(listed.stdout)] == [cli_trained_copy.run_id]
    assert list(cli_trained_copy.runs_dir.glob("index.sqlite.corrupt-*"))  # kept aside, not deleted
    again = run_cli("runs", "list", "--json", *runs)
    assert again.exit_code == 0 and again.stderr == ""  # rebuilt once, then sound

    with sqlite3.connect(index) as conn:  # of another layout (vmap 0.1's: 0, with a sweeps table)
        conn.execute("PRAGMA user_version=0")
        conn.execute("CREATE TABLE sweeps (id TEXT PRIMARY KEY)")
    listed = run_cli("runs", "list", "--json", *runs)
    assert listed.exit_code == 0 and "had layout 0" in listed.stderr
    assert [r["id"] for r in json.loads(listed.stdout)] == [cli_trained_copy.run_id]


@pytest.mark.parametrize(
    ("args", "needles"),
    cases(
        (("--nope",), ("No such option '--nope'", "vmap --help")),
        (("trian",), ("No such command 'trian'", "Did you mean 'train'")),
        (("runs", "lst"), ("No such command 'lst'", "vmap runs --help")),
        (("train", "--num-envs", "1e8"), ("'--num-envs'", "'1e8' is not a valid integer", "vmap train --help")),
        (("sweep", "--er", "0.01", "--eval-beside", "on"), ("No such option '--eval-beside'",)),
    ),
)
def test_click_usage_errors_are_one_line_naming_the_help(tmp_path: Path, args: tuple[str, ...], needles) -> None:
    assert_user_error(run_cli(*args, "--runs-dir", tmp_path / "runs"), *needles)
    assert not (tmp_path / "runs").exists()


@pytest.mark.parametrize("source", ["/dev/zero", "fifo", "huge"])
def test_a_config_that_is_no_regular_small_file_is_refused_unread(tmp_path: Path, source: str) -> None:
    if source == "fifo":
        path = tmp_path / "config.toml"
        os.mkfifo(path)  # reading it would block for ever
    elif source == "huge":
        path = tmp_path / "config.toml"
        path.write_text("# " + "x" * (2 << 20) + "\n")
    else:
        path = Path(source)
    result = run_cli("train", "--config", path, "--runs-dir", tmp_path / "runs")
    assert result.exit_code == 2 and len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert "not a regular file" in result.stderr or "not a config file" in result.stderr
    assert not (tmp_path / "runs").exists()
