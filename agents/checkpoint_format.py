"""What a checkpoint is, in constants and errors, without torch: its kinds and how reading one fails.

The run store checks the kinds a record names and the ``vmap`` command catches these errors to
print one line; neither loads a network, so neither may pay torch's import (seconds) for them.
:mod:`agents.checkpoint` reads and writes the files.
"""

from __future__ import annotations

KINDS = ("full", "model")
"""``full``: everything a run resumes from; ``model``: the weights, enough to evaluate it."""

MIGRATE = "written by vmap 0.1: run `vmap runs migrate`"
"""What a refusal of vmap 0.1's files says: the one command that rewrites them."""


class CheckpointError(ValueError):
    """A checkpoint that is missing, corrupt, or does not match the config it is used with."""


class OutdatedCheckpoint(CheckpointError):
    """A checkpoint of vmap 0.1 (format 1): ``vmap runs migrate`` seals it; nothing else reads it."""
