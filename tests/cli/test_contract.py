"""The exit-code contract of every command: 0, 1 (the machine), 2 (the input), 130 (Ctrl-C), and JSON on
stdout for a failed ``--json`` command."""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path

import pytest
from conftest import TINY, assert_machine_error, assert_user_error, run_cli

COMMITTED = Path(__file__).resolve().parents[2] / "results" / "er-curriculum-3"


def interrupted(*args, **kwargs):
    raise KeyboardInterrupt


@pytest.mark.parametrize(
    ("target", "args"),
    [
        ("vmap_cli.cli.commands.report.load_sources", ("report", str(COMMITTED), "--out", "{tmp}/report")),
        ("vmap_cli.cli.commands.evaluate.evaluate", ("eval", "--policy", "scripted", "--steps", "200")),
    ],
    ids=["report", "eval"],
)
def test_ctrl_c_exits_130_without_click_aborted(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, target: str, args: tuple
) -> None:
    monkeypatch.setattr(target, interrupted)
    result = run_cli(*(a.format(tmp=tmp_path) for a in args), "--runs-dir", tmp_path / "runs")
    assert result.exit_code == 130, result.output + result.stderr
    assert "Aborted!" not in result.stderr


def test_sigterm_is_an_interruption_for_every_command(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """A scheduler's SIGTERM during any command ends it as Ctrl-C does (130), and the handler is put back after."""

    def terminated(*args, **kwargs):
        os.kill(os.getpid(), signal.SIGTERM)
        raise AssertionError("SIGTERM did not interrupt the command")

    before = signal.getsignal(signal.SIGTERM)
    monkeypatch.setattr("vmap_cli.cli.commands.report.load_sources", terminated)
    result = run_cli("report", str(COMMITTED), "--out", tmp_path / "report", "--runs-dir", tmp_path / "runs")
    assert result.exit_code == 130, result.output + result.stderr
    assert signal.getsignal(signal.SIGTERM) == before


@pytest.mark.parametrize(
    "args",
    [
        ("runs", "show", "no-such-run", "--json"),
        ("runs", "list", "--json", "--no-such-option"),
        ("report", "no-such-folder", "--out", "x", "--json"),
    ],
)
def test_a_failed_json_command_prints_json_with_its_exit_code(tmp_path: Path, args: tuple) -> None:
    (tmp_path / "runs").mkdir()
    result = run_cli(*args, "--runs-dir", tmp_path / "runs")
    assert result.exit_code == 2
    found = json.loads(result.stdout)
    assert found["exit_code"] == 2 and found["error"]


@pytest.mark.slow
def test_sweep_quiet_prints_the_table_alone(tmp_path: Path) -> None:
    result = run_cli("sweep", "--seeds", "1", "--er", "0.01", "--algo", "a3c", *TINY, "--quiet", "--runs-dir", tmp_path)
    assert result.exit_code == 0, result.output + result.stderr
    assert "to run" not in result.output and "[1/1]" not in result.output + result.stderr
    assert "a3c" in result.output


def test_a_second_driver_of_a_sweep_is_refused_in_one_line(tmp_path: Path) -> None:
    from vmap_cli.store.registry import Registry

    runs = ("--runs-dir", tmp_path / "runs")
    listed = run_cli("sweep", "--name", "twice", "--er", "0.01", "--seeds", "1", *TINY, "--list", *runs)
    assert listed.exit_code == 0, listed.output + listed.stderr
    with Registry(tmp_path / "runs").claim_sweep("twice"):  # the first driver, still running
        second = run_cli("sweep", "--name", "twice", *runs)
    assert second.exit_code == 2 and "is being run by another vmap sweep" in second.stderr
    assert len(second.stderr.strip().splitlines()) == 1
    assert Registry(tmp_path / "runs").list(sweep="twice") == []  # it trained nothing


@pytest.mark.parametrize("source", ["results/no-such-experiment", "empty"])
def test_report_of_a_folder_that_is_no_results_folder_says_so(tmp_path: Path, source: str) -> None:
    (tmp_path / "empty").mkdir()
    result = run_cli("report", tmp_path / source, "--out", tmp_path / "report", "--runs-dir", tmp_path / "runs")
    assert result.exit_code == 2 and "not a results folder" in result.stderr, result.stderr
    assert "no registry" not in result.stderr and not (tmp_path / "report").exists()


@pytest.mark.parametrize(
    ("make", "words"),
    [
        (lambda tmp: Path("/dev/null"), "not a regular file"),
        (lambda tmp: tmp, "a folder, not a checkpoint file"),
        (
            lambda tmp: (
                (tmp / "a.pt").symlink_to(tmp / "b.pt") or (tmp / "b.pt").symlink_to(tmp / "a.pt") or tmp / "a.pt"
            ),
            "Too many levels of symbolic links",
        ),
        (lambda tmp: os.mkfifo(tmp / "fifo.pt") or tmp / "fifo.pt", "not a regular file"),
    ],
    ids=["dev-null", "folder", "symlink-loop", "fifo"],
)
def test_a_checkpoint_that_is_no_file_is_named_for_what_it_is(tmp_path: Path, make, words: str) -> None:
    result = run_cli("eval", "--checkpoint", make(tmp_path), "--runs-dir", tmp_path / "runs")
    assert result.exit_code == 2 and words in result.stderr, result.stderr
    assert "no such file" not in result.stderr and "invalid run id" not in result.stderr


@pytest.mark.parametrize("command", [("runs", "list"), ("train", *TINY)], ids=["runs-list", "train"])
def test_a_runs_dir_one_may_not_write_is_the_machines_refusal(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, command: tuple
) -> None:
    """Exit 1, as the README's contract has it for a folder one may not write (it was exit 2, as bad input).
    Root may write anywhere, so the file system's refusal is faked."""
    runs_dir = tmp_path / "runs"
    runs_dir.mkdir()
    real_access = os.access
    monkeypatch.setattr(os, "access", lambda path, mode, **kw: Path(path) != runs_dir and real_access(path, mode, **kw))
    result = run_cli(*command, "--runs-dir", runs_dir)
    assert_machine_error(result, "may not write in --runs-dir", str(runs_dir))
    assert list(runs_dir.iterdir()) == []


def test_a_video_folder_one_may_not_write_is_the_machines_refusal(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    folder = tmp_path / "videos"
    folder.mkdir()
    real_access = os.access
    monkeypatch.setattr(os, "access", lambda path, mode, **kw: Path(path) != folder and real_access(path, mode, **kw))
    result = run_cli("eval", "--policy", "scripted", "--steps", "200", "--video", folder / "episode.mp4")
    assert_machine_error(result, "may not write in --video", str(folder))
    assert list(folder.iterdir()) == []


@pytest.mark.parametrize("length", [237, 250, 300])
def test_a_sweep_name_too_long_for_a_file_is_refused_naming_it(tmp_path: Path, length: int) -> None:
    """It failed naming a temporary file (File name too long: sweeps/.NAME.json.XXXXXXXX.tmp), exit 1."""
    from vmap_cli.store.sweep_files import SWEEP_NAME_MAX

    name = "n" * length
    result = run_cli("sweep", "--name", name, "--er", "0.01", *TINY, "--list", "--runs-dir", tmp_path / "runs")
    line = assert_user_error(result, f"invalid --name {name!r}", f"at most {SWEEP_NAME_MAX}")
    assert ".tmp" not in line and not (tmp_path / "runs").exists()


def test_the_longest_sweep_name_is_taken(tmp_path: Path) -> None:
    from vmap_cli.store.sweep_files import SWEEP_NAME_MAX

    name = "n" * SWEEP_NAME_MAX
    result = run_cli("sweep", "--name", name, "--er", "0.01", *TINY, "--list", "--runs-dir", tmp_path / "runs")
    assert result.exit_code == 0, result.output + result.stderr
    assert (tmp_path / "runs" / "sweeps" / f"{name}.json").is_file()


@pytest.mark.parametrize("size", [2 << 30, 4096, 0], ids=["2-GiB", "4-KiB", "empty"])
def test_a_file_of_zeros_as_a_checkpoint_is_not_a_vmap_checkpoint(tmp_path: Path, size: int) -> None:
    """It was said to hold pickled code (torch unpickles any file that is no zip archive). Sparse: no 2 GiB written."""
    zeros = tmp_path / "zeros.pt"
    with open(zeros, "wb") as stream:
        stream.truncate(size)
    result = run_cli("eval", "--checkpoint", zeros, "--runs-dir", tmp_path / "runs")
    line = assert_user_error(result, f"corrupt checkpoint {zeros}: not a vmap checkpoint")
    assert "pickled" not in line


@pytest.mark.parametrize(
    ("make", "words"),
    [
        (lambda tmp: (tmp / "loop").symlink_to("loop") or tmp / "loop", "a symbolic link to nothing"),
        (lambda tmp: (tmp / "file").touch() or tmp / "file" / "out", "is a file, not a folder"),
        (lambda tmp: os.mkfifo(tmp / "fifo") or tmp / "fifo", "it is a FIFO, not a folder"),
        (lambda tmp: tmp / ("o" * 300), "longer than a file name may be (255 bytes)"),
    ],
    ids=["link-loop", "under-a-file", "fifo", "name-too-long"],
)
@pytest.mark.parametrize("command", ["export", "report"])
def test_an_out_folder_that_cannot_be_is_bad_input_naming_it(tmp_path: Path, make, words: str, command: str) -> None:
    """Exit 2 naming --out; a link loop said "File exists", a path under a file "Not a directory", exit 1."""
    out = make(tmp_path)
    before = sorted(tmp_path.iterdir())
    source = ("no-such-run",) if command == "export" else (str(COMMITTED),)
    result = run_cli(command, *source, "--out", out, "--runs-dir", tmp_path / "runs")
    assert_user_error(result, f"invalid --out {str(out)!r}", words)
    assert sorted(tmp_path.iterdir()) == before


A_STOP_AS_THE_COMMAND_EXITS = """
import atexit, os, signal, sys, time, types
command = types.ModuleType("vmap_cli.cli.main")
def cli(prog_name):
    def stop_now():  # what a sweep stopping its runs sends a run that is just exiting
        os.kill(os.getpid(), signal.{signal})
        time.sleep(0.2)
    atexit.register(stop_now)
    sys.exit({code})
command.cli = cli
sys.modules["vmap_cli.cli.main"] = command
from vmap_cli.cli.entry import main
main()
"""


@pytest.mark.parametrize(("signum", "code"), [("SIGINT", 0), ("SIGTERM", 0), ("SIGINT", 2)])
def test_a_stop_that_arrives_while_a_command_exits_keeps_its_exit_status(signum: str, code: int) -> None:
    import subprocess
    import sys

    script = A_STOP_AS_THE_COMMAND_EXITS.format(signal=signum, code=code)
    ended = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert (ended.returncode, ended.stderr) == (code, "")
