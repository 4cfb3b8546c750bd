"""The MCAP log of a run: training metrics, evaluations, evaluation frames and recorded episodes.

A run writes one MCAP file per process: ``log.mcap`` for the first one, then ``log-1.mcap``,
``log-2.mcap``, ... for each resumption. MCAP has no append mode (the footer and summary sit at
the end of the file), so a resumed run never reopens an old file: :meth:`RunLog.append` starts
the next *segment* beside it, and :func:`read_log` on the run folder reads all segments in
order. A segment records ``resume_step`` (the step of the checkpoint the run resumed from) in a
``vmap.segment`` metadata record; the reader drops the messages of earlier segments whose step
is above it, since the resumed run redoes those steps and the plots must not see them twice.

Topics and schemas (all JSON messages, schema encoding ``jsonschema``):

==============  ===========================  =================================================
topic           schema                       payload
==============  ===========================  =================================================
``/train`` ...  ``vmap.Metrics``             ``step``, ``wall_time``, grouped keys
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
summary, so that its flush covers them). Such a file has no footer or summary: :func:`read_log` streams it without
seeking, with CRCs checked, and stops at the first record that cannot be read, keeping what came
before and saying why in :attr:`LogData.incomplete`. A file that is not MCAP at all raises
:class:`LogError`.
"""

from __future__ import annotations

import base64
import json
import math
import re
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Self

import cv2
import numpy as np
from mcap.records import Channel, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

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
def _plain(value: Any) -> Any:
    """A JSON-ready copy of ``value``: numpy to Python, non-finite floats to None."""
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, np.generic):
        return _plain(value.item())
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


def _nest(values: Mapping[str, Any]) -> dict[str, Any]:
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
        node[leaf] = _plain(value)
    return out


def _flatten(payload: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """The inverse of :func:`_nest`."""
    out: dict[str, Any] = {}
    for key, value in payload.items():
        if isinstance(value, dict):
            out.update(_flatten(value, f"{prefix}{key}/"))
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
def _base_file(path: str | Path) -> Path:
    """The first segment's file: ``path`` itself if it names a ``.mcap`` file, else ``path/log.mcap``."""
    path = Path(path)
    return path if path.suffix == ".mcap" else path / f"{DEFAULT_STEM}.mcap"


def segment_paths(base: str | Path) -> list[Path]:
    """Existing segments of the log whose first file is ``base`` (or of a run folder), in write order."""
    base = _base_file(base)
    pattern = re.compile(rf"^{re.escape(base.stem)}(?:-(\d+))?\.mcap$")
    found = []
    if base.parent.is_dir():
        for child in base.parent.iterdir():
            match = pattern.match(child.name)
            if match and child.is_file():
                found.append((int(match.group(1) or 0), child))
    return [p for _, p in sorted(found)]


def _segment_file(base: Path, index: int) -> Path:
    return base if index == 0 else base.with_name(f"{base.stem}-{index}.mcap")


# Writer ---------------------------------------------------------------------------------------
class RunLog:
    """Writes one segment of a run's log. Use :meth:`open` or :meth:`append`, ideally in a ``with`` block."""

    def __init__(self, file: Path, segment: int, resume_step: int | None) -> None:
        """Create ``file`` (never overwriting) and write its header and segment record."""
        file.parent.mkdir(parents=True, exist_ok=True)
        try:
            self._stream = open(file, "xb")  # closed in close()
        except FileExistsError:
            raise LogError(f"log {file} exists; resume with RunLog.append") from None
        self.path = file
        self.segment = segment
        self._writer = Writer(self._stream, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="vmap")
        meta = {"segment": str(segment), "created_ns": str(time.time_ns())}
        if resume_step is not None:
            meta["resume_step"] = str(int(resume_step))
        self._writer.add_metadata(SEGMENT_METADATA, meta)
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, tuple[int, str]] = {}  # topic -> (channel id, schema name)
        self._sequence = 0
        self._last_ns = 0
        self._closed = False
        self.flush()

    @classmethod
    def open(cls, path: str | Path) -> Self:
        """Start a new run's log: ``path`` is the run folder (``log.mcap`` inside) or the ``.mcap`` file."""
        return cls(_base_file(path), 0, None)

    @classmethod
    def append(cls, path: str | Path, resume_step: int | None = None) -> Self:
        """Start the next segment (``log-<n>.mcap``) of an existing log, for a resumed run.

        ``resume_step`` is the step of the checkpoint resumed from: readers drop the earlier
        segments' messages past it, which the resumed run will write again.
        """
        base = _base_file(path)
        existing = segment_paths(base)
        index = 0
        if existing:
            last = existing[-1]
            index = 1 if last == base else int(last.stem.rsplit("-", 1)[1]) + 1
        return cls(_segment_file(base, index), index, resume_step)

    # Writing ------------------------------------------------------------------------------
    def metrics(
        self,
        topic: str,
        step: int,
        values: Mapping[str, float | int | list | None],
        wall_time: float | None = None,
    ) -> None:
        """Log the scalars (or lists) ``values`` of ``step`` on ``topic``; keys may be grouped (``loss/value``)."""
        payload: dict[str, Any] = {"step": _step(step)}
        if wall_time is not None:
            payload["wall_time"] = _plain(float(wall_time))
        for key, value in _nest(values).items():
            if key in payload:
                raise ValueError(f"metric key {key!r} is reserved")
            payload[key] = value
        schema = TOPIC_SCHEMAS.get(topic, METRICS_SCHEMA)
        self._write(topic, schema, payload)
        if topic in FLUSH_TOPICS:
            self.flush()

    def evaluation(
        self,
        step: int,
        mean: float,
        stderr: float,
        episode_rewards: Sequence[float],
        agent_means: Sequence[float] = (),
        wall_time: float | None = None,
    ) -> None:
        """Log one checkpoint evaluation on ``/eval`` (and flush, like every ``/eval`` message)."""
        values = {
            "mean": mean,
            "stderr": stderr,
            "episode_rewards": list(episode_rewards),
            "agent_means": list(agent_means),
        }
        self.metrics("/eval", step, values, wall_time=wall_time)

    def episode_step(
        self,
        step: int,
        episode: int,
        t: int,
        actions: Sequence[int],
        statuses: Sequence[int | str],
        reward: float | None = None,
        **extra: Any,
    ) -> None:
        """Log one time step ``t`` of recorded evaluation episode ``episode`` of checkpoint ``step`` on ``/episode``."""
        values = {"episode": int(episode), "t": int(t), "actions": list(actions), "statuses": list(statuses)}
        values["reward"] = reward
        self.metrics("/episode", step, {**values, **extra})

    def image(
        self,
        topic: str,
        step: int,
        image: bytes | bytearray | memoryview | np.ndarray,
        frame_id: str = "colour",
    ) -> None:
        """Log a frame (PNG bytes or a uint8 RGB/grey array) as a ``foxglove.CompressedImage`` on ``topic``."""
        data = encode_png(image)
        log_time = self._now_ns()
        payload = {
            "timestamp": {"sec": log_time // 1_000_000_000, "nsec": log_time % 1_000_000_000},
            "frame_id": frame_id,
            "data": base64.b64encode(data).decode("ascii"),
            "format": "png",
            "step": _step(step),
        }
        self._write(topic, COMPRESSED_IMAGE_SCHEMA, payload, log_time)

    def flush(self) -> None:
        """Close the chunk in progress and push everything to the OS, so that a kill loses nothing so far."""
        self._writer.flush()
        self._last_flush = time.monotonic()

    def close(self) -> None:
        """Write the summary and footer; idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.finish()
        finally:
            self._stream.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # Internals ----------------------------------------------------------------------------
    def _now_ns(self) -> int:
        """The wall clock in ns, strictly increasing even if the clock steps back."""
        self._last_ns = max(time.time_ns(), self._last_ns + 1)
        return self._last_ns

    def _channel(self, topic: str, schema: dict[str, Any]) -> int:
        name = schema["title"]
        if topic in self._channels:
            channel_id, channel_schema = self._channels[topic]
            if channel_schema != name:
                raise LogError(f"topic {topic} carries {channel_schema}, not {name}")
            return channel_id
        if name not in self._schemas:
            self._schemas[name] = self._writer.register_schema(
                name=name, encoding="jsonschema", data=json.dumps(schema).encode()
            )
        channel_id = self._writer.register_channel(topic=topic, message_encoding="json", schema_id=self._schemas[name])
        self._channels[topic] = (channel_id, name)
        return channel_id

    def _write(self, topic: str, schema: dict[str, Any], payload: dict[str, Any], log_time: int | None = None) -> None:
        if self._closed:
            raise LogError(f"log {self.path} is closed")
        channel_id = self._channel(topic, schema)
        log_time = self._now_ns() if log_time is None else log_time
        data = json.dumps(payload, separators=(",", ":"), allow_nan=False).encode()
        self._writer.add_message(
            channel_id=channel_id, log_time=log_time, data=data, publish_time=log_time, sequence=self._sequence
        )
        self._sequence += 1
        if time.monotonic() - self._last_flush > FLUSH_INTERVAL_S:
            self.flush()


def _step(step: int) -> int:
    value = int(step)
    if value < 0:
        raise ValueError(f"step must be >= 0, got {step}")
    return value


# Reader ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class LogImage:
    """One logged frame."""

    topic: str
    step: int
    log_time: int
    frame_id: str
    format: str
    data: bytes

    def decode(self) -> np.ndarray:
        """The frame as a uint8 array: (H, W) grey or (H, W, 3) RGB."""
        array = cv2.imdecode(np.frombuffer(self.data, np.uint8), cv2.IMREAD_UNCHANGED)
        if array is None:
            raise LogError(f"frame on {self.topic} at step {self.step} does not decode")
        if array.ndim == 3:
            array = cv2.cvtColor(array, cv2.COLOR_BGR2RGB if array.shape[2] == 3 else cv2.COLOR_BGRA2RGBA)
        return array


@dataclass
class LogData:
    """All that a log holds, its segments merged."""

    metrics: dict[str, list[dict[str, Any]]] = field(default_factory=dict)
    """JSON topic -> records in write order: ``step``, ``log_time`` and flat keys (``loss/policy``)."""
    images: list[LogImage] = field(default_factory=list)
    segments: list[Path] = field(default_factory=list)
    incomplete: dict[str, str] = field(default_factory=dict)
    """Segment file name -> why reading stopped before its footer (a killed writer: truncated)."""

    def series(self, topic: str, key: str) -> tuple[list[int], list[Any]]:
        """Steps and values of ``key`` on ``topic``, skipping records without it."""
        rows = [r for r in self.metrics.get(topic, []) if key in r]
        return [r["step"] for r in rows], [r[key] for r in rows]


@dataclass
class _Entry:
    topic: str
    schema: str
    step: int
    log_time: int
    payload: dict[str, Any]


def _read_segment(path: Path) -> tuple[list[_Entry], dict[str, str], str | None]:
    """Entries, segment metadata and why reading stopped early (None: the file is complete)."""
    with open(path, "rb") as stream:
        head = stream.read(len(MAGIC))
        if head != MAGIC:
            if MAGIC.startswith(head):  # empty, or cut inside the magic: killed right after creation
                return [], {}, "truncated before the header"
            raise LogError(f"corrupt log {path}: not an MCAP file (bad magic {head!r})")
        stream.seek(0)
        size = path.stat().st_size
        records = StreamReader(stream, validate_crcs=True, record_size_limit=size).records
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        entries: list[_Entry] = []
        meta: dict[str, str] = {}
        reason = None
        while True:
            try:
                record = next(records)
            except StopIteration:
                break
            except Exception as exc:  # cut bytes surface as EndOfFile, struct.error, CRC or zstd errors
                where = "truncated" if stream.tell() >= size else "corrupt record"
                reason = f"{where} near byte {stream.tell()} of {size} ({type(exc).__name__}: {exc})"
                break
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Metadata) and record.name == SEGMENT_METADATA:
                meta = dict(record.metadata)
            elif isinstance(record, Message):
                channel = channels.get(record.channel_id)
                schema = schemas.get(channel.schema_id) if channel else None
                if channel is None or schema is None or channel.message_encoding != "json":
                    continue  # not written by RunLog: skip rather than guess
                try:
                    payload = json.loads(record.data)
                    step = int(payload.get("step", 0))
                except (ValueError, TypeError, AttributeError):
                    reason = f"corrupt message on {channel.topic} at log_time {record.log_time}"
                    break
                entries.append(_Entry(channel.topic, schema.name, step, record.log_time, payload))
            elif isinstance(record, Footer):
                break
    return entries, meta, reason


def read_log(path: str | Path) -> LogData:
    """Read a run's log: a run folder (all its segments, in order) or one ``.mcap`` file.

    Truncated segments yield what was written before the cut; see :attr:`LogData.incomplete`.
    Raises :class:`LogError` if there is no log or a file is not MCAP.
    """
    path = Path(path)
    files = [path] if path.is_file() else segment_paths(path)
    if not files:
        raise LogError(f"no log in {path}: expected {DEFAULT_STEM}.mcap")
    data = LogData(segments=files)
    entries: list[_Entry] = []
    for file in files:
        segment, meta, reason = _read_segment(file)
        if "resume_step" in meta:
            resume_step = int(meta["resume_step"])
            entries = [e for e in entries if e.step <= resume_step]
        entries.extend(segment)
        if reason is not None:
            data.incomplete[file.name] = reason
    for e in entries:
        if e.schema == IMAGE_SCHEMA_NAME:
            p = e.payload
            image = base64.b64decode(p.get("data", ""))
            data.images.append(LogImage(e.topic, e.step, e.log_time, p.get("frame_id", ""), p.get("format", ""), image))
        else:
            data.metrics.setdefault(e.topic, []).append({"log_time": e.log_time, **_flatten(e.payload)})
    return data
