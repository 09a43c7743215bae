"""The run journal: JSON Lines, one event a line, each written whole and at once.

Every event is encoded first and handed to the kernel in one ``write`` on a file opened for
appending, so a run killed at any moment (SIGKILL included) leaves a file whose every line
parses: no line is written in pieces. While the runner ticks the tree (:meth:`Journal.batch`)
the tick's events are gathered and handed over in one ``write`` when the tick returns, before
the next one starts; outside a tick each event is written as it comes.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import orjson

from shokunin.runtime.errors import ShokuninError

ENCODING = orjson.OPT_NON_STR_KEYS | orjson.OPT_SERIALIZE_NUMPY


class JournalError(ShokuninError):
    """The journal cannot be written (the disk is full): the run stops, exit 3."""


class Journal:
    """Appends events to a JSON Lines file; ``t`` counts seconds from the journal's start.

    A file that exists is appended to, never truncated: one run's events follow another's, each
    from its ``start``. A write that fails (ENOSPC, EIO) takes back what it wrote of its line, so
    the file keeps every whole line it had and no torn one, and raises :class:`JournalError`;
    later writes do nothing, and ``error`` says why, for the runner to stop the run.
    """

    def __init__(self, path: str | Path, clock=time.monotonic):
        self.path = Path(path)
        self.clock = clock
        self.start = clock()
        self.error: JournalError | None = None
        self._lock = threading.Lock()
        self._gathered: list[bytes] | None = None  # a tick's lines, while the runner ticks (batch)
        self._paths: dict[str, bytes] = {}  # node path -> its JSON string
        self._fd: int | None = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)

    def write(self, event: str, /, at: float | None = None, **fields: Any) -> None:
        """Append one event that happened now, or at clock time ``at`` (a fault a simulated
        driver fired); ``t`` and ``event`` are the journal's own and win over ``fields``."""
        record = {"t": round((self.clock() if at is None else at) - self.start, 6), "event": event}
        record.update((k, v) for k, v in fields.items() if k not in record)
        self._append(orjson.dumps(record, default=str, option=ENCODING) + b"\n")  # NaN and inf as null

    def status(self, node: str, status: str) -> None:
        """A ``status`` event (node path, status name): the line a run writes most (each node's
        every change; two thousand a tick in a big reactive tree), formatted directly, each
        node's path encoded once."""
        path = self._paths.get(node)
        if path is None:
            path = self._paths[node] = orjson.dumps(node)
        t = round(self.clock() - self.start, 6)
        self._append(b'{"t":%r,"event":"status","node":%s,"status":"%s"}\n' % (t, path, status.encode()))

    def _append(self, line: bytes) -> None:
        with self._lock:
            if self._fd is None or self.error is not None:
                return
            if self._gathered is not None:
                self._gathered.append(line)
                return
            self._write(line)

    @contextmanager
    def batch(self) -> Iterator[None]:
        """Gather the events written inside (from any thread), then write them in one go."""
        with self._lock:
            self._gathered = []
        try:
            yield
        finally:
            with self._lock:
                gathered, self._gathered = self._gathered, None
                if gathered and self._fd is not None and self.error is None:
                    self._write(b"".join(gathered))

    def _write(self, data: bytes) -> None:
        """Hand ``data`` (whole lines) to the kernel, all of it or none (under the lock)."""
        end = os.lseek(self._fd, 0, os.SEEK_END)
        view = memoryview(data)
        try:
            while view:
                view = view[os.write(self._fd, view) :]
        except OSError as exc:
            self._take_back(end)
            self.error = JournalError(f"cannot write the journal {self.path}: {exc.strerror or exc}")
            raise self.error from None

    def _take_back(self, end: int) -> None:
        """Cut the file back to ``end``, where the failed line began (a device file has no end to cut)."""
        try:
            os.ftruncate(self._fd, end)
        except OSError:
            pass

    def close(self) -> None:
        with self._lock:
            if self._fd is not None:
                os.close(self._fd)
                self._fd = None


def short_path(path: str) -> str:
    """A node's path shortened to the node and its parent: enough to tell the nodes of a
    progress line or a report's timeline apart."""
    return "/".join(path.split("/")[-2:])
