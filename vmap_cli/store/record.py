"""A run's record, ``run.json``: the truth about one run, from which everything else is rebuilt.

The record holds the run's :class:`~vmap_cli.store.config.Config` once; what the index lists of a
run (preset, algo, error rate, seed, device) is read from it, never stored beside it.
A record of vmap 0.1 (``record_version`` 1) is refused with one line naming ``vmap runs migrate``
(:mod:`vmap_cli.store.migrate`), which rewrites it in this layout once. A run setting added
since this layout (``keep_checkpoints``, ``er_schedule``) gets, in a record without it, the value
that says what that run did (:data:`ADDED_RUN_SETTINGS`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from agents.checkpoint_format import KINDS as CHECKPOINT_KINDS
from agents.checkpoint_format import MIGRATE
from envs.validation import ConfigError
from vmap_cli.store.config import Config
from vmap_cli.store.schedule import checkpoint_steps, unevaluated_checkpoints

STATUSES = ("running", "finished", "failed", "interrupted")
"""Every status a run can have; all but ``running`` are final."""
RECORD_VERSION = 2
"""Version of the run.json layout, stored in it as ``record_version``."""
ADDED_RUN_SETTINGS = {"keep_checkpoints": "all"}
"""Run settings added to version 2 records since it was first written: what a record without them did."""
ADDED_GAME_SETTINGS = {"observation_radius": 0}
"""Game settings added to version 2 records since: what a record without them did (every robot saw the whole)."""
ADDED_LEARNER_SETTINGS = {
    "er_schedule": [],
    "pipeline": "off",
    "learner": "a2c",
    "adam_eps": 1e-5,
    "gae_lambda": 0.95,
    "ppo_epochs": 4,
    "ppo_minibatches": 4,
    "ppo_clip": 0.1,
    "ppo_clip_value": True,
    "normalize_advantages": True,
    "memory": "none",
}
"""Learner settings added to version 2 records since: what a record without them did (no curriculum, play then
learn, the A2C update; PPO's settings at their defaults, unused by it; no memory)."""


class RegistryError(Exception):
    """A registry problem a user can act on: unknown run, corrupt record or checkpoint, bad argument."""


class UnknownRun(RegistryError):
    """No run of that id in the registry."""


class CorruptRecord(RegistryError):
    """A run.json that cannot be read or does not hold a valid record."""


class OutdatedRecord(CorruptRecord):
    """A run.json of vmap 0.1 (``record_version`` 1): unreadable here until ``vmap runs migrate`` rewrites it.

    A kind of corrupt record to the commands that may act on one all the same (``vmap runs rm``)."""


@dataclass
class RunRecord:
    """A run, as stored in its ``run.json`` (all fields but ``path``)."""

    id: str
    config: Config
    created: str
    """UTC time of creation, ISO 8601."""
    status: str = "running"
    steps: int = 0
    """Environment steps done so far."""
    best_mean: float | None = None
    """Best evaluation mean so far."""
    started: str | None = None
    ended: str | None = None
    wall_time: float | None = None
    """Seconds of run time (set by the runner; ended - started when it sets none)."""
    sweep: str | None = None
    pid: int | None = None
    hostname: str | None = None
    pid_start: float | None = None
    """Start time of ``pid`` (seconds since the epoch), to tell a reused pid apart."""
    code: dict[str, Any] = field(default_factory=dict)
    """``commit`` and ``dirty``, see :func:`vmap_cli.store.provenance.code_version`."""
    versions: dict[str, str | None] = field(default_factory=dict)
    machines: list[dict[str, Any]] = field(default_factory=list)
    """Each machine that trained the run, in order (:func:`vmap_cli.store.provenance.machine`): one, unless it was
    resumed on another kind. A record written before machines were recorded has none."""
    checkpoints: list[dict[str, Any]] = field(default_factory=list)
    """One entry per checkpoint: ``path`` (relative to the run folder), ``step``, ``sha256``, ``size`` and ``kind``.

    ``kind`` is ``full`` (resumable) or ``model`` (weights only, see ``--keep-checkpoints``); an
    entry without one, written before it existed, is full."""
    evaluations: list[dict[str, Any]] = field(default_factory=list)
    """One per evaluated checkpoint: ``step``, ``mean``, ``stderr``, ``agent_means``, ``episode_rewards``.

    The log holds them too; here one damaged log cannot lose a result."""
    ceiling: dict[str, Any] | None = None
    """The scripted policy's evaluation (``mean``, ``stderr``), logged on ``/ceiling`` too."""
    record_version: int = RECORD_VERSION
    path: Path = field(default=Path(), compare=False)
    """The run folder (not stored)."""

    # What the index lists, read from the config ------------------------------------------------
    @property
    def preset(self) -> str:
        return self.config.run.preset

    @property
    def algo(self) -> str:
        return self.config.run.algo

    @property
    def error_rate(self) -> float:
        return self.config.game.error_rate

    @property
    def seed(self) -> int:
        return self.config.learner.seed

    @property
    def device(self) -> str:
        return self.config.learner.device

    def unevaluated_checkpoints(self) -> list[int]:
        """Steps of the run's scheduled checkpoints that are saved but have no evaluation (a kill between the two)."""
        learner = self.config.learner
        return [
            step
            for _, step in unevaluated_checkpoints(
                checkpoint_steps(learner.total_steps, learner.checkpoints),
                (c["step"] for c in self.checkpoints),
                (e["step"] for e in self.evaluations),
            )
        ]

    def index_row(self) -> dict[str, Any]:
        """The run's row in the index: its columns, all derived from this record."""
        names = ("id", "created", "preset", "algo", "error_rate", "seed", "status", "steps", "best_mean")
        return {name: getattr(self, name) for name in (*names, "wall_time", "sweep", "pid", "hostname")}

    # run.json ------------------------------------------------------------------------------------
    def to_json(self) -> dict[str, Any]:
        """The run.json content."""
        data = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "path"}
        data["config"] = self.config.to_dict()
        return data

    @classmethod
    def from_json(cls, data: Any, path: Path) -> RunRecord:
        """Check and load a run.json content: a malformed one is a ``RegistryError``, 0.1's an ``OutdatedRecord``."""
        where = path / "run.json"
        if not isinstance(data, dict) or not {"id", "config", "created", "record_version"} <= data.keys():
            raise CorruptRecord(f"corrupt run record {where}: missing fields")
        version = data["record_version"]
        if version == 1:
            raise OutdatedRecord(f"run record {where} was {MIGRATE} (record_version 1)")
        if version != RECORD_VERSION:
            raise RegistryError(f"run record {where} has layout version {version!r}: this vmap reads {RECORD_VERSION}")
        if data.get("status") not in STATUSES:
            raise CorruptRecord(f"corrupt run record {where}: bad status {data.get('status')!r}")
        values = {k: v for k, v in data.items() if k in {f.name for f in fields(cls)} - {"path"}}
        data = {**data, "config": with_added_settings(data["config"])}
        try:
            values["config"] = Config.from_dict(data["config"])
        except ConfigError as exc:
            raise CorruptRecord(f"corrupt run record {where}: its config is not valid ({exc})") from None
        record = cls(**values, path=path)
        record._check(where)
        return record

    def _check(self, where: Path) -> None:
        """Field types that a hand-edited run.json could get wrong, which later code would trust."""
        problems = [
            ("steps", isinstance(self.steps, int) and not isinstance(self.steps, bool) and self.steps >= 0),
            ("best_mean", self.best_mean is None or isinstance(self.best_mean, int | float)),
            ("wall_time", self.wall_time is None or isinstance(self.wall_time, int | float)),
            ("checkpoints", isinstance(self.checkpoints, list) and all(_is_entry(c) for c in self.checkpoints)),
            ("sweep", self.sweep is None or isinstance(self.sweep, str)),
            ("evaluations", isinstance(self.evaluations, list) and all(_is_evaluation(e) for e in self.evaluations)),
            ("ceiling", self.ceiling is None or (isinstance(self.ceiling, dict) and _number(self.ceiling.get("mean")))),
            ("machines", isinstance(self.machines, list) and all(_is_machine(m) for m in self.machines)),
            ("pid", self.pid is None or (isinstance(self.pid, int) and not isinstance(self.pid, bool))),
        ]
        for name, ok in problems:
            if not ok:
                raise CorruptRecord(f"corrupt run record {where}: bad {name} {getattr(self, name)!r}")


def with_added_settings(config: Any) -> Any:
    """A record written before a setting existed did what its value for them says (every checkpoint kept, ...)."""
    if isinstance(config, dict) and isinstance(config.get("run"), dict):
        config = {**config, "run": {**ADDED_RUN_SETTINGS, **config["run"]}}
    if isinstance(config, dict) and isinstance(config.get("game"), dict):
        config = {**config, "game": {**ADDED_GAME_SETTINGS, **config["game"]}}
    if isinstance(config, dict) and isinstance(config.get("learner"), dict):
        config = {**config, "learner": {**ADDED_LEARNER_SETTINGS, **config["learner"]}}
    return config


def _number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _is_evaluation(entry: Any) -> bool:
    """An evaluation: its step, and mean and stderr (null where they were not finite)."""
    return (
        isinstance(entry, dict)
        and isinstance(entry.get("step"), int)
        and all(entry.get(k) is None or _number(entry.get(k)) for k in ("mean", "stderr"))
    )


def _is_machine(entry: Any) -> bool:
    return isinstance(entry, dict) and isinstance(entry.get("id"), str)


def machine_ids(record: RunRecord) -> str | None:
    """The short ids of the machines that trained the run, ``+``-joined in order (None: not recorded)."""
    return "+".join(dict.fromkeys(m["id"] for m in record.machines)) or None


def _is_entry(entry: Any) -> bool:
    """A checkpoint entry: path, step, SHA-256, size and kind (none: full), each of its type."""
    return (
        isinstance(entry, dict)
        and isinstance(entry.get("path"), str)
        and isinstance(entry.get("step"), int)
        and isinstance(entry.get("sha256"), str)
        and isinstance(entry.get("size"), int)
        and entry.get("kind", "full") in CHECKPOINT_KINDS
    )


@dataclass(frozen=True)
class RunRow:
    """A run as the index lists it: the columns of ``runs/index.sqlite`` and the folder."""

    id: str
    created: str
    preset: str
    algo: str
    error_rate: float
    seed: int
    status: str
    steps: int
    best_mean: float | None
    wall_time: float | None
    sweep: str | None
    pid: int | None
    hostname: str | None
    path: Path

    def to_json(self) -> dict[str, Any]:
        data = {f.name: getattr(self, f.name) for f in fields(self) if f.name not in ("pid", "hostname")}
        data["path"] = str(self.path)
        return data
