"""``vmap``: train, evaluate, sweep and plot VMA3C / A3C runs over a registry in ``runs/``.

The group is thin: the commands live in ``vmap_cli.commands``. Every error a user can
cause (the ValueErrors of the config dataclasses, unknown runs, missing or corrupt
checkpoints and logs) is one line on stderr with exit status 2 and no traceback.
"""

from __future__ import annotations

from typing import Any

import click

from agents.checkpoint import CheckpointError
from vmap_cli.log import LogError
from vmap_cli.registry import RegistryError

USER_ERRORS = (ValueError, CheckpointError, RegistryError, LogError, FileNotFoundError)


class VmapGroup(click.Group):
    """Turns the errors a user can cause into one line and exit status 2."""

    def invoke(self, ctx: click.Context) -> Any:
        try:
            return super().invoke(ctx)
        except USER_ERRORS as exc:
            click.echo(f"Error: {exc}", err=True)
            ctx.exit(2)


@click.group(cls=VmapGroup, context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 110})
@click.version_option(package_name="vmap")
def cli() -> None:
    """vmap: Milk Factory and VMA3C, the visual communication map for multi-agent deep RL.

    \b
    Examples:
      vmap train --preset two-agent --algo vma3c --error-rate 0.01 --steps 1000000
      vmap eval --checkpoint RUN --steps 10000
      vmap sweep --er 0.02..0.05 --algo a3c,vma3c --preset two-agent --seeds 3 --workers 2
      vmap plot RUN OTHER_RUN --out figures/
      vmap runs list --algo vma3c
    """


from vmap_cli import commands  # noqa: E402  (the commands register themselves on `cli`)

for _command in (commands.train, commands.evaluate_command, commands.sweep, commands.plot, commands.runs):
    cli.add_command(_command)
