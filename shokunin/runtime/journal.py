"""The run journal: JSON Lines, one event a line, each written whole and at once.

Every event is encoded first and handed to the kernel in one ``write`` on a file opened for
appending, so a run killed at any moment (SIGKILL included) leaves a file whose every line
parses: nothing sits in a user-space buffer, and no line is written in pieces.
"""

from __future__ import annotations

import json
import math
import os
import threading
import time
from pathlib import Path
from typing import Any

from shokunin.runtime.errors import ShokuninError


def _clean(value: Any) -> Any:
    """Non-finite floats become null, so every line is strict JSON."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    return value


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
        self._fd: int | None = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)

    def write(self, event: str, /, at: float | None = None, **fields: Any) -> None:
        """Append one event that happened now, or at clock time ``at`` (a fault a simulated
        driver fired); ``t`` and ``event`` are the journal's own and win over ``fields``."""
        record = {"t": round((self.clock() if at is None else at) - self.start, 6), "event": event}
        record.update((k, v) for k, v in fields.items() if k not in record)
        data = (json.dumps(_clean(record), default=str, allow_nan=False) + "\n").encode()
        with self._lock:
            if self._fd is None or self.error is not None:
                return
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
