"""A run recorded as one MCAP file (the format of ROS 2 bags, read by Foxglove, PlotJuggler and
Rerun): every journal event on the channel ``journal``, every bus message on its zenoh key (a
driver's publications as they arrive; a command on its key and its reply on ``<key>/reply``), the
tree (YAML and BT.CPP XML) as attachments and the run's params, seed, faults and scene as metadata.

Messages are JSON, each channel with a JSON schema. The file is written as the run goes, a chunk
at a time (CHUNK bytes, compressed) handed to the kernel as it is finished, so a run killed at any
moment leaves a file whose chunks up to the last one finished read back (:func:`read_messages` reads such a file).
"""

from __future__ import annotations

import json
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from shokunin.runtime.journal import _clean

CHUNK = 64 * 1024  # bytes of messages a chunk holds before it is written out
JOURNAL = "journal"
OBJECT_SCHEMA = json.dumps({"type": "object"}).encode()  # a JSON message: any object
EVENT_SCHEMA = json.dumps(
    {
        "type": "object",
        "properties": {"t": {"type": "number"}, "event": {"type": "string"}},
        "required": ["t", "event"],
    }
).encode()


class Recording:
    """Writes one run's MCAP file at ``path``; ``clock`` (s) stamps what is recorded. Thread-safe:
    the bus's threads and the tree's record into it at once."""

    def __init__(self, path: str | Path, clock):
        from mcap.writer import CompressionType, Writer

        self.path, self.clock = Path(path), clock
        self.start = clock()
        self._lock = threading.Lock()
        self._file = open(self.path, "wb")  # noqa: SIM115 - closed by close()
        self._writer = Writer(self._file, chunk_size=CHUNK, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="shokunin")
        self._schemas = {
            name: self._writer.register_schema(name, "jsonschema", data)
            for name, data in (("shokunin.Event", EVENT_SCHEMA), ("shokunin.Message", OBJECT_SCHEMA))
        }
        self._channels: dict[str, int] = {}
        self._sequence = 0
        self.closed = False

    def event(self, event: str, /, **fields: Any) -> None:
        """A journal event, as the journal writes it (``t`` from the recording's start)."""
        record = {"t": round(self.clock() - self.start, 6), "event": event}
        record.update((k, v) for k, v in fields.items() if k not in record)
        self._add(JOURNAL, "shokunin.Event", record)

    def message(self, key: str, message: dict[str, Any]) -> None:
        """A bus message on zenoh key ``key``."""
        self._add(key, "shokunin.Message", message)

    def attach(self, name: str, media_type: str, data: bytes) -> None:
        with self._lock:
            if not self.closed:
                now = self._nanoseconds()
                self._writer.add_attachment(now, now, name, media_type, data)

    def metadata(self, name: str, data: dict[str, Any]) -> None:
        """``data``'s values as JSON strings (MCAP's metadata holds strings)."""
        with self._lock:
            if not self.closed:
                self._writer.add_metadata(name, {k: json.dumps(_clean(v), default=str) for k, v in data.items()})

    def close(self) -> None:
        with self._lock:
            if self.closed:
                return
            self.closed = True
            try:
                self._writer.finish()
            finally:
                self._file.close()

    def _add(self, topic: str, schema: str, message: dict[str, Any]) -> None:
        data = json.dumps(_clean(message), default=str, allow_nan=False).encode()
        with self._lock:
            if self.closed:
                return
            channel = self._channels.get(topic)
            if channel is None:
                channel = self._channels[topic] = self._writer.register_channel(topic, "json", self._schemas[schema])
            now = self._nanoseconds()
            self._sequence += 1
            self._writer.add_message(channel, now, data, now, self._sequence)
            self._file.flush()  # a chunk the writer just finished goes to the kernel now (else nothing waits)

    def _nanoseconds(self) -> int:
        return max(0, int(round((self.clock() - self.start) * 1e9)))


def read_messages(path: str | Path) -> Iterator[tuple[str, dict[str, Any], str | None]]:
    """Every message of an MCAP file in the order written: (channel, message, its schema's
    name). A file whose writer was killed reads up to its last whole chunk."""
    import struct

    from mcap.exceptions import McapError
    from mcap.records import Channel, Chunk, Message, Schema
    from mcap.stream_reader import StreamReader, breakup_chunk

    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, int]] = {}

    def take(record) -> Iterator[tuple[str, dict[str, Any], str | None]]:
        if isinstance(record, Schema):
            schemas[record.id] = record.name
        elif isinstance(record, Channel):
            channels[record.id] = (record.topic, record.schema_id)
        elif isinstance(record, Message):
            topic, schema = channels[record.channel_id]
            yield topic, json.loads(record.data), schemas.get(schema)

    with open(path, "rb") as stream:
        records = StreamReader(stream, skip_magic=False).records
        try:
            for record in records:
                for inner in breakup_chunk(record) if isinstance(record, Chunk) else [record]:
                    yield from take(inner)
        except (McapError, EOFError, ValueError, struct.error):  # the file ends inside a record: a killed writer
            return
