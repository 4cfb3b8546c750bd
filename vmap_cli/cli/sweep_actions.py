"""What ``vmap sweep`` does once its grid is known: drive the cells left here (or on Ray), or run one array task's cell.

The command (:mod:`vmap_cli.cli.commands.sweep`) reads the options and the sweep; these print
what happens while the sweep service (:mod:`vmap_cli.sweep.service`) runs it.
"""

from __future__ import annotations

import sys
from typing import Any

import click

from vmap_cli.cli.display import echo_json, print_runs
from vmap_cli.cli.sweep_display import print_outcomes
from vmap_cli.store.registry import Registry
from vmap_cli.sweep.grid import Job, SweepCell, SweepConfig
from vmap_cli.sweep.ray_backend import RayBackend
from vmap_cli.sweep.service import drive, jobs_left, run_cell_alone


def drive_cells(
    cfg: SweepConfig,
    registry: Registry,
    runs_dir: str,
    sweep_id: str,
    cells: list[SweepCell],
    train_values: dict[str, dict[str, Any]],
    as_json: bool,
    quiet: bool,
) -> None:
    """Run the cells left, a line a finished cell (or the live table on a terminal), then the sweep's runs."""
    todo = jobs_left(cells)
    if not quiet:
        click.echo(
            f"sweep {sweep_id}: {len(cells)} cells, {len(cells) - len(todo)} done or running, {len(todo)} to run, "
            f"{cfg.workers} at a time",
            err=as_json,
        )
    done = [0]

    def on_done(job: Job, code: int) -> None:
        done[0] += 1
        state = "ok" if code == 0 else f"exit {code}"
        if code != 0 or not quiet:
            click.echo(f"[{done[0]}/{len(todo)}] {job.label}: {state}", err=as_json or quiet)

    live = sys.stderr.isatty() and not as_json and not quiet  # a terminal: the live table; a log: a line a cell
    try:
        codes, backend = drive(cfg, registry, runs_dir, sweep_id, cells, train_values, on_done, live)
    except KeyboardInterrupt:
        again = f"vmap sweep --name {sweep_id} --runs-dir {runs_dir}"
        click.echo(f"sweep {sweep_id} interrupted: continue it with {again}", err=True)
        raise SystemExit(130) from None
    rows = registry.list(sweep=sweep_id)
    if isinstance(backend, RayBackend) and not as_json:
        print_outcomes(backend.outcomes)
    if as_json:
        echo_json([r.to_json() for r in rows])
    else:
        print_runs(rows)
        click.echo(f"plot it: vmap plot {sweep_id} --runs-dir {runs_dir}")
    if any(codes):
        raise SystemExit(1)


def run_one_cell(cells: list[SweepCell], index: int, runs_dir: str, sweep_id: str) -> None:
    """An array task: cell ``index`` alone (kept if finished, resumed if stopped), no SQLite index written."""
    cell = cells[index]
    job = cell.to_run()
    if job is None:
        click.echo(f"cell {index} ({cell.job.label}): {cell.state}, run {cell.run.id if cell.run else cell.exported}")
        return
    click.echo(f"cell {index} ({cell.job.label}): {'resuming ' + cell.run.id if cell.run else 'starting'}")
    try:
        code = run_cell_alone(job, runs_dir, sweep_id)
    except KeyboardInterrupt:  # Ctrl-C or a scheduler's SIGTERM: the run checkpointed
        raise SystemExit(130) from None
    if code:
        raise SystemExit(code)
