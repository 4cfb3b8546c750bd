"""``vmap runs``: what the registry holds: list, show, remove, reindex and migrate runs."""

from __future__ import annotations

from pathlib import Path

import click

from agents.checkpoint import MIGRATE
from envs.config import PRESETS, check_error_rate
from envs.validation import fail
from vmap_cli.cli.context import find_checkpoint, open_registry
from vmap_cli.cli.display import echo_json, print_runs
from vmap_cli.cli.options import json_option, runs_dir_option
from vmap_cli.store.config import ALGOS
from vmap_cli.store.evaluations import run_evaluations
from vmap_cli.store.record import STATUSES, CorruptRecord


def _error_rate(value: float | None) -> float | None:
    if value is not None:
        check_error_rate("--er", value)  # NaN and inf too, which a float range lets through
    return value


@click.group("runs")
def runs() -> None:
    """What the registry holds: list, show, remove, reindex and migrate runs.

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
    for run_id in run_ids:  # every id checked before anything is removed
        try:
            registry.get(run_id)
        except CorruptRecord as exc:
            click.echo(f"Warning: {exc} (removing it all the same)", err=True)
    if not yes and not click.confirm(f"remove {len(run_ids)} run(s) and their checkpoints?", default=False):
        raise SystemExit(1)
    for run_id in run_ids:
        registry.remove(run_id)  # refuses a run that started running meanwhile, under the registry's lock
        click.echo(f"removed {run_id}")


@runs.command("reindex")
@runs_dir_option
def runs_reindex(runs_dir: str) -> None:
    """Rebuild the index from the run folders (the truth); the index is only a cache of them.

    \b
    Examples:
      vmap runs reindex --runs-dir runs
    """
    registry = open_registry(runs_dir)
    count = registry.reindex()
    left_out = f"; {len(registry.outdated)} run folder(s) {MIGRATE}" if registry.outdated else ""
    click.echo(f"index rebuilt: {count} runs{left_out}")


@runs.command("migrate")
@runs_dir_option
@click.option("--dry-run", is_flag=True, help="Say what would change, and write nothing.")
def runs_migrate(runs_dir: str, dry_run: bool) -> None:
    """Rewrite the run folders of vmap 0.1 in today's formats, once: this vmap reads them no other way.

    run.json in layout 2 with the settings 0.1 ran with, its evaluations and ceiling copied from
    the log, checkpoints sealed with their SHA-256, config.toml complete, the index rebuilt. Each
    run is named with what changed; a second run finds nothing to do. A folder that cannot be
    migrated (a damaged or missing checkpoint, a run still running) is refused in one line, and
    nothing is written.

    \b
    Examples:
      vmap runs migrate --dry-run
      vmap runs migrate --runs-dir runs
    """
    from vmap_cli.store.migrate import migrate_registry

    for line in migrate_registry(Path(runs_dir), dry_run=dry_run).lines():
        click.echo(line)


@runs.command("save-model")
@click.argument("spec", metavar="RUN[:STEP]")
@click.option("--out", type=click.Path(dir_okay=False), required=True, help="The model file to write (.pt).")
@runs_dir_option
def runs_save_model(spec: str, out: str, runs_dir: str) -> None:
    """Write a run's checkpoint as weights alone (a few MB: no optimizer, no games) and its config beside it.

    `vmap eval --checkpoint FILE` plays it anywhere; FILE.toml (the run's config) retrains it.

    \b
    Examples:
      vmap runs save-model RUN --out models/two-agent-vma3c.pt
      vmap runs save-model RUN:500000 --out models/halfway.pt
    """
    from agents.checkpoint import load_checkpoint, model_only, save_checkpoint

    path = Path(out)
    if path.suffix != ".pt":
        fail("--out", out, "a model file ends in .pt")
    if spec.endswith(".pt") or Path(spec).is_file():
        fail("save-model", spec, "give a run of the registry, RUN or RUN:STEP (its config goes beside the model)")
    source, run_id = find_checkpoint(spec, runs_dir)
    save_checkpoint(path, model_only(load_checkpoint(source)))
    config_toml = path.with_suffix(".toml")
    config_toml.write_text(open_registry(runs_dir).get(run_id.partition(":")[0]).config.to_toml())
    click.echo(f"{path} ({path.stat().st_size / 1e6:.1f} MB) and {config_toml}, from {source}")
