"""What every command opens first: the registry, with stale runs marked and its notices shown."""

from __future__ import annotations

from pathlib import Path

import click

from vmap_cli.registry import Registry


def open_registry(runs_dir: str) -> Registry:
    """The registry at ``runs_dir``; a run whose process died (SIGKILL) is ``failed`` from now on."""
    registry = Registry(Path(runs_dir))
    for notice in registry.notices:
        click.echo(f"Notice: {notice}", err=True)
    registry.mark_stale()
    return registry
