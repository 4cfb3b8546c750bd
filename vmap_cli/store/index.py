"""The registry's index, ``runs/index.sqlite``: a cache of the run folders, and the registry's write lock.

The index holds one row per run (the columns of :class:`~vmap_cli.store.record.RunRow`), so that
``vmap runs list`` need not open every run.json. It is a cache: :meth:`RunIndex.replace_all`
rebuilds it from the run folders, and an index that is unreadable, of another layout or
missing beside existing runs is rebuilt that way on open (``needs_rebuild`` says why).

Several processes may write at once: each write is one ``BEGIN IMMEDIATE`` transaction (WAL
mode, a busy timeout), inside which the registry also rewrites run.json, so the index
doubles as the registry's lock. WAL needs every writer on one host (sqlite.org: "WAL does
not work over a network filesystem").
"""

from __future__ import annotations

import sqlite3
import time
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

BUSY_TIMEOUT_MS = 30_000
LAYOUT_VERSION = 2
"""``PRAGMA user_version`` of the index; an index of another layout is rebuilt from the folders."""
COLUMNS = ("id", "created", "preset", "algo", "error_rate", "seed", "status", "steps", "best_mean")
COLUMNS += ("wall_time", "sweep", "pid", "hostname")
SCHEMA = """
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
"""


CORRUPTION_CODES = (sqlite3.SQLITE_CORRUPT, sqlite3.SQLITE_NOTADB) if hasattr(sqlite3, "SQLITE_CORRUPT") else (11, 26)
"""SQLite's result codes for a damaged file; every other error (full, read-only, locked) leaves the file alone."""


BUSY_CODES = (5, 6)
"""SQLITE_BUSY and SQLITE_LOCKED: another process holds the file for a moment."""


def is_corruption(exc: sqlite3.DatabaseError) -> bool:
    """Whether ``exc`` says the file itself is damaged (only then is it moved aside and rebuilt)."""
    code = getattr(exc, "sqlite_errorcode", None)
    if code is not None:
        return code & 0xFF in CORRUPTION_CODES
    return any(words in str(exc) for words in ("malformed", "not a database"))


def stored_layout(path: Path) -> int | None:
    """The layout of the index file ``path``, read without changing it (None: no file, or not a readable one)."""
    if not path.is_file():
        return None
    try:
        conn = sqlite3.connect(f"{path.absolute().as_uri()}?mode=ro", uri=True, timeout=BUSY_TIMEOUT_MS / 1000)
        try:
            return int(conn.execute("PRAGMA user_version").fetchone()[0])
        finally:
            conn.close()
    except sqlite3.DatabaseError:
        return None


class RunIndex:
    """The SQLite file ``path``; opened (and, if it must be, recreated empty) at construction."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.needs_rebuild: str | None = None
        """Why the rows must be rebuilt from the run folders (None: the index is sound)."""
        existed = path.exists()
        try:
            self._open_when_free()
        except sqlite3.DatabaseError as exc:
            if not is_corruption(exc):
                raise  # a full disk, a read-only folder: the machine's, not a damaged file
            aside = path.with_name(f"{path.name}.corrupt-{time.strftime('%Y%m%d-%H%M%S')}")
            for suffix in ("", "-wal", "-shm"):
                part = Path(f"{path}{suffix}")
                if part.exists():
                    part.rename(Path(f"{aside}{suffix}"))
            self.needs_rebuild = f"the index {path} was unreadable ({exc}); moved to {aside.name}"
            self._open()
        if not existed and self.needs_rebuild is None:
            self.needs_rebuild = "missing"

    def _open_when_free(self) -> None:
        """:meth:`_open`, again while another process holds the file (switching to WAL can be refused busy
        at once, without SQLite's busy handler), for up to the busy timeout."""
        deadline = time.monotonic() + BUSY_TIMEOUT_MS / 1000
        while True:
            try:
                return self._open()
            except sqlite3.OperationalError as exc:
                busy = getattr(exc, "sqlite_errorcode", 0) & 0xFF in BUSY_CODES or "locked" in str(exc)
                if not busy or time.monotonic() > deadline:
                    raise
                time.sleep(0.05)

    def _open(self) -> None:
        with self.connect() as conn:
            conn.execute("PRAGMA journal_mode=WAL")
            version = conn.execute("PRAGMA user_version").fetchone()[0]
            damage = [row[0] for row in conn.execute("PRAGMA quick_check")]
            if damage != ["ok"]:  # a damaged page reads as rows until a query meets it: never trusted
                problems = sum(1 for line in "\n".join(damage).splitlines() if not line.startswith("***"))
                raise sqlite3.DatabaseError(f"database disk image is malformed (quick_check: {problems} problems)")
            listed = conn.execute("SELECT name FROM sqlite_master WHERE type='table' AND name NOT LIKE 'sqlite_%'")
            tables = [row[0] for row in listed]
            if version != LAYOUT_VERSION and tables:  # a cache of another layout: emptied, then refilled
                conn.executescript("".join(f'DROP TABLE IF EXISTS "{name}";' for name in tables))
                self.needs_rebuild = f"the index had layout {version}, this vmap writes {LAYOUT_VERSION}"
            conn.executescript(SCHEMA)
            conn.execute(f"PRAGMA user_version={LAYOUT_VERSION}")

    @contextmanager
    def connect(self) -> Iterator[sqlite3.Connection]:
        """A fresh connection per operation: cheap, and safe across fork and threads."""
        conn = sqlite3.connect(self.path, timeout=BUSY_TIMEOUT_MS / 1000, isolation_level=None)
        try:
            conn.execute(f"PRAGMA busy_timeout={BUSY_TIMEOUT_MS}")
            conn.execute("PRAGMA synchronous=NORMAL")  # durable enough in WAL mode, far fewer fsyncs
            conn.row_factory = sqlite3.Row
            yield conn
        finally:
            conn.close()

    @contextmanager
    def write(self) -> Iterator[sqlite3.Connection]:
        """One write transaction, holding the registry's write lock from its first statement."""
        with self.connect() as conn:
            conn.execute("BEGIN IMMEDIATE")
            try:
                yield conn
            except BaseException:
                conn.execute("ROLLBACK")
                raise
            conn.execute("COMMIT")

    @staticmethod
    def upsert(conn: sqlite3.Connection, row: dict[str, Any]) -> None:
        marks = ", ".join("?" * len(COLUMNS))
        conn.execute(f"INSERT OR REPLACE INTO runs ({', '.join(COLUMNS)}) VALUES ({marks})", [row[c] for c in COLUMNS])

    @staticmethod
    def delete(conn: sqlite3.Connection, run_id: str) -> bool:
        return conn.execute("DELETE FROM runs WHERE id=?", (run_id,)).rowcount > 0

    @staticmethod
    def has(conn: sqlite3.Connection, run_id: str) -> bool:
        return conn.execute("SELECT 1 FROM runs WHERE id=?", (run_id,)).fetchone() is not None

    def replace_all(self, rows: Iterable[dict[str, Any]]) -> None:
        """Make the index hold exactly ``rows`` (a rebuild from the run folders)."""
        with self.write() as conn:
            conn.execute("DELETE FROM runs")
            for row in rows:
                self.upsert(conn, row)
        self.needs_rebuild = None

    def query(self, filters: dict[str, Any], error_rate: float | None = None) -> list[dict[str, Any]]:
        """Rows matching every given filter (column = value; the error rate within 1e-12), oldest first."""
        clauses = [f"{name} = ?" for name, value in filters.items() if value is not None]
        params: list[Any] = [value for value in filters.values() if value is not None]
        if error_rate is not None:
            clauses.append("abs(error_rate - ?) < 1e-12")
            params.append(float(error_rate))
        where = f"WHERE {' AND '.join(clauses)}" if clauses else ""
        with self.connect() as conn:
            rows = conn.execute(f"SELECT * FROM runs {where} ORDER BY created, id", params).fetchall()
        return [{c: row[c] for c in COLUMNS} for row in rows]


class FolderIndex:
    """No index file: every query reads the run folders. For the compute nodes of a cluster
    (``vmap sweep --index I``), whose runs dir is a network filesystem: SQLite's WAL needs every
    process on one host (sqlite.org: "WAL does not work over a network filesystem").

    Writes need no lock there: a cell's process is the only writer of its run folder, and a new
    folder's id is claimed by an atomic rename. The login node's next command adds the new
    folders to its index (:meth:`vmap_cli.store.registry.Registry.reconcile`).
    """

    needs_rebuild: str | None = None
    path = None

    def __init__(self, root: Path, load_row: Callable[[str], dict[str, Any] | None]) -> None:
        self.root, self.load_row = root, load_row

    @contextmanager
    def write(self) -> Iterator[None]:
        yield None

    @staticmethod
    def upsert(conn: None, row: dict[str, Any]) -> None:
        """Nothing to write: the folder is the row."""

    @staticmethod
    def delete(conn: None, run_id: str) -> bool:
        return False

    @staticmethod
    def has(conn: None, run_id: str) -> bool:
        return False  # the registry checks the folder itself

    def replace_all(self, rows: Iterable[dict[str, Any]]) -> None:
        """Nothing to rebuild."""

    def query(self, filters: dict[str, Any], error_rate: float | None = None) -> list[dict[str, Any]]:
        """The runs whose folders match every given filter, oldest first (corrupt records left out)."""
        rows = []
        for child in self.root.iterdir():
            if child.name.startswith(".") or not (child / "run.json").is_file():
                continue
            row = self.load_row(child.name)
            if row is None or any(v is not None and row.get(k) != v for k, v in filters.items()):
                continue
            if error_rate is not None and abs(row["error_rate"] - float(error_rate)) >= 1e-12:
                continue
            rows.append(row)
        return sorted(rows, key=lambda r: (r["created"], r["id"]))
