"""What commands open first: the registry, reconciled with its folders and its notices shown; checkpoints by name."""

from __future__ import annotations

import stat
from pathlib import Path

import click

from agents.checkpoint_format import CheckpointError
from envs.validation import fail
from vmap_cli.store.registry import Registry


def open_registry(runs_dir: str, create: bool = False, index: bool = True) -> Registry:
    """The registry at ``runs_dir`` (created only for a command that adds runs, ``create``).

    The index is brought in line with the run folders, and a run whose process died (SIGKILL)
    is ``failed`` from now on. ``index=False``: no SQLite file read or written (a cluster's
    compute node, see :class:`vmap_cli.store.index.FolderIndex`).
    """
    registry = Registry(runs_dir, create=create, index=index)
    for notice in registry.notices:
        click.echo(f"Notice: {notice}", err=True)
    registry.reconcile()
    registry.mark_stale()
    return registry


def find_checkpoint(spec: str, runs_dir: str) -> tuple[Path, str]:
    """A checkpoint file and a label for it: ``RUN[:STEP]`` through the registry (SHA-256 checked) or a path."""
    path = Path(spec)
    a_run_folder = path.is_dir() and (path / "run.json").is_file()  # RUN given from inside runs/
    if path.suffix == ".pt" or ((path.exists() or path.is_symlink()) and not a_run_folder):
        try:
            mode = path.stat().st_mode
        except FileNotFoundError:
            raise CheckpointError(f"missing checkpoint {path}: no such file") from None
        except OSError as exc:  # a symlink loop, a folder one may not enter
            raise CheckpointError(f"unreadable checkpoint {path}: {exc.strerror}") from None
        if stat.S_ISDIR(mode):
            raise CheckpointError(
                f"invalid checkpoint {path}: a folder, not a checkpoint file (give RUN, RUN:STEP or a .pt)"
            )
        if not stat.S_ISREG(mode):
            raise CheckpointError(f"invalid checkpoint {path}: not a regular file (a device or a FIFO)")
        return path, path.name
    run_id, _, step_text = spec.partition(":")
    step = None
    if step_text:
        if not step_text.isdigit():
            fail("checkpoint step", step_text, f"in {spec!r}: RUN:STEP with STEP a number")
        step = int(step_text)
    registry: Registry = open_registry(runs_dir)
    found = registry.checkpoint(run_id, step)
    if found is None:
        raise CheckpointError(f"run {run_id} has no checkpoint yet")
    return found[0], run_id
