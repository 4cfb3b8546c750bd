"""``vmap export``: runs and sweeps as a small results folder (CSV + configs) to commit."""

from __future__ import annotations

from pathlib import Path

import click

from envs.validation import fail
from vmap_cli.cli.context import open_registry
from vmap_cli.cli.options import runs_dir_option


@click.command("export")
@click.argument("ids", nargs=-1, required=True)
@click.option("--out", type=click.Path(file_okay=False), required=True, help="The results folder to write or add to.")
@click.option(
    "--force",
    is_flag=True,
    help="Write into a folder that holds other things too (they are left as they are).",
)
@click.option("--finished-only", is_flag=True, help="Leave out runs not finished yet (a sweep still running).")
@runs_dir_option
def export(ids: tuple[str, ...], out: str, force: bool, finished_only: bool, runs_dir: str) -> None:
    """Write runs and sweeps as a results folder: runs.csv, evaluations.csv, configs/RUN.toml.

    A few hundred KB for a sweep, small enough to commit: `vmap report` reads it with no
    runs/ at all, and `vmap train --config DIR/configs/RUN.toml` retrains a run (to the bit
    in sync mode on the same kind of machine). Exporting into an existing folder adds the
    runs, replacing the rows of runs exported before. Checkpoints are not needed.

    \b
    Examples:
      vmap export SWEEP --out results/e3
      vmap export RUN OTHER_RUN --out results/e1
      vmap export SWEEP --out results/e3 --finished-only    # a batch of a sweep still running
    """
    from vmap_cli.analysis.export import result_of
    from vmap_cli.store.results import check_export_folder, write_results

    check_export_folder(Path(out), force)  # before any run is read
    registry = open_registry(runs_dir)
    records = registry.records(ids)
    if finished_only:
        records = [r for r in records if r.status == "finished"]
        if not records:
            fail("export", " ".join(ids), "no finished run among them (leave out --finished-only to export them)")
    results = []
    for record in records:
        result, damage = result_of(record)
        if damage:
            click.echo(f"Warning: {damage}", err=True)
        if record.status != "finished":
            click.echo(f"Note: run {record.id} is {record.status} at step {record.steps:,}", err=True)
        results.append(result)
    folder = Path(out)
    added, replaced = write_results(folder, results, force=force)
    size = sum((folder / name).stat().st_size for name in ("runs.csv", "evaluations.csv"))
    size += sum(p.stat().st_size for p in (folder / "configs").glob("*.toml"))
    noun = "run" if len(results) == 1 else "runs"
    click.echo(
        f"{folder}: {len(results)} {noun} exported ({added} added, {replaced} replaced; "
        f"{size / 1024:.0f} KB of results in the folder)"
    )
