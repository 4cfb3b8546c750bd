"""The local backend: a sweep's runs as ``vmap train`` subprocesses of this machine, a few at a time.

A backend only has to run command lines, at most ``workers`` at a time, and report their
exit codes; the registry ties the runs to the sweep through ``--sweep ID``. A cluster
backend (:mod:`vmap_cli.sweep.ray_backend`) is one more class with the same ``run`` method.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Protocol

from vmap_cli.sweep.grid import Job


class Backend(Protocol):
    def run(self, jobs: Sequence[Job], on_done: Callable[[Job, int], None]) -> list[int]:
        """Run every job; call ``on_done(job, exit_code)`` as each ends; return the exit codes."""
        ...


class LocalBackend:
    """Subprocesses on this machine, ``workers`` at a time, the cores shared out between them."""

    def __init__(self, workers: int, runs_dir: str, sweep_id: str, extra: tuple[str, ...] = ()) -> None:
        """``extra``: more ``vmap train`` arguments for every run (``--no-index`` on a compute node)."""
        self.workers, self.runs_dir, self.sweep_id, self.extra = workers, runs_dir, sweep_id, extra

    def _command(self, job: Job) -> list[str]:
        train = [sys.executable, "-m", "vmap_cli", "train", *job.args]
        return [*train, "--runs-dir", self.runs_dir, "--sweep", self.sweep_id, "--quiet", *self.extra]

    def run(self, jobs: Sequence[Job], on_done: Callable[[Job, int], None]) -> list[int]:
        # the cores this process may use (a Slurm job's, not the node's) shared out, unless $VMAP_THREADS says
        threads = os.environ.get("VMAP_THREADS") or str(max(1, len(os.sched_getaffinity(0)) // self.workers))
        env = {**os.environ, "OMP_NUM_THREADS": threads, "VMAP_THREADS": threads}
        running: set[subprocess.Popen] = set()
        stopping = threading.Event()
        lock = threading.Lock()

        def one(job: Job) -> int:
            with lock:
                if stopping.is_set():  # interrupted while queued: never started
                    return 130
                proc = subprocess.Popen(
                    self._command(job), env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
                )
                running.add(proc)
            _, err = proc.communicate()
            with lock:
                running.discard(proc)
            if proc.returncode != 0 and err:
                print(f"{job.label}: {err.strip().splitlines()[-1]}", file=sys.stderr)
            on_done(job, proc.returncode)
            return proc.returncode

        pool = ThreadPoolExecutor(max_workers=self.workers)
        futures = [pool.submit(one, job) for job in jobs]
        try:
            return [f.result() for f in futures]
        except KeyboardInterrupt:
            # Start none of the queued runs; ask the running ones to checkpoint and stop, as
            # Ctrl-C in their own terminal would (a terminal's Ctrl-C reached them already).
            with lock:
                stopping.set()
                for proc in running:
                    proc.send_signal(signal.SIGINT)
            pool.shutdown(wait=True, cancel_futures=True)
            raise
        finally:
            pool.shutdown(wait=True)
