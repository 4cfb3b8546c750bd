"""``vmap train``: a new run of the registry from the settings' options (or a TOML file), or a resumed one."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from agents.devices import resolve_device
from envs.validation import ConfigError
from vmap_cli.cli.context import open_registry
from vmap_cli.cli.display import TrainingProgress
from vmap_cli.cli.options import config_options, runs_dir_option, take_config_values
from vmap_cli.experiment.budget import check_run
from vmap_cli.experiment.checkpoint_evals import BESIDE_CHOICES
from vmap_cli.store import config as cfgmod


@click.command("train")
@click.option(
    "--config",
    "config_file",
    type=click.Path(dir_okay=False),
    default=None,
    help="TOML file with [run], [game] and [learner] sections (e.g. a run's config.toml).",
)
@click.option("--resume", "resume_id", default=None, help="Continue run RUN from its last checkpoint.")
@runs_dir_option
@click.option("--sweep", "sweep_id", default=None, hidden=True)
@click.option("--no-index", "no_index", is_flag=True, hidden=True)  # vmap sweep --index: a compute node
@click.option("--quiet", is_flag=True, help="No progress bar.")
@click.option(
    "--eval-beside",
    type=click.Choice(BESIDE_CHOICES),
    default="auto",
    show_default=True,
    help="Evaluate each checkpoint on a thread of its own while the next one trains (auto: where the run is "
    "pipelined). Changes no number, so the run's config does not record it.",
)
@config_options()
def train(
    config_file: str | None,
    resume_id: str | None,
    runs_dir: str,
    sweep_id: str | None,
    no_index: bool,
    quiet: bool,
    eval_beside: str,
    **kwargs: Any,
) -> None:
    """Train a learner (A3C, VMA3C, PPO, VMAPPO) in a new run of the registry, or resume one.

    Writes --checkpoints checkpoints evenly spread over --steps and evaluates each over
    --eval-steps (the paper: 40 checkpoints, 10,000 steps each). --mode async runs true
    A3C (Hogwild processes): not reproducible by nature; sync is bit-identical on the CPU.

    \b
    Examples:
      vmap train --preset two-agent --algo vma3c --error-rate 0.01 --steps 1000000
      vmap train --algo a3c --steps 4000000 --seed 2 --mode async
      vmap train --algo vmappo --memory lstm --precision fp32
      vmap train --config runs/RUN/config.toml          # reproduce a run
      vmap train --resume RUN                           # continue an interrupted run
    """
    from vmap_cli.experiment.checkpoints import check_resumable
    from vmap_cli.experiment.training import run_training

    cli_values = take_config_values(kwargs)
    if resume_id is not None:
        if config_file or any(cli_values.values()):
            raise ConfigError("invalid --resume with other settings: a resumed run keeps its recorded config")
        registry = open_registry(runs_dir, index=not no_index)
        config = registry.get(resume_id).config
        check_resumable(registry, resume_id, config)  # a damaged checkpoint is refused with the record untouched
        record = registry.reopen(resume_id)
        registry.tidy(record)
    else:
        file_values = cfgmod.read_toml(Path(config_file)) if config_file else {}
        config = cfgmod.resolve(file_values, cli_values)
        resolve_device(config.learner.device)  # a device this machine lacks: refused before anything is made
        check_run(config)  # sizes this machine cannot hold, too
        config = config.for_this_machine()  # precision and threads as they will be used, recorded
        notices = config.machine_notices()
        if config_file and "pipeline" not in file_values.get("learner", {}) and config.learner.pipeline == "on":
            notices.append(
                "the config names no pipeline (a run recorded before vmap had one played, then learned): "
                'it trains pipelined here; add pipeline = "off" under [learner] to retrain it as recorded'
            )
        for notice in notices:
            click.echo(f"Notice: {notice}", err=True)
        registry = open_registry(runs_dir, create=True, index=not no_index)
        record = registry.create_run(config, sweep=sweep_id, files={"config.toml": config.to_toml()})
    if not quiet:
        click.echo(f"run {record.id}: {config.label}")
    with TrainingProgress(config.learner.total_steps, quiet) as (on_update, on_eval):
        final = run_training(
            registry,
            record,
            config,
            resume=resume_id is not None,
            progress=on_update,
            on_evaluation=on_eval,
            eval_beside=eval_beside,
        )
    if not quiet:
        best = f"{final.best_mean:.1f}" if final.best_mean is not None else "-"
        click.echo(f"run {final.id}: {final.status} at step {final.steps:,}, best evaluation {best}")
        if final.status == "interrupted":
            click.echo(f"continue with: vmap train --resume {final.id} --runs-dir {runs_dir}")
    if final.status == "interrupted":
        raise SystemExit(130)
