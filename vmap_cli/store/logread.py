"""Reads a run's MCAP log back (format: :mod:`vmap_cli.store.logformat`): all segments, in order.

A truncated segment (a killed writer) yields what was written before the cut, CRCs checked,
and says why it stopped in :attr:`LogData.incomplete`; a file that is not MCAP raises
:class:`~vmap_cli.store.logformat.LogError`. Frames are decoded only when asked for
(``images=True``): resuming, ``runs show`` and plots read the metrics alone.
"""

from __future__ import annotations

import base64
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from mcap.records import Channel, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from vmap_cli.store.logformat import (
    DEFAULT_STEM,
    IMAGE_SCHEMA_NAME,
    MAGIC,
    SEGMENT_METADATA,
    LogError,
    flatten,
    segment_paths,
)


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


@dataclass
class _Entry:
    topic: str
    schema: str
    step: int
    log_time: int
    payload: dict[str, Any]


def _read_segment(path: Path, images: bool) -> tuple[list[_Entry], dict[str, str], str | None]:
    """Entries (frames only if ``images``), segment metadata and why reading stopped early (None: complete)."""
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
                if schema.name == IMAGE_SCHEMA_NAME and not images:
                    continue  # a frame's base64 PNG is most of the log: decode it only when asked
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


def read_log(path: str | Path, images: bool = False) -> LogData:
    """Read a run's log: a run folder (all its segments, in order) or one ``.mcap`` file; frames if ``images``.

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
        segment, meta, reason = _read_segment(file, images)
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
            data.metrics.setdefault(e.topic, []).append({"log_time": e.log_time, **flatten(e.payload)})
    return data
