"""Sweep files: ``sweeps/<id>.json`` (id, creation time, name, spec, the exported folders it counts) and the
claim one driver holds on a sweep.

A part of :class:`vmap_cli.store.registry.Registry` (a mixin: its root and its lock are the
registry's), in a file of its own so that the registry's file keeps to the runs.
"""

from __future__ import annotations

import json
import os
import re
import secrets
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from vmap_cli.store.files import atomic_write_json, iso, utc_now
from vmap_cli.store.paths import NAME_MAX
from vmap_cli.store.record import RegistryError

RUN_ID_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")
"""A run or sweep id: a file name on every system, never an option (no leading dash)."""
SWEEP_NAME_MAX = NAME_MAX - len(".") - len(".json") - len(".12345678.tmp")
"""The longest sweep name: the longest file a sweep makes is the temporary ``sweeps/.NAME.json.XXXXXXXX.tmp``
that its file ``sweeps/NAME.json`` is written through (:func:`agents.checkpoint.atomic_write`)."""


def check_sweep_name(name: str) -> None:
    """Refuse a sweep name that is no id, or that no file name could carry, before anything is made.

    A name too long otherwise failed when the sweep's file was written, naming a temporary file
    the user never chose, after the runs dir was made.
    """
    if not RUN_ID_RE.match(name):
        raise RegistryError(
            f"invalid --name {name!r}: letters, digits, '.', '_' and '-', starting with a letter or digit"
        )
    if len(name) > SWEEP_NAME_MAX:
        raise RegistryError(
            f"invalid --name {name!r}: {len(name)} characters, at most {SWEEP_NAME_MAX} "
            f"(a file name's {NAME_MAX}, less what the sweep's files add)"
        )


def recorded_folder(folder: str | Path) -> str:
    """An exported folder as a sweep file records it: absolute, so a command run from any directory finds it."""
    return str(Path(folder).absolute())


def _plain_json(spec: Any) -> None:
    try:
        json.dumps(spec, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise RegistryError(f"sweep spec is not plain JSON: {exc}") from exc


class SweepFiles:
    """Creating, growing, reading and claiming the registry's sweeps."""

    def create_sweep(self, spec: dict[str, Any], name: str | None = None) -> str:
        """Write a sweep's file with its spec (plain JSON); returns its id, to pass to :meth:`create_run`.

        A named sweep's id is its name (``vmap sweep --name e3`` continues sweep ``e3``); an
        unnamed one gets ``sweep-<UTC time>``.
        """
        _plain_json(spec)
        if name is not None:
            check_sweep_name(name)
        now = utc_now()
        folder = self.root / "sweeps"
        folder.mkdir(exist_ok=True)
        with self.index.write():  # the lock: two sweeps started in one second get two ids
            if name is not None:
                if (folder / f"{name}.json").exists():
                    raise RegistryError(f"sweep {name!r} exists already in {self.root}")
                sweep_id = name
            else:
                sweep_id = base = f"sweep-{now:%Y%m%d-%H%M%S}"
                while (folder / f"{sweep_id}.json").exists():
                    sweep_id = f"{base}-{secrets.token_hex(2)}"
            atomic_write_json(
                folder / f"{sweep_id}.json", {"id": sweep_id, "created": iso(now), "name": name, "spec": spec}
            )
        return sweep_id

    def update_sweep(self, sweep_id: str, spec: dict[str, Any]) -> None:
        """Replace a sweep's spec (its grid grew), keeping its id, name and creation time."""
        _plain_json(spec)
        with self.index.write():
            data = self.get_sweep(sweep_id)
            atomic_write_json(self.root / "sweeps" / f"{sweep_id}.json", {**data, "spec": spec})

    def remember_exported(self, sweep_id: str, folders: Sequence[str | Path]) -> None:
        """Add exported results folders (``vmap sweep --exported``) to the ones the sweep counts, as absolute paths.

        So that ``vmap sweep --name NAME --status``, or a continue without the option, still counts
        the runs that live only in those folders instead of calling their cells missing.
        """
        if not folders:
            return
        with self.index.write():
            data = self.get_sweep(sweep_id)
            known = list(data.get("exported", []))
            new = [path for path in dict.fromkeys(map(recorded_folder, folders)) if path not in known]
            if new:
                atomic_write_json(self.root / "sweeps" / f"{sweep_id}.json", {**data, "exported": known + new})

    def get_sweep(self, sweep_id: str) -> dict[str, Any]:
        """A sweep's ``id``, ``created``, ``name``, ``spec`` and ``exported`` folders (if any), from its file."""
        if not RUN_ID_RE.match(sweep_id):
            raise RegistryError(f"invalid sweep id {sweep_id!r}")
        path = self.root / "sweeps" / f"{sweep_id}.json"
        try:
            data = json.loads(path.read_text())
        except FileNotFoundError:
            raise RegistryError(f"unknown sweep {sweep_id!r} in {self.root}") from None
        except (ValueError, OSError) as exc:
            raise RegistryError(f"corrupt sweep file {path}: {exc}") from None
        if not isinstance(data, dict) or data.get("id") != sweep_id or not isinstance(data.get("spec"), dict):
            raise RegistryError(f"corrupt sweep file {path}: not this sweep's record")
        exported = data.get("exported", [])
        if not isinstance(exported, list) or not all(isinstance(folder, str) for folder in exported):
            raise RegistryError(f"corrupt sweep file {path}: 'exported' is not a list of folders")
        return data

    @contextmanager
    def claim_sweep(self, sweep_id: str) -> Iterator[None]:
        """Hold the sweep for this process: a second driver of the same sweep is refused, not run twice.

        An advisory lock (``flock``) on ``sweeps/.SWEEP.lock``, released when the driver ends
        however it ends (a killed driver's lock goes with its process); the file names the pid
        that holds it, for the refusal's message.
        """
        try:
            import fcntl
        except ImportError:  # not POSIX: nothing to lock with
            yield
            return
        path = self.root / "sweeps" / f".{sweep_id}.lock"
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
                raise RegistryError(
                    f"sweep {sweep_id} is being run by another vmap sweep (pid {holder}): one driver a sweep; "
                    f"wait for it, or stop it and run this again (vmap sweep --name {sweep_id} --status shows it)"
                ) from None
            os.ftruncate(fd, 0)
            os.pwrite(fd, str(os.getpid()).encode(), 0)
            yield
        finally:
            os.close(fd)

    def is_sweep(self, ident: str) -> bool:
        return bool(RUN_ID_RE.match(ident)) and (self.root / "sweeps" / f"{ident}.json").is_file()
