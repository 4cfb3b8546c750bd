"""A sweep's live table: each cell's state, steps, latest evaluation and node, and the sweep's ETA.

Read from the run folders every few seconds (never the index: a Ray or array worker writes
none), so it shows the same on every backend; for ``--storage ship`` a cell's numbers move
when its node ships a checkpoint.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Mapping, Sequence
from typing import Any

from vmap_cli.store.registry import Registry
from vmap_cli.sweep.grid import Job, cells_of

REFRESH_S = 3.0


class SweepProgress:
    """``with SweepProgress(...):`` draws the table on stderr while the sweep runs (when ``enabled``)."""

    def __init__(
        self,
        runs_dir: str,
        sweep_id: str,
        jobs: Sequence[Job],
        total_steps: int,
        enabled: bool,
        exported: Mapping[tuple[str, str, float, int], str] | None = None,
    ) -> None:
        """``exported``: the run id exported for a cell (by its key), done though no run folder holds it."""
        self.runs_dir, self.sweep_id, self.jobs = runs_dir, sweep_id, list(jobs)
        self.exported = dict(exported or {})
        self.total, self.enabled = total_steps, enabled
        self.start_time = time.monotonic()
        self.start_steps: int | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def rows(self) -> list[dict[str, Any]]:
        """Each cell as the table shows it."""
        registry = Registry(self.runs_dir, create=False, index=False)
        rows = []
        for cell in cells_of(self.jobs, registry.list(sweep=self.sweep_id)):
            cell = dataclasses.replace(cell, exported=self.exported.get(cell.job.key))
            record = registry.get(cell.run.id) if cell.run else None
            latest = record.evaluations[-1]["mean"] if record and record.evaluations else None
            rows.append(
                {
                    "cell": cell.job.label,
                    "state": cell.state,
                    "steps": record.steps if record else self.total if cell.state == "exported" else 0,
                    "latest": latest,
                    "node": record.hostname if record else None,
                }
            )
        return rows

    def eta(self, rows: list[dict[str, Any]]) -> float | None:
        """Seconds left at the speed since the table started (None until something moved)."""
        done = sum(min(r["steps"], self.total) for r in rows)
        if self.start_steps is None:
            self.start_steps = done
        rate = (done - self.start_steps) / max(time.monotonic() - self.start_time, 1e-9)
        left = self.total * len(rows) - done
        return left / rate if rate > 0 else None

    def table(self) -> Any:
        from rich.table import Table

        rows = self.rows()
        eta = self.eta(rows)
        finished = sum(r["state"] in ("finished", "exported") for r in rows)
        when = f"{eta / 60:.0f} min left" if eta is not None else "time left: measuring"
        table = Table(title=f"sweep {self.sweep_id}: {finished}/{len(rows)} finished, {when}")
        for column in ("cell", "state", "steps", "latest eval", "node"):
            table.add_column(column, justify="right" if column in ("steps", "latest eval") else "left")
        for r in rows:
            latest = f"{r['latest']:.1f}" if r["latest"] is not None else "-"
            table.add_row(r["cell"], r["state"], f"{r['steps']:,} / {self.total:,}", latest, r["node"] or "-")
        return table

    def _draw(self) -> None:
        from rich.console import Console
        from rich.live import Live

        with Live(self.table(), console=Console(stderr=True), auto_refresh=False) as live:
            while not self._stop.wait(REFRESH_S):
                live.update(self.table(), refresh=True)
            live.update(self.table(), refresh=True)

    def __enter__(self) -> SweepProgress:
        if self.enabled:
            self._thread = threading.Thread(target=self._draw, daemon=True)
            self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10)
