"""The registry of runs: one self-describing folder per run, a file per sweep, and an index to list them.

Layout under the root (``runs/`` by default)::

    runs/
      index.sqlite                 the index (:mod:`vmap_cli.store.index`): a cache, rebuilt from the folders
      sweeps/<sweep_id>.json       a sweep: its id, creation time, name and spec
      <run_id>/
        run.json                   the run record (:class:`~vmap_cli.store.record.RunRecord`): the truth
        config.toml                the record's config in TOML, for ``vmap train --config``
        checkpoints/               checkpoint files, registered in run.json with step, SHA-256 and kind
        log.mcap, log-1.mcap ...   the MCAP log (see :mod:`vmap_cli.store.log`)

The run folders and the sweep files are the truth; :meth:`Registry.reindex` rebuilds the index
from them, and so does opening a registry whose index is unreadable or missing (with a notice in
:attr:`Registry.notices`). Run ids read as ``<UTC time>-<preset>-<algo>-er<error rate>-s<seed>``,
with ``-<4 hex>`` added when taken.

Every write happens inside one write transaction of the index, which is the registry's lock:
run.json is read, changed and atomically replaced while it is held, so no update is lost. A
run folder is built under a temporary name and renamed into place, so a failed creation leaves
neither a folder nor an index row. A process killed with SIGKILL cannot mark its run:
:meth:`Registry.mark_stale`, which the next command calls, turns ``running`` runs whose process
is gone (by its pid on this host, by its heartbeat on another) into ``failed``.
"""

from __future__ import annotations

import builtins
import errno
import json
import os
import re
import secrets
import shutil
import tempfile
import time
from datetime import datetime
from pathlib import Path
from typing import Any

from vmap_cli.store import heartbeat, provenance
from vmap_cli.store.checkpoint_entries import CheckpointEntries
from vmap_cli.store.config import Config
from vmap_cli.store.files import atomic_write_json, iso, utc_now
from vmap_cli.store.index import FolderIndex, RunIndex
from vmap_cli.store.logrecover import recover_log
from vmap_cli.store.paths import REFUSED_BY_THE_MACHINE, unwritable
from vmap_cli.store.record import STATUSES, CorruptRecord, OutdatedRecord, RegistryError, RunRecord, RunRow, UnknownRun
from vmap_cli.store.sweep_files import RUN_ID_RE, SweepFiles

ABANDONED_AFTER_S = 600
"""A ``.new-*`` folder with no record yet, this old, belongs to a creator that died."""


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "-", text).strip("-") or "x"


class Registry(CheckpointEntries, SweepFiles):
    """Run folders, sweep files and their index under ``root``; safe to use from several processes at once."""

    def __init__(self, root: str | Path = "runs", create: bool = True, index: bool = True) -> None:
        """Open the registry at ``root``, creating it if ``create`` (else a missing one is an error).

        ``index=False``: no SQLite index, the folders read instead (:class:`~vmap_cli.store.index.FolderIndex`),
        for a cluster's compute nodes."""
        if str(root) == "":
            raise RegistryError("invalid --runs-dir '': give a folder, e.g. runs")
        self.root = Path(root).absolute()  # run paths stay valid if the cwd changes
        if self.root.exists() and not self.root.is_dir():
            raise RegistryError(f"invalid --runs-dir {str(root)!r}: it is a file, not a folder")
        if not create and not self.root.exists():
            raise RegistryError(f"no registry at {self.root}: the folder does not exist (see --runs-dir)")
        try:
            self.root.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            if exc.errno in REFUSED_BY_THE_MACHINE:  # a parent one may not write in, a full disk: exit 1
                raise OSError(exc.errno, f"cannot create --runs-dir: {exc.strerror}", str(self.root)) from None
            raise RegistryError(f"invalid --runs-dir {str(root)!r}: cannot create it ({exc.strerror})") from None
        if not os.access(self.root, os.W_OK | os.X_OK):
            raise unwritable("--runs-dir", self.root)
        self.outdated: dict[str, str] = {}
        """Runs whose run.json vmap 0.1 wrote (found by :meth:`reconcile` or a rebuild), with the refusal of each:
        :meth:`list` refuses to list the registry without them, until ``vmap runs migrate``."""
        self.index = RunIndex(self.root / "index.sqlite") if index else FolderIndex(self.root, self._row)
        self.notices: list[str] = []
        """What a user should know about this registry (an index rebuilt from the folders)."""
        self.left_out: dict[str, str] = {}
        """The folders holding a run.json that the last :meth:`reindex` left out, each with why."""
        if self.index.needs_rebuild is not None:
            reason = self.index.needs_rebuild
            count = self.reindex()
            if count and reason == "missing":
                reason = f"the index {self.index.path} was missing"
            # beside runs of vmap 0.1 the news is theirs: whatever reads them says `vmap runs migrate`
            if (count or reason != "missing") and not self.outdated:
                self.notices.append(f"{reason}: rebuilt it from the run folders ({count} runs)")
            self.notices += self.left_out_notices()

    # Runs -----------------------------------------------------------------------------------
    def create_run(
        self, config: Config, sweep: str | None = None, pid: int | None = None, files: dict[str, str] | None = None
    ) -> RunRecord:
        """Register a new ``running`` run of this process (or ``pid``) and create its folder.

        ``files`` (name -> text, e.g. the run's ``config.toml``) are written into the folder
        before it appears, so a run folder is never seen half made.
        """
        now = utc_now()
        pid = os.getpid() if pid is None else pid
        record = RunRecord(
            id="",
            config=config,
            created=iso(now),
            started=iso(now),
            sweep=sweep,
            pid=pid,
            hostname=provenance.hostname(),
            pid_start=provenance.process_start(pid),
            code=provenance.code_version(),
            versions=provenance.library_versions(),
            machines=[provenance.machine()],
        )
        if sweep is not None:
            self.get_sweep(sweep)  # an unknown sweep is an error before anything is made
        base = f"{now:%Y%m%d-%H%M%S}-{_slug(record.preset)}-{_slug(record.algo)}-er{record.error_rate:g}-s{record.seed}"
        tmp = Path(tempfile.mkdtemp(prefix=".new-", dir=self.root))
        renamed = False
        try:
            (tmp / "checkpoints").mkdir()
            for name, text in (files or {}).items():
                (tmp / name).write_text(text)
            with self.index.write() as conn:
                record.id = base
                while True:
                    while self.index.has(conn, record.id) or (self.root / record.id).exists():
                        record.id = f"{base}-{secrets.token_hex(2)}"
                    record.path = self.root / record.id
                    atomic_write_json(tmp / "run.json", record.to_json())
                    self.index.upsert(conn, record.index_row())
                    try:
                        os.rename(tmp, record.path)  # last: if it fails, the transaction rolls back too
                    except OSError as exc:
                        # without the SQLite lock (an array job's node), another process can take
                        # the name between the check and the rename: take another
                        if exc.errno not in (errno.ENOTEMPTY, errno.EEXIST) or not (self.root / record.id).exists():
                            raise
                        self.index.delete(conn, record.id)
                        continue
                    renamed = True
                    break
        except BaseException:
            shutil.rmtree(record.path if renamed else tmp, ignore_errors=True)
            raise
        return record

    def _row(self, run_id: str) -> dict[str, Any] | None:
        """A run folder's index row (None for a corrupt record: reported by whoever reads it)."""
        try:
            return self.get(run_id).index_row()
        except OutdatedRecord as exc:
            self.outdated[run_id] = str(exc)
            return None
        except RegistryError:
            return None

    def _folder(self, run_id: str) -> Path:
        """The folder of ``run_id``, refusing ids that are not a plain folder name (``..``, ``a/b``)."""
        if not RUN_ID_RE.match(run_id):
            raise RegistryError(f"invalid run id {run_id!r}; see `vmap runs list`")
        return self.root / run_id

    def get(self, run_id: str) -> RunRecord:
        """The run ``run_id``, read from its run.json (ids are exact: a prefix could name a removed run's twin)."""
        path = self._folder(run_id)
        try:
            data = json.loads((path / "run.json").read_text())
        except FileNotFoundError:
            raise UnknownRun(f"unknown run {run_id!r} in {self.root}; see `vmap runs list`") from None
        except (ValueError, OSError) as exc:
            raise CorruptRecord(f"corrupt run record {path / 'run.json'}: {exc}") from None
        record = RunRecord.from_json(data, path)
        if record.id != run_id:
            raise CorruptRecord(f"corrupt run record {path / 'run.json'}: it names run {record.id!r}")
        return record

    def list(
        self,
        preset: str | None = None,
        algo: str | None = None,
        status: str | None = None,
        sweep: str | None = None,
        error_rate: float | None = None,
        seed: int | None = None,
    ) -> builtins.list[RunRow]:
        """Runs of the index matching every filter given, oldest first.

        A registry holding runs of vmap 0.1 is refused (:class:`OutdatedRecord`): a list without
        them would pass for the whole registry, a sweep's cells for runs never made."""
        filters = {"preset": preset, "algo": algo, "status": status, "sweep": sweep, "seed": seed}
        rows = self.index.query(filters, error_rate)
        if self.outdated:
            first, more = next(iter(self.outdated.values())), len(self.outdated) - 1
            raise OutdatedRecord(f"{first}{f'; {more} more run(s) here too' if more else ''}")
        return [RunRow(**row, path=self.root / row["id"]) for row in rows]

    def update(
        self,
        run_id: str,
        *,
        status: str | None = None,
        steps: int | None = None,
        best_mean: float | None = None,
        ended: str | None = None,
        wall_time: float | None = None,
        evaluation: dict[str, Any] | None = None,
        ceiling: dict[str, Any] | None = None,
    ) -> RunRecord:
        """Change some fields of a run in run.json and the index together; returns the new record.

        ``evaluation`` (with its ``step``) is added to the run's evaluations, replacing one of that step.

        A final status without ``ended`` sets it to now; without ``wall_time`` as well, the wall
        time becomes ended - started.
        """
        if status is not None and status not in STATUSES:
            raise RegistryError(f"unknown status {status!r}; one of {', '.join(STATUSES)}")
        with self.index.write() as conn:
            record = self.get(run_id)
            if status is not None:
                record.status = status
                if status != "running" and ended is None:
                    ended = iso(utc_now())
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
            if evaluation is not None:
                kept = [e for e in record.evaluations if e["step"] != evaluation["step"]]
                record.evaluations = sorted([*kept, evaluation], key=lambda e: e["step"])
            if ceiling is not None:
                record.ceiling = ceiling
            self._save(conn, record)
        return record

    def reopen(self, run_id: str, pid: int | None = None) -> RunRecord:
        """Mark a run ``running`` again in this process (or ``pid``), for a resumption.

        Checked inside the write transaction, so that of two processes resuming one run at
        once only the first gets it; a running run is refused, and so is a finished one unless
        a checkpoint of it has no evaluation (which the resumption adds).
        """
        with self.index.write() as conn:
            record = self.get(run_id)
            if record.status == "running":
                raise RegistryError(f"run {run_id} is running (pid {record.pid}); stop it before resuming")
            if record.status == "finished" and not record.unevaluated_checkpoints():
                raise RegistryError(f"run {run_id} is finished: nothing to resume")
            record.status, record.ended = "running", None
            record.pid = os.getpid() if pid is None else pid
            record.pid_start = provenance.process_start(record.pid)
            record.hostname = provenance.hostname()
            here = provenance.machine()
            if not record.machines or record.machines[-1]["id"] != here["id"]:
                record.machines.append(here)
            self._save(conn, record)
        return record

    def _save(self, conn: Any, record: RunRecord) -> None:
        atomic_write_json(record.path / "run.json", record.to_json())
        self.index.upsert(conn, record.index_row())

    def remove(self, run_id: str) -> None:
        """Delete a run: its index row and its folder (either may already be gone, not both).

        A running run is refused, checked under the lock that its resumption takes too.
        """
        folder = self._folder(run_id)
        trash = self.root / f".removed-{run_id}-{secrets.token_hex(2)}"
        with self.index.write() as conn:
            try:
                record = self.get(run_id)
            except UnknownRun:
                if self.index.delete(conn, run_id):
                    return  # its folder was deleted by hand: the row goes too
                raise
            except CorruptRecord:
                pass  # a corrupt record may go: nothing can be running it
            else:
                if record.status == "running":
                    raise RegistryError(f"run {run_id} is running (pid {record.pid}); stop it first")
            self.index.delete(conn, run_id)
            if folder.is_symlink():
                folder.unlink()  # the link goes; what it points to is not the registry's to delete
                return
            os.rename(folder, trash)  # atomic: the run vanishes at once
        shutil.rmtree(trash, ignore_errors=True)

    def reconcile(self) -> None:
        """Make the index agree with the folders (the truth), and clear what killed processes left.

        A process killed while creating a run can leave its folder without an index row (killed
        between the rename and the commit) or a ``.new-*`` folder (killed before the rename);
        one killed while removing a run leaves a ``.removed-*`` folder. Each command calls this
        first, so that such a run is listed (and then marked failed by :meth:`mark_stale`). A row
        whose run.json changed without the index (a run resumed by ``vmap sweep --index`` or on
        a Ray worker, which write no index) is refreshed from the folder, the truth.
        """
        folders = {c.name for c in self.root.iterdir() if c.is_dir() and RUN_ID_RE.match(c.name)}
        folders = {name for name in folders if (self.root / name / "run.json").is_file()}
        rows = {row["id"]: row for row in self.index.query({})}
        indexed = set(rows)
        with self.index.write() as conn:
            for name in folders:
                row = self._row(name)
                if row is None:
                    continue  # a corrupt record: reported by whoever reads it
                if name not in rows or any(rows[name].get(k) != v for k, v in row.items()):
                    self.index.upsert(conn, row)  # new, or run.json changed behind the index's back
            for name in indexed - folders:
                self.index.delete(conn, name)
        for child in self.root.iterdir():
            if child.name.startswith(".removed-"):
                shutil.rmtree(child, ignore_errors=True)
            elif child.name.startswith(".new-") and self._abandoned(child):
                shutil.rmtree(child, ignore_errors=True)

    @staticmethod
    def _abandoned(tmp: Path) -> bool:
        """A ``.new-*`` folder whose creator is gone (its record names a dead process, or it is old and empty)."""
        try:
            data = json.loads((tmp / "run.json").read_text())
        except (OSError, ValueError):
            return time.time() - tmp.stat().st_mtime > ABANDONED_AFTER_S
        pid = data.get("pid") if isinstance(data, dict) else None
        return not isinstance(pid, int) or not provenance.pid_alive(pid, data.get("pid_start"))

    def mark_stale(self) -> builtins.list[str]:
        """Set ``failed`` on the ``running`` runs whose process is gone; returns their ids.

        On this host a run's pid tells; on another (a compute node sharing the runs dir) its
        heartbeat does (:mod:`vmap_cli.store.heartbeat`), and a run with none is left running.
        """
        host = provenance.hostname()
        stale = []
        for row in self.index.query({"status": "running"}):
            with self.index.write() as conn:
                try:
                    record = self.get(row["id"])
                except RegistryError:
                    continue  # reported by whoever reads it; not ours to fix here
                if record.status != "running" or record.pid is None:
                    continue
                if record.hostname == host and provenance.pid_alive(record.pid, record.pid_start):
                    continue
                if record.hostname != host and not heartbeat.is_lost(record.path):
                    continue
                record.status, record.ended = "failed", iso(utc_now())
                self._save(conn, record)
                stale.append(record.id)
                # inside the lock: a resumption (reopen takes it) must not start before this tidying ends
                self.tidy(record)
        return stale

    def tidy(self, record: RunRecord) -> None:
        """What a killed process left in a run folder: half-written temporary files go, cut logs are completed."""
        for folder in (record.path, record.path / "checkpoints"):
            for tmp in folder.glob(".*.tmp"):
                tmp.unlink(missing_ok=True)
        recover_log(record.path)

    def reindex(self) -> int:
        """Rebuild the index from the run folders (the truth); returns how many runs it holds (not vmap 0.1's).

        A folder whose name is no run id (a copy, ``RUN (copy)``) or whose run.json is damaged is
        left out and said in :attr:`left_out`, as :meth:`reconcile` leaves them out every time.
        """
        records = []
        self.left_out = {}
        for child in sorted(self.root.iterdir()):
            if child.is_dir() and not child.name.startswith(".") and (child / "run.json").is_file():
                if not RUN_ID_RE.match(child.name):
                    self.left_out[child.name] = "its name is not a run id (letters, digits, '.', '_' and '-')"
                    continue
                try:
                    records.append(self.get(child.name))
                except OutdatedRecord as exc:  # left out, and refused by list() until migrated
                    self.outdated[child.name] = str(exc)
                except CorruptRecord as exc:
                    self.left_out[child.name] = str(exc)
        self.index.replace_all(record.index_row() for record in records)
        return len(records)

    def left_out_notices(self) -> builtins.list[str]:
        """What the last :meth:`reindex` left out, a line a folder, for the user."""
        return [f"left out of the index: {name!r}, {why}" for name, why in self.left_out.items()]

    def records(self, ids: tuple[str, ...]) -> builtins.list[RunRecord]:
        """The runs named: run ids as they are, sweep ids as their runs; each once, in the order named."""
        records: dict[str, RunRecord] = {}
        for ident in ids:
            if self.is_sweep(ident):
                for row in self.list(sweep=ident):
                    records.setdefault(row.id, self.get(row.id))
            else:
                record = self.get(ident)
                records.setdefault(record.id, record)
        return builtins.list(records.values())
