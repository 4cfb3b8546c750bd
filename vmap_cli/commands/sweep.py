"""``vmap sweep``: one run per preset x algo x ER x seed, every other training option passed to each run."""

from __future__ import annotations

import signal
from typing import Any

import click

from vmap_cli.commands.context import open_registry
from vmap_cli.display import echo_json, print_runs
from vmap_cli.options import (
    config_options,
    dataclass_options,
    json_option,
    runs_dir_option,
    take_config_values,
    take_values,
)
from vmap_cli.sweep import GRID_AXES, Backend, Job, LocalBackend, SweepConfig, expand


@click.command("sweep")
@dataclass_options(SweepConfig)
@runs_dir_option
@json_option
@config_options(exclude=GRID_AXES, rename={("learner", "workers"): "async-workers"})
def sweep(runs_dir: str, as_json: bool, **kwargs: Any) -> None:
    """The paper's robustness experiment (E3): one run per preset x algo x ER x seed.

    Every `vmap train` option but the grid's own (--preset, --algo, --error-rate, --seed)
    is passed to each run, e.g. --steps, --checkpoints, --eval-steps, --mode, --lr; train's
    --workers (async processes) is --async-workers here, --workers being the runs in parallel.

    \b
    Examples:
      vmap sweep --er 0.02..0.05 --algo a3c,vma3c --preset two-agent,three-agent
      vmap sweep --er 0.01,0.03 --seeds 3 --workers 2 --steps 1000000
    """
    train_values = take_config_values(kwargs)
    cfg = SweepConfig(**take_values(SweepConfig, kwargs))
    jobs = expand(cfg, train_values)  # every cell's config validated before anything is made
    registry = open_registry(runs_dir, create=True)
    sweep_id = registry.create_sweep(cfg.spec(train_values))
    click.echo(f"sweep {sweep_id}: {len(jobs)} runs, {cfg.workers} at a time", err=as_json)
    done = [0]

    def on_done(job: Job, code: int) -> None:
        done[0] += 1
        state = "ok" if code == 0 else f"exit {code}"
        click.echo(f"[{done[0]}/{len(jobs)}] {job.label}: {state}", err=as_json)

    # SIGTERM (a scheduler stopping the sweep) is handled like Ctrl-C: the runs checkpoint.
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    try:
        backend: Backend = LocalBackend(cfg.workers, runs_dir, sweep_id)
        codes = backend.run(jobs, on_done)
    except KeyboardInterrupt:
        click.echo(
            f"sweep {sweep_id} interrupted: runs not started were dropped; continue an interrupted run "
            f"with vmap train --resume RUN (vmap runs list --sweep {sweep_id})",
            err=True,
        )
        raise SystemExit(130) from None
    rows = registry.list(sweep=sweep_id)
    if as_json:
        echo_json([r.to_json() for r in rows])
    else:
        print_runs(rows)
        click.echo(f"plot it: vmap plot {sweep_id} --runs-dir {runs_dir}")
    if any(codes):
        raise SystemExit(1)
