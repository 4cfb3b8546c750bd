"""The checkpoints a run registers: each file with its step, SHA-256, size and kind, listed in run.json.

A part of :class:`vmap_cli.store.registry.Registry` (a mixin: the run records it reads and
changes, and the lock every write takes, are the registry's), in a file of its own so that the
registry's file keeps to the runs.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from agents.checkpoint_format import KINDS as CHECKPOINT_KINDS
from vmap_cli.store.files import sha256_file
from vmap_cli.store.record import RegistryError, RunRecord

CHECKPOINT_NAME_RE = re.compile(r"^step-\d+(-model)?\.pt$")
"""How the training names its checkpoint files: ``step-000400000.pt``, ``step-000400000-model.pt``."""


class CheckpointEntries:
    """Registering, replacing, dropping and finding a run's checkpoints (every write under the registry's lock)."""

    def add_checkpoint(self, run_id: str, path: str | Path, step: int, kind: str = "full") -> dict[str, Any]:
        """Register checkpoint file ``path`` of step ``step`` (``kind``: full or model); returns its entry."""
        with self.index.write() as conn:
            record = self.get(run_id)
            entry = self._entry(record, path, step, kind)
            record.checkpoints = [c for c in record.checkpoints if c["path"] != entry["path"]] + [entry]
            record.checkpoints.sort(key=lambda c: c["step"])
            self._save(conn, record)
        return entry

    def replace_checkpoint(self, run_id: str, step: int, path: str | Path, kind: str) -> dict[str, Any]:
        """Make file ``path`` the checkpoint of step ``step`` in place of the registered one, then delete that one.

        The new file is registered before the old one goes: a crash in between leaves an
        unregistered file (:meth:`drop_unregistered_checkpoints` clears it), never a step without one.
        """
        with self.index.write() as conn:
            record = self.get(run_id)
            old = next((c for c in record.checkpoints if c["step"] == step), None)
            if old is None:
                raise RegistryError(f"run {run_id} has no checkpoint at step {step}")
            entry = self._entry(record, path, step, kind)
            record.checkpoints = sorted(
                [c for c in record.checkpoints if c is not old and c["path"] != entry["path"]] + [entry],
                key=lambda c: c["step"],
            )
            self._save(conn, record)
            if old["path"] != entry["path"]:
                self._delete_checkpoint_file(record, old["path"])
        return entry

    def drop_checkpoint(self, run_id: str, step: int) -> None:
        """Unregister the checkpoint of step ``step`` (run.json first), then delete its file."""
        with self.index.write() as conn:
            record = self.get(run_id)
            dropped = [c for c in record.checkpoints if c["step"] == step]
            record.checkpoints = [c for c in record.checkpoints if c["step"] != step]
            self._save(conn, record)
            for entry in dropped:
                self._delete_checkpoint_file(record, entry["path"])

    def drop_unregistered_checkpoints(self, run_id: str) -> list[str]:
        """Delete the files of vmap's naming in the run's ``checkpoints/`` that run.json does not list.

        What a crash between registering a checkpoint's replacement and deleting the replaced
        file leaves; returns their names.
        """
        with self.index.write():
            record = self.get(run_id)
            registered = {self._checkpoint_file(record, c["path"]).resolve() for c in record.checkpoints}
            dropped = []
            for file in sorted((record.path / "checkpoints").glob("step-*.pt")):
                if CHECKPOINT_NAME_RE.match(file.name) and file.resolve() not in registered:
                    file.unlink(missing_ok=True)
                    dropped.append(file.name)
        return dropped

    def _entry(self, record: RunRecord, path: str | Path, step: int, kind: str) -> dict[str, Any]:
        if kind not in CHECKPOINT_KINDS:
            raise RegistryError(f"unknown checkpoint kind {kind!r}; one of {', '.join(CHECKPOINT_KINDS)}")
        file = self._checkpoint_file(record, path)
        if not file.is_file():
            raise RegistryError(f"no checkpoint file {file}")
        return {
            "path": self._checkpoint_name(record, file),
            "step": int(step),
            "sha256": sha256_file(file),
            "size": file.stat().st_size,
            "kind": kind,
        }

    def _delete_checkpoint_file(self, record: RunRecord, path: str) -> None:
        """Delete a checkpoint file the run no longer lists, if it lies in the run's folder (not one elsewhere)."""
        file = self._checkpoint_file(record, path)
        if file.resolve().is_relative_to(record.path.resolve()):
            file.unlink(missing_ok=True)

    def checkpoint(self, run_id: str, step: int | None = None) -> tuple[Path, dict[str, Any]] | None:
        """The file and entry of run ``run_id``'s checkpoint at ``step`` (None: the latest), its SHA-256 checked.

        None when the run has no checkpoint yet and no step was asked for; a missing step, a
        missing file or a changed file is a :class:`RegistryError`.
        """
        record = self.get(run_id)
        entries = sorted(record.checkpoints, key=lambda e: e["step"])
        if step is None:
            if not entries:
                return None
            entry = entries[-1]
        else:
            entry = next((e for e in entries if e["step"] == step), None)
            if entry is None:
                latest = ", ".join(str(e["step"]) for e in entries[-5:]) or "none yet"
                raise RegistryError(f"run {run_id} has no checkpoint at step {step} (latest: {latest})")
        file = self._checkpoint_file(record, entry["path"])
        if not file.is_file():
            raise RegistryError(f"missing checkpoint {file}")
        actual = sha256_file(file)
        if actual != entry["sha256"]:
            raise RegistryError(f"corrupt checkpoint {file}: SHA-256 {actual[:12]}... != {entry['sha256'][:12]}...")
        return file, entry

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
