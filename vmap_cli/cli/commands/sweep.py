"""``vmap sweep``: one run per preset x algo x ER x seed, every other training option passed to each run."""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import Any

import click
from click.core import ParameterSource

from envs.validation import fail
from vmap_cli.cli.context import open_registry
from vmap_cli.cli.options import (
    config_options,
    dataclass_options,
    json_option,
    runs_dir_option,
    take_config_values,
    take_values,
)
from vmap_cli.cli.sweep_actions import drive_cells, run_one_cell
from vmap_cli.cli.sweep_display import print_commands, show_cells
from vmap_cli.sweep.grid import GRID_AXES, SweepConfig, cells_of, expand, read_exported, with_exported
from vmap_cli.sweep.ray_backend import import_ray
from vmap_cli.sweep.service import continued, create_or_join, remembered_exported


@click.command("sweep")
@dataclass_options(SweepConfig)
@click.option(
    "--status", "show_status", is_flag=True, help="Print the named sweep's grid with each cell's state; run nothing."
)
@click.option(
    "--list", "list_cells", is_flag=True, help="Print the cells, one a line: index, state, vmap train command."
)
@click.option(
    "--index",
    "cell_index",
    type=int,
    default=None,
    help="Run cell I alone (an array job's task), writing no SQLite index: for a cluster's compute node.",
)
@click.option(
    "--exported",
    "exported_dirs",
    multiple=True,
    metavar="DIR",
    help="An exported results folder (vmap export): a cell whose finished run is there with the same settings is "
    "done, not run again (a sweep continued where its run folders are gone). Repeatable; the sweep remembers it.",
)
@click.option("--quiet", is_flag=True, help="No live table and no line a finished cell (a failed cell still says so).")
@runs_dir_option
@json_option
@config_options(exclude=GRID_AXES, rename={("learner", "workers"): "async-workers"})
def sweep(
    runs_dir: str,
    as_json: bool,
    show_status: bool,
    list_cells: bool,
    cell_index: int | None,
    exported_dirs: tuple[str, ...],
    quiet: bool,
    **kwargs: Any,
) -> None:
    """The paper's robustness experiment (E3): one run per preset x algo x ER x seed.

    A new sweep needs --er (a --name alone continues one). Every `vmap train` setting but the
    grid's own (--preset, --algo, --error-rate, --seed) is passed to each run, e.g. --steps,
    --checkpoints, --eval-steps, --mode, --lr; train's --workers (async processes) is
    --async-workers here, --workers being the runs in parallel.
    A sweep's runs play, then learn (--pipeline off) unless it is given --pipeline on, so
    that every seed of a cell runs one algorithm whatever the machine's cores.

    A sweep with --name continues when run again: finished cells are kept, interrupted or
    failed ones resume from their last checkpoint, missing ones run; more seeds or another
    ER add only the new cells. Cells run seed-major: the first seed of every cell first.

    \b
    Examples:
      vmap sweep --er 0.02..0.05 --algo a3c,vma3c --preset two-agent,three-agent
      vmap sweep --name e3 --er 0.01..0.05 --seeds 3 --workers 2 --steps 1000000
      vmap sweep --name e3                     # continue it (or --status: where it stands)
      vmap sweep --name e3 --list              # array jobs: one line a cell; then, per task,
      vmap sweep --name e3 --index $SLURM_ARRAY_TASK_ID
      vmap sweep --name e3 --er 0.01..0.05 --seeds 3 --steps 1000000 --exported results/e3   # on a new machine
      vmap sweep --name tune --er 0.05 --algo vmappo --seeds 2 --first-seed 101 --ppo-clip 0.2   # seeds 101, 102
    """
    train_values = take_config_values(kwargs)
    cfg = SweepConfig(**take_values(SweepConfig, kwargs))
    if cfg.backend == "ray":
        import_ray()  # not installed: one line saying how, before anything is made
    if (list_cells or cell_index is not None) and cfg.name is None:
        flag = "--list" if list_cells else "--index"
        fail(
            flag,
            cell_index if cell_index is not None else True,
            "array jobs need --name: every task finds its sweep by it",
        )
    exported = read_exported(exported_dirs)  # a damaged folder: one line, before anything is made
    # A sweep to continue can only be in a registry that exists; a new one is made after the grid is checked.
    registry = open_registry(runs_dir, index=cell_index is None) if Path(runs_dir).exists() else None
    existing = registry.get_sweep(cfg.name) if registry and cfg.name and registry.is_sweep(cfg.name) else None
    if existing is not None:
        source = click.get_current_context().get_parameter_source
        typed = frozenset(name for name in ("seeds", "first_seed") if source(name) == ParameterSource.COMMANDLINE)
        cfg, train_values, kept = continued(cfg, existing["spec"], train_values, typed)
        if kept:
            click.echo(
                f"sweep {cfg.name} keeps {'; '.join(kept)}, which this command leaves out: a continued sweep only "
                "adds cells (a new --name makes a smaller one)",
                err=True,
            )
        remembered, gone = remembered_exported(existing, exported_dirs)
        exported += remembered
        for folder in gone:
            click.echo(
                f"sweep {cfg.name} counts the runs exported to {folder}, which is not there: "
                "their cells count as missing",
                err=True,
            )
    elif show_status or cfg.er is None:
        where = Path(runs_dir).absolute()
        fail("--name", cfg.name, f"no sweep of that name in {where} (vmap runs list shows the sweeps' runs)")
    jobs = expand(cfg, train_values, memory=not show_status)  # every cell's config validated before anything is made
    if cell_index is not None and not 0 <= cell_index < len(jobs):
        fail("--index", cell_index, f"the grid has {len(jobs)} cells: 0..{len(jobs) - 1} (see --list)")
    if registry is None:
        registry = open_registry(runs_dir, create=True, index=cell_index is None)
    spec = cfg.spec(train_values)
    sweep_id = existing["id"] if existing is not None else create_or_join(registry, spec, cfg.name)
    driving = not (show_status or list_cells or cell_index is not None)
    with registry.claim_sweep(sweep_id) if driving else contextlib.nullcontext():
        # claimed before the cells are read: two drivers started together must not both run them
        if not show_status and cell_index is None:
            if existing is not None and existing["spec"] != spec:
                registry.update_sweep(sweep_id, spec)  # grown: --list shows, and --index runs, it
            registry.remember_exported(sweep_id, exported_dirs)
        cells = with_exported(cells_of(jobs, registry.list(sweep=sweep_id)), exported)
        if show_status:
            show_cells(sweep_id, cells, as_json)
        elif list_cells:
            print_commands(cells, runs_dir, sweep_id, as_json)
        elif cell_index is not None:
            run_one_cell(cells, cell_index, runs_dir, sweep_id)
        else:
            drive_cells(cfg, registry, runs_dir, sweep_id, cells, train_values, as_json, quiet)
