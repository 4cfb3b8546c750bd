"""What the commands show people: tables, JSON, and the training progress bar (rich)."""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import click

from envs.config import GameConfig
from vmap_cli.store.logformat import plain
from vmap_cli.store.record import RunRow

if TYPE_CHECKING:  # the progress bar's type only: a table of runs does not load torch
    from agents.evaluate import EvalResult


def echo_json(data: Any) -> None:
    """Strict JSON on stdout: non-finite numbers as null (a bare NaN is not JSON)."""
    click.echo(json.dumps(plain(data), indent=2, default=str, allow_nan=False))


def print_runs(rows: Sequence[RunRow]) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table()
    for column in ("id", "preset", "algo", "ER", "seed", "status", "steps", "best", "wall time"):
        table.add_column(column, justify="left" if column in ("id", "preset", "algo", "status") else "right")
    for r in rows:
        best = f"{r.best_mean:.1f}" if r.best_mean is not None else "-"
        wall = f"{r.wall_time / 60:.1f} min" if r.wall_time else "-"
        table.add_row(r.id, r.preset, r.algo, f"{r.error_rate:g}", str(r.seed), r.status, f"{r.steps:,}", best, wall)
    Console(width=160).print(table)


def print_cells(cells: Sequence[Any]) -> None:
    """A sweep's grid (:class:`vmap_cli.sweep.grid.SweepCell`): each cell's state and its run."""
    from rich.console import Console
    from rich.table import Table

    table = Table()
    for column in ("preset", "algo", "ER", "seed", "state", "run", "steps", "best"):
        table.add_column(column, justify="right" if column in ("ER", "seed", "steps", "best") else "left")
    for cell in cells:
        job = cell.job
        # an exported cell shows the run that counts, in its results folder, not an interrupted one here
        run = None if cell.state == "exported" else cell.run
        best = f"{run.best_mean:.1f}" if run is not None and run.best_mean is not None else "-"
        steps = f"{run.steps:,}" if run is not None else "-"
        shown = run.id if run else (cell.exported or "-")
        row = (job.preset, job.algo, f"{job.error_rate:g}", str(job.seed), cell.state, shown)
        table.add_row(*row, steps, best)
    Console(width=160).print(table)


def print_evaluation(summary: dict[str, Any], game: GameConfig) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"{summary['label']}, ER {game.error_rate:g}")
    for column in ("episodes", "mean total reward", "stderr", *game.agent_names):
        table.add_column(column, justify="right")
    table.add_row(
        str(summary["episodes"]),
        f"{summary['mean']:.1f}",
        f"{summary['stderr']:.1f}",
        *(f"{v:.1f}" for v in summary["agent_means"]),
    )
    Console().print(table)


class TrainingProgress:
    """A rich progress bar fed by the training hooks: steps, steps/s, latest evaluation, time left."""

    def __init__(self, total_steps: int, quiet: bool) -> None:
        self.total, self.quiet = total_steps, quiet
        self.last_draw = 0.0

    def __enter__(self) -> tuple[Any, Any]:
        if self.quiet:
            return None, None
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

        self.bar = Progress(
            TextColumn("[bold]train"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("{task.fields[sps]} steps/s"),
            TextColumn("eval {task.fields[eval]}"),
            TimeRemainingColumn(),
            transient=False,
        )
        self.bar.__enter__()
        self.task = self.bar.add_task("train", total=self.total, sps="-", eval="-")
        self.started, self.start_step = time.perf_counter(), None
        return self.on_update, self.on_eval

    def on_update(self, step: int, metrics: dict[str, Any]) -> None:
        now = time.perf_counter()
        if self.start_step is None:
            self.start_step, self.started = step, now
        if now - self.last_draw < 0.25:
            return
        self.last_draw = now
        sps = (step - self.start_step) / max(now - self.started, 1e-9)
        self.bar.update(self.task, completed=step, sps=f"{sps:,.0f}")

    def on_eval(self, step: int, result: EvalResult) -> None:
        self.bar.update(self.task, completed=step, eval=f"{result.mean:.1f}±{result.stderr:.1f}")
        self.start_step, self.started = None, time.perf_counter()  # evaluation time is not training speed

    def __exit__(self, *exc: Any) -> None:
        if not self.quiet:
            self.bar.__exit__(*exc)
