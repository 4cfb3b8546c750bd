"""`vmap sweep --exported DIR`: which exported runs count as a cell's result (vmap_cli/sweep/grid.py)."""

from __future__ import annotations

from pathlib import Path

import pytest

from vmap_cli.cli.display import print_cells
from vmap_cli.store.config import resolve
from vmap_cli.store.record import RunRow
from vmap_cli.store.results import RunResult
from vmap_cli.sweep.grid import Job, SweepCell, with_exported


def test_a_replay_is_not_a_cells_result_and_its_run_is() -> None:
    """A sampled replay has its run's config exactly, but holds only the last checkpoints: the cell is its run's."""
    config = resolve(cli_values={"run": {"preset": "two-agent", "algo": "vma3c"}})
    cell = SweepCell(Job("two-agent", "vma3c", 0.01, 1, (), config), None)
    replay = RunResult({"id": "run-s1.replay-sampled", "status": "finished", "replay_of": "run-s1"}, config)
    trained = RunResult({"id": "run-s1", "status": "finished", "replay_of": None}, config)
    assert [c.state for c in with_exported([cell], [replay])] == ["missing"]
    assert [c.exported for c in with_exported([cell], [replay, trained])] == ["run-s1"]


def test_the_status_of_an_exported_cell_names_the_exported_run_not_an_interrupted_one_here(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """A cell whose seed was exported counts as done; the interrupted run of it in this registry is not what counts."""
    config = resolve(cli_values={"run": {"preset": "two-agent", "algo": "vma3c"}})
    here = RunRow(
        "local-s1", "2026-12-22T10:55:33", "two-agent", "vma3c", 0.05, 1, "interrupted", 302_800, 98.6, None, "s", None,
        None, Path("runs/local-s1"),
    )  # fmt: skip
    cell = SweepCell(Job("two-agent", "vma3c", 0.05, 1, (), config), here, exported="exported-s1")
    print_cells([cell])
    row = next(line for line in capsys.readouterr().out.splitlines() if "two-agent" in line)
    assert "exported-s1" in row and "local-s1" not in row and "302,800" not in row
    assert cell.to_run() is None  # and nothing runs it again
