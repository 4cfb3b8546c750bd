"""Recovery of a log segment whose writer was killed: rewritten as a complete MCAP file.

A killed writer leaves a file with no summary or footer; vmap's reader streams it, but the
``mcap`` library's indexed reader (and so Foxglove) refuses it. :func:`recover_segment` copies
every record readable before the cut (schemas, channels, messages, metadata) into a new,
complete file and puts it in the old one's place, as ``mcap recover`` does.
"""

from __future__ import annotations

import os
from pathlib import Path

from mcap.records import Channel, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from vmap_cli.store.logformat import CHUNK_SIZE, MAGIC, LogError, segment_paths


def _records(path: Path) -> tuple[list[object], str]:
    """The records before the first unreadable one, and how the file ends: complete, truncated or corrupt."""
    out: list[object] = []
    size = path.stat().st_size
    with open(path, "rb") as stream:
        if stream.read(len(MAGIC)) != MAGIC:
            raise LogError(f"corrupt log {path}: not an MCAP file")
        stream.seek(0)
        records = StreamReader(stream, validate_crcs=True, record_size_limit=max(size, 1)).records
        while True:
            try:
                record = next(records)
            except Exception:  # the end without a footer, or a damaged record: whatever the library raises
                return out, "truncated" if stream.tell() >= size else "corrupt"
            if isinstance(record, Footer):
                return out, "complete"
            out.append(record)


def recover_segment(path: Path) -> bool:
    """Rewrite ``path`` as a complete MCAP file if its writer was cut off; returns whether it did.

    Only a file that reads well up to its end is rewritten: one damaged in the middle keeps its
    bytes (the reader reports it), since a rewrite would drop what follows the damage.
    """
    if path.stat().st_size < len(MAGIC):
        path.unlink()  # killed before the header: nothing to keep
        return True
    records, ending = _records(path)
    if ending != "truncated":
        return False
    tmp = path.with_name(f".{path.name}.recover")
    with open(tmp, "wb") as stream:
        writer = Writer(stream, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD)
        writer.start(profile="", library="vmap (recovered)")
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        for record in records:
            if isinstance(record, Schema):
                schemas[record.id] = writer.register_schema(record.name, record.encoding, record.data)
            elif isinstance(record, Channel) and record.schema_id in schemas:
                channels[record.id] = writer.register_channel(
                    record.topic, record.message_encoding, schemas[record.schema_id], record.metadata
                )
            elif isinstance(record, Metadata):
                writer.add_metadata(record.name, record.metadata)
            elif isinstance(record, Message) and record.channel_id in channels:
                writer.add_message(
                    channels[record.channel_id], record.log_time, record.data, record.publish_time, record.sequence
                )
        writer.finish()
        stream.flush()
        os.fsync(stream.fileno())
    os.replace(tmp, path)
    return True


def recover_log(run_dir: Path) -> list[str]:
    """Recover every incomplete segment of a run's log; returns the names of those rewritten."""
    return [p.name for p in segment_paths(run_dir) if recover_segment(p)]
