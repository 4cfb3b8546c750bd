"""What every command opens first: the registry, reconciled with its folders, stale runs marked, notices shown."""

from __future__ import annotations

import click

from vmap_cli.registry import Registry


def open_registry(runs_dir: str, create: bool = False, index: bool = True) -> Registry:
    """The registry at ``runs_dir`` (created only for a command that adds runs, ``create``).

    The index is brought in line with the run folders, and a run whose process died (SIGKILL)
    is ``failed`` from now on. ``index=False``: no SQLite file read or written (a cluster's
    compute node, see :class:`vmap_cli.index.FolderIndex`).
    """
    registry = Registry(runs_dir, create=create, index=index)
    for notice in registry.notices:
        click.echo(f"Notice: {notice}", err=True)
    registry.reconcile()
    registry.mark_stale()
    return registry
