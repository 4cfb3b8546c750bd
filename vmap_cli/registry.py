"""The registry of runs: one self-describing folder per run, and an SQLite index to list them fast.

Layout under the root (``runs/`` by default)::

    runs/
      index.sqlite                 the index: tables ``runs`` and ``sweeps`` (a cache, see below)
      sweeps/<sweep_id>.json       a sweep's spec
      <run_id>/
        run.json                   the run record (:class:`RunRecord`): the truth about the run
        checkpoints/               checkpoint files, registered in run.json with step and SHA-256
        log.mcap, log-1.mcap ...   the MCAP log (see :mod:`vmap_cli.log`)

``run.json`` is the truth and the index a copy of some of its fields for ``vmap runs list``;
:meth:`Registry.reindex` rebuilds the index from the folders. Run ids read as
``<UTC time>-<preset>-<algo>-er<error rate>-s<seed>``, with ``-<4 hex>`` added when taken.

Several processes (a sweep's workers, a ``vmap runs list`` beside them) may write at once. Every
write runs inside one ``BEGIN IMMEDIATE`` transaction of the index (WAL mode, a busy timeout), and
``run.json`` is read, changed and atomically replaced (temp file + ``os.replace``) while that
transaction holds the write lock: the index doubles as the registry's lock, so no update is lost.
A run folder is built under a temporary name and renamed into place, so a failed creation leaves
neither a folder nor an index row.

A process killed with SIGKILL cannot mark its run: :meth:`Registry.mark_stale`, which the next
command calls, turns ``running`` runs of this host whose process is gone into ``failed``.
"""

from __future__ import annotations

import builtins
import hashlib
import json
import os
import platform
import re
import secrets
import shutil
import socket
import sqlite3
import subprocess
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field, fields
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path
from typing import Any

from agents.checkpoint import atomic_write

STATUSES = ("running", "finished", "failed", "interrupted")
"""Every status a run can have; all but ``running`` are final."""
RECORD_VERSION = 1
"""Version of the run.json layout, stored in it as ``record_version``."""
BUSY_TIMEOUT_MS = 30_000
RUN_ID_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")
PROJECT_DIR = Path(__file__).resolve().parent.parent

INDEX_SCHEMA = """
CREATE TABLE IF NOT EXISTS runs (
    id TEXT PRIMARY KEY,
    created TEXT NOT NULL,
    preset TEXT NOT NULL,
    algo TEXT NOT NULL,
    error_rate REAL NOT NULL,
    seed INTEGER NOT NULL,
    status TEXT NOT NULL,
    steps INTEGER NOT NULL DEFAULT 0,
    best_mean REAL,
    wall_time REAL,
    sweep TEXT,
    pid INTEGER,
    hostname TEXT
);
CREATE INDEX IF NOT EXISTS runs_sweep ON runs (sweep);
CREATE TABLE IF NOT EXISTS sweeps (
    id TEXT PRIMARY KEY,
    created TEXT NOT NULL,
    name TEXT,
    spec TEXT NOT NULL
);
"""
INDEX_COLUMNS = ("id", "created", "preset", "algo", "error_rate", "seed", "status", "steps", "best_mean")
INDEX_COLUMNS += ("wall_time", "sweep", "pid", "hostname")


class RegistryError(Exception):
    """A registry problem a user can act on: unknown run, corrupt record or checkpoint, bad argument."""


# Records --------------------------------------------------------------------------------------
@dataclass
class RunRecord:
    """A run, as stored in its ``run.json`` (all fields but ``path``)."""

    id: str
    preset: str
    algo: str
    error_rate: float
    seed: int
    config: dict[str, Any]
    """The resolved config, as plain JSON values."""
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
    pid_start: int | None = None
    """Start time of ``pid`` in clock ticks since boot (Linux), to tell a reused pid apart."""
    device: str = "cpu"
    code: dict[str, Any] = field(default_factory=dict)
    """``commit`` and ``dirty``, see :func:`code_version`."""
    versions: dict[str, str | None] = field(default_factory=dict)
    checkpoints: list[dict[str, Any]] = field(default_factory=list)
    """One entry per checkpoint: ``path`` (relative to the run folder), ``step``, ``sha256``, ``size``."""
    record_version: int = RECORD_VERSION
    path: Path = field(default=Path(), compare=False)
    """The run folder (not stored)."""

    def to_json(self) -> dict[str, Any]:
        """The run.json content."""
        data = asdict(self)
        del data["path"]
        return data

    @classmethod
    def from_json(cls, data: Any, path: Path) -> RunRecord:
        """Check and load a run.json content; a malformed one raises ``RegistryError``."""
        names = {f.name for f in fields(cls)} - {"path"}
        required = {"id", "preset", "algo", "error_rate", "seed", "config", "created"}
        if not isinstance(data, dict) or not required <= data.keys():
            raise RegistryError(f"corrupt run record {path / 'run.json'}: missing fields")
        if data.get("status") not in STATUSES or not isinstance(data["config"], dict):
            raise RegistryError(f"corrupt run record {path / 'run.json'}: bad status or config")
        return cls(**{k: v for k, v in data.items() if k in names}, path=path)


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


# Environment helpers --------------------------------------------------------------------------
def _git(args: list[str], cwd: Path) -> str | None:
    try:
        out = subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True, timeout=10, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout if out.returncode == 0 else None


def code_version(project_dir: Path = PROJECT_DIR) -> dict[str, Any]:
    """``{"commit": sha or None, "dirty": bool or None}`` of the project's git tree; never raises."""
    commit = _git(["rev-parse", "HEAD"], project_dir)
    if commit is None:
        return {"commit": None, "dirty": None}
    status = _git(["status", "--porcelain"], project_dir)
    return {"commit": commit.strip(), "dirty": None if status is None else bool(status.strip())}


def library_versions() -> dict[str, str | None]:
    """Versions of Python and the libraries a result depends on (None: not installed)."""
    versions: dict[str, str | None] = {"python": platform.python_version()}
    for name in ("torch", "numpy", "gymnasium"):
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return versions


def _now() -> datetime:
    return datetime.now(UTC)


def _iso(moment: datetime) -> str:
    return moment.isoformat(timespec="seconds")


def _process_start(pid: int) -> int | None:
    """Start time of process ``pid`` in clock ticks since boot, from /proc (None elsewhere or if gone)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
        # The command name (field 2) may hold spaces and parentheses: split after its last ')'.
        return int(stat.rsplit(")", 1)[1].split()[19])
    except (OSError, IndexError, ValueError):
        return None


def pid_alive(pid: int, start: int | None = None) -> bool:
    """Whether process ``pid`` runs on this host (and, if ``start`` is known, is the same process)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass  # alive, owned by someone else
    if start is not None:
        now = _process_start(pid)
        return now is None or now == start
    return True


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "-", text).strip("-") or "x"


def _atomic_write_json(path: Path, data: Any) -> None:
    """Write ``data`` as JSON to ``path`` so that readers see the old or the new file, never half of one."""
    text = json.dumps(data, indent=2, allow_nan=False) + "\n"
    atomic_write(path, lambda f: f.write(text.encode()))


def sha256_file(path: Path) -> str:
    """Hex SHA-256 of a file, read in 1 MiB blocks."""
    digest = hashlib.sha256()
    with open(path, "rb") as stream:
        while block := stream.read(1 << 20):
            digest.update(block)
    return digest.hexdigest()


# The registry ---------------------------------------------------------------------------------
class Registry:
    """Run folders and their index under ``root``; safe to use from several processes at once."""

    def __init__(self, root: str | Path = "runs") -> None:
        self.root = Path(root).absolute()  # run paths stay valid if the cwd changes
        self.root.mkdir(parents=True, exist_ok=True)
        self.index_path = self.root / "index.sqlite"
        with self._connect() as conn:
            conn.execute("PRAGMA journal_mode=WAL")
            conn.executescript(INDEX_SCHEMA)

    # Connections ----------------------------------------------------------------------------
    @contextmanager
    def _connect(self) -> Iterator[sqlite3.Connection]:
        """A fresh connection per operation: cheap, and safe across fork and threads."""
        conn = sqlite3.connect(self.index_path, timeout=BUSY_TIMEOUT_MS / 1000, isolation_level=None)
        try:
            conn.execute(f"PRAGMA busy_timeout={BUSY_TIMEOUT_MS}")
            conn.execute("PRAGMA synchronous=NORMAL")  # durable enough in WAL mode, far fewer fsyncs
            conn.row_factory = sqlite3.Row
            yield conn
        finally:
            conn.close()

    @contextmanager
    def _write(self) -> Iterator[sqlite3.Connection]:
        """One write transaction, holding the registry's write lock from its first statement."""
        with self._connect() as conn:
            conn.execute("BEGIN IMMEDIATE")
            try:
                yield conn
            except BaseException:
                conn.execute("ROLLBACK")
                raise
            conn.execute("COMMIT")

    # Runs -----------------------------------------------------------------------------------
    def create_run(
        self,
        config: dict[str, Any],
        preset: str,
        algo: str,
        error_rate: float,
        seed: int,
        sweep: str | None = None,
        device: str = "cpu",
        pid: int | None = None,
        files: dict[str, str] | None = None,
    ) -> RunRecord:
        """Register a new ``running`` run of this process (or ``pid``) and create its folder.

        ``files`` (name -> text, e.g. the run's ``config.toml``) are written into the folder
        before it appears, so a run folder is never seen half made.
        """
        now = _now()
        pid = os.getpid() if pid is None else pid
        record = RunRecord(
            id="",
            preset=preset,
            algo=algo,
            error_rate=float(error_rate),
            seed=int(seed),
            config=config,
            created=_iso(now),
            started=_iso(now),
            sweep=sweep,
            pid=pid,
            hostname=socket.gethostname(),
            pid_start=_process_start(pid),
            device=device,
            code=code_version(),
            versions=library_versions(),
        )
        try:
            json.dumps(config, allow_nan=False)
        except (TypeError, ValueError) as exc:
            raise RegistryError(f"config is not plain JSON: {exc}") from exc
        base = f"{now:%Y%m%d-%H%M%S}-{_slug(preset)}-{_slug(algo)}-er{error_rate:g}-s{seed}"
        tmp = Path(tempfile.mkdtemp(prefix=".new-", dir=self.root))
        renamed = False
        try:
            (tmp / "checkpoints").mkdir()
            for name, text in (files or {}).items():
                (tmp / name).write_text(text)
            with self._write() as conn:
                if sweep is not None and conn.execute("SELECT 1 FROM sweeps WHERE id=?", (sweep,)).fetchone() is None:
                    raise RegistryError(f"unknown sweep {sweep!r}")
                record.id = base
                while self._taken(conn, record.id):
                    record.id = f"{base}-{secrets.token_hex(2)}"
                record.path = self.root / record.id
                _atomic_write_json(tmp / "run.json", record.to_json())
                self._upsert(conn, record)
                os.rename(tmp, record.path)  # last: if it fails, the transaction rolls back too
                renamed = True
        except BaseException:
            shutil.rmtree(record.path if renamed else tmp, ignore_errors=True)
            raise
        return record

    def _taken(self, conn: sqlite3.Connection, run_id: str) -> bool:
        row = conn.execute("SELECT 1 FROM runs WHERE id=?", (run_id,)).fetchone()
        return row is not None or (self.root / run_id).exists()

    def _upsert(self, conn: sqlite3.Connection, record: RunRecord) -> None:
        values = {name: getattr(record, name) for name in INDEX_COLUMNS}
        columns = ", ".join(INDEX_COLUMNS)
        marks = ", ".join("?" * len(INDEX_COLUMNS))
        conn.execute(f"INSERT OR REPLACE INTO runs ({columns}) VALUES ({marks})", tuple(values.values()))

    def _folder(self, run_id: str) -> Path:
        """The folder of ``run_id``, refusing ids that are not a plain folder name (``..``, ``a/b``)."""
        if not RUN_ID_RE.match(run_id):
            raise RegistryError(f"invalid run id {run_id!r}; see `vmap runs list`")
        return self.root / run_id

    def _load(self, run_id: str) -> RunRecord:
        path = self._folder(run_id)
        try:
            data = json.loads((path / "run.json").read_text())
        except FileNotFoundError:
            raise RegistryError(f"unknown run {run_id!r} in {self.root}; see `vmap runs list`") from None
        except (ValueError, OSError) as exc:
            raise RegistryError(f"corrupt run record {path / 'run.json'}: {exc}") from None
        record = RunRecord.from_json(data, path)
        if record.id != run_id:
            raise RegistryError(f"corrupt run record {path / 'run.json'}: it names run {record.id!r}")
        return record

    def get(self, run_id: str) -> RunRecord:
        """The run ``run_id``, read from its run.json (ids are exact: a prefix could name a removed run's twin)."""
        return self._load(run_id)

    def list(
        self,
        preset: str | None = None,
        algo: str | None = None,
        status: str | None = None,
        sweep: str | None = None,
        error_rate: float | None = None,
        seed: int | None = None,
    ) -> list[RunRow]:
        """Runs of the index matching every filter given, oldest first."""
        filters = {"preset": preset, "algo": algo, "status": status, "sweep": sweep, "seed": seed}
        clauses = [f"{name} = ?" for name, value in filters.items() if value is not None]
        params: list[Any] = [value for value in filters.values() if value is not None]
        if error_rate is not None:
            clauses.append("abs(error_rate - ?) < 1e-12")
            params.append(float(error_rate))
        where = f"WHERE {' AND '.join(clauses)}" if clauses else ""
        with self._connect() as conn:
            rows = conn.execute(f"SELECT * FROM runs {where} ORDER BY created, id", params).fetchall()
        return [RunRow(**{k: row[k] for k in INDEX_COLUMNS}, path=self.root / row["id"]) for row in rows]

    def update(
        self,
        run_id: str,
        *,
        status: str | None = None,
        steps: int | None = None,
        best_mean: float | None = None,
        ended: str | None = None,
        wall_time: float | None = None,
    ) -> RunRecord:
        """Change some fields of a run in run.json and the index together; returns the new record.

        A final status without ``ended`` sets it to now; without ``wall_time`` as well, the wall
        time becomes ended - started.
        """
        if status is not None and status not in STATUSES:
            raise RegistryError(f"unknown status {status!r}; one of {', '.join(STATUSES)}")
        with self._write() as conn:
            record = self._load(run_id)
            if status is not None:
                record.status = status
                if status != "running" and ended is None:
                    ended = _iso(_now())
                    if wall_time is None and record.started is not None:
                        elapsed = datetime.fromisoformat(ended) - datetime.fromisoformat(record.started)
                        wall_time = elapsed.total_seconds()
            if steps is not None:
                record.steps = int(steps)
            if best_mean is not None:
                record.best_mean = float(best_mean)
            if ended is not None:
                record.ended = ended
            if wall_time is not None:
                record.wall_time = float(wall_time)
            self._save(conn, record)
        return record

    def reopen(self, run_id: str, pid: int | None = None) -> RunRecord:
        """Mark a run ``running`` again in this process (or ``pid``), for a resumption.

        Checked inside the write transaction, so that of two processes resuming one run at
        once only the first gets it; a running or finished run is refused.
        """
        with self._write() as conn:
            record = self._load(run_id)
            if record.status == "running":
                raise RegistryError(f"run {run_id} is running (pid {record.pid}); stop it before resuming")
            if record.status == "finished":
                raise RegistryError(f"run {run_id} is finished: nothing to resume")
            record.status, record.ended = "running", None
            record.pid = os.getpid() if pid is None else pid
            record.pid_start = _process_start(record.pid)
            record.hostname = socket.gethostname()
            self._save(conn, record)
        return record

    def _save(self, conn: sqlite3.Connection, record: RunRecord) -> None:
        _atomic_write_json(record.path / "run.json", record.to_json())
        self._upsert(conn, record)

    def remove(self, run_id: str) -> None:
        """Delete a run: its index row and its folder (either may already be gone, not both)."""
        folder = self._folder(run_id)
        trash = self.root / f".removed-{run_id}-{secrets.token_hex(2)}"
        with self._write() as conn:
            deleted = conn.execute("DELETE FROM runs WHERE id=?", (run_id,)).rowcount
            if folder.is_dir():
                os.rename(folder, trash)  # atomic: the run vanishes at once
            elif not deleted:
                raise RegistryError(f"unknown run {run_id!r} in {self.root}; see `vmap runs list`")
        shutil.rmtree(trash, ignore_errors=True)

    def mark_stale(self) -> builtins.list[str]:
        """Set ``failed`` on the ``running`` runs of this host whose process is gone; returns their ids."""
        host = socket.gethostname()
        with self._connect() as conn:
            rows = conn.execute("SELECT id FROM runs WHERE status='running' AND hostname=?", (host,)).fetchall()
        stale = []
        for row in rows:
            with self._write() as conn:
                try:
                    record = self._load(row["id"])
                except RegistryError:
                    continue  # reported by whoever reads it; not ours to fix here
                if record.status != "running" or record.pid is None or pid_alive(record.pid, record.pid_start):
                    continue
                record.status, record.ended = "failed", _iso(_now())
                self._save(conn, record)
                stale.append(record.id)
        return stale

    def reindex(self) -> int:
        """Rebuild the ``runs`` table from the run folders (the truth); returns how many runs it holds."""
        records = []
        for child in sorted(self.root.iterdir()):
            if child.is_dir() and not child.name.startswith(".") and (child / "run.json").is_file():
                records.append(self._load(child.name))
        with self._write() as conn:
            conn.execute("DELETE FROM runs")
            for record in records:
                self._upsert(conn, record)
        return len(records)

    # Checkpoints ----------------------------------------------------------------------------
    def add_checkpoint(self, run_id: str, path: str | Path, step: int) -> dict[str, Any]:
        """Register checkpoint file ``path`` of step ``step`` with its SHA-256; returns its entry."""
        with self._write() as conn:
            record = self._load(run_id)
            file = self._checkpoint_file(record, path)
            if not file.is_file():
                raise RegistryError(f"no checkpoint file {file}")
            entry = {
                "path": self._checkpoint_name(record, file),
                "step": int(step),
                "sha256": sha256_file(file),
                "size": file.stat().st_size,
            }
            record.checkpoints = [c for c in record.checkpoints if c["path"] != entry["path"]] + [entry]
            record.checkpoints.sort(key=lambda c: c["step"])
            self._save(conn, record)
        return entry

    def verify_checkpoint(self, run_id: str, path: str | Path) -> dict[str, Any]:
        """The registered entry of checkpoint ``path``, after checking the file still has its SHA-256."""
        record = self.get(run_id)
        file = self._checkpoint_file(record, path)
        name = self._checkpoint_name(record, file)
        entry = next((c for c in record.checkpoints if c["path"] == name), None)
        if entry is None:
            raise RegistryError(f"checkpoint {file} is not registered in run {record.id}")
        if not file.is_file():
            raise RegistryError(f"missing checkpoint {file}")
        actual = sha256_file(file)
        if actual != entry["sha256"]:
            raise RegistryError(f"corrupt checkpoint {file}: SHA-256 {actual[:12]}... != {entry['sha256'][:12]}...")
        return entry

    @staticmethod
    def _checkpoint_file(record: RunRecord, path: str | Path) -> Path:
        """An absolute path: ``path`` as given, or relative to the run folder."""
        path = Path(path)
        return path if path.is_absolute() else record.path / path

    @staticmethod
    def _checkpoint_name(record: RunRecord, file: Path) -> str:
        """How run.json names a checkpoint: relative to the run folder when inside it (folders can move)."""
        try:
            return file.resolve().relative_to(record.path.resolve()).as_posix()
        except ValueError:
            return str(file.resolve())

    # Sweeps ---------------------------------------------------------------------------------
    def create_sweep(self, spec: dict[str, Any], name: str | None = None) -> str:
        """Register a sweep with its spec (plain JSON); returns its id, to pass to :meth:`create_run`."""
        try:
            text = json.dumps(spec, allow_nan=False, sort_keys=True)
        except (TypeError, ValueError) as exc:
            raise RegistryError(f"sweep spec is not plain JSON: {exc}") from exc
        now = _now()
        base = f"sweep-{now:%Y%m%d-%H%M%S}" + (f"-{_slug(name)}" if name else "")
        folder = self.root / "sweeps"
        folder.mkdir(exist_ok=True)
        with self._write() as conn:
            sweep_id = base
            while conn.execute("SELECT 1 FROM sweeps WHERE id=?", (sweep_id,)).fetchone() is not None:
                sweep_id = f"{base}-{secrets.token_hex(2)}"
            conn.execute("INSERT INTO sweeps VALUES (?, ?, ?, ?)", (sweep_id, _iso(now), name, text))
            _atomic_write_json(folder / f"{sweep_id}.json", {"id": sweep_id, "created": _iso(now), "spec": spec})
        return sweep_id

    def get_sweep(self, sweep_id: str) -> dict[str, Any]:
        """A sweep's ``id``, ``created``, ``name`` and ``spec``."""
        with self._connect() as conn:
            row = conn.execute("SELECT * FROM sweeps WHERE id=?", (sweep_id,)).fetchone()
        if row is None:
            raise RegistryError(f"unknown sweep {sweep_id!r} in {self.root}; see `vmap runs list`")
        return {"id": row["id"], "created": row["created"], "name": row["name"], "spec": json.loads(row["spec"])}
