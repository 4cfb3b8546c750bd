"""The commands that never load a network start without torch or scipy: ``vmap runs list`` answers in well
under a second, not after the seconds those imports take."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from conftest import run_cli

pytestmark = pytest.mark.slow  # starts interpreters

PROBE = """
import sys
from click.testing import CliRunner
from vmap_cli.cli.main import cli
result = CliRunner().invoke(cli, sys.argv[1:])
print(result.exit_code, ",".join(m for m in ("torch", "scipy", "matplotlib") if m in sys.modules) or "-")
"""


def exit_code_and_heavy_imports(*args: str) -> tuple[int, str]:
    """``vmap ARGS`` in a fresh interpreter: its exit status and which heavy libraries it imported."""
    done = subprocess.run([sys.executable, "-c", PROBE, *args], capture_output=True, text=True, check=True)
    code, loaded = done.stdout.split()[-2:]
    return int(code), loaded


@pytest.mark.parametrize(
    ("args", "code"),
    [
        (("--version",), 0),
        (("runs", "list", "--runs-dir", "{tmp}"), 0),
        (("runs", "list", "--json", "--runs-dir", "{tmp}"), 0),
        (("sweep", "--name", "none-such", "--status", "--runs-dir", "{tmp}"), 2),
        (("sweep", "--name", "listed", "--status", "--runs-dir", "{tmp}"), 0),
        (("export", "--help"), 0),
        (("report", "--help"), 0),
    ],
    ids=["version", "runs-list", "runs-list-json", "no-such-sweep", "sweep-status", "export-help", "report-help"],
)
def test_a_command_without_a_network_loads_neither_torch_nor_scipy(tmp_path: Path, args: tuple, code: int) -> None:
    runs_dir = tmp_path / "runs"
    listed = run_cli("sweep", "--name", "listed", "--er", "0.01,0.05", "--list", "--runs-dir", runs_dir)
    assert listed.exit_code == 0, listed.output + listed.stderr  # a sweep of two cells, none run
    given = [a.format(tmp=runs_dir) for a in args]
    assert exit_code_and_heavy_imports(*given) == (code, "-")


def test_a_command_that_trains_does_load_torch(tmp_path: Path) -> None:
    """The probe sees the imports it looks for: ``vmap train --help`` names the network's options."""
    code, loaded = exit_code_and_heavy_imports("train", "--help")
    assert code == 0 and "torch" in loaded.split(",")
