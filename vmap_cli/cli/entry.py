"""The ``vmap`` executable: the click group, with Ctrl-C during start-up (imports take seconds) a clean exit."""

from __future__ import annotations

import os
import signal
import sys

OMP_WAIT_POLICY: str | None = "PASSIVE"
"""OpenMP's wait policy for torch's threads, set before torch loads unless the user set one.

OpenMP's default lets a waiting thread spin; beside another CPU-bound process its peer is
descheduled and the spinning costs a run 3/4 of its speed (bench/train_speed.py --busy: 0.27
of its quiet speed with the default, 0.64 with PASSIVE, which costs about 15 % on a quiet machine).
"""


def configure_process() -> None:
    """What must be set before torch loads (call it before importing any of vmap's modules)."""
    if OMP_WAIT_POLICY is not None:
        os.environ.setdefault("OMP_WAIT_POLICY", OMP_WAIT_POLICY)


def main() -> None:
    configure_process()
    try:
        from vmap_cli.cli.main import cli  # torch and friends load here

        cli(prog_name="vmap")
    except KeyboardInterrupt:
        print("Aborted.", file=sys.stderr)
        ignore_stops()
        sys.exit(130)
    except SystemExit:
        ignore_stops()
        raise


def ignore_stops() -> None:
    """The command has ended and its exit status is decided: a Ctrl-C or SIGTERM that arrives while the interpreter
    shuts down (a sweep stopping its runs as one finishes) has nothing left to stop, and would turn a finished
    run's exit 0 into death by signal, with a KeyboardInterrupt traceback from the shutdown."""
    for stop in (signal.SIGINT, signal.SIGTERM):
        signal.signal(stop, signal.SIG_IGN)
