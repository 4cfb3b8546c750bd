"""Sweeps: a grid of runs, grown and continued by name, run by a local or a Ray backend.

:mod:`.grid` expands a sweep into jobs and cells and runs them as local processes;
:mod:`.ray_backend` runs them on a Ray cluster; :mod:`.progress` shows where a sweep stands.

May import: :mod:`vmap_cli.experiment`, :mod:`vmap_cli.store`, ``agents``, ``envs``.
"""
