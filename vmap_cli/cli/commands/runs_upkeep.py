"""``vmap runs rm | reindex | migrate | save-model``: the registry's upkeep, beside what ``vmap runs`` shows.

Subcommands of the ``runs`` group (:mod:`vmap_cli.cli.commands.runs` adds them), in a module of
their own so that each file keeps to one side: reading the registry there, changing it here.
"""

from __future__ import annotations

from pathlib import Path

import click

from agents.checkpoint_format import MIGRATE
from envs.validation import fail
from vmap_cli.cli.context import find_checkpoint, open_registry
from vmap_cli.cli.options import runs_dir_option
from vmap_cli.store.record import CorruptRecord


@click.command("rm")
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


@click.command("reindex")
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
    for notice in registry.left_out_notices():
        click.echo(f"Notice: {notice}", err=True)


@click.command("migrate")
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


@click.command("save-model")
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
