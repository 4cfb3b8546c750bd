"""A training job around a trainer: the checkpoint schedule, evaluations, signals, the memory budget.

:func:`.training.run_training` trains a registered run to its budget and stores each
checkpoint and its evaluation; :mod:`.checkpoint_evals` evaluates checkpoints (inline or
beside the training); :mod:`.budget` refuses a run that would not fit in memory;
:mod:`.reference` plays the scripted and random policies under a run's protocol.

May import: :mod:`vmap_cli.store`, ``agents``, ``envs``.
"""
