"""A run told to a person: what ``shokunin run`` prints while a tree runs and when it ends.

The journal is for programs; the console is for whoever watches. On a terminal a live line shows
the time, the tick and the leaves running; piped, a line when a leaf starts (at most one every
PIPED_PROGRESS_S), so a log stays short. Logs, faults and errors get a line each, and the run ends
with its result and figures, each figure with the unit its name ends with.
"""

from __future__ import annotations

import math
import shutil
import time
from typing import TYPE_CHECKING, Any, TextIO

from py_trees.common import Status

from shokunin.runtime.journal import short_path
from shokunin.runtime.node import Node

if TYPE_CHECKING:
    from shokunin.runtime.runner import RunResult

UNITS = {"_mm": "mm", "_m": "m", "_s": "s", "_n": "N", "_deg": "°", "_hz": "Hz"}  # figure name suffix -> unit
PIPED_PROGRESS_S = 1.0  # without a terminal, a line for a leaf that starts at most this often


def figure_line(name: str, value: Any) -> str:
    """A result figure for a person: its name, value and the unit its name ends with."""
    for suffix, unit in UNITS.items():
        if name.endswith(suffix):
            return f"  {name.removesuffix(suffix)}: {value} {unit}"
    return f"  {name}: {value}"


class Console:
    """Run output for a person: plain lines, plus a live status line on a terminal; without a
    terminal, a line when a leaf starts (at most one every PIPED_PROGRESS_S)."""

    def __init__(self, stream: TextIO, live: bool, clock=time.monotonic):
        self.stream = stream
        self.live = live
        self.clock, self.started = clock, clock()
        self.width = shutil.get_terminal_size().columns if live else 0
        self.running: dict[str, None] = {}
        self.last_draw = 0.0
        self.last_line = -math.inf
        self.drawn = False

    def line(self, text: str) -> None:
        if self.drawn:
            self.stream.write("\r\033[K")
            self.drawn = False
        self.stream.write(text + "\n")
        self.stream.flush()

    def status(self, node: Node, status: Status) -> None:
        if status == Status.RUNNING and not node.children:
            self.running[node.path] = None
            elapsed = self.clock() - self.started
            if not self.live and node.path and elapsed - self.last_line >= PIPED_PROGRESS_S:
                self.last_line = elapsed
                self.line(f"{elapsed:7.1f} s  {short_path(node.path)}")
        else:
            self.running.pop(node.path, None)

    def event(self, event: str, at: float | None = None, **fields: Any) -> None:
        if event == "log":
            self.line(f"{fields['node']}: {fields['message']}")
        elif event in ("fault", "recovery", "error"):
            details = " ".join(f"{k}={v}" for k, v in fields.items())
            self.line(f"{event}: {details}")

    def progress(self, elapsed: float, ticks: int) -> None:
        now = time.monotonic()
        if not self.live or now - self.last_draw < 0.1:
            return
        self.last_draw = now
        running = ", ".join(short_path(path) for path in list(self.running)[-2:]) or "-"
        self.stream.write(f"\r\033[K{elapsed:7.1f} s  tick {ticks}  running: {running}"[: max(self.width - 1, 20)])
        self.stream.flush()
        self.drawn = True

    def result(self, result: RunResult) -> None:
        """The run's last lines: how it ended, then its figures."""
        message = f" - {result.message}" if result.message else ""
        self.line(f"result: {result.status} in {result.duration_s:.2f} s ({result.ticks} ticks){message}")
        for name, value in result.figures.items():
            self.line(figure_line(name, value))
