"""A running run's pulse: ``.heartbeat`` in its folder, the training process's clock rewritten every minute.

A process killed on this host is found by its pid (:meth:`Registry.mark_stale`); one on another
node (an array task whose node died, or that Slurm killed with no signal) leaves its run
``running`` with a pid no other host can check. Its heartbeat tells: a run whose last beat is
older than ``LOST_AFTER_S`` has no live process, as Optuna's ``fail_stale_trials`` decides from
its heartbeat and grace period. The file holds the writer's own time, not its modification time,
so a file server's clock does not enter; the grace period covers clocks of nodes that differ by
minutes. A dot file: shipping a run folder (``--storage ship``) leaves it behind, since a
shipped copy's beat is only as fresh as its last shipment.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from types import TracebackType

from agents.atomic import atomic_write

FILE = ".heartbeat"
BEAT_EVERY_S = 60.0
LOST_AFTER_S = 15 * 60.0


class Heartbeat:
    """``with Heartbeat(folder):`` beats on a daemon thread while the block runs, and once at its start."""

    def __init__(self, folder: Path, every_s: float = BEAT_EVERY_S) -> None:
        self.path, self.every_s = folder / FILE, every_s
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="vmap-heartbeat", daemon=True)

    def beat(self) -> None:
        try:
            stamp = f"{time.time():.3f}\n".encode()
            atomic_write(self.path, lambda file: file.write(stamp))
        except OSError:  # a full disk: the training's own writes report it; a missed beat is not an error
            pass

    def _run(self) -> None:
        while not self._stop.wait(self.every_s):
            self.beat()

    def __enter__(self) -> Heartbeat:
        self.beat()
        self._thread.start()
        return self

    def __exit__(self, *exc: type[BaseException] | BaseException | TracebackType | None) -> None:
        self._stop.set()
        self._thread.join()


def last_beat(folder: Path) -> float | None:
    """The time of a run's last beat (None: no heartbeat, as from a vmap before it, or an unreadable one)."""
    try:
        return float((folder / FILE).read_text())
    except (OSError, ValueError):
        return None


def is_lost(folder: Path, now: float | None = None) -> bool:
    """Whether a run's process is gone by its heartbeat: one beat, and none for ``LOST_AFTER_S``."""
    beat = last_beat(folder)
    return beat is not None and (time.time() if now is None else now) - beat > LOST_AFTER_S
