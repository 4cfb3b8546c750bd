"""Sweeps: expand ``--er 0.02..0.05 --algo a3c,vma3c ...`` into runs, and run them on a backend.

A sweep is a list of :class:`Job` (one ``vmap train`` command line each). A backend only
has to run command lines, at most ``workers`` at a time, and report their exit codes; the
registry ties the runs to the sweep through ``--sweep ID``. The local backend runs them as
subprocesses of this machine; a cluster backend (Ray, Slurm) is one more class with the
same ``run`` method.
"""

from __future__ import annotations

import itertools
import os
import signal
import subprocess
import sys
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from decimal import Decimal, InvalidOperation
from typing import Protocol


def parse_float_list(text: str, step: float | None, name: str = "--er") -> list[float]:
    """``a..b`` (with ``step``, default 0.01), ``a,b,c`` or a single value, as floats."""
    try:
        if ".." in text:
            start_text, end_text = text.split("..", 1)
            start, end = Decimal(start_text), Decimal(end_text)
            inc = Decimal(str(step if step is not None else 0.01))
            if start > end:
                raise ValueError(f"invalid {name} {text!r}: a range must go up (start <= end), e.g. 0.02..0.05")
            if inc <= 0:
                raise ValueError(f"invalid --step {step!r}: must be > 0")
            count = int((end - start) / inc + Decimal("1e-9")) + 1
            return [float(start + i * inc) for i in range(count)]
        values = [float(Decimal(v)) for v in text.split(",") if v.strip()]
        if not values:
            raise ValueError(f"invalid {name} {text!r}: give at least one value, e.g. 0.01 or 0.01,0.03")
        return values
    except InvalidOperation:
        raise ValueError(
            f"invalid {name} {text!r}: expected a number, a list (0.01,0.03) or a range (0.02..0.05)"
        ) from None


def parse_choice_list(text: str, allowed: Sequence[str], name: str) -> list[str]:
    values = [v.strip() for v in text.split(",") if v.strip()]
    for v in values:
        if v not in allowed:
            raise ValueError(f"invalid {name} {v!r}: allowed: {', '.join(allowed)}")
    if not values:
        raise ValueError(f"invalid {name} {text!r}: give at least one of {', '.join(allowed)}")
    return values


@dataclass(frozen=True)
class Job:
    """One run of a sweep: its settings and the ``vmap train`` arguments that make it."""

    preset: str
    algo: str
    error_rate: float
    seed: int
    args: tuple[str, ...]

    @property
    def label(self) -> str:
        return f"{self.preset} {self.algo} er={self.error_rate:g} seed={self.seed}"


def expand(
    presets: list[str], algos: list[str], error_rates: list[float], seeds: list[int], extra: Sequence[str] = ()
) -> list[Job]:
    """Every combination, as ``vmap train`` arguments (``extra`` is passed to each)."""
    jobs = []
    for preset, algo, er, seed in itertools.product(presets, algos, error_rates, seeds):
        args = ("--preset", preset, "--algo", algo, "--error-rate", repr(er), "--seed", str(seed), *extra)
        jobs.append(Job(preset, algo, er, seed, args))
    return jobs


class Backend(Protocol):
    def run(self, jobs: Sequence[Job], on_done: Callable[[Job, int], None]) -> list[int]:
        """Run every job; call ``on_done(job, exit_code)`` as each ends; return the exit codes."""
        ...


class LocalBackend:
    """Subprocesses on this machine, ``workers`` at a time, the cores shared out between them."""

    def __init__(self, workers: int, runs_dir: str, sweep_id: str) -> None:
        self.workers, self.runs_dir, self.sweep_id = workers, runs_dir, sweep_id

    def _command(self, job: Job) -> list[str]:
        return [
            sys.executable,
            "-m",
            "vmap_cli",
            "train",
            *job.args,
            "--runs-dir",
            self.runs_dir,
            "--sweep",
            self.sweep_id,
            "--quiet",
        ]

    def run(self, jobs: Sequence[Job], on_done: Callable[[Job, int], None]) -> list[int]:
        threads = max(1, (os.cpu_count() or 1) // self.workers)
        env = {**os.environ, "OMP_NUM_THREADS": str(threads), "VMAP_THREADS": str(threads)}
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
