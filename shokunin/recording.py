"""A run recorded as one MCAP file (the format of ROS 2 bags, read by Foxglove, PlotJuggler and
Rerun): every journal event on the channel ``journal``, every bus message on its zenoh key (a
driver's publications as they arrive; a command on its key and its reply on ``<key>/reply``), the
tree (YAML and BT.CPP XML) as attachments and the run's params, seed, faults and scene as metadata.
A cell's messages are also shown the way Foxglove draws them (:class:`CellViews`): the tool's pose
and each capture's points in the world, in Foxglove's own schemas; the joints and the wrench.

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

import orjson

from shokunin.runtime.journal import ENCODING

CHUNK = 64 * 1024  # bytes of messages a chunk holds before it is written out
RECORDED_POINTS = 100_000  # the most points of a capture ``/camera/points`` shows (every k-th: enough to see)
JOURNAL = "journal"


_VECTOR = {"type": "object", "properties": {axis: {"type": "number"} for axis in "xyz"}}
_TIME = {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}}
_POSE = {
    "type": "object",
    "properties": {
        "position": _VECTOR,
        "orientation": {"type": "object", "properties": {axis: {"type": "number"} for axis in "xyzw"}},
    },
}
SCHEMAS = {  # name -> JSON schema; the foxglove.* ones are Foxglove's own, which it draws in 3D
    "shokunin.Event": {
        "type": "object",
        "properties": {"t": {"type": "number"}, "event": {"type": "string"}},
        "required": ["t", "event"],
    },
    "shokunin.Message": {"type": "object"},  # a bus message: any JSON object
    "foxglove.PoseInFrame": {
        "type": "object",
        "properties": {"timestamp": _TIME, "frame_id": {"type": "string"}, "pose": _POSE},
    },
    "foxglove.PointCloud": {
        "type": "object",
        "properties": {
            "timestamp": _TIME,
            "frame_id": {"type": "string"},
            "pose": _POSE,
            "point_stride": {"type": "integer"},
            "fields": {"type": "array", "items": {"type": "object"}},
            "data": {"type": "string", "contentEncoding": "base64"},
        },
    },
    "shokunin.JointState": {
        "type": "object",
        "properties": {
            "t": {"type": "number"},
            "name": {"type": "array", "items": {"type": "string"}},
            "position": {"type": "array", "items": {"type": "number"}},
        },
    },
    "shokunin.Wrench": {
        "type": "object",
        "properties": {"t": {"type": "number"}, "force": _VECTOR, "torque": _VECTOR},
    },
}
FLOAT32 = 7  # foxglove.NumericType of a float32 field


class CellViews:
    """What a robot cell's bus messages show, in the schemas a viewer draws: the arm's state as
    its joints (``/<arm>/joints``) and the tool's pose in the world (``/<arm>/tcp``,
    foxglove.PoseInFrame), the F/T sensor's as its wrench (``/ft/wrench``), and each capture's
    points in the world frame (``/camera/points``, foxglove.PointCloud, the camera's pose where
    the scene has it: on the hand, where the arm's last state put it; thinned to every k-th
    point, at most RECORDED_POINTS: a camera's million points a capture would make the file
    mostly clouds)."""

    def __init__(self, robot, scene):
        self.robot, self.scene = robot, scene
        self.names = [f"joint{i + 1}" for i in range(robot.nq)]
        self.tcp = None  # the tool's pose at the arm's last state

    def __call__(self, key: str, message: dict[str, Any]) -> list[tuple[str, str, dict[str, Any]]]:
        device, topic = key.split("/")[2], "/".join(key.split("/")[3:])
        if device == "arm" and topic == "state" and isinstance(message.get("q"), list):
            return self._arm(message)
        if device == "ft" and topic == "state" and "force" in message and "torque" in message:
            vector = lambda v: dict(zip("xyz", v, strict=True))  # noqa: E731
            wrench = {"t": message.get("t"), "force": vector(message["force"]), "torque": vector(message["torque"])}
            return [("/ft/wrench", "shokunin.Wrench", wrench)]
        if device == "camera" and topic == "capture/reply" and message.get("encoding") == "float32-le xyz":
            return self._points(message)
        return []

    def _arm(self, message: dict[str, Any]) -> list[tuple[str, str, dict[str, Any]]]:
        import numpy as np

        self.tcp = self.robot.fk(np.asarray(message["q"], dtype=float))
        stamp = message.get("t")
        pose = {"timestamp": _time(stamp), "frame_id": "world", "pose": _pose(self.tcp)}
        joints = {"t": stamp, "name": self.names, "position": message["q"]}
        return [("/arm/joints", "shokunin.JointState", joints), ("/arm/tcp", "foxglove.PoseInFrame", pose)]

    def _points(self, message: dict[str, Any]) -> list[tuple[str, str, dict[str, Any]]]:
        import base64

        camera = self.scene.camera
        if camera is None or not isinstance(message.get("data"), bytes):
            return []
        if self.scene.camera_on_tcp and self.tcp is not None:
            camera = self.scene.camera_at(self.tcp)
        cloud = {
            "timestamp": _time(message.get("t")),
            "frame_id": "world",
            "pose": _pose(camera.pose),
            "point_stride": 12,
            "fields": [{"name": axis, "offset": 4 * i, "type": FLOAT32} for i, axis in enumerate("xyz")],
            "data": base64.b64encode(_thinned(message["data"])).decode(),
        }
        return [("/camera/points", "foxglove.PointCloud", cloud)]


def _thinned(data: bytes) -> bytes:
    """Every k-th point of a float32 xyz cloud, at most RECORDED_POINTS of them."""
    count = len(data) // 12
    if count <= RECORDED_POINTS:
        return data
    import numpy as np

    points = np.frombuffer(data, dtype="<f4", count=3 * count).reshape(-1, 3)
    return points[:: -(-count // RECORDED_POINTS)].tobytes()


def _time(seconds: float | None) -> dict[str, int]:
    nanoseconds = max(0, int(round((seconds or 0.0) * 1e9)))
    return {"sec": nanoseconds // 1_000_000_000, "nsec": nanoseconds % 1_000_000_000}


def _pose(pose) -> dict[str, Any]:
    """A pinocchio SE3 as a Foxglove pose (its quaternion x, y, z, w)."""
    import pinocchio as pin

    x, y, z, w = pin.Quaternion(pose.rotation).coeffs()
    position = pose.translation
    return {
        "position": {"x": float(position[0]), "y": float(position[1]), "z": float(position[2])},
        "orientation": {"x": float(x), "y": float(y), "z": float(z), "w": float(w)},
    }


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
        self._schemas: dict[str, int] = {}  # registered as first used
        self._channels: dict[str, int] = {}
        self.views: list = []  # each (key, message) -> [(channel, schema, message)]: more ways to show it
        self._sequence = 0
        self.closed = False

    def event(self, event: str, /, **fields: Any) -> None:
        """A journal event, as the journal writes it (``t`` from the recording's start)."""
        record = {"t": round(self.clock() - self.start, 6), "event": event}
        record.update((k, v) for k, v in fields.items() if k not in record)
        self._add(JOURNAL, "shokunin.Event", record)

    def message(self, key: str, message: dict[str, Any]) -> None:
        """A bus message on zenoh key ``key`` (a binary payload, ``data``, as its length,
        ``data_bytes``), and what the views make of it."""
        fields = {k: v for k, v in message.items() if k != "data"}
        if isinstance(message.get("data"), bytes):
            fields["data_bytes"] = len(message["data"])
        self._add(key, "shokunin.Message", fields)
        for view in self.views:
            for channel, schema, shown in view(key, message):
                self._add(channel, schema, shown)

    def attach(self, name: str, media_type: str, data: bytes) -> None:
        with self._lock:
            if not self.closed:
                now = self._nanoseconds()
                self._writer.add_attachment(now, now, name, media_type, data)

    def metadata(self, name: str, data: dict[str, Any]) -> None:
        """``data``'s values as JSON strings (MCAP's metadata holds strings)."""
        with self._lock:
            if not self.closed:
                self._writer.add_metadata(
                    name, {k: orjson.dumps(v, default=str, option=ENCODING).decode() for k, v in data.items()}
                )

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
        data = orjson.dumps(message, default=str, option=orjson.OPT_SERIALIZE_NUMPY)  # NaN and inf as null
        with self._lock:
            if self.closed:
                return
            channel = self._channels.get(topic)
            if channel is None:
                if schema not in self._schemas:
                    self._schemas[schema] = self._writer.register_schema(
                        schema, "jsonschema", json.dumps(SCHEMAS[schema]).encode()
                    )
                channel = self._channels[topic] = self._writer.register_channel(topic, "json", self._schemas[schema])
            now = self._nanoseconds()
            self._sequence += 1
            self._writer.add_message(channel, now, data, now, self._sequence)
            self._file.flush()  # a chunk the writer just finished goes to the kernel now (else nothing waits)

    def _nanoseconds(self) -> int:
        return max(0, int(round((self.clock() - self.start) * 1e9)))


def read_messages(path: str | Path, topics: set[str] | None = None) -> Iterator[tuple[str, dict[str, Any], str | None]]:
    """Every message of an MCAP file in the order written (those on ``topics`` only, when
    given): (channel, message, its schema's name). A file whose writer was killed reads up to
    its last whole chunk."""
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
            if topics is None or topic in topics:
                yield topic, orjson.loads(record.data), schemas.get(schema)

    with open(path, "rb") as stream:
        records = StreamReader(stream, skip_magic=False).records
        try:
            for record in records:
                for inner in breakup_chunk(record) if isinstance(record, Chunk) else [record]:
                    yield from take(inner)
        except (McapError, EOFError, ValueError, struct.error):  # the file ends inside a record: a killed writer
            return
