"""The learners' own failure a user can cause, kept free of torch so the ``vmap`` command can catch it
without loading torch for commands that never train."""

from __future__ import annotations


class TrainingDiverged(RuntimeError):
    """The network's outputs or gradients stopped being finite numbers (a learning rate far too high)."""
