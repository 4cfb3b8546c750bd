"""``vmap runs``: what the registry holds: list, show, remove and reindex runs."""

from __future__ import annotations

import click

from envs.config import PRESETS
from vmap_cli.commands.context import open_registry
from vmap_cli.config import ALGOS
from vmap_cli.display import echo_json, print_runs
from vmap_cli.logread import read_log
from vmap_cli.options import json_option, runs_dir_option
from vmap_cli.record import STATUSES


@click.group("runs")
def runs() -> None:
    """What the registry holds: list, show, remove and reindex runs.

    \b
    Examples:
      vmap runs list --status finished
      vmap runs show RUN --json
      vmap runs rm RUN OTHER_RUN --yes
      vmap runs reindex
    """


@runs.command("list")
@click.option("--preset", type=click.Choice(tuple(PRESETS)), default=None, help="Only runs of this layout.")
@click.option("--algo", type=click.Choice(tuple(ALGOS)), default=None, help="Only runs of this algorithm.")
@click.option("--status", type=click.Choice(STATUSES), default=None, help="Only runs in this state.")
@click.option("--sweep", "sweep_id", default=None, help="Only the runs of this sweep.")
@click.option("--er", "error_rate", type=click.FloatRange(0, 1), default=None, help="Only runs at this error rate.")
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
    registry = open_registry(runs_dir)
    rows = registry.list(preset=preset, algo=algo, status=status, sweep=sweep_id, error_rate=error_rate)
    if as_json:
        echo_json([r.to_json() for r in rows])
    else:
        print_runs(rows)


@runs.command("show")
@click.argument("run_id")
@runs_dir_option
@json_option
def runs_show(run_id: str, runs_dir: str, as_json: bool) -> None:
    """One run: its record, config, checkpoints and evaluations (from its log).

    \b
    Examples:
      vmap runs show RUN
      vmap runs show RUN --json
    """
    record = open_registry(runs_dir).get(run_id)
    data = record.to_json()
    data.update(record.index_row(), device=record.device, path=str(record.path))  # the columns, for scripts
    log = read_log(record.path) if any(record.path.glob("log*.mcap")) else None
    data["evaluations"] = [
        {"step": int(m["step"]), "mean": m["mean"], "stderr": m["stderr"]}
        for m in (log.metrics.get("/eval", []) if log else [])
    ]
    ceiling = log.metrics.get("/ceiling", []) if log else []
    data["ceiling"] = ceiling[0]["mean"] if ceiling else None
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


@runs.command("rm")
@click.argument("run_ids", nargs=-1, required=True)
@runs_dir_option
@click.option("--yes", "-y", is_flag=True, help="Do not ask for confirmation.")
def runs_rm(run_ids: tuple[str, ...], runs_dir: str, yes: bool) -> None:
    """Remove runs: their folders (checkpoints, logs) and index rows. A running run is refused.

    \b
    Examples:
      vmap runs rm RUN
      vmap runs rm RUN OTHER_RUN --yes
    """
    registry = open_registry(runs_dir)
    records = [registry.get(r) for r in run_ids]  # every id checked before anything is removed
    if not yes and not click.confirm(f"remove {len(records)} run(s) and their checkpoints?", default=False):
        raise SystemExit(1)
    for record in records:
        registry.remove(record.id)  # refuses a run that started running meanwhile, under the registry's lock
        click.echo(f"removed {record.id}")


@runs.command("reindex")
@runs_dir_option
def runs_reindex(runs_dir: str) -> None:
    """Rebuild the index from the run folders (the truth); the index is only a cache of them.

    \b
    Examples:
      vmap runs reindex --runs-dir runs
    """
    count = open_registry(runs_dir).reindex()
    click.echo(f"index rebuilt: {count} runs")
