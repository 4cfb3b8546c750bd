"""``vmap sweep``: one run per preset x algo x ER x seed, every other training option passed to each run."""

from __future__ import annotations

import signal
from typing import Any

import click

from envs.validation import fail
from vmap_cli.commands.context import open_registry
from vmap_cli.display import echo_json, print_cells, print_runs
from vmap_cli.options import (
    config_options,
    dataclass_options,
    json_option,
    runs_dir_option,
    take_config_values,
    take_values,
    to_args,
)
from vmap_cli.sweep import CELL_STATES, GRID_AXES, Backend, Cell, Job, LocalBackend, SweepConfig, cells_of, expand


@click.command("sweep")
@dataclass_options(SweepConfig)
@click.option(
    "--status", "show_status", is_flag=True, help="Print the named sweep's grid with each cell's state; run nothing."
)
@runs_dir_option
@json_option
@config_options(exclude=GRID_AXES, rename={("learner", "workers"): "async-workers"})
def sweep(runs_dir: str, as_json: bool, show_status: bool, **kwargs: Any) -> None:
    """The paper's robustness experiment (E3): one run per preset x algo x ER x seed.

    Every `vmap train` option but the grid's own (--preset, --algo, --error-rate, --seed)
    is passed to each run, e.g. --steps, --checkpoints, --eval-steps, --mode, --lr; train's
    --workers (async processes) is --async-workers here, --workers being the runs in parallel.

    A sweep with --name continues when run again: finished cells are kept, interrupted or
    failed ones resume from their last checkpoint, missing ones run; more seeds or another
    ER add only the new cells. Cells run seed-major: seed 1 of every cell first.

    \b
    Examples:
      vmap sweep --er 0.02..0.05 --algo a3c,vma3c --preset two-agent,three-agent
      vmap sweep --name e3 --er 0.01..0.05 --seeds 3 --workers 2 --steps 1000000
      vmap sweep --name e3                     # continue it (or --status: where it stands)
    """
    train_values = take_config_values(kwargs)
    cfg = SweepConfig(**take_values(SweepConfig, kwargs))
    registry = open_registry(runs_dir, create=not show_status)
    existing = registry.get_sweep(cfg.name) if cfg.name and registry.is_sweep(cfg.name) else None
    if existing is not None:
        train_values = same_settings(cfg.name, existing["spec"], train_values)
        cfg = cfg.grown(existing["spec"])
    elif show_status or cfg.er is None:
        fail("--name", cfg.name, f"no sweep of that name in {registry.root} (vmap runs list shows the sweeps' runs)")
    jobs = expand(cfg, train_values)  # every cell's config validated before anything is made
    if existing is None:
        sweep_id = registry.create_sweep(cfg.spec(train_values), name=cfg.name)
    else:
        sweep_id = existing["id"]
    cells = cells_of(jobs, registry.list(sweep=sweep_id))
    if show_status:
        show_cells(sweep_id, cells, as_json)
        return
    if existing is not None and existing["spec"] != cfg.spec(train_values):
        registry.update_sweep(sweep_id, cfg.spec(train_values))
    todo = [job for job in (cell.to_run() for cell in cells) if job is not None]
    kept = len(cells) - len(todo)
    click.echo(
        f"sweep {sweep_id}: {len(cells)} cells, {kept} done or running, {len(todo)} to run, {cfg.workers} at a time",
        err=as_json,
    )
    done = [0]

    def on_done(job: Job, code: int) -> None:
        done[0] += 1
        state = "ok" if code == 0 else f"exit {code}"
        click.echo(f"[{done[0]}/{len(todo)}] {job.label}: {state}", err=as_json)

    # SIGTERM (a scheduler stopping the sweep) is handled like Ctrl-C: the runs checkpoint.
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    try:
        backend: Backend = LocalBackend(cfg.workers, runs_dir, sweep_id)
        codes = backend.run(todo, on_done)
    except KeyboardInterrupt:
        again = f"vmap sweep --name {sweep_id} --runs-dir {runs_dir}"
        click.echo(f"sweep {sweep_id} interrupted: continue it with {again}", err=True)
        raise SystemExit(130) from None
    rows = registry.list(sweep=sweep_id)
    if as_json:
        echo_json([r.to_json() for r in rows])
    else:
        print_runs(rows)
        click.echo(f"plot it: vmap plot {sweep_id} --runs-dir {runs_dir}")
    if any(codes):
        raise SystemExit(1)


def same_settings(name: str, recorded: dict[str, Any], given: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """The training settings of a continued sweep: the recorded ones; other ones given are refused."""
    mine = {s: v for s, v in given.items() if v}
    if mine and mine != recorded.get("train", {}):
        was = " ".join(to_args(recorded.get("train", {}))) or "no option"
        fail("--name", name, f"this sweep was made with {was}: continue it with those, or name a new sweep")
    return recorded.get("train", {})


def show_cells(sweep_id: str, cells: list[Cell], as_json: bool) -> None:
    """The grid with each cell's state, run, steps and best evaluation."""
    if as_json:
        echo_json(
            [
                {**cell_json(cell.job), "state": cell.state, "run": cell.run.to_json() if cell.run else None}
                for cell in cells
            ]
        )
        return
    counts = {state: sum(cell.state == state for cell in cells) for state in CELL_STATES}
    print_cells(cells)
    click.echo(f"sweep {sweep_id}: " + ", ".join(f"{n} {state}" for state, n in counts.items() if n))


def cell_json(job: Job) -> dict[str, Any]:
    return {"preset": job.preset, "algo": job.algo, "error_rate": job.error_rate, "seed": job.seed}
