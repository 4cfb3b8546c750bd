"""The ``vmap`` command line: click only, each command parsing its options, calling a service, printing.

:mod:`.main` (the group and the exit-code contract), :mod:`.entry` (the console script),
:mod:`.options` (options made from the config dataclasses), :mod:`.display` (tables,
progress), :mod:`.context` (opening the registry), one module a command in :mod:`.commands`.

May import every other room of ``vmap_cli``; nothing imports it but ``vmap_cli.__main__``.
"""
