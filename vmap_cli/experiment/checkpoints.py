"""A run's checkpoints during training: saved and registered, thinned out, restored, loaded back.

Each checkpoint is written atomically and registered with its SHA-256 before the older ones
are thinned out as the run's ``keep_checkpoints`` says, so a crash at any point leaves every
step with a checkpoint (at worst one more full one, or an unregistered file the next pass
deletes).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from agents.checkpoint import (
    CheckpointError,
    check_compatible,
    checkpoint_kind,
    load_checkpoint,
    model_only,
    require_full,
    save_checkpoint,
)
from agents.network import ActorCritic
from agents.policy import load_policy
from agents.trainer import Trainer
from vmap_cli.store.config import Config
from vmap_cli.store.record import RegistryError, RunRecord
from vmap_cli.store.registry import Registry


def save(registry: Registry, record: RunRecord, trainer: Trainer, keep: str) -> Path:
    """Save and register the trainer's checkpoint (full), then thin out the older ones as ``keep`` says."""
    path = record.path / "checkpoints" / f"step-{trainer.step:09d}.pt"
    save_checkpoint(path, trainer.state_dict())
    registry.add_checkpoint(record.id, path, trainer.step)
    keep_checkpoints(registry, record.id, keep)
    return path


def model_path(path: Path) -> Path:
    """Where the model-only rewrite of checkpoint ``path`` goes: ``step-000400000-model.pt`` beside it."""
    return path if path.stem.endswith("-model") else path.with_name(f"{path.stem}-model{path.suffix}")


def keep_checkpoints(registry: Registry, run_id: str, keep: str) -> None:
    """Keep the run's latest checkpoint full and its older ones as ``keep`` says.

    ``all``: as they are. ``last``: each older one is unregistered, then deleted. ``models``:
    each older full one is rewritten model-only into a new file, which is registered in its
    place before the full one is deleted. The latest is never touched: a resumption needs it,
    and it is written and registered before this is called. An older checkpoint that fails its
    SHA-256 or its seal is left as it is, to be reported where it is used.
    """
    if keep == "all":
        return
    entries = sorted(registry.get(run_id).checkpoints, key=lambda e: e["step"])
    for entry in entries[:-1]:
        if keep == "last":
            registry.drop_checkpoint(run_id, entry["step"])
        elif entry.get("kind", "full") == "full":
            try:
                found = registry.checkpoint(run_id, entry["step"])
                state = load_checkpoint(found[0]) if found is not None else None
            except (RegistryError, CheckpointError):
                continue
            if state is None or checkpoint_kind(state) != "full":
                continue
            slim = save_checkpoint(model_path(found[0]), model_only(state))
            registry.replace_checkpoint(run_id, entry["step"], slim, "model")
    registry.drop_unregistered_checkpoints(run_id)


def check_resumable(registry: Registry, run_id: str, config: Config) -> dict[str, Any] | None:
    """The run's latest checkpoint, loaded: its SHA-256, its seal and its game checked (None: it has none)."""
    found = registry.checkpoint(run_id)
    if found is None:
        return None
    path, _ = found
    state = load_checkpoint(path, map_location="cpu")
    require_full(state, path)  # the latest is always full; a model-only one was put there by hand
    check_compatible(state, config.game.to_dict(), path)  # e.g. a checkpoint copied from another run
    return state


def restore(registry: Registry, record: RunRecord, trainer: Trainer, config: Config) -> None:
    """Load the run's latest checkpoint into ``trainer``; nothing if it has none."""
    state = check_resumable(registry, record.id, config)
    if state is not None:
        trainer.load_state_dict(state)


def checkpoint_model(registry: Registry, run_id: str, step: int, config: Config) -> ActorCritic:
    """The weights of the run's checkpoint at ``step`` (full or model-only), checked against the run's game."""
    found = registry.checkpoint(run_id, step)
    if found is None:
        raise RegistryError(f"run {run_id} has no checkpoint at step {step:,}")
    return load_policy(found[0], expected_game=config.game).model
