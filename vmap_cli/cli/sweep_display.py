"""How ``vmap sweep`` shows a sweep: its cells and their states, each cell's command, the Ray outcomes."""

from __future__ import annotations

import shlex
from typing import Any

import click

from vmap_cli.cli.display import echo_json, print_cells
from vmap_cli.sweep.grid import CELL_STATES, Job, SweepCell


def print_outcomes(outcomes: dict[str, dict[str, Any]]) -> None:
    """The Ray sweep's cells: where each ran, after how many attempts, and why one failed."""
    for label, o in outcomes.items():
        state = "finished" if o["code"] == 0 else f"failed (exit {o['code']}): {o.get('error') or '-'}"
        tries = o.get("attempt", 1)
        again = f", {tries - 1} retr{'y' if tries == 2 else 'ies'} after a lost worker" if tries > 1 else ""
        resumed = ", resumed from its checkpoint" if o.get("resumed") else ""
        click.echo(f"{label}: {state} on {o.get('node', '?')}{again}{resumed}")


def cell_command(job: Job, runs_dir: str, sweep_id: str) -> str:
    return shlex.join(["vmap", "train", *job.args, "--runs-dir", runs_dir, "--sweep", sweep_id])


def print_commands(cells: list[SweepCell], runs_dir: str, sweep_id: str, as_json: bool) -> None:
    """Each cell's index, state and the `vmap train` command that completes it (resumes a stopped one)."""
    rows = []
    for i, cell in enumerate(cells):
        job = cell.to_run() or cell.job
        rows.append(
            {"index": i, **cell_json(cell.job), "state": cell.state, "command": cell_command(job, runs_dir, sweep_id)}
        )
    if as_json:
        echo_json(rows)
        return
    for row in rows:
        click.echo(f"{row['index']}\t{row['state']}\t{row['command']}")


def show_cells(sweep_id: str, cells: list[SweepCell], as_json: bool) -> None:
    """The grid with each cell's state, run, steps and best evaluation."""
    if as_json:
        echo_json(
            [
                {
                    **cell_json(cell.job),
                    "state": cell.state,
                    "run": cell.run.to_json() if cell.run else None,
                    "exported": cell.exported,
                }
                for cell in cells
            ]
        )
        return
    counts = {state: sum(cell.state == state for cell in cells) for state in CELL_STATES}
    print_cells(cells)
    click.echo(f"sweep {sweep_id}: " + ", ".join(f"{n} {state}" for state, n in counts.items() if n))


def cell_json(job: Job) -> dict[str, Any]:
    return {"preset": job.preset, "algo": job.algo, "error_rate": job.error_rate, "seed": job.seed}
