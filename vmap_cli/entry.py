"""The ``vmap`` executable: the click group, with Ctrl-C during start-up (imports take seconds) a clean exit."""

from __future__ import annotations

import sys


def main() -> None:
    try:
        from vmap_cli.main import cli  # torch and friends load here

        cli(prog_name="vmap")
    except KeyboardInterrupt:
        print("Aborted.", file=sys.stderr)
        sys.exit(130)
