"""The ``vmap`` commands: train, eval, sweep, plot and runs.

Options of ``vmap train`` are generated from the config dataclasses' fields (their help
is the field's docstring), so a new setting is one new field, never a new option by hand.
"""

from __future__ import annotations

import dataclasses
import json
import signal
import time
import typing
from pathlib import Path
from typing import Any

import click

from agents.checkpoint import CheckpointError, load_checkpoint
from agents.config import MODES, REDUCTIONS, LearnerConfig
from agents.devices import resolve_device
from agents.evaluate import POLICIES, EvalResult, evaluate, model_policy, random_policy, scripted_policy
from agents.network import make_model
from envs.config import COMM_MAPS, OBSERVATIONS, PRESETS, GameConfig, make_config
from vmap_cli import config as cfgmod
from vmap_cli.log import read_log
from vmap_cli.registry import STATUSES, Registry, RegistryError, RunRecord

CHOICES = {
    "comm_map": COMM_MAPS,
    "observation": OBSERVATIONS,
    "preset": tuple(PRESETS),
    "algo": tuple(cfgmod.ALGOS),
    "mode": MODES,
    "loss_reduction": REDUCTIONS,
}


def _echo_json(data: Any) -> None:
    click.echo(json.dumps(data, indent=2, default=str))


def _registry(runs_dir: str) -> Registry:
    registry = Registry(Path(runs_dir))
    registry.mark_stale()  # a run whose process died (SIGKILL) is `failed` from now on
    return registry


# -- options generated from the config dataclasses ---------------------------------------


def _parse_boxes(ctx: click.Context, param: click.Parameter, value: str | None) -> Any:
    if value is None:
        return None
    try:
        return tuple(tuple(int(v) for v in box.split(",")) for box in value.split())
    except ValueError:
        raise click.BadParameter(f"{value!r}: give boxes as 'ROW,COL ROW,COL', e.g. '4,0 4,4'") from None


def _parse_optional_float(ctx: click.Context, param: click.Parameter, value: str | None) -> Any:
    if value is None or value.lower() == "none":
        return None if value is None else "none"
    try:
        return float(value)
    except ValueError:
        raise click.BadParameter(f"{value!r}: a number, or 'none'") from None


def _config_option(section: str, f: dataclasses.Field, cls: type) -> Any:
    name = cfgmod.option_name(section, f.name)
    hints = typing.get_type_hints(cls)
    kind = hints[f.name]
    default = f.default
    shown = " ".join(f"{r},{c}" for r, c in default) if f.name == "boxes" else default
    help_text = f"{cfgmod.field_docs(cls).get(f.name, '')} [default: {shown}]"
    dest = f"{section}__{f.name}"
    if f.name in CHOICES:
        return click.option(f"--{name}", dest, type=click.Choice(CHOICES[f.name]), default=None, help=help_text)
    if kind is bool:
        return click.option(f"--{name}/--no-{name}", dest, default=None, help=help_text)
    if kind is int:
        return click.option(f"--{name}", dest, type=int, default=None, help=help_text)
    if kind is float:
        return click.option(f"--{name}", dest, type=float, default=None, help=help_text)
    if f.name == "boxes":
        return click.option(f"--{name}", dest, default=None, callback=_parse_boxes, help=help_text)
    if kind == float | None:
        return click.option(f"--{name}", dest, default=None, callback=_parse_optional_float, help=help_text)
    return click.option(f"--{name}", dest, type=str, default=None, help=help_text)


def config_options(command: Any) -> Any:
    for section, f in reversed(cfgmod.all_fields()):
        command = _config_option(section, f, cfgmod.SECTIONS[section])(command)
    return command


def _cli_values(kwargs: dict[str, Any]) -> dict[str, dict[str, Any]]:
    values: dict[str, dict[str, Any]] = {s: {} for s in cfgmod.SECTIONS}
    for key in list(kwargs):
        if "__" in key:
            section, name = key.split("__", 1)
            value = kwargs.pop(key)
            if value is not None:
                values[section][name] = value
    return values


# -- train -------------------------------------------------------------------------------


@click.command("train")
@click.option(
    "--config",
    "config_file",
    type=click.Path(dir_okay=False),
    default=None,
    help="TOML file with [run], [game] and [learner] sections (e.g. a run's config.toml).",
)
@click.option("--resume", "resume_id", default=None, help="Continue run RUN from its last checkpoint.")
@click.option("--runs-dir", default="runs", show_default=True, help="The registry folder.")
@click.option("--sweep", "sweep_id", default=None, hidden=True)
@click.option("--quiet", is_flag=True, help="No progress bar.")
@config_options
def train(
    config_file: str | None, resume_id: str | None, runs_dir: str, sweep_id: str | None, quiet: bool, **kwargs: Any
) -> None:
    """Train A3C or VMA3C in a new run of the registry, or resume one.

    Writes --checkpoints checkpoints evenly spread over --steps and evaluates each over
    --eval-steps (the paper: 40 checkpoints, 10,000 steps each). --mode async runs true
    A3C (Hogwild processes): not reproducible by nature; sync is bit-identical on the CPU.

    \b
    Examples:
      vmap train --preset two-agent --algo vma3c --error-rate 0.01 --steps 1000000
      vmap train --algo a3c --steps 4000000 --seed 2 --mode async
      vmap train --config runs/RUN/config.toml          # reproduce a run
      vmap train --resume RUN                           # continue an interrupted run
    """
    from vmap_cli.train import run_training

    cli_values = _cli_values(kwargs)
    registry = _registry(runs_dir)
    if resume_id is not None:
        if config_file or any(cli_values.values()):
            raise ValueError("invalid --resume with other settings: a resumed run keeps its recorded config")
        config = cfgmod.from_dict(registry.get(resume_id).config)
        record = registry.reopen(resume_id)
    else:
        file_values = cfgmod.read_toml(Path(config_file)) if config_file else {}
        config = cfgmod.resolve(file_values, cli_values)
        resolve_device(config.learner.device)
        record = registry.create_run(
            config.to_dict(),
            config.run.preset,
            config.run.algo,
            config.game.error_rate,
            config.learner.seed,
            sweep=sweep_id,
            device=config.learner.device,
            files={"config.toml": config.to_toml()},
        )
    if not quiet:
        click.echo(
            f"run {record.id}: {config.run.algo} {config.run.preset} ER {config.game.error_rate:g} "
            f"seed {config.learner.seed}, {config.learner.total_steps:,} steps, {config.learner.mode}"
        )
    with TrainingProgress(config, quiet) as (on_update, on_eval):
        final = run_training(
            registry, record, config, resume=resume_id is not None, progress=on_update, on_evaluation=on_eval
        )
    if not quiet:
        best = f"{final.best_mean:.1f}" if final.best_mean is not None else "-"
        click.echo(f"run {final.id}: {final.status} at step {final.steps:,}, best evaluation {best}")
        if final.status == "interrupted":
            click.echo(f"continue with: vmap train --resume {final.id} --runs-dir {runs_dir}")
    if final.status == "interrupted":
        raise SystemExit(130)


class TrainingProgress:
    """A rich progress bar fed by the training hooks: steps, steps/s, latest evaluation, time left."""

    def __init__(self, config: cfgmod.ResolvedConfig, quiet: bool) -> None:
        self.total, self.quiet = config.learner.total_steps, quiet
        self.last_draw = 0.0

    def __enter__(self) -> tuple[Any, Any]:
        if self.quiet:
            return None, None
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

        self.bar = Progress(
            TextColumn("[bold]train"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("{task.fields[sps]} steps/s"),
            TextColumn("eval {task.fields[eval]}"),
            TimeRemainingColumn(),
            transient=False,
        )
        self.bar.__enter__()
        self.task = self.bar.add_task("train", total=self.total, sps="-", eval="-")
        self.started, self.start_step = time.perf_counter(), None
        return self.on_update, self.on_eval

    def on_update(self, step: int, metrics: dict[str, Any]) -> None:
        now = time.perf_counter()
        if self.start_step is None:
            self.start_step, self.started = step, now
        if now - self.last_draw < 0.25:
            return
        self.last_draw = now
        sps = (step - self.start_step) / max(now - self.started, 1e-9)
        self.bar.update(self.task, completed=step, sps=f"{sps:,.0f}")

    def on_eval(self, step: int, result: EvalResult) -> None:
        self.bar.update(self.task, completed=step, eval=f"{result.mean:.1f}±{result.stderr:.1f}")
        self.start_step, self.started = None, time.perf_counter()  # evaluation time is not training speed

    def __exit__(self, *exc: Any) -> None:
        if not self.quiet:
            self.bar.__exit__(*exc)


# -- eval --------------------------------------------------------------------------------


def _find_checkpoint(registry: Registry, spec: str) -> tuple[Path, RunRecord | None]:
    """``RUN[:STEP]`` through the registry (hash verified) or a path to a checkpoint file."""
    path = Path(spec)
    if path.suffix == ".pt" or path.is_file():
        if not path.is_file():
            raise CheckpointError(f"missing checkpoint {path}: no such file")
        return path, None
    run_id, _, step_text = spec.partition(":")
    record = registry.get(run_id)
    entries = sorted(record.checkpoints, key=lambda e: e["step"])
    if not entries:
        raise CheckpointError(f"run {run_id} has no checkpoint yet")
    if step_text:
        try:
            step = int(step_text)
        except ValueError:
            raise ValueError(
                f"invalid checkpoint step {step_text!r} in {spec!r}: RUN:STEP with STEP a number"
            ) from None
        match = [e for e in entries if e["step"] == step]
        if not match:
            steps = ", ".join(str(e["step"]) for e in entries[-5:])
            raise CheckpointError(f"run {run_id} has no checkpoint at step {step} (latest: {steps})")
        entry = match[0]
    else:
        entry = entries[-1]
    registry.verify_checkpoint(record.id, entry["path"])
    return record.path / entry["path"], record


@click.command("eval")
@click.option("--checkpoint", "checkpoint_spec", default=None, help="RUN, RUN:STEP or a checkpoint file.")
@click.option(
    "--policy",
    type=click.Choice(POLICIES),
    default="model",
    show_default=True,
    help="The checkpoint's network, or a reference policy (no checkpoint needed).",
)
@click.option("--steps", type=int, default=10_000, show_default=True, help="Steps to play (whole 200-step episodes).")
@click.option("--greedy", is_flag=True, help="Argmax of the actor heads instead of sampling.")
@click.option("--error-rate", type=float, default=None, help="Evaluate at another ER than the training one.")
@click.option(
    "--preset",
    type=click.Choice(tuple(PRESETS)),
    default=None,
    help="Layout for --policy scripted/random [default: two-agent].",
)
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the evaluation games.")
@click.option("--video", type=click.Path(dir_okay=False), default=None, help="Write the first episode (.mp4/.avi).")
@click.option("--device", default="cpu", show_default=True, help="Torch device for the network.")
@click.option("--runs-dir", default="runs", show_default=True, help="The registry folder.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
def evaluate_command(
    checkpoint_spec: str | None,
    policy: str,
    steps: int,
    greedy: bool,
    error_rate: float | None,
    preset: str | None,
    seed: int,
    video: str | None,
    device: str,
    runs_dir: str,
    as_json: bool,
) -> None:
    """Evaluate a checkpoint (or the scripted / random policy) with the paper's protocol.

    Prints the mean total reward per episode, its standard error and each robot's mean.

    \b
    Examples:
      vmap eval --checkpoint RUN                     # its latest checkpoint, 10,000 steps
      vmap eval --checkpoint RUN:500000 --error-rate 0.05 --json
      vmap eval --policy scripted --preset three-agent --error-rate 0.01
      vmap eval --checkpoint RUN --video episode.mp4
    """
    if steps < 1:
        raise ValueError(f"invalid --steps {steps}: must be >= 1")
    if error_rate is not None and not 0.0 <= error_rate <= 1.0:
        raise ValueError(f"invalid --error-rate {error_rate}: must be a probability in [0, 1]")
    if video is not None and Path(video).suffix.lower() not in (".mp4", ".avi"):
        raise ValueError(f"invalid --video {video!r}: the file must end in .mp4 or .avi")
    overrides = {} if error_rate is None else {"error_rate": error_rate}
    if policy == "model":
        if checkpoint_spec is None:
            raise ValueError("missing --checkpoint: give RUN, RUN:STEP or a file (or --policy scripted/random)")
        torch_device = resolve_device(device)  # before any file is read: a bad device is a usage error
        path, record = _find_checkpoint(_registry(runs_dir), checkpoint_spec)
        state = load_checkpoint(path)
        config = cfgmod.from_dict(state["config"])
        game = config.game.replace(**overrides)
        model = make_model(game).to(torch_device)
        try:
            model.load_state_dict(state["model"])
        except RuntimeError as exc:
            raise CheckpointError(f"checkpoint {path} does not fit its network: {str(exc).splitlines()[0]}") from None
        model.eval()
        result = evaluate(game, lambda env: model_policy(model, torch_device, greedy, seed), steps, seed, bool(video))
        label = f"{record.id if record else path.name} step {int(state['step']):,}"
    else:
        if checkpoint_spec is not None:
            raise ValueError(f"invalid --checkpoint with --policy {policy}: the reference policies need none")
        game = make_config(preset or "two-agent", **overrides)
        make = scripted_policy if policy == "scripted" else (lambda env: random_policy(env, seed))
        result = evaluate(game, make, steps, seed, bool(video))
        label = f"{policy} policy, {preset or 'two-agent'}"
    if video:
        _write_video(Path(video), result.frames)
    summary = {"policy": policy, "label": label, "error_rate": game.error_rate, **result.summary()}
    if as_json:
        _echo_json(summary)
        return
    _print_eval(summary, game)
    if video:
        click.echo(f"video: {video} ({len(result.frames)} frames)")


def _print_eval(summary: dict[str, Any], game: GameConfig) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"{summary['label']}, ER {game.error_rate:g}")
    for column in ("episodes", "mean total reward", "stderr", *game.agent_names):
        table.add_column(column, justify="right")
    table.add_row(
        str(summary["episodes"]),
        f"{summary['mean']:.1f}",
        f"{summary['stderr']:.1f}",
        *(f"{v:.1f}" for v in summary["agent_means"]),
    )
    Console().print(table)


def _write_video(path: Path, frames: list) -> None:
    import cv2

    path.parent.mkdir(parents=True, exist_ok=True)
    h, w = frames[0].shape[:2]
    fourcc = cv2.VideoWriter_fourcc(*("mp4v" if path.suffix.lower() == ".mp4" else "MJPG"))
    writer = cv2.VideoWriter(str(path), fourcc, 8.0, (w, h))
    if not writer.isOpened():
        raise ValueError(f"invalid --video {str(path)!r}: OpenCV cannot write this file here")
    for frame in frames:
        writer.write(frame[:, :, ::-1].copy())
    writer.release()


# -- sweep -------------------------------------------------------------------------------


@click.command("sweep")
@click.option("--er", "er_text", required=True, help="Error rates: a range 0.02..0.05, a list 0.01,0.03 or one.")
@click.option("--step", "er_step", type=float, default=None, help="Step of an --er range [default: 0.01].")
@click.option("--algo", "algo_text", default="a3c,vma3c", show_default=True, help="Algorithms, comma-separated.")
@click.option("--preset", "preset_text", default="two-agent", show_default=True, help="Presets, comma-separated.")
@click.option("--seeds", type=int, default=1, show_default=True, help="Seeds 1..N per combination.")
@click.option("--workers", type=int, default=1, show_default=True, help="Runs in parallel.")
@click.option(
    "--steps", type=int, default=None, help=f"Training steps per run [default: {LearnerConfig().total_steps:,}]."
)
@click.option(
    "--checkpoints", type=int, default=None, help=f"Checkpoints per run [default: {LearnerConfig().checkpoints}]."
)
@click.option(
    "--eval-steps",
    type=int,
    default=None,
    help=f"Evaluation steps per checkpoint [default: {cfgmod.RunConfig().eval_steps:,}].",
)
@click.option("--mode", type=click.Choice(MODES), default=None, help="Learner mode of each run.")
@click.option(
    "--backend",
    type=click.Choice(("local",)),
    default="local",
    show_default=True,
    help="Where runs execute: local subprocesses (a cluster backend plugs in here).",
)
@click.option("--runs-dir", default="runs", show_default=True, help="The registry folder.")
@click.option("--json", "as_json", is_flag=True, help="Print the sweep's runs as JSON at the end.")
def sweep(
    er_text: str,
    er_step: float | None,
    algo_text: str,
    preset_text: str,
    seeds: int,
    workers: int,
    steps: int | None,
    checkpoints: int | None,
    eval_steps: int | None,
    mode: str | None,
    backend: str,
    runs_dir: str,
    as_json: bool,
) -> None:
    """The paper's robustness experiment (E3): one run per preset x algo x ER x seed.

    \b
    Examples:
      vmap sweep --er 0.02..0.05 --algo a3c,vma3c --preset two-agent,three-agent
      vmap sweep --er 0.01,0.03 --seeds 3 --workers 2 --steps 1000000
    """
    from vmap_cli.sweep import LocalBackend, expand, parse_choice_list, parse_float_list

    ers = parse_float_list(er_text, er_step)
    for er in ers:
        if not 0.0 <= er <= 1.0:
            raise ValueError(f"invalid --er value {er:g}: error rates are probabilities in [0, 1]")
    algos = parse_choice_list(algo_text, tuple(cfgmod.ALGOS), "--algo")
    presets = parse_choice_list(preset_text, tuple(PRESETS), "--preset")
    if seeds < 1 or workers < 1:
        raise ValueError(f"invalid --{'seeds' if seeds < 1 else 'workers'} {min(seeds, workers)}: must be >= 1")
    extra: list[str] = []
    for flag, value in (
        ("--steps", steps),
        ("--checkpoints", checkpoints),
        ("--eval-steps", eval_steps),
        ("--mode", mode),
    ):
        if value is not None:
            extra += [flag, str(value)]
    cfgmod.resolve(
        cli_values={
            "learner": {k: v for k, v in (("total_steps", steps), ("checkpoints", checkpoints)) if v is not None},
            "run": {"eval_steps": eval_steps} if eval_steps is not None else {},
        }
    )
    jobs = expand(presets, algos, ers, list(range(1, seeds + 1)), extra)
    registry = _registry(runs_dir)
    spec = {"er": ers, "algo": algos, "preset": presets, "seeds": seeds, "extra": extra}
    sweep_id = registry.create_sweep(spec)
    click.echo(f"sweep {sweep_id}: {len(jobs)} runs, {workers} at a time", err=as_json)
    done = [0]

    def on_done(job: Any, code: int) -> None:
        done[0] += 1
        state = "ok" if code == 0 else f"exit {code}"
        click.echo(f"[{done[0]}/{len(jobs)}] {job.label}: {state}", err=as_json)

    # SIGTERM (a scheduler stopping the sweep) is handled like Ctrl-C: the runs checkpoint.
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    try:
        codes = LocalBackend(workers, runs_dir, sweep_id).run(jobs, on_done)
    except KeyboardInterrupt:
        click.echo(
            f"sweep {sweep_id} interrupted: runs not started were dropped; continue an interrupted run "
            f"with vmap train --resume RUN (vmap runs list --sweep {sweep_id})",
            err=True,
        )
        raise SystemExit(130) from None
    rows = registry.list(sweep=sweep_id)
    if as_json:
        _echo_json([_row_json(r) for r in rows])
    else:
        _print_runs(rows)
        click.echo(f"plot it: vmap plot {sweep_id} --runs-dir {runs_dir}")
    if any(codes):
        raise SystemExit(1)


# -- plot --------------------------------------------------------------------------------


@click.command("plot")
@click.argument("ids", nargs=-1, required=True)
@click.option(
    "--out",
    type=click.Path(file_okay=False),
    default="figures",
    show_default=True,
    help="Folder for the PNG and SVG figures.",
)
@click.option("--runs-dir", default="runs", show_default=True, help="The registry folder.")
def plot(ids: tuple[str, ...], out: str, runs_dir: str) -> None:
    """Draw the paper's figures from the MCAP logs of runs or sweeps.

    One reward-distribution figure per run (Figs. 8, 10), the mean and standard error of
    all runs on one axis (Figs. 9, 11) and, for sweeps, one panel per ER (Figs. 12, 13).

    \b
    Examples:
      vmap plot RUN
      vmap plot A3C_RUN VMA3C_RUN --out figures/e1
      vmap plot SWEEP
    """
    from vmap_cli.plot import plot_distribution, plot_means, plot_sweep, read_curve

    registry = _registry(runs_dir)
    records, sweeps = [], []
    for ident in ids:
        rows = registry.list(sweep=ident)
        if rows:
            sweeps.append(ident)
            records += [registry.get(r.id) for r in rows]
        else:
            records.append(registry.get(ident))
    curves, plotted, skipped = [], [], []
    for record in records:
        if not any(record.path.glob("log*.mcap")):
            skipped.append(f"{record.id} has no log ({record.status})")
            continue
        label = f"{record.algo.upper()} er={record.error_rate:g} s{record.seed}"
        curve = read_curve(record.path, label, record.preset, record.algo, record.error_rate)
        if not curve.steps:
            skipped.append(f"{record.id} has no evaluation in its log yet ({record.status})")
            continue
        curves.append(curve)
        plotted.append(record)
    if not curves:
        raise ValueError(f"nothing to plot: {'; '.join(skipped)}")
    for reason in skipped:  # a sweep still running: plot what is there
        click.echo(f"skipped: {reason}", err=True)
    records = plotted
    out_dir = Path(out)
    written = []
    for record, curve in zip(records, curves, strict=True):
        written += plot_distribution(curve, out_dir, f"distribution-{record.id}")
    written += plot_means(curves, out_dir)
    if sweeps:
        written += plot_sweep(curves, out_dir)
    for path in written:
        click.echo(str(path))


# -- runs --------------------------------------------------------------------------------


@click.group("runs")
def runs() -> None:
    """What the registry holds: list, show and remove runs.

    \b
    Examples:
      vmap runs list --status finished
      vmap runs show RUN --json
      vmap runs rm RUN OTHER_RUN --yes
    """


def _row_json(row: Any) -> dict[str, Any]:
    data = {
        k: getattr(row, k)
        for k in (
            "id",
            "preset",
            "algo",
            "error_rate",
            "seed",
            "status",
            "steps",
            "best_mean",
            "wall_time",
            "sweep",
            "created",
        )
    }
    data["path"] = str(row.path)
    return data


def _print_runs(rows: list) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table()
    for column in ("id", "preset", "algo", "ER", "seed", "status", "steps", "best", "wall time"):
        table.add_column(column, justify="left" if column in ("id", "preset", "algo", "status") else "right")
    for r in rows:
        best = f"{r.best_mean:.1f}" if r.best_mean is not None else "-"
        wall = f"{r.wall_time / 60:.1f} min" if r.wall_time else "-"
        table.add_row(r.id, r.preset, r.algo, f"{r.error_rate:g}", str(r.seed), r.status, f"{r.steps:,}", best, wall)
    Console(width=160).print(table)


@runs.command("list")
@click.option("--preset", type=click.Choice(tuple(PRESETS)), default=None)
@click.option("--algo", type=click.Choice(tuple(cfgmod.ALGOS)), default=None)
@click.option("--status", type=click.Choice(STATUSES), default=None)
@click.option("--sweep", "sweep_id", default=None, help="Only the runs of this sweep.")
@click.option("--er", "error_rate", type=float, default=None, help="Only runs at this error rate.")
@click.option("--runs-dir", default="runs", show_default=True)
@click.option("--json", "as_json", is_flag=True, help="Print a JSON list.")
def runs_list(
    preset: str | None,
    algo: str | None,
    status: str | None,
    sweep_id: str | None,
    error_rate: float | None,
    runs_dir: str,
    as_json: bool,
) -> None:
    """List runs (id, preset, algo, ER, seed, status, steps, best evaluation, wall time).

    \b
    Examples:
      vmap runs list
      vmap runs list --algo vma3c --status finished --json
    """
    rows = _registry(runs_dir).list(preset=preset, algo=algo, status=status, sweep=sweep_id, error_rate=error_rate)
    if as_json:
        _echo_json([_row_json(r) for r in rows])
    else:
        _print_runs(rows)


@runs.command("show")
@click.argument("run_id")
@click.option("--runs-dir", default="runs", show_default=True)
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
def runs_show(run_id: str, runs_dir: str, as_json: bool) -> None:
    """One run: its record, config, checkpoints and evaluations (from its log).

    \b
    Examples:
      vmap runs show RUN
      vmap runs show RUN --json
    """
    record = _registry(runs_dir).get(run_id)
    data = record.to_json()
    data["path"] = str(record.path)
    data["best_mean"] = record.best_mean
    log = read_log(record.path) if any(record.path.glob("log*.mcap")) else None
    data["evaluations"] = [
        {"step": int(m["step"]), "mean": m["mean"], "stderr": m["stderr"]}
        for m in (log.metrics.get("/eval", []) if log else [])
    ]
    ceiling = log.metrics.get("/ceiling", []) if log else []
    data["ceiling"] = ceiling[0]["mean"] if ceiling else None
    if as_json:
        _echo_json(data)
        return
    click.echo(
        f"{record.id}  [{record.status}]  {record.preset} {record.algo} ER {record.error_rate:g} "
        f"seed {record.seed}, {record.steps:,} steps, device {record.device}"
    )
    click.echo(
        f"folder {record.path}   code {record.code.get('commit') or '-'}"
        f"{' (dirty)' if record.code.get('dirty') else ''}"
    )
    if data["ceiling"] is not None:
        click.echo(f"scripted ceiling {data['ceiling']:.1f}")
    for e in data["evaluations"]:
        click.echo(f"  step {e['step']:>10,}  mean {e['mean']:7.1f} ± {e['stderr']:.1f}")


@runs.command("rm")
@click.argument("run_ids", nargs=-1, required=True)
@click.option("--runs-dir", default="runs", show_default=True)
@click.option("--yes", "-y", is_flag=True, help="Do not ask for confirmation.")
def runs_rm(run_ids: tuple[str, ...], runs_dir: str, yes: bool) -> None:
    """Remove runs: their folders (checkpoints, logs) and index rows.

    \b
    Examples:
      vmap runs rm RUN
      vmap runs rm RUN OTHER_RUN --yes
    """
    registry = _registry(runs_dir)
    records = [registry.get(r) for r in run_ids]
    for record in records:
        if record.status == "running":
            raise RegistryError(f"run {record.id} is running (pid {record.pid}); stop it first")
    if not yes and not click.confirm(f"remove {len(records)} run(s) and their checkpoints?", default=False):
        raise SystemExit(1)
    for record in records:
        registry.remove(record.id)
        click.echo(f"removed {record.id}")
