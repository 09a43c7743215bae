"""Where a run's events go for programs: the journal, the MCAP recording, the live view.

Each is optional and opened before anything runs, so a path that cannot be written or a port
that cannot be served is bad input (a LoadError), not a failed run. Every event goes to all of
them; a node's status goes to the journal through its compact ``status`` line.
"""

from __future__ import annotations

import contextlib
from typing import Any

from py_trees.common import Status

from shokunin.runtime.context import RunContext
from shokunin.runtime.errors import LoadError
from shokunin.runtime.journal import Journal
from shokunin.runtime.node import Node
from shokunin.runtime.tree_spec import TreeSpec


class Sinks:
    """The run's journal, recording and live view, those asked for."""

    def __init__(self, journal: Journal | None, recording=None, live=None):
        self.journal, self.recording, self.live = journal, recording, live
        self.others = [sink.event for sink in (recording, live) if sink is not None]  # besides the journal
        self.writers = ([journal.write] if journal is not None else []) + self.others

    @classmethod
    def open(
        cls,
        tree: TreeSpec,
        context: RunContext,
        journal_path: str | None,
        record_path: str | None,
        live_port: int | None,
    ) -> Sinks:
        """Those asked for, opened; LoadError when one cannot be, with those already opened closed."""
        try:
            journal = Journal(journal_path, clock=context.clock) if journal_path else None
        except OSError as exc:
            raise LoadError.single(f"--journal {journal_path}", f"cannot write the journal: {exc.strerror}") from None
        recording = None
        try:
            recording = _recording(record_path, tree, context) if record_path else None
            live = _live(live_port, context) if live_port is not None else None
        except LoadError:  # nothing has run: what was opened is closed again
            for opened in (journal, recording):
                if opened is not None:
                    opened.close()
            raise
        return cls(journal, recording, live)

    def listen(self, context: RunContext) -> None:
        """Take the run's statuses and events."""
        if self.writers:
            context.status_listeners.append(self.status)
            context.event_listeners.append(self.note)

    def note(self, event: str, /, **fields: Any) -> None:
        """A journal event, to the journal, the recording and the live view."""
        for sink in self.writers:
            sink(event, **fields)

    def status(self, node: Node, status: Status) -> None:
        if status == Status.FAILURE and node.feedback_message:
            self.note("status", node=node.path, status=status.name, message=node.feedback_message)
            return
        if self.journal is not None:
            self.journal.status(node.path, status.name)
        for sink in self.others:
            sink("status", node=node.path, status=status.name)

    def batch(self):
        """A tick's journal events, gathered into one write."""
        return self.journal.batch() if self.journal is not None else contextlib.nullcontext()

    def check(self) -> None:
        """Raise the journal's write error, if a write (from any thread) failed: the run stops."""
        if self.journal is not None and self.journal.error is not None:
            raise self.journal.error

    def close(self) -> None:
        for sink in (self.journal, self.recording, self.live):
            if sink is not None:
                sink.close()


def _live(port: int, context: RunContext):
    """The live view on 127.0.0.1:``port``, told the bus's messages of the resources'."""
    from shokunin.live import LiveView

    try:
        live = LiveView(port, context.clock)
    except OSError as exc:
        raise LoadError.single(f"--live {port}", f"cannot serve the live view: {exc.strerror}") from None
    if hasattr(context.resources, "tap"):
        context.resources.tap(live.message)
    return live


def _recording(path: str, tree: TreeSpec, context: RunContext):
    """The run's MCAP recording at ``path``: the tree's YAML and BT.CPP XML attached, what it
    runs with as metadata, and every bus message of the resources' from when their bus opens."""
    from shokunin.recording import Recording
    from shokunin.runtime.btcpp_xml import to_xml

    try:
        recording = Recording(path, context.clock)
    except OSError as exc:
        raise LoadError.single(f"--record {path}", f"cannot write the recording: {exc.strerror}") from None
    if tree.file.is_file():
        recording.attach(tree.file.name, "application/yaml", tree.file.read_bytes())
    try:
        recording.attach(f"{tree.id}.xml", "application/xml", to_xml(tree).encode())
    except Exception as exc:  # noqa: BLE001 - a tree BT.CPP cannot hold is recorded without its XML
        recording.metadata("btcpp_xml", {"missing": f"{type(exc).__name__}: {exc}"})
    resources = context.resources
    faults = getattr(resources, "faults", None)
    recording.metadata(
        "run",
        {
            "tree": tree.id,
            "params": tree.params,
            "seed": context.seed,
            "scene": getattr(resources, "scene_name", None),
            "faults": [repr(fault) for fault in faults.faults] if faults is not None else [],
        },
    )
    if hasattr(resources, "record"):  # a robot cell: its bus, both ways
        resources.record(recording)
    return recording
