"""``vmap eval``: a checkpoint (or the scripted / random policy) played with the paper's protocol."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from agents.devices import resolve_device
from agents.evaluate import evaluate, model_policy, random_policy, scripted_policy
from agents.policy import load_policy
from envs.config import make_config
from vmap_cli.analysis.video import write_video
from vmap_cli.cli.context import find_checkpoint
from vmap_cli.cli.display import echo_json, print_evaluation
from vmap_cli.cli.options import dataclass_options, json_option, runs_dir_option, take_values
from vmap_cli.experiment.budget import check_memory, evaluation_bytes
from vmap_cli.store.config import EvalConfig


@click.command("eval")
@dataclass_options(EvalConfig)
@runs_dir_option
@json_option
def evaluate_command(runs_dir: str, as_json: bool, **kwargs: Any) -> None:
    """Evaluate a checkpoint (or the scripted / random policy) with the paper's protocol.

    Prints the mean total reward per episode, its standard error and each robot's mean.

    \b
    Examples:
      vmap eval --checkpoint RUN                     # its latest checkpoint, 10,000 steps
      vmap eval --checkpoint RUN:500000 --error-rate 0.05 --json
      vmap eval --policy scripted --preset three-agent --error-rate 0.01
      vmap eval --checkpoint RUN --video episode.mp4
    """
    cfg = EvalConfig(**take_values(EvalConfig, kwargs))
    overrides = {} if cfg.error_rate is None else {"error_rate": cfg.error_rate}
    record = cfg.video is not None
    if cfg.policy == "model":
        device = resolve_device(cfg.device)  # before any file is read: a bad device is a usage error
        path, name = find_checkpoint(str(cfg.checkpoint), runs_dir)
        policy = load_policy(path, device)
        game = policy.game.replace(**overrides)
        check_memory("the evaluation", evaluation_bytes(game, cfg.steps), "--steps")
        result = evaluate(
            game, lambda env: model_policy(policy.model, device, cfg.greedy, cfg.seed), cfg.steps, cfg.seed, record
        )
        label = f"{name} step {policy.step:,}"
    else:
        preset = cfg.preset or "two-agent"
        game = make_config(preset, **overrides)
        check_memory("the evaluation", evaluation_bytes(game, cfg.steps), "--steps")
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
