"""The MCAP log of a run, its format: topics, schemas, segments and payload encoding.

:mod:`vmap_cli.store.log` writes it and :mod:`vmap_cli.store.logread` reads it back.

A run writes one MCAP file per process: ``log.mcap`` for the first one, then ``log-1.mcap``,
``log-2.mcap``, ... for each resumption. MCAP has no append mode (the footer and summary sit at
the end of the file), so a resumed run never reopens an old file: ``RunLog.append`` starts
the next *segment* beside it, and ``read_log`` on the run folder reads all segments in order.
A segment records ``resume_step`` (the step of the checkpoint the run resumed from) in a
``vmap.segment`` metadata record; the reader drops the messages of earlier segments whose step
is above it, since the resumed run redoes those steps and the plots must not see them twice.

Topics and schemas (all JSON messages, schema encoding ``jsonschema``):

==============  ===========================  =================================================
topic           schema                       payload
==============  ===========================  =================================================
``/train``      ``vmap.Metrics``             ``step``, ``wall_time`` (run time so far), grouped keys
``/ceiling``    ``vmap.Metrics``             ``step`` 0, the scripted policy's ``mean``, ``stderr``
``/timing``     ``vmap.Metrics``             at a process's end: ``seconds/<part>`` it spent per part
``/eval``       ``vmap.Evaluation``          ``step``, ``mean``, ``stderr``, ``episode_rewards``,
                                             ``agent_means``
``/episode``    ``vmap.EpisodeStep``         ``step``, ``episode``, ``t``, ``actions``,
                                             ``statuses``, ``reward`` of one recorded step
any image       ``foxglove.CompressedImage`` ``timestamp``, ``frame_id``, ``data``, ``format``
==============  ===========================  =================================================

Grouped keys (``loss/policy``) are written nested (``{"loss": {"policy": ...}}``) so that
Foxglove's message paths read ``/train.loss.policy``; the reader flattens them back. JSON has no
NaN: non-finite floats are written as ``null``.

Frames use Foxglove's own JSON schema of ``foxglove.CompressedImage`` (``data`` a base64 string,
``contentEncoding: base64``), which Foxglove decodes for JSON channels and shows in its Image
panel. JSON was chosen over the protobuf schema because it needs no extra dependency (no
``protobuf``, ``foxglove-schemas-protobuf``, ``mcap-protobuf-support``) for a few PNGs per
evaluation; base64 costs a third more bytes, which zstd chunk compression partly wins back. The
payload also carries ``step``, which the schema allows (it lists no ``additionalProperties``).

Every message's ``log_time`` is the wall clock in ns, forced strictly increasing per writer.

Durability: chunks are small (:data:`CHUNK_SIZE`) and the writer flushes after every ``/eval``
message and at least every :data:`FLUSH_INTERVAL_S` seconds, so a killed process loses at most
the chunk in progress (log an evaluation's frames and episode steps before its ``/eval``
summary, so that its flush covers them). Such a file has no footer or summary: ``read_log``
streams it without seeking, with CRCs checked, and stops at the first record that cannot be
read, keeping what came before and saying why. A file that is not MCAP at all raises
:class:`LogError`.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import cv2
import numpy as np

MAGIC = b"\x89MCAP0\r\n"
"""The 8 bytes that open (and close) every MCAP file."""
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
CHUNK_SIZE = 64 * 1024
"""Bytes of messages per chunk: what a killed process can lose at most, besides the flush interval."""
FLUSH_INTERVAL_S = 30.0
"""Longest time between two flushes while messages arrive."""
FLUSH_TOPICS = frozenset({"/eval", "/ceiling"})
"""Topics whose every message is flushed at once: an evaluation is expensive, never lose one."""
DEFAULT_STEM = "log"
SEGMENT_METADATA = "vmap.segment"


class LogError(Exception):
    """A log that cannot be written or read (not an MCAP file, no log in a folder, misuse)."""


# Schemas --------------------------------------------------------------------------------------
METRICS_SCHEMA: dict[str, Any] = {
    "title": "vmap.Metrics",
    "description": "Scalars of one training step, grouped by key prefix (loss/, train/).",
    "type": "object",
    "properties": {
        "step": {"type": "integer", "minimum": 0, "description": "Environment steps so far"},
        "wall_time": {"type": "number", "description": "Seconds of run time so far"},
    },
    "required": ["step"],
}
EVAL_SCHEMA: dict[str, Any] = {
    "title": "vmap.Evaluation",
    "description": "One checkpoint evaluation: the total reward of every episode and its summary.",
    "type": "object",
    "properties": {
        "step": {"type": "integer", "minimum": 0},
        "wall_time": {"type": "number"},
        "mean": {"type": ["number", "null"], "description": "Mean total reward per episode"},
        "stderr": {"type": ["number", "null"], "description": "Standard error of the mean"},
        "episode_rewards": {"type": "array", "items": {"type": ["number", "null"]}},
        "agent_means": {"type": "array", "items": {"type": ["number", "null"]}},
    },
    "required": ["step", "mean", "stderr"],
}
EPISODE_SCHEMA: dict[str, Any] = {
    "title": "vmap.EpisodeStep",
    "description": "One time step of a recorded evaluation episode.",
    "type": "object",
    "properties": {
        "step": {"type": "integer", "minimum": 0, "description": "Training step of the checkpoint"},
        "episode": {"type": "integer", "minimum": 0},
        "t": {"type": "integer", "minimum": 0, "description": "Time step in the episode"},
        "actions": {"type": "array", "items": {"type": "integer"}},
        "statuses": {"type": "array", "items": {"type": ["string", "integer"]}},
        "reward": {"type": ["number", "null"]},
    },
    "required": ["step", "episode", "t"],
}
COMPRESSED_IMAGE_SCHEMA: dict[str, Any] = {
    # Foxglove's foxglove.CompressedImage, JSON flavour (github.com/foxglove/schemas, jsonschema/).
    "title": "foxglove.CompressedImage",
    "description": "A compressed image",
    "type": "object",
    "properties": {
        "timestamp": {
            "type": "object",
            "title": "time",
            "properties": {
                "sec": {"type": "integer", "minimum": 0},
                "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
            },
            "description": "Timestamp of image",
        },
        "frame_id": {"type": "string", "description": "Frame of reference for the image."},
        "data": {"type": "string", "contentEncoding": "base64", "description": "Compressed image data"},
        "format": {"type": "string", "description": "Image format"},
    },
}
TOPIC_SCHEMAS = {"/eval": EVAL_SCHEMA, "/episode": EPISODE_SCHEMA}
"""Topics with their own schema; every other JSON topic is ``vmap.Metrics``."""
IMAGE_SCHEMA_NAME = COMPRESSED_IMAGE_SCHEMA["title"]


# Payload helpers ------------------------------------------------------------------------------
def plain(value: Any) -> Any:
    """A JSON-ready copy of ``value``: numpy to Python, non-finite floats to None."""
    if isinstance(value, np.ndarray):
        return plain(value.tolist())
    if isinstance(value, np.generic):
        return plain(value.item())
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [plain(v) for v in value]
    return value


def nest(values: Mapping[str, Any]) -> dict[str, Any]:
    """``{"loss/policy": x}`` -> ``{"loss": {"policy": x}}``, refusing a key that is also a group."""
    out: dict[str, Any] = {}
    for key, value in values.items():
        *groups, leaf = key.split("/")
        node = out
        for group in groups:
            node = node.setdefault(group, {})
            if not isinstance(node, dict):
                raise ValueError(f"metric key {key!r} clashes with the metric {group!r}")
        if leaf in node:
            raise ValueError(f"metric key {key!r} clashes with another key")
        node[leaf] = plain(value)
    return out


def flatten(payload: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """The inverse of :func:`_nest`."""
    out: dict[str, Any] = {}
    for key, value in payload.items():
        if isinstance(value, dict):
            out.update(flatten(value, f"{prefix}{key}/"))
        else:
            out[f"{prefix}{key}"] = value
    return out


def encode_png(image: bytes | bytearray | memoryview | np.ndarray) -> bytes:
    """PNG bytes of ``image``: PNG bytes as they are, or a uint8 array (H, W), (H, W, 3) RGB or (H, W, 4) RGBA."""
    if isinstance(image, bytes | bytearray | memoryview):
        data = bytes(image)
        if not data.startswith(PNG_SIGNATURE):
            raise ValueError("image bytes are not a PNG")
        return data
    array = np.asarray(image)
    if array.dtype != np.uint8:
        raise ValueError(f"image array must be uint8, got {array.dtype}")
    if array.ndim == 3 and array.shape[2] == 1:
        array = array[:, :, 0]
    if array.ndim == 3 and array.shape[2] in (3, 4):
        array = cv2.cvtColor(array, cv2.COLOR_RGB2BGR if array.shape[2] == 3 else cv2.COLOR_RGBA2BGRA)
    elif array.ndim != 2:
        raise ValueError(f"image array must be (H, W), (H, W, 3) or (H, W, 4), got {array.shape}")
    ok, buffer = cv2.imencode(".png", array)
    if not ok:
        raise ValueError("PNG encoding failed")
    return buffer.tobytes()


# Segments -------------------------------------------------------------------------------------
def base_file(path: str | Path) -> Path:
    """The first segment's file: ``path`` itself if it names a ``.mcap`` file, else ``path/log.mcap``."""
    path = Path(path)
    return path if path.suffix == ".mcap" else path / f"{DEFAULT_STEM}.mcap"


def segment_paths(base: str | Path) -> list[Path]:
    """Existing segments of the log whose first file is ``base`` (or of a run folder), in write order."""
    base = base_file(base)
    pattern = re.compile(rf"^{re.escape(base.stem)}(?:-(\d+))?\.mcap$")
    found = []
    if base.parent.is_dir():
        for child in base.parent.iterdir():
            match = pattern.match(child.name)
            if match and child.is_file():
                found.append((int(match.group(1) or 0), child))
    return [p for _, p in sorted(found)]


def segment_file(base: Path, index: int) -> Path:
    return base if index == 0 else base.with_name(f"{base.stem}-{index}.mcap")


def check_step(step: int) -> int:
    value = int(step)
    if value < 0:
        raise ValueError(f"step must be >= 0, got {step}")
    return value
