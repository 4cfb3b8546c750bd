"""``vmap runs migrate``: the run folders of vmap 0.1 rewritten once in today's formats.

vmap 0.1 wrote, and the readers of this vmap refuse in one line naming this command:

* run.json of ``record_version`` 1: preset, algo, error rate, seed and device stored beside the
  config, the process's start time in clock ticks, a config without the settings added since,
  and neither evaluations nor the scripted ceiling (its log held them alone);
* checkpoints of format 1: the payload without its SHA-256 seal, its config with a ``run``
  section and a ``game_config`` copy;
* ``config.toml`` without the settings added since (``vmap train --config`` would not reproduce the run);
* the index in layout 0 (a ``sweeps`` table beside ``runs``): a cache, rebuilt from the folders.

The folder of a 0.1 run resumed by a later vmap has a layout-2 record and can still hold
format-1 checkpoints (their entries in run.json have no ``kind``: every vmap that records one
seals what it writes): it is migrated the same way. Every other folder is left as it is, a
damaged one included (its readers report it).

Every folder is planned before anything is written: its record converted and validated, each
format-1 checkpoint checked against the SHA-256 its record holds, then read. A folder that
cannot be migrated (a damaged or missing checkpoint, a run still running) refuses the whole
command, with nothing written. Each folder is then written in an order a kill cannot break: the
sealed checkpoints beside the old ones, a journal (``.migrate.json``) of each one's old and
new SHA-256, the old files replaced, config.toml, and run.json, the truth, last; then the
journal goes. Until run.json is replaced a 0.1 record's folder reads as vmap 0.1's (refused,
naming this command), and the next ``migrate`` takes the files already replaced on the
journal's word. The checkpoint files are
replaced under the registry's lock (the index's write transaction); the work before it
(reading, sealing) holds no lock, so that runs training beside it are not kept waiting.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from agents.checkpoint import (
    CheckpointError,
    atomic_write,
    checkpoint_kind,
    load_format_1,
    save_checkpoint,
    stored_format,
)
from agents.trainer import checkpoint_config
from envs.config import GameConfig
from envs.validation import ConfigError
from vmap_cli.store import provenance
from vmap_cli.store.files import atomic_write_json, sha256_file
from vmap_cli.store.index import LAYOUT_VERSION, RunIndex, stored_layout
from vmap_cli.store.logformat import LogError, plain, segment_paths
from vmap_cli.store.logread import read_log
from vmap_cli.store.record import RECORD_VERSION, RegistryError, RunRecord, with_added_settings
from vmap_cli.store.registry import Registry

V1_COPIES = ("preset", "algo", "error_rate", "seed", "device")
"""What a vmap 0.1 record stored beside its config, which holds them all."""
V1_LEARNER = {"precision": "fp32", "threads": 0, "optimizer": "rmsprop", "reward_scale": 1.0}
"""Learner settings vmap 0.1 had not, at what it did: fp32, a thread per core, PyTorch's RMSProp, rewards as
they came (the settings added to layout 2 since, :func:`with_added_settings`, come on top)."""
JOURNAL = ".migrate.json"
"""In a run folder being migrated: each replaced checkpoint's old and new SHA-256, by its path in run.json."""


class Refused(RegistryError):
    """A run folder that cannot be migrated as it is; the message says why."""


@dataclass
class RunMigration:
    """One run folder's migration: what it becomes and what changes, planned before anything is written."""

    run_id: str
    folder: Path
    source: bytes
    """run.json as it was planned from (a run.json changed since is not overwritten)."""
    record: RunRecord
    """The record it becomes; the SHA-256 and size of the checkpoints it seals are filled in when they are."""
    seal: dict[str, Path] = field(default_factory=dict)
    """Format-1 checkpoints to seal: the file of each, by its path in run.json."""
    journal: dict[str, dict[str, str]] = field(default_factory=dict)
    """The entries of a migration cut short whose files were replaced (kept until run.json is)."""
    toml: str | None = None
    """config.toml's new text (None: it is current)."""
    changes: list[str] = field(default_factory=list)


@dataclass
class MigrationReport:
    """What ``vmap runs migrate`` did, or would do (``dry_run``)."""

    root: Path
    dry_run: bool
    migrated: list[RunMigration]
    current: int
    """Run folders already in today's formats (or not vmap 0.1's to change)."""
    index: str | None
    """What happened to the index (None: nothing)."""

    def lines(self) -> list[str]:
        """The report, one line a run, the index's, then a summary."""
        verb = "would migrate" if self.dry_run else "migrated"
        out = [f"{verb} {m.run_id}: {'; '.join(m.changes)}" for m in self.migrated]
        if self.index is not None:
            out.append(f"index: {self.index}")
        if not self.migrated and self.index is None:
            out.append(f"nothing to migrate in {self.root}: {self.current} run folder(s), all in today's formats")
        elif self.dry_run:
            out.append(f"dry run: {len(self.migrated)} run(s) to migrate, {self.current} current; nothing written")
        else:
            out.append(f"{len(self.migrated)} run(s) migrated, {self.current} already in today's formats")
        return out


def run_folders(root: Path) -> list[Path]:
    """The run folders under ``root``, as :meth:`Registry.reindex` finds them."""
    return [
        c for c in sorted(root.iterdir()) if c.is_dir() and not c.name.startswith(".") and (c / "run.json").is_file()
    ]


def migrate_registry(root: Path, dry_run: bool = False) -> MigrationReport:
    """Migrate every vmap 0.1 run folder under ``root`` (``dry_run``: plan only); a refusal writes nothing."""
    root = Path(root).absolute()
    if not root.is_dir():
        raise RegistryError(f"no registry at {root}: the folder does not exist (see --runs-dir)")
    folders = run_folders(root)
    plans: list[RunMigration] = []
    refusals: list[str] = []
    for folder in folders:
        try:
            plan = plan_run(folder)
        except Refused as exc:
            refusals.append(str(exc))
            continue
        if plan is not None:
            plans.append(plan)
    if refusals:
        more = f" ({len(refusals) - 1} more folder(s) refused too)" if len(refusals) > 1 else ""
        raise Refused(f"{refusals[0]}{more}; nothing was written")
    layout = stored_layout(root / "index.sqlite")
    index_note = None
    if layout is not None and layout != LAYOUT_VERSION:
        index_note = f"layout {layout}, {'would be rebuilt' if dry_run else 'rebuilt'} from the run folders"
    report = MigrationReport(root, dry_run, plans, len(folders) - len(plans), index_note)
    if dry_run or (not plans and index_note is None):
        return report
    index = RunIndex(root / "index.sqlite")  # the registry's lock; an index of another layout is emptied here
    for plan in plans:
        apply(plan, index)
    registry = Registry(root)
    registry.reconcile()  # the rows of every readable folder, the migrated ones included
    return report


# Planning ----------------------------------------------------------------------------------------
def plan_run(folder: Path) -> RunMigration | None:
    """What migrating ``folder`` changes (None: nothing); a folder that cannot be migrated is :class:`Refused`."""
    source = (folder / "run.json").read_bytes()
    try:
        data = json.loads(source)
    except ValueError:
        data = None
    journal = _read_journal(folder)
    version = data.get("record_version") if isinstance(data, dict) else None
    if version == 1:
        plan = _plan_v1(folder, source, data)
    elif version == RECORD_VERSION:
        try:
            record = RunRecord.from_json(data, folder)
        except RegistryError:
            return None  # a damaged layout-2 record is not vmap 0.1's: its readers report it
        plan = RunMigration(record.id, folder, source, record)
    else:
        return None  # not a record of vmap 0.1, nor of today: its readers report it
    plan.journal = {path: entry for path, entry in journal.items() if _replaced(plan.record, path, entry)}
    _plan_checkpoints(plan, strict=version == 1)
    if version != 1 and not plan.seal and not plan.journal and not (folder / JOURNAL).exists():
        return None
    _check_not_running(plan, data.get("pid_start") if version == 1 else None)
    if not plan.record.evaluations or plan.record.ceiling is None:
        _take_from_log(plan)
    toml = plan.record.config.to_toml()
    if _read_text(folder / "config.toml") != toml:
        plan.toml = toml
        plan.changes.append("config.toml rewritten with every setting")
    if plan.journal:
        plan.changes.append(f"{len(plan.journal)} checkpoint(s) sealed by a migration cut short, taken as they are")
    elif (folder / JOURNAL).exists() and version != 1 and not plan.seal:
        plan.changes.append("the journal of a migration cut short after its run.json was written removed")
    return plan


def _plan_v1(folder: Path, source: bytes, data: dict[str, Any]) -> RunMigration:
    """A record of layout 1 as layout 2: the copies beside the config dropped, the settings it lacked added."""
    if data.get("id") != folder.name:
        raise Refused(f"cannot migrate run folder {folder}: its run.json names run {data.get('id')!r}")
    config = data.get("config")
    if not isinstance(config, dict) or not all(isinstance(config.get(s), dict) for s in ("run", "learner")):
        raise Refused(f"cannot migrate run {folder.name}: its run.json holds no run and learner settings")
    completed = with_added_settings({**config, "learner": {**V1_LEARNER, **config["learner"]}})
    converted = {k: v for k, v in data.items() if k not in V1_COPIES}
    converted.update(config=completed, pid_start=None, record_version=RECORD_VERSION)  # 0.1's start: clock ticks
    try:
        record = RunRecord.from_json(converted, folder)
    except RegistryError as exc:
        raise Refused(f"cannot migrate run {folder.name}: {exc}") from None
    added = [f"{k}={v}" for s in ("run", "learner") for k, v in completed[s].items() if k not in config[s]]
    changes = [f"run.json in layout {RECORD_VERSION} (vmap 0.1's settings as it ran: {', '.join(added)})"]
    return RunMigration(record.id, folder, source, record, changes=changes)


def _plan_checkpoints(plan: RunMigration, strict: bool) -> None:
    """Find the format-1 checkpoints to seal, each checked; ``strict`` (a 0.1 record): every one must be."""
    run = plan.record
    for entry in run.checkpoints:
        name = entry["path"]
        file = _checkpoint_file(plan.folder, name)
        if name in plan.journal or (not strict and "kind" in entry):  # registered with a kind: by a vmap that seals
            continue
        if not file.is_file():
            if strict:
                raise Refused(f"cannot migrate run {run.id}: its checkpoint {name} is missing")
            continue
        version = stored_format(file)
        if version != 1:
            if strict:
                what = f"format {version}" if version is not None else "unreadable"
                raise Refused(f"cannot migrate run {run.id}: its checkpoint {name} is not vmap 0.1's ({what})")
            continue
        if sha256_file(file) != entry["sha256"]:
            raise Refused(f"cannot migrate run {run.id}: its checkpoint {name} does not match its SHA-256 (damaged)")
        try:
            state = load_format_1(file)
            game = GameConfig.from_dict(state["config"]["game"])
        except (CheckpointError, ConfigError, TypeError) as exc:
            raise Refused(f"cannot migrate run {run.id}: {exc}") from None
        if game != run.config.game:
            raise Refused(f"cannot migrate run {run.id}: its checkpoint {name} is of another game than the run")
        if checkpoint_kind(state) != "full":
            raise Refused(f"cannot migrate run {run.id}: its checkpoint {name} is not a full one, as 0.1 wrote")
        plan.seal[name] = file
    if plan.seal:
        plan.changes.append(f"{len(plan.seal)} checkpoint(s) sealed with their SHA-256 (format 1 -> 2)")


def _check_not_running(plan: RunMigration, ticks: Any) -> None:
    """A run whose process may still write its folder is refused; one marked running whose process is gone is
    marked failed, as every command marks such a run (``ticks``: a 0.1 record's start time of its process)."""
    record = plan.record
    if record.status != "running" or record.pid is None:
        return
    if record.hostname != provenance.hostname():
        raise Refused(
            f"cannot migrate run {record.id}: it is marked running on host {record.hostname}; migrate it once it ends"
        )
    alive = provenance.pid_alive(record.pid, record.pid_start)
    if alive and ticks is not None:
        alive = _start_ticks(record.pid) == ticks
    if alive:
        raise Refused(f"cannot migrate run {record.id}: it is running (pid {record.pid}); migrate it once it ends")
    record.status, record.ended = "failed", datetime.now(UTC).isoformat(timespec="seconds")
    plan.changes.append("marked failed: its process is gone")


def _start_ticks(pid: int) -> int | None:
    """A process's start time as vmap 0.1 recorded it: clock ticks since boot (field 22 of /proc/PID/stat)."""
    try:
        return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[19])
    except (OSError, IndexError, ValueError):
        return None


def _take_from_log(plan: RunMigration) -> None:
    """The evaluations and the ceiling that run.json lacks, from the log that held them alone in vmap 0.1."""
    record = plan.record
    if not segment_paths(plan.folder):
        return
    try:
        metrics = read_log(plan.folder).metrics
    except LogError as exc:
        plan.changes.append(f"no evaluations taken from the log, which cannot be read ({exc})")
        return
    taken = []
    if not record.evaluations:
        by_step = {int(m["step"]): m for m in metrics.get("/eval", [])}  # a step evaluated twice: the later one
        keys = ("mean", "stderr", "agent_means", "episode_rewards")
        record.evaluations = [plain({"step": s, **{k: by_step[s].get(k) for k in keys}}) for s in sorted(by_step)]
        if record.evaluations:
            taken.append(f"{len(record.evaluations)} evaluation(s)")
    ceiling = metrics.get("/ceiling", [])
    if record.ceiling is None and ceiling:
        record.ceiling = plain({"mean": ceiling[0]["mean"], "stderr": ceiling[0].get("stderr")})
        taken.append("the scripted ceiling")
    if taken:
        plan.changes.append(f"{' and '.join(taken)} copied from the log into run.json")


def _replaced(record: RunRecord, path: str, entry: Any) -> bool:
    """Whether the journal's ``entry`` is a checkpoint of ``record`` already replaced by its sealed file."""
    registered = next((c for c in record.checkpoints if c["path"] == path), None)
    if registered is None or not isinstance(entry, dict) or entry.get("from") != registered["sha256"]:
        return False
    file = _checkpoint_file(record.path, path)
    if not file.is_file() or sha256_file(file) != entry.get("to"):
        return False
    registered.update(sha256=entry["to"], size=file.stat().st_size, kind="full")
    return True


# Writing -----------------------------------------------------------------------------------------
def apply(plan: RunMigration, index: RunIndex) -> None:
    """Write one planned folder: sealed files beside, the journal, the replacements, config.toml, run.json."""
    record = plan.record
    sealed: dict[str, Path] = {}
    try:
        for name, file in plan.seal.items():  # the heavy part, with no lock held
            state = load_format_1(file)
            payload = {k: v for k, v in state.items() if k not in ("format", "game_config")}
            payload["config"] = checkpoint_config(record.config.game, record.config.learner)
            sealed[name] = save_checkpoint(file.with_name(f".{file.name}.sealed"), payload)
        hashes = {name: sha256_file(path) for name, path in sealed.items()}
        with index.write():
            if (plan.folder / "run.json").read_bytes() != plan.source:
                raise Refused(
                    f"cannot migrate run {plan.run_id}: its run.json changed while it was being migrated; "
                    "run `vmap runs migrate` again"
                )
            old = {c["path"]: c["sha256"] for c in record.checkpoints}
            journal = {**plan.journal, **{name: {"from": old[name], "to": hashes[name]} for name in sealed}}
            if sealed:
                atomic_write_json(plan.folder / JOURNAL, journal)
            for name, path in sealed.items():
                os.replace(path, plan.seal[name])
            for entry in record.checkpoints:
                if entry["path"] in sealed:
                    entry.update(sha256=hashes[entry["path"]], size=plan.seal[entry["path"]].stat().st_size)
                    entry["kind"] = "full"
            if plan.toml is not None:
                text = plan.toml.encode()
                atomic_write(plan.folder / "config.toml", lambda f: f.write(text))
            atomic_write_json(plan.folder / "run.json", record.to_json())
            (plan.folder / JOURNAL).unlink(missing_ok=True)
    finally:
        for path in sealed.values():
            path.unlink(missing_ok=True)


# Helpers -----------------------------------------------------------------------------------------
def _checkpoint_file(folder: Path, path: str) -> Path:
    """A checkpoint's file: run.json names it relative to the run folder, or absolute."""
    return Path(path) if Path(path).is_absolute() else folder / path


def _read_journal(folder: Path) -> dict[str, Any]:
    try:
        data = json.loads((folder / JOURNAL).read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def _read_text(path: Path) -> str | None:
    try:
        return path.read_text()
    except OSError:
        return None
