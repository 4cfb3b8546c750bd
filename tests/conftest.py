"""Fixtures of the CLI tests (tests/cli/): the click runner, real ``vmap`` processes, a trained run.

Every budget is tiny (a run is a few seconds) and every command gets ``--runs-dir`` under a
temporary folder. Torch uses one thread (``VMAP_THREADS=1``), in-process and in subprocesses.
Nothing here is autouse: the other test files do not see these fixtures unless they ask.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest
import torch
from click.testing import CliRunner, Result

from vmap_cli.cli.main import cli
from vmap_cli.experiment import training as train_module

VMAP_BIN = Path(sys.executable).with_name("vmap")
THREADS_ENV = {"VMAP_THREADS": "1", "OMP_NUM_THREADS": "1"}
TINY = ("--steps", "800", "--checkpoints", "2", "--eval-steps", "200", "--num-envs", "4")
"""The shared run's budget: 40 updates of 4 games, 2 checkpoints, one 200-step episode per evaluation."""


def run_cli(*args: str) -> Result:
    """``vmap ARGS`` in this process, through click's runner (stdout and stderr kept apart).

    A run sets torch's thread count for its process (``--threads``, or a config's); here that
    process is pytest's, so the caller's count is given back: a later test's trainer would
    otherwise resolve pipeline auto from it."""
    threads = torch.get_num_threads()
    try:
        return CliRunner().invoke(cli, [str(a) for a in args], env=THREADS_ENV, prog_name="vmap")
    finally:
        torch.set_num_threads(threads)


def subprocess_env() -> dict[str, str]:
    return {**os.environ, **THREADS_ENV}


def vmap_process(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    """``.venv/bin/vmap ARGS`` as a real process."""
    return subprocess.run(
        [str(VMAP_BIN), *map(str, args)], env=subprocess_env(), capture_output=True, text=True, timeout=timeout
    )


def spawn_vmap(*args: str, log: Path) -> subprocess.Popen[bytes]:
    """Start ``.venv/bin/vmap ARGS`` in the background, its stdout and stderr into ``log``."""
    with open(log, "wb") as stream:  # the child keeps its own copy of the descriptor
        return subprocess.Popen([str(VMAP_BIN), *map(str, args)], env=subprocess_env(), stdout=stream, stderr=stream)


def run_dirs(runs_dir: Path) -> list[Path]:
    """The run folders of a registry (no index files, no hidden temporary folders, no sweeps/)."""
    if not runs_dir.exists():
        return []
    return sorted(p for p in runs_dir.iterdir() if p.is_dir() and not p.name.startswith(".") and p.name != "sweeps")


def read_record(run_dir: Path) -> dict:
    return json.loads((run_dir / "run.json").read_text())


def wait_for(predicate: Callable[[], bool], timeout: float, what: str, proc: subprocess.Popen | None = None) -> None:
    """Poll ``predicate`` every 10 ms; fail if it stays false for ``timeout`` s (or ``proc`` exits first)."""
    deadline = time.monotonic() + timeout
    while not predicate():
        if proc is not None and proc.poll() is not None:
            pytest.fail(f"the process exited ({proc.returncode}) before {what}")
        if time.monotonic() > deadline:
            pytest.fail(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.01)


@dataclass(frozen=True)
class Trained:
    """A finished tiny run: ``runs_dir`` is its registry, ``run_id`` the run. Read-only: copy it to change it."""

    runs_dir: Path
    run_id: str
    output: str

    @property
    def run_dir(self) -> Path:
        return self.runs_dir / self.run_id


@pytest.fixture(scope="session")
def cli_trained(tmp_path_factory: pytest.TempPathFactory) -> Trained:
    """One ``vmap train`` (pixels, the default) with the progress display on, shared by the CLI tests."""
    runs_dir = tmp_path_factory.mktemp("shared") / "runs"
    result = run_cli("train", *TINY, "--runs-dir", runs_dir)
    assert result.exit_code == 0, result.output
    (run_dir,) = run_dirs(runs_dir)
    return Trained(runs_dir, run_dir.name, result.output)


@pytest.fixture
def cli_trained_copy(cli_trained: Trained, tmp_path: Path) -> Trained:
    """A private copy of the shared run's registry, to damage or change."""
    runs_dir = tmp_path / "runs"
    shutil.copytree(cli_trained.runs_dir, runs_dir)
    return Trained(runs_dir, cli_trained.run_id, cli_trained.output)


def assert_user_error(result, *needles: str) -> str:
    """Exit 2, no traceback, exactly one ``Error: ...`` line, which holds every needle; returns that line."""
    return assert_one_error_line(result, 2, *needles)


def assert_machine_error(result, *needles: str) -> str:
    """As :func:`assert_user_error`, with exit 1: what the machine refused (a full disk, a folder one may not write)."""
    return assert_one_error_line(result, 1, *needles)


def assert_one_error_line(result, code: int, *needles: str) -> str:
    """Exit ``code``, no traceback, exactly one ``Error: ...`` line, which holds every needle; returns that line."""
    assert result.exit_code == code, f"exit {result.exit_code}: {result.output}"
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    assert "Traceback" not in result.output
    errors = [line for line in result.output.splitlines() if line.startswith("Error")]
    assert len(errors) == 1, result.output
    others = [line for line in result.stderr.splitlines() if line.strip() and line != errors[0]]
    assert all(line.startswith("Warning: ") for line in others), f"more than the error line: {result.stderr!r}"
    for needle in needles:
        assert needle in errors[0], f"{needle!r} not in {errors[0]!r}"
    return errors[0]


def assert_nothing_registered(runs_dir: Path) -> None:
    assert run_dirs(runs_dir) == []
    if runs_dir.exists():
        assert not [p for p in runs_dir.iterdir() if p.name.startswith(".new-")]
    listed = run_cli("runs", "list", "--json", "--runs-dir", runs_dir)
    assert listed.exit_code == 0 and json.loads(listed.stdout) == []


def after_every_update(monkeypatch: pytest.MonkeyPatch, hook: Callable[[int], None]) -> None:
    """Call ``hook(step)`` after every update of a ``vmap train`` run in this process (after its own display)."""
    real = train_module.run_training

    def run_training(*args, progress=None, **kwargs):
        def on_update(step: int, metrics: dict) -> None:
            if progress is not None:
                progress(step, metrics)
            hook(step)

        return real(*args, progress=on_update, **kwargs)

    monkeypatch.setattr(train_module, "run_training", run_training)


@pytest.fixture
def one_thread():
    """One torch thread, as every training run of a sweep has: two threads beside other work spin-wait."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)
