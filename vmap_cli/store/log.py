"""Writes a run's MCAP log (format: :mod:`vmap_cli.store.logformat`), one segment per process.

Every message's ``log_time`` is the wall clock in ns, forced strictly increasing per writer.
Chunks are small and the writer flushes after every ``/eval`` message and at least every
:data:`~vmap_cli.store.logformat.FLUSH_INTERVAL_S` seconds, so a killed process loses at most the
chunk in progress.
"""

from __future__ import annotations

import base64
import json
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Self

import numpy as np
from mcap.writer import CompressionType, Writer

from vmap_cli.store.logformat import (
    CHUNK_SIZE,
    COMPRESSED_IMAGE_SCHEMA,
    FLUSH_INTERVAL_S,
    FLUSH_TOPICS,
    METRICS_SCHEMA,
    SEGMENT_METADATA,
    TOPIC_SCHEMAS,
    LogError,
    base_file,
    check_step,
    encode_png,
    nest,
    plain,
    segment_file,
    segment_paths,
)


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
        return cls(base_file(path), 0, None)

    @classmethod
    def append(cls, path: str | Path, resume_step: int | None = None) -> Self:
        """Start the next segment (``log-<n>.mcap``) of an existing log, for a resumed run.

        ``resume_step`` is the step of the checkpoint resumed from: readers drop the earlier
        segments' messages past it, which the resumed run will write again.
        """
        base = base_file(path)
        existing = segment_paths(base)
        index = 0
        if existing:
            last = existing[-1]
            index = 1 if last == base else int(last.stem.rsplit("-", 1)[1]) + 1
        return cls(segment_file(base, index), index, resume_step)

    # Writing ------------------------------------------------------------------------------
    def metrics(
        self,
        topic: str,
        step: int,
        values: Mapping[str, float | int | list | None],
        wall_time: float | None = None,
    ) -> None:
        """Log the scalars (or lists) ``values`` of ``step`` on ``topic``; keys may be grouped (``loss/value``)."""
        payload: dict[str, Any] = {"step": check_step(step)}
        if wall_time is not None:
            payload["wall_time"] = plain(float(wall_time))
        for key, value in nest(values).items():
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
            "step": check_step(step),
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
