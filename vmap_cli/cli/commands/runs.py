"""``vmap runs``: what the registry holds: list, show, remove, reindex and migrate runs."""

from __future__ import annotations

from pathlib import Path

import click

from envs.config import PRESETS, check_error_rate
from vmap_cli.cli.commands.runs_upkeep import runs_migrate, runs_reindex, runs_rm, runs_save_model
from vmap_cli.cli.context import open_registry
from vmap_cli.cli.display import echo_json, print_runs
from vmap_cli.cli.options import json_option, runs_dir_option
from vmap_cli.store.config import ALGOS
from vmap_cli.store.evaluations import run_evaluations
from vmap_cli.store.record import STATUSES


def _error_rate(value: float | None) -> float | None:
    if value is not None:
        check_error_rate("--er", value)  # NaN and inf too, which a float range lets through
    return value


@click.group("runs")
def runs() -> None:
    """What the registry holds: list, show, remove, reindex and migrate runs, save a run's model.

    \b
    Examples:
      vmap runs list --status finished
      vmap runs show RUN --json
      vmap runs rm RUN OTHER_RUN --yes
      vmap runs reindex
      vmap runs migrate --dry-run
    """


@runs.command("list")
@click.option("--preset", type=click.Choice(tuple(PRESETS)), default=None, help="Only runs of this layout.")
@click.option("--algo", type=click.Choice(tuple(ALGOS)), default=None, help="Only runs of this algorithm.")
@click.option("--status", type=click.Choice(STATUSES), default=None, help="Only runs in this state.")
@click.option("--sweep", "sweep_id", default=None, help="Only the runs of this sweep.")
@click.option(
    "--er",
    "error_rate",
    type=float,
    default=None,
    callback=lambda ctx, param, value: _error_rate(value),
    help="Only runs at this error rate.",
)
@runs_dir_option
@json_option
def runs_list(
    preset: str | None,
    algo: str | None,
    status: str | None,
    sweep_id: str | None,
    error_rate: float | None,
    runs_dir: str,
    as_json: bool,
) -> None:
    """List runs (id, preset, algo, ER, seed, status, steps, best evaluation, wall time).

    \b
    Examples:
      vmap runs list
      vmap runs list --algo vma3c --status finished --json
    """
    if not Path(runs_dir).exists():  # nothing has run there: an empty list, and no folder made
        rows = []
    else:
        rows = open_registry(runs_dir).list(
            preset=preset, algo=algo, status=status, sweep=sweep_id, error_rate=error_rate
        )
    if as_json:
        echo_json([r.to_json() for r in rows])
    else:
        print_runs(rows)


@runs.command("show")
@click.argument("run_id")
@runs_dir_option
@json_option
def runs_show(run_id: str, runs_dir: str, as_json: bool) -> None:
    """One run: its record, config, checkpoints and evaluations (a damaged log is named).

    A checkpoint saved but never evaluated (the run was killed between the two) is named, with
    the command that evaluates it.

    \b
    Examples:
      vmap runs show RUN
      vmap runs show RUN --json
    """
    record = open_registry(runs_dir).get(run_id)
    data = record.to_json()
    data.update(record.index_row(), device=record.device, path=str(record.path))  # the columns, for scripts
    found = run_evaluations(record)
    if found.damage:
        click.echo(f"Warning: {found.damage}", err=True)
    data["evaluations"] = [{k: e[k] for k in ("step", "mean", "stderr")} for e in found.evaluations]
    data["ceiling"] = found.ceiling
    data["unevaluated_checkpoints"] = record.unevaluated_checkpoints()
    if as_json:
        echo_json(data)
        return
    click.echo(
        f"{record.id}  [{record.status}]  {record.preset} {record.algo} ER {record.error_rate:g} "
        f"seed {record.seed}, {record.steps:,} steps, device {record.device}"
    )
    click.echo(
        f"folder {record.path}   code {record.code.get('commit') or '-'}"
        f"{' (dirty)' if record.code.get('dirty') else ''}"
    )
    if data["ceiling"] is not None:
        click.echo(f"scripted ceiling {data['ceiling']:.1f}")
    for e in data["evaluations"]:
        click.echo(f"  step {e['step']:>10,}  mean {e['mean']:7.1f} ± {e['stderr']:.1f}")
    if data["unevaluated_checkpoints"]:
        steps = ", ".join(f"{s:,}" for s in data["unevaluated_checkpoints"])
        click.echo(f"checkpoints without an evaluation: {steps} (vmap train --resume {record.id} evaluates them)")


for command in (runs_rm, runs_reindex, runs_migrate, runs_save_model):
    runs.add_command(command)
