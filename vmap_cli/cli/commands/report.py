"""``vmap report``: the tables and figures across seeds, from results folders, sweeps or runs."""

from __future__ import annotations

from pathlib import Path

import click

from envs.validation import fail
from vmap_cli.cli.display import echo_json
from vmap_cli.cli.options import json_option, runs_dir_option


@click.command("report")
@click.argument("sources", nargs=-1, required=True)
@click.option(
    "--out", type=click.Path(file_okay=False), required=True, help="Folder for report.md, report.json and figures/."
)
@runs_dir_option
@json_option
def report(sources: tuple[str, ...], out: str, runs_dir: str, as_json: bool) -> None:
    """Tables over seeds, figures and verdicts on the paper's claims, per preset, method and ER.

    Under 5 seeds a cell gives its mean and the range of its seeds, from 5 on a 95 % bootstrap
    confidence interval; a difference between methods, the range over seed pairings until then.

    A SOURCE is an exported results folder (vmap export), a sweep or a run of --runs-dir.
    Writes OUT/report.md, OUT/report.json and OUT/figures/ (PNG and SVG); a report from an
    exported folder alone equals the one from the runs it came from.

    \b
    Examples:
      vmap report results/e3 --out docs/e3
      vmap report SWEEP --out reports/today --json
    """
    from vmap_cli.analysis.report_files import write_report
    from vmap_cli.store.paths import check_out_folder

    check_out_folder("--out", Path(out))  # before any source is read
    results = load_sources(sources, runs_dir)
    if not results:
        fail("report", " ".join(sources), "no run to report on")
    found = write_report(results, Path(out), list(sources))
    if found["seeds_run_twice"]:
        count = len(found["seeds_run_twice"])
        click.echo(
            f"Note: {count} seed(s) claimed by more than one run; the report uses one run each "
            "(see its section 'Seeds run more than once')",
            err=True,
        )
    if as_json:
        echo_json(found)
    else:
        click.echo(f"{Path(out) / 'report.md'}: {found['runs']} runs, {len(found['experiments'])} experiment(s)")


def load_sources(sources: tuple[str, ...], runs_dir: str) -> list:
    """Every run of the sources, each once: folders with runs.csv read alone, ids from the registry."""
    from vmap_cli.analysis.export import result_of
    from vmap_cli.cli.context import open_registry
    from vmap_cli.store.paths import entry_kind
    from vmap_cli.store.results import read_results

    results, ids = {}, []
    for source in sources:
        if entry_kind(Path(source) / "runs.csv") is not None:  # a results folder, whole or damaged
            for r in read_results(Path(source)):
                results.setdefault(r.id, r)
        elif "/" in source or (Path(source).is_dir() and not (Path(source) / "run.json").is_file()):  # a folder
            what = "holds no runs.csv" if Path(source).is_dir() else "does not exist"
            fail("report", source, f"not a results folder: it {what} (vmap export writes one), nor a run or sweep id")
        else:
            ids.append(source)
    if ids:
        registry = open_registry(runs_dir)
        for record in registry.records(tuple(ids)):
            result, damage = result_of(record)
            if damage:
                click.echo(f"Warning: {damage}", err=True)
            results.setdefault(result.id, result)
    return list(results.values())
