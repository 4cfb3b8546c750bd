"""``vmap``: train, evaluate, sweep and plot VMA3C / A3C runs over a registry in ``runs/``.

The group is thin: each command lives in its own module of ``vmap_cli.cli.commands``. The errors
a user can cause (a bad setting, an unknown run, a missing or corrupt checkpoint or log) are
vmap's own exception types, shown as one line on stderr with exit status 2 and no traceback;
what the machine refuses (a full disk, a folder one may not write) is one line and exit status
1; Ctrl-C is exit status 130; any other exception is a bug and keeps its traceback. With
``--json`` a failure also prints ``{"error": ..., "exit_code": ...}`` on stdout.
"""

from __future__ import annotations

import importlib
import json
import sqlite3
from typing import Any, NoReturn

import click

from agents.checkpoint_format import CheckpointError
from agents.errors import TrainingDiverged
from envs.validation import ConfigError
from vmap_cli.experiment.signals import sigterm_interrupts
from vmap_cli.store.index import is_corruption
from vmap_cli.store.logformat import LogError
from vmap_cli.store.record import RegistryError

USER_ERRORS = (ConfigError, CheckpointError, RegistryError, LogError, TrainingDiverged)
ENVIRONMENT_ERRORS = (OSError, sqlite3.OperationalError)
"""A full disk, a read-only folder, a locked database: not the user's input, and not a bug to trace."""


def exit_with_usage_error(exc: click.UsageError) -> NoReturn:
    """A bad flag or value as click words it, on one line: click's own three-line form adds the usage."""
    see = f" (see: {exc.ctx.command_path} --help)" if exc.ctx is not None else ""
    click.echo(f"Error: {exc.format_message()}{see}", err=True)
    raise click.exceptions.Exit(exc.exit_code)


COMMANDS = {
    "train": "vmap_cli.cli.commands.train:train",
    "eval": "vmap_cli.cli.commands.evaluate:evaluate_command",
    "sweep": "vmap_cli.cli.commands.sweep:sweep",
    "plot": "vmap_cli.cli.commands.plot:plot",
    "export": "vmap_cli.cli.commands.export:export",
    "report": "vmap_cli.cli.commands.report:report",
    "runs": "vmap_cli.cli.commands.runs:runs",
}
"""Each command and where it lives: imported only when it runs (or ``--help`` lists it), so
``vmap runs list`` or ``vmap --version`` does not wait seconds for torch and scipy to load
(click's "lazily loading subcommands" pattern)."""


class VmapGroup(click.Group):
    """Loads a command when it is named; turns the errors a user can cause into one line and exit
    status 2 (the machine's: exit status 1)."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return list(COMMANDS)

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name not in COMMANDS:
            return None
        module, name = COMMANDS[cmd_name].split(":")
        return getattr(importlib.import_module(module), name)

    def resolve_command(
        self, ctx: click.Context, args: list[str]
    ) -> tuple[str | None, click.Command | None, list[str]]:
        try:
            return super().resolve_command(ctx, args)
        except click.exceptions.NoSuchCommand as exc:  # click's "Did you mean" looks among loaded commands only
            raise click.exceptions.NoSuchCommand(exc.command_name, possibilities=COMMANDS, ctx=ctx) from None

    def parse_args(self, ctx: click.Context, args: list[str]) -> list[str]:
        try:
            return super().parse_args(ctx, args)
        except click.UsageError as exc:  # an unknown option of the group itself: vmap --nope
            exit_with_usage_error(exc)

    def invoke(self, ctx: click.Context) -> Any:
        wants_json = "--json" in [*getattr(ctx, "_protected_args", []), *ctx.args]
        try:
            with sigterm_interrupts():  # every command: a scheduler's SIGTERM is an interruption, as Ctrl-C is
                return super().invoke(ctx)
        except click.UsageError as exc:  # a command's bad flag or value, or an unknown command
            if wants_json:
                echo_json_error(exc.format_message(), exc.exit_code)
            exit_with_usage_error(exc)
        except USER_ERRORS as exc:
            exit_with_error(ctx, str(exc), 2, wants_json)
        except ENVIRONMENT_ERRORS as exc:
            where = f" ({exc.filename})" if isinstance(exc, OSError) and exc.filename else ""
            reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
            exit_with_error(ctx, f"{reason}{where}", 1, wants_json)
        except sqlite3.DatabaseError as exc:  # damaged while the command ran: opening checks it, and moves it aside
            if not is_corruption(exc):
                raise
            message = f"the run index is damaged ({exc}); the next vmap command rebuilds it from the run folders"
            exit_with_error(ctx, message, 2, wants_json)
        except KeyboardInterrupt:  # click would print "Aborted!" and exit 1; every vmap command exits 130
            click.echo("Aborted.", err=True)
            ctx.exit(130)


def exit_with_error(ctx: click.Context, message: str, code: int, wants_json: bool) -> NoReturn:
    """One line on stderr (and the JSON form on stdout for ``--json``), then exit ``code``."""
    click.echo(f"Error: {message}", err=True)
    if wants_json:
        echo_json_error(message, code)
    ctx.exit(code)


def echo_json_error(message: str, code: int) -> None:
    """A failed ``--json`` command still prints JSON on stdout: ``{"error": ..., "exit_code": ...}``."""
    click.echo(json.dumps({"error": message, "exit_code": code}))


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
      vmap export SWEEP --out results/e3
      vmap report results/e3 --out docs/e3
      vmap runs list --algo vma3c
    """
