"""``python -m vmap_cli`` is the ``vmap`` command."""

from vmap_cli.cli.entry import main

main()
