"""``vmap plot``: the paper's figures from the evaluations of runs and sweeps (run.json, checked against the log)."""

from __future__ import annotations

from pathlib import Path

import click

from envs.validation import fail
from vmap_cli.cli.context import open_registry
from vmap_cli.cli.options import runs_dir_option
from vmap_cli.store.evaluations import run_evaluations


@click.command("plot")
@click.argument("ids", nargs=-1, required=True)
@click.option(
    "--out",
    type=click.Path(file_okay=False),
    default="figures",
    show_default=True,
    help="Folder for the PNG and SVG figures.",
)
@runs_dir_option
def plot(ids: tuple[str, ...], out: str, runs_dir: str) -> None:
    """Draw the paper's figures from the evaluations that runs or sweeps recorded.

    One reward-distribution figure per run (Figs. 8, 10), the mean and standard error of
    all runs on one axis (Figs. 9, 11) and, for sweeps, one panel per ER (Figs. 12, 13).

    \b
    Examples:
      vmap plot RUN
      vmap plot A3C_RUN VMA3C_RUN --out figures/e1
      vmap plot SWEEP
    """
    from vmap_cli.analysis.plot import curve_of, plot_distribution, plot_means, plot_sweep

    registry = open_registry(runs_dir)
    records, sweeps = [], []
    for ident in ids:
        if registry.is_sweep(ident):
            sweeps.append(ident)
            records += [registry.get(r.id) for r in registry.list(sweep=ident)]
        else:
            records.append(registry.get(ident))
    curves, plotted, skipped = [], [], []
    for record in records:
        found = run_evaluations(record)
        if found.damage:
            click.echo(f"Warning: {found.damage}", err=True)
        label = f"{record.algo.upper()} er={record.error_rate:g} s{record.seed}"
        curve = curve_of(label, record.preset, record.algo, record.error_rate, found)
        if not curve.steps:
            skipped.append(f"{record.id} has no evaluation yet ({record.status})")
            continue
        curves.append(curve)
        plotted.append(record)
    if not curves:
        fail("plot", " ".join(ids), f"nothing to plot: {'; '.join(skipped) or 'the sweep has no run yet'}")
    for reason in skipped:  # a sweep still running: plot what is there
        click.echo(f"skipped: {reason}", err=True)
    out_dir = Path(out)
    written = []
    for record, curve in zip(plotted, curves, strict=True):
        written += plot_distribution(curve, out_dir, f"distribution-{record.id}")
    written += plot_means(curves, out_dir)
    if sweeps:
        written += plot_sweep(curves, out_dir)
    for path in written:
        click.echo(str(path))
