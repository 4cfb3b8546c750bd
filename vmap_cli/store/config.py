"""A run's config: one value (:class:`Config`: run, game and learner settings) with one serialised form.

The three dataclasses (``envs.config.GameConfig``, ``agents.config.LearnerConfig`` and
:class:`RunConfig` here) are the single source: the click options of ``vmap train`` and the
sections of a TOML config file are derived from their fields (:mod:`vmap_cli.cli.options`), and
each option's help is its field's docstring. Precedence: defaults < preset < ``--algo`` <
TOML file < options given on the command line.

:meth:`Config.to_dict` is the serialised form: run.json holds it (the registry's columns,
preset, algo, ER, seed, are read from it), a checkpoint holds its game and learner sections
(``agents.trainer.trainer_state``), and ``config.toml`` in a run folder is the same dict in
TOML, so that ``vmap train --config runs/RUN/config.toml`` reproduces the run.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import os
import tomllib
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

import tomli_w

from agents.config import POLICIES, PPO_DEFAULTS, SEED_LIMIT, LearnerConfig, check_device_name
from agents.curriculum import close_schedule, schedule_text
from envs.config import PRESETS, STATUS_MAPS, GameConfig, check_error_rate, make_config
from envs.validation import ConfigError, check_names, check_types, fail
from vmap_cli.store.paths import check_writable_file

ALGOS = {"a3c": "none", "vma3c": "holder", "ppo": "none", "vmappo": "holder"}
"""An algorithm is a learner with a map mode: A3C and PPO see no map, VMA3C and VMAPPO the holder picture."""
ALGO_LEARNERS = {"a3c": "a2c", "vma3c": "a2c", "ppo": "ppo", "vmappo": "ppo"}
"""The update rule of each algorithm (``learner.learner``); PPO's come with :data:`agents.config.PPO_DEFAULTS`."""
VIDEO_SUFFIXES = (".mp4", ".gif", ".avi")
"""The video formats ``vmap eval --video`` writes, by suffix."""
KEEP_CHECKPOINTS = ("all", "last", "models")
"""Which checkpoints a run keeps (see :func:`vmap_cli.experiment.checkpoints.keep_checkpoints`)."""


@dataclass(frozen=True)
class RunConfig:
    """What a run is, beyond the game and the learner."""

    preset: str = dataclasses.field(default="two-agent", metadata={"choices": tuple(PRESETS)})
    """Factory layout the game starts from: the paper's two-agent and three-agent, or the bigger four-, six- and
    ten-agent (docs/game.md); a game option given beside it overrides the preset's value."""
    algo: str = dataclasses.field(default="vma3c", metadata={"choices": tuple(ALGOS)})
    """a3c or ppo (no map), vma3c or vmappo (the visual communication map; holder unless --comm-map says otherwise):
    the paper's A3C learner or PPO (with CleanRL's ppo_atari settings), each with or without the map."""
    eval_steps: int = 10_000
    """Steps each checkpoint is evaluated over (the paper: 10,000 = 50 episodes)."""
    eval_greedy: bool = False
    """Evaluate with the heads' argmax instead of sampling from them."""
    frames_every: int = 5
    """Log the frames of one evaluation episode at every n-th checkpoint (and the last)."""
    keep_checkpoints: str = dataclasses.field(default="models", metadata={"choices": KEEP_CHECKPOINTS})
    """Which checkpoints stay on disk: models (the latest full; older ones rewritten model-only, which evaluate but do
    not resume, under half the size), last (the latest only) or all (every one full)."""

    def __post_init__(self) -> None:
        check_types(self)
        for name in ("eval_steps", "frames_every"):
            if getattr(self, name) < 1:
                fail(name, getattr(self, name), "must be an integer >= 1")


SECTIONS: dict[str, type] = {"run": RunConfig, "game": GameConfig, "learner": LearnerConfig}


@dataclass(frozen=True)
class EvalConfig:
    """What ``vmap eval`` plays: a checkpoint's network or a reference policy, and how."""

    checkpoint: str | None = None
    """RUN, RUN:STEP or a checkpoint file."""
    policy: str = dataclasses.field(default="model", metadata={"choices": POLICIES})
    """The checkpoint's network, or a reference policy (scripted, random: no checkpoint needed)."""
    steps: int = 10_000
    """Steps to play, in whole episodes (the paper: 10,000 = 50 episodes of 200)."""
    greedy: bool = False
    """Argmax of the actor heads instead of sampling."""
    error_rate: float | None = None
    """Evaluate at another ER than the training one."""
    preset: str | None = dataclasses.field(default=None, metadata={"choices": tuple(PRESETS)})
    """Layout for --policy scripted or random (a checkpoint brings its own) [two-agent when not given]."""
    seed: int = 0
    """Seed of the evaluation games."""
    video: str | None = None
    """Write the first episode to this file (.mp4: H.264, .gif, or .avi: MJPEG)."""
    device: str = "cpu"
    """Torch device for the network (a replay, --run or --sweep: each run's own when not given)."""

    def __post_init__(self) -> None:
        check_types(self)
        if self.steps < 1:
            fail("--steps", self.steps, "must be >= 1")
        if self.error_rate is not None:
            check_error_rate("--error-rate", self.error_rate)
        if not 0 <= self.seed < SEED_LIMIT:
            fail("--seed", self.seed, f"must be in 0..{SEED_LIMIT - 1}")
        check_device_name("--device", self.device)
        if self.video is not None:
            check_writable_file("--video", Path(self.video), VIDEO_SUFFIXES)
        if self.policy == "model" and self.checkpoint is None:
            raise ConfigError("missing --checkpoint: give RUN, RUN:STEP or a file (or --policy scripted / random)")
        if self.policy != "model" and self.checkpoint is not None:
            raise ConfigError(f"invalid --checkpoint with --policy {self.policy}: the reference policies need none")
        if self.policy == "model" and self.preset is not None:
            fail("--preset", self.preset, "a checkpoint plays the layout it was trained on (no --preset)")


def check_learner(algo: str, learner: str) -> None:
    """An algo names its learner; another one given beside it is a mistake, named before the learner's own checks."""
    if learner != ALGO_LEARNERS[algo]:
        named, own = " or ".join(a for a, rule in ALGO_LEARNERS.items() if rule == learner), ALGO_LEARNERS[algo]
        fail(f"learner for algo {algo}", learner, f"{algo} learns with {own} (--algo {named} for {learner})")


@dataclass(frozen=True)
class Config:
    """Everything that defines a run; validated as a whole (the sections must agree)."""

    run: RunConfig
    game: GameConfig
    learner: LearnerConfig

    def __post_init__(self) -> None:
        algo = self.run.algo
        with_map = {"a3c": "vma3c", "ppo": "vmappo"}
        if algo in with_map and self.game.shows_status:
            allowed = f"{algo.upper()} sees no map (none, or blank for the control; --algo {with_map[algo]} for a map)"
            fail(f"comm_map={self.game.comm_map!r} for algo", algo, allowed)
        if algo not in with_map and not self.game.shows_status:
            maps = f"{', '.join(STATUS_MAPS[:-1])} or {STATUS_MAPS[-1]}"
            fail(f"comm_map={self.game.comm_map!r} for algo", algo, f"{algo.upper()} needs a map ({maps})")
        check_learner(algo, self.learner.learner)
        if self.run.eval_steps < self.game.max_steps:
            fail("eval_steps", self.run.eval_steps, f"at least one episode ({self.game.max_steps} steps)")
        learner = self.learner
        updates = max(1, learner.total_steps // learner.steps_per_update)
        if learner.checkpoints > updates:  # a checkpoint every few steps is a typo, and gigabytes of files
            per_update = f"{learner.steps_per_update:,} steps per update (t_max x num_envs)"
            fail(
                "checkpoints",
                learner.checkpoints,
                f"at most {updates} in {learner.total_steps:,} steps at {per_update}",
            )
        if self.learner.mode == "async" and self.learner.device != "cpu":
            fail("device", self.learner.device, "async mode runs its Hogwild workers on the cpu")
        schedule = learner.er_schedule
        if schedule and schedule[-1][1] != self.game.error_rate:
            fail(
                "er_schedule",
                schedule_text(schedule),
                f"must end at the run's error rate {self.game.error_rate:g}, the one its checkpoints are evaluated at",
            )
        if schedule and schedule[-1][0] > learner.total_steps:
            fail("er_schedule", schedule_text(schedule), f"its last step is past the budget ({learner.total_steps:,})")

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """The serialised form: plain JSON values, every field of every section."""
        learner = dataclasses.asdict(self.learner)
        learner["er_schedule"] = [list(point) for point in self.learner.er_schedule]
        return {"run": dataclasses.asdict(self.run), "game": self.game.to_dict(), "learner": learner}

    @classmethod
    def from_dict(cls, data: Any) -> Config:
        """The inverse of :meth:`to_dict`: every section and field must be there (a record is never guessed)."""
        if not isinstance(data, dict) or set(data) != set(SECTIONS):
            fail("config sections", sorted(data) if isinstance(data, dict) else data, f"need {', '.join(SECTIONS)}")
        for section, kind in SECTIONS.items():
            values = data[section]
            if not isinstance(values, dict):
                fail(f"config section [{section}]", values, "must be a table of settings")
            check_names(kind, values, f"config key in [{section}]")
            missing = sorted({f.name for f in dataclasses.fields(kind)} - set(values))
            if missing:
                fail(f"config [{section}]", f"no {missing[0]}", "a recorded config holds every setting")
        game = dict(data["game"])
        game["boxes"] = _boxes(game["boxes"])
        try:
            return cls(RunConfig(**data["run"]), GameConfig(**game), LearnerConfig(**data["learner"]))
        except TypeError as exc:
            raise ConfigError(f"invalid config: {exc}") from None

    def for_this_machine(self) -> Config:
        """This config with ``precision``, ``pipeline`` auto and ``threads`` 0 resolved here: what a new run records."""
        from agents.devices import resolve_device
        from agents.precision import resolve_pipeline, resolve_precision, resolve_threads

        learner = self.learner
        device = resolve_device(learner.device)
        precision = resolve_precision(learner.precision, device)
        threads = 1 if learner.mode == "async" else resolve_threads(learner.threads)  # a worker: one thread
        pipeline = resolve_pipeline(learner.pipeline, device, learner.mode, threads, learner.learner, learner.memory)
        resolved = learner.replace(precision=precision, threads=threads, pipeline=pipeline)
        return dataclasses.replace(self, learner=resolved)

    def machine_notices(self) -> list[str]:
        """What this machine does to a run of this config: slower, or other numbers than where it was recorded.

        Said at every new run, not only for ``--config``: a sweep's cells name their precision on
        the command line, and a bf16 cell on a CPU without bf16 trained at 238 steps/s against fp32's
        1,342 (a 2-core AMD EPYC without AVX-512, one thread) with nothing telling why.
        """
        from agents.devices import resolve_device
        from agents.precision import hardware_bf16

        notices = []
        learner = self.learner
        cores = len(os.sched_getaffinity(0))
        if learner.threads > cores:
            notices.append(
                f"the run asks for {learner.threads} torch threads and this process may use {cores} cores: "
                "the numbers match, the run is slower"
            )
        if learner.precision == "bf16" and not hardware_bf16(resolve_device(learner.device)):
            notices.append(
                "the run trains in bf16 and this machine has no bf16 hardware (AMX, AVX-512 BF16 or a CUDA GPU "
                "with it): torch emulates it, several times slower than fp32, and the numbers may differ from a "
                "machine that has it; --precision auto trains in fp32 here"
            )
        return notices

    def to_toml(self) -> str:
        """TOML has no null: a None (e.g. no reward clipping) is written as the string "none"."""
        data = self.to_dict()
        for section in data.values():
            for key, value in section.items():
                if value is None:
                    section[key] = "none"
        return tomli_w.dumps(data)

    @property
    def label(self) -> str:
        """One line for people: algo, preset, ER, seed, budget and mode."""
        return (
            f"{self.run.algo} {self.run.preset} ER {self.game.error_rate:g} seed {self.learner.seed}, "
            f"{self.learner.total_steps:,} steps, {self.learner.mode}"
        )


@cache
def field_docs(cls: type) -> dict[str, str]:
    """Each field's docstring (the string literal under it in the class body)."""
    tree = ast.parse(inspect.getsource(cls))
    body = tree.body[0].body  # type: ignore[attr-defined]
    docs: dict[str, str] = {}
    for node, after in zip(body, body[1:], strict=False):
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            if isinstance(after, ast.Expr) and isinstance(after.value, ast.Constant):
                docs[node.target.id] = " ".join(str(after.value.value).split())
    return docs


CONFIG_MAX_BYTES = 1 << 20
"""A config file is a few KB; past 1 MiB it is not one (``--config /dev/zero`` must not read forever)."""


def read_toml(path: Path) -> dict[str, dict[str, Any]]:
    """A TOML config file as sections; unknown sections or keys are a ConfigError naming them.

    Only a regular file of at most :data:`CONFIG_MAX_BYTES` is read: a device, a FIFO or a
    huge file is refused before a byte of it is read."""
    try:
        if Path(path).exists() and not Path(path).is_file():
            fail("config", str(path), "not a regular file")
        if Path(path).is_file() and Path(path).stat().st_size > CONFIG_MAX_BYTES:
            fail("config", str(path), f"larger than {CONFIG_MAX_BYTES // 1024} KiB: not a config file")
        data = tomllib.loads(Path(path).read_text())
    except FileNotFoundError:
        fail("config", str(path), "no such file")
    except (IsADirectoryError, PermissionError) as exc:
        fail("config", str(path), f"cannot read it ({exc.strerror})")
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        fail("config", str(path), f"not valid TOML ({exc})")
    for section, values in data.items():
        if section not in SECTIONS or not isinstance(values, dict):
            raise ConfigError(f"invalid config section [{section}] in {path}: allowed: {', '.join(SECTIONS)}")
        known = {f.name for f in dataclasses.fields(SECTIONS[section])}
        for key in values:
            if key not in known:
                allowed = ", ".join(sorted(known))
                raise ConfigError(f"invalid config key {section}.{key} in {path}: allowed: {allowed}")
    return data


NAMED_CHOICES = {f.name for f in dataclasses.fields(LearnerConfig) if "choices" in f.metadata}
"""Learner settings whose values are names (``memory = "none"`` is a choice, not a missing value)."""


def _none(value: Any) -> Any:
    """'none' in a file or on the command line: an optional setting turned off (``reward_clip``)."""
    return None if isinstance(value, str) and value.lower() == "none" else value


def _boxes(boxes: Any) -> Any:
    """TOML and JSON give lists of lists; the game wants tuples (it checks the items itself)."""
    if isinstance(boxes, list | tuple) and all(isinstance(b, list | tuple) for b in boxes):
        return tuple(tuple(b) for b in boxes)
    return boxes


def resolve(
    file_values: dict[str, dict[str, Any]] | None = None, cli_values: dict[str, dict[str, Any]] | None = None
) -> Config:
    """Merge defaults < preset < algo < file < command line into one validated :class:`Config`."""
    merged: dict[str, dict[str, Any]] = {s: {} for s in SECTIONS}
    for layer in (file_values or {}, cli_values or {}):
        for section, values in layer.items():
            check_names(SECTIONS[section], values, f"setting in [{section}]")
            merged[section].update(values)
    run = RunConfig(**merged["run"])
    game_values = dict(merged["game"])
    game_values.setdefault("comm_map", ALGOS[run.algo])
    if "boxes" in game_values:
        game_values["boxes"] = _boxes(game_values["boxes"])
    game = make_config(run.preset, **game_values)
    learner_values = {k: v if k in NAMED_CHOICES else _none(v) for k, v in merged["learner"].items()}
    check_learner(run.algo, learner_values.get("learner", ALGO_LEARNERS[run.algo]))
    if ALGO_LEARNERS[run.algo] == "ppo":  # the algo layer: below the file and the command line
        learner_values = {**PPO_DEFAULTS, **learner_values}
    if "er_schedule" in learner_values:
        learner_values["er_schedule"] = close_schedule(learner_values["er_schedule"], game.error_rate)
    learner = LearnerConfig(**learner_values)
    return Config(run, game, learner)
