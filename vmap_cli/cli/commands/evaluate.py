"""``vmap eval``: a checkpoint (or the scripted / random policy) played with the paper's protocol, or runs'
last checkpoints replayed into a results folder (:mod:`vmap_cli.analysis.replay`)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from agents.devices import resolve_device
from agents.evaluate import evaluate, model_policy, random_policy, scripted_policy
from agents.policy import load_policy
from envs.config import make_config
from envs.validation import ConfigError, fail
from vmap_cli.analysis.stats import FINAL_LAST
from vmap_cli.analysis.video import write_video
from vmap_cli.cli.context import find_checkpoint, open_registry
from vmap_cli.cli.display import echo_json, print_evaluation
from vmap_cli.cli.options import dataclass_options, json_option, runs_dir_option, take_values
from vmap_cli.experiment.budget import check_memory, evaluation_bytes
from vmap_cli.store.config import EvalConfig

REPLAY_SETTINGS = ("greedy", "device")
"""What a replay may be given; the rest is each run's own protocol (its game, eval steps, seed 0 games)."""


@click.command("eval")
@dataclass_options(EvalConfig)
@click.option("--run", "run_ids", multiple=True, help="Replay this run's last checkpoints into --out (repeatable).")
@click.option("--sweep", "sweeps", multiple=True, help="Replay every run of this sweep (repeatable).")
@click.option("--last", type=int, help=f"Checkpoints a run replays, its last [default: {FINAL_LAST}].")
@click.option("--out", type=click.Path(file_okay=False), help="The results folder replays are written or added to.")
@click.option("--force", is_flag=True, help="Write replays into a folder holding other things (left as they are).")
@runs_dir_option
@json_option
def evaluate_command(
    runs_dir: str, as_json: bool, run_ids: tuple[str, ...], sweeps: tuple[str, ...], **kwargs: Any
) -> None:
    """Evaluate a checkpoint (or the scripted / random policy) with the paper's protocol, or replay runs.

    Prints the mean total reward per episode, its standard error and each robot's mean. With
    --run or --sweep, each run's last checkpoints (its final performance's) are played again as
    its training evaluated them, greedy or sampled, into --out: a results folder as vmap export
    writes it, which vmap report reads.

    \b
    Examples:
      vmap eval --checkpoint RUN                     # its latest checkpoint, 10,000 steps
      vmap eval --checkpoint RUN:500000 --error-rate 0.05 --json
      vmap eval --policy scripted --preset three-agent --error-rate 0.01
      vmap eval --checkpoint RUN --video episode.mp4
      vmap eval --sweep e3 --greedy --out results/e3-greedy    # each run's last 5 checkpoints, argmax
    """
    replays = {"last": kwargs.pop("last"), "out": kwargs.pop("out"), "force": kwargs.pop("force") or None}
    if run_ids or sweeps:
        replay_runs(runs_dir, as_json, run_ids, sweeps, take_values(EvalConfig, kwargs), **replays)
        return
    if stray := next((name for name, value in replays.items() if value is not None), None):
        raise ConfigError(f"invalid --{stray} without --run or --sweep: it is for replays of runs")
    cfg = EvalConfig(**take_values(EvalConfig, kwargs))
    overrides = {} if cfg.error_rate is None else {"error_rate": cfg.error_rate}
    record = cfg.video is not None
    if cfg.policy == "model":
        device = resolve_device(cfg.device)  # before any file is read: a bad device is a usage error
        path, name = find_checkpoint(str(cfg.checkpoint), runs_dir)
        policy = load_policy(path, device)
        game = policy.game.replace(**overrides)
        check_memory("the evaluation", evaluation_bytes(game, cfg.steps, policy.model.memory), "--steps")
        result = evaluate(
            game, lambda env: model_policy(policy.model, device, cfg.greedy, cfg.seed), cfg.steps, cfg.seed, record
        )
        label = f"{name} step {policy.step:,}"
    else:
        preset = cfg.preset or "two-agent"
        game = make_config(preset, **overrides)
        check_memory("the evaluation", evaluation_bytes(game, cfg.steps, memory=None), "--steps")
        make = scripted_policy if cfg.policy == "scripted" else (lambda env: random_policy(env, cfg.seed))
        result = evaluate(game, make, cfg.steps, cfg.seed, record)
        label = f"{cfg.policy} policy, {preset}"
    if cfg.video is not None:
        write_video(Path(cfg.video), result.frames)
    summary = {"policy": cfg.policy, "label": label, "error_rate": game.error_rate, **result.summary()}
    if as_json:
        echo_json(summary)
        return
    print_evaluation(summary, game)
    if cfg.video is not None:
        click.echo(f"video: {cfg.video} ({len(result.frames)} frames)")


def replay_runs(
    runs_dir: str, as_json: bool, run_ids: tuple[str, ...], sweeps: tuple[str, ...], given: dict[str, Any],
    last: int | None, out: str | None, force: bool | None,
) -> None:  # fmt: skip
    """The runs' last checkpoints replayed into ``out``, each run written as soon as it is played."""
    from vmap_cli.analysis.replay import plan, replay, runs_named
    from vmap_cli.store.results import check_export_folder, write_results

    if stray := next((name for name in given if name not in REPLAY_SETTINGS), None):
        flag = "--" + stray.replace("_", "-")
        raise ConfigError(f"invalid {flag} with --run or --sweep: a replay plays each run's own evaluation")
    if out is None:
        raise ConfigError("missing --out: the results folder the replays are written to")
    if last is not None and last < 1:
        fail("--last", last, "must be an integer >= 1")
    greedy, folder = given.get("greedy", False), Path(out)
    check_export_folder(folder, bool(force))  # before any run is read
    registry = open_registry(runs_dir)
    written, added = [], 0
    for job in plan(registry, runs_named(registry, run_ids, sweeps), last or FINAL_LAST, given.get("device")):
        if job.damage:
            click.echo(f"Warning: {job.damage}", err=True)
        done = replay(job, greedy)
        if done.differs:
            steps = ", ".join(f"{step:,}" for step in done.differs)
            click.echo(f"Warning: {job.source.id}: the sampled replay is not what the run logged at {steps}", err=True)
        added += write_results(folder, [done.result], force=bool(force))[0]
        written.append({"id": done.result.id, "replay_of": job.source.id, "steps": done.result.steps})
        written[-1] |= {"mean": done.mean, "logged_mean": done.logged_mean}
        if not as_json:
            played = f"{len(done.result.steps)} checkpoints {'greedy' if greedy else 'sampled'}"
            click.echo(f"{done.result.id}: {played}, mean {done.mean:.1f} (the run logged {done.logged_mean:.1f})")
    if as_json:
        echo_json({"out": str(folder), "added": added, "replaced": len(written) - added, "replays": written})
    else:
        noun = "replay" if len(written) == 1 else "replays"
        click.echo(f"{folder}: {len(written)} {noun} written ({added} added, {len(written) - added} replaced)")
