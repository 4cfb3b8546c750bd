"""Checkpoints: save atomically, load safely, refuse what does not fit.

A checkpoint is a trainer's ``state_dict()`` (:func:`agents.trainer.trainer_state`): the model,
the optimiser state, the step and update counts, the random states (``rng``: torch's, and in
sync mode the action generator's, beside ``env``, the games with their generators and frame
stacks; ``memory``, a recurrent network's state) and ``config``, the game and learner configs
that built it. It is serialised, sealed with the SHA-256 of those bytes (a flipped bit anywhere
is caught on every load, whoever names the file), written to a temporary file and renamed, so a
crash never leaves half a checkpoint, and read with ``torch.load(weights_only=True)``, which
unpickles no code. numpy arrays are stored as tensors (the safe loader refuses numpy objects)
behind a ``{"__numpy__": tensor}`` marker and turned back on load.

A checkpoint is of one of two kinds (``kind`` in it; none: ``full``): ``full``, all of the
above, from which a run resumes; or ``model`` (:func:`model_only`), the network's weights,
the step and update counts and the config, which evaluates like a full one (2.7 MB of a 5.9 MB
checkpoint: the RMSProp statistics are as large as the weights) but cannot be resumed from.
"""

from __future__ import annotations

import errno
import hashlib
import io
from pathlib import Path
from typing import Any

import numpy as np
import torch

from agents.atomic import atomic_write
from agents.checkpoint_format import KINDS, MIGRATE, CheckpointError, OutdatedCheckpoint

FORMAT_VERSION = 2
"""2: the payload sealed with its SHA-256 (1, vmap 0.1's: the payload alone, read only by the migration)."""
REQUIRED_KEYS = ("model", "optimizer", "step", "updates", "config")
"""What every full checkpoint holds; a sync runner's also holds ``env`` and ``rng.actions``."""
MODEL_KEYS = ("model", "step", "updates", "config")
"""What a model-only checkpoint holds: enough to evaluate it, not to resume from it."""
ZIP_MAGIC = b"PK\x03\x04"
"""How every file ``torch.save`` writes begins (a zip archive), so every vmap checkpoint."""


def _to_safe(tree: Any) -> Any:
    if isinstance(tree, np.ndarray):
        return {"__numpy__": torch.from_numpy(np.ascontiguousarray(tree)).clone()}
    if isinstance(tree, np.generic):
        return tree.item()
    if isinstance(tree, dict):
        return {k: _to_safe(v) for k, v in tree.items()}
    if isinstance(tree, list | tuple):
        return [_to_safe(v) for v in tree]
    return tree


def _from_safe(tree: Any) -> Any:
    if isinstance(tree, dict):
        if set(tree) == {"__numpy__"}:
            return tree["__numpy__"].numpy()
        return {k: _from_safe(v) for k, v in tree.items()}
    if isinstance(tree, list):
        return [_from_safe(v) for v in tree]
    return tree


def save_checkpoint(path: str | Path, payload: dict[str, Any]) -> Path:
    """Write ``payload`` to ``path`` atomically, sealed with the SHA-256 of its bytes."""
    buffer = io.BytesIO()
    torch.save({"format": FORMAT_VERSION, **_to_safe(payload)}, buffer)
    content = buffer.getvalue()
    sealed = {
        "format": FORMAT_VERSION,
        "sha256": hashlib.sha256(content).hexdigest(),
        "content": torch.frombuffer(bytearray(content), dtype=torch.uint8),
    }
    try:
        return atomic_write(path, lambda f: torch.save(sealed, f))
    except RuntimeError as exc:  # torch's writer reports a failed write (a full disk) as "unexpected pos ..."
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise OSError(
            errno.EIO, f"could not write the checkpoint: the disk is full or failing ({first})", str(path)
        ) from None


def checkpoint_kind(state: dict[str, Any]) -> str:
    """``full`` (resumable) or ``model`` (weights only); a checkpoint without ``kind`` is full."""
    return str(state.get("kind", "full"))


def model_only(state: dict[str, Any]) -> dict[str, Any]:
    """The model-only checkpoint of a checkpoint's ``state``: its weights, step, updates and config."""
    return {"kind": "model", **{key: state[key] for key in MODEL_KEYS}}


def require_full(state: dict[str, Any], path: str | Path | None = None) -> None:
    """Refuse to resume from a model-only checkpoint (it has no optimizer, games or random states)."""
    if checkpoint_kind(state) != "full":
        where = f"checkpoint {path}" if path is not None else "this checkpoint"
        raise CheckpointError(
            f"cannot resume from {where}: it is model-only, for evaluation "
            "(no optimizer, games or random states; see --keep-checkpoints)"
        )


def _safe_load(source: Any, path: Path, map_location: str | torch.device) -> Any:
    """``torch.load(weights_only=True)``; whatever it raises for a damaged or foreign file is a CheckpointError."""
    try:
        return torch.load(source, map_location=map_location, weights_only=True)
    except Exception as exc:  # torch raises many kinds for a damaged zip or pickle
        text = str(exc).strip()
        if "weights_only" in text:  # torch's advice is to load it unsafely: vmap never does, nor should you
            reason = "it holds pickled code or objects, which vmap never loads (do not load it with weights_only=False)"
        else:
            reason = text.splitlines()[0][:200] if text else type(exc).__name__
        raise CheckpointError(f"corrupt checkpoint {path}: {reason}") from None


def check_zip(path: Path) -> None:
    """Refuse a file that is no zip archive, from its first bytes, before torch reads it.

    torch takes any other file for its legacy pickle format and unpickles it, so that a file of
    zeros (a disk that lost its blocks, a sparse file) was called one that "holds pickled code".
    """
    with open(path, "rb") as stream:
        head = stream.read(len(ZIP_MAGIC))
    if head != ZIP_MAGIC:
        found = "the file is empty" if not head else f"it begins with the bytes {head.hex(' ')}"
        raise CheckpointError(
            f"corrupt checkpoint {path}: not a vmap checkpoint (one is a zip archive, as torch.save writes; {found})"
        )


def _read(path: Path, map_location: str | torch.device) -> dict[str, Any]:
    """The file's outer dict, unsealed where it is sealed (its SHA-256 checked); format 1 as it is."""
    if not path.is_file():
        raise CheckpointError(f"missing checkpoint {path}: no such file")
    check_zip(path)
    raw = _safe_load(path, path, map_location)
    if isinstance(raw, dict) and raw.get("format") == FORMAT_VERSION and set(raw) == {"format", "sha256", "content"}:
        content = raw["content"].numpy().tobytes() if isinstance(raw["content"], torch.Tensor) else b""
        if hashlib.sha256(content).hexdigest() != raw["sha256"]:
            raise CheckpointError(f"corrupt checkpoint {path}: its content does not match its SHA-256 (damaged)")
        raw = _safe_load(io.BytesIO(content), path, map_location)
        if not isinstance(raw, dict) or raw.get("format") != FORMAT_VERSION:
            raise CheckpointError(f"corrupt checkpoint {path}: not a vmap checkpoint (format {FORMAT_VERSION})")
    elif not isinstance(raw, dict) or raw.get("format") != 1:  # an unsealed payload is vmap 0.1's or no vmap's
        raise CheckpointError(f"corrupt checkpoint {path}: not a vmap checkpoint (format {FORMAT_VERSION})")
    return raw


def _checked(raw: dict[str, Any], path: Path) -> dict[str, Any]:
    """A payload with the keys of its kind and a config with game and learner sections, numpy arrays restored."""
    kind = raw.get("kind", "full")
    if kind not in KINDS:
        raise CheckpointError(f"corrupt checkpoint {path}: unknown kind {kind!r} (allowed: {', '.join(KINDS)})")
    missing = [key for key in (REQUIRED_KEYS if kind == "full" else MODEL_KEYS) if key not in raw]
    if missing:
        raise CheckpointError(f"corrupt checkpoint {path}: not a vmap checkpoint (no {missing[0]!r} in it)")
    config = raw["config"]
    if not isinstance(config, dict) or not all(isinstance(config.get(k), dict) for k in ("game", "learner")):
        raise CheckpointError(f"corrupt checkpoint {path}: its config has no game and learner sections")
    return _from_safe(raw)


def load_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Read a checkpoint with the safe loader, its SHA-256 checked; a missing or corrupt file is a CheckpointError.

    A checkpoint of vmap 0.1 (format 1) is an :class:`OutdatedCheckpoint`: it carries no seal,
    and its config lacks the settings added since, so it is rewritten once rather than read
    here with guesses.
    """
    path = Path(path)
    raw = _read(path, map_location)
    if raw["format"] == 1:
        raise OutdatedCheckpoint(f"checkpoint {path} was {MIGRATE} (format 1, without its SHA-256 seal)")
    return _checked(raw, path)


def load_format_1(path: str | Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """The payload of a vmap 0.1 checkpoint, for ``vmap runs migrate`` alone.

    Format 1 has no seal: only the SHA-256 that the run's record holds vouches for the file,
    so the caller checks it first. A sealed checkpoint is refused: it needs no migration.
    """
    path = Path(path)
    raw = _read(path, map_location)
    if raw["format"] != 1:
        raise CheckpointError(f"checkpoint {path} is of format {raw['format']}, not vmap 0.1's format 1")
    return _checked(raw, path)


def stored_format(path: str | Path) -> int | None:
    """The format of the checkpoint file ``path`` from its outer dict alone (memory-mapped: its tensors are not
    read); None where it cannot be read as a checkpoint. Cheap enough to ask of every file of a registry."""
    try:
        raw = torch.load(path, map_location="cpu", weights_only=True, mmap=True)
    except Exception:  # damaged or foreign: reported by whoever loads it
        return None
    version = raw.get("format") if isinstance(raw, dict) else None
    return version if isinstance(version, int) else None


def check_compatible(checkpoint: dict[str, Any], game: dict[str, Any], path: str | Path) -> None:
    """Refuse a checkpoint whose game (layout, map, observation) differs from the one asked for.

    The error rate and the episode length may differ: evaluating a policy at another ER is
    the paper's robustness experiment.
    """
    free = {"error_rate", "max_steps"}
    saved = checkpoint["config"]["game"]
    diffs = [k for k in sorted(set(saved) | set(game)) if k not in free and saved.get(k) != game.get(k)]
    if diffs:
        k = diffs[0]
        raise CheckpointError(
            f"checkpoint {path} does not match the config: {k}={saved.get(k)!r} in the checkpoint, "
            f"{game.get(k)!r} asked for"
        )
