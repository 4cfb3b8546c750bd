"""`vmap sweep --exported DIR`: which exported runs count as a cell's result (vmap_cli/sweep/grid.py)."""

from __future__ import annotations

from vmap_cli.store.config import resolve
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
