"""The run store: what a run leaves on disk and how it is read back, with no training and no click.

Runs and sweeps in a registry folder (:mod:`.registry`, :mod:`.index`), each run's record
(:mod:`.record`, the truth), its config (:mod:`.config`), where it came from
(:mod:`.provenance`), its checkpoint schedule (:mod:`.schedule`), its MCAP log (format,
writer, reader, recovery: :mod:`.logformat`, :mod:`.log`, :mod:`.logread`,
:mod:`.logrecover`), its evaluations as record and log agree on them (:mod:`.evaluations`),
and the exported results folder that outlives the machine (:mod:`.results`).

May import: ``agents``, ``envs``. Nothing else of ``vmap_cli``.
"""
