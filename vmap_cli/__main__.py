"""``python -m vmap_cli`` is the ``vmap`` command."""

from vmap_cli.main import cli

cli(prog_name="vmap")
