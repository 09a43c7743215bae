"""What the nodes of one running tree share, and the one interface through which a tree reaches
the world outside it.

The runtime knows no robot cell. A tree whose nodes drive devices or use models gets them from
its :class:`Resources`, which whoever runs the tree provides (``shokunin run`` gives the robot
cell of :mod:`shokunin.cell`; a Python caller may give its own). The runtime only opens the
resources before the tree is set up, asks them at the end which devices were lost, and closes
them; the nodes that need more (a bus client, a scene, a robot model) know the resources' type.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

from py_trees.common import Status

from shokunin.runtime.blackboard import Blackboard
from shokunin.runtime.clock import Clock

if TYPE_CHECKING:
    from shokunin.runtime.node import Node

DEFAULT_SEED = 0  # a run's seed unless told otherwise: two runs alike give the same journal
EventSink = Callable[..., None]


@runtime_checkable
class Resources(Protocol):
    """Devices and models a tree's nodes use, opened and closed around one run."""

    def open(self, emit: EventSink, seed: int) -> None:
        """Before the tree is set up: ``emit(event, **fields)`` journals what the devices report
        (faults); every random generator behind the resources is seeded from ``seed``."""

    def lost(self, wait_s: float) -> list[str]:
        """The devices lost during the run. A tree can fail from a loss before the notice of it
        arrives, so when none is known yet but devices were in use this waits up to ``wait_s``."""

    def close(self) -> None:
        """Release every device (stop motions, close connections); called once, at the end."""

    # Optional: ``clock``, the :class:`~shokunin.runtime.clock.Clock` the devices keep (a
    # simulation's); the run then keeps it too. Without one a run keeps wall time. And
    # ``engine_name``, a simulated cell's physics, for the journal's start event.


class NoResources:
    """The resources of a tree that only uses the blackboard and the clock."""

    def open(self, emit: EventSink, seed: int) -> None:
        pass

    def lost(self, wait_s: float) -> list[str]:
        return []

    def close(self) -> None:
        pass


class RunContext:
    """What the nodes of one running tree share: blackboard, clock, event sink, wake-up signal,
    the run's seed and its :class:`Resources`."""

    def __init__(self, resources: Resources | None = None, clock: Clock | None = None, seed: int = DEFAULT_SEED):
        self.resources: Resources = resources if resources is not None else NoResources()
        self.seed = seed
        self.blackboard = Blackboard()
        self.time = clock or getattr(self.resources, "clock", None) or Clock()  # the run's Clock
        self.clock = self.time.now  # what a node reads the time from (s)
        self.started = self.clock()
        self.wakeup = self.time.event()  # set by async work that finished, so the runner ticks at once
        self.status_listeners: list[Callable[[Node, Status], None]] = []
        self.event_listeners: list[EventSink] = []
        self.wake_times: list[float] = []  # clock times at which a node needs a tick (deadlines)
        self.last_failure: tuple[str, str] | None = None  # the latest leaf (or Timeout) that failed saying why

    def wake_at(self, when: float) -> None:
        """Ask the runner for a tick at clock time ``when`` (a deadline), even between tick periods."""
        self.wake_times.append(when)

    def emit(self, event: str, /, **fields: Any) -> None:
        """Send a journal event (fault, recovery, log, error) to whoever listens."""
        for listener in self.event_listeners:
            listener(event, **fields)

    def _status_changed(self, node: Node, status: Status) -> None:
        if status == Status.FAILURE and node.feedback_message and (not node.children or node.FAILS_ON_ITS_OWN):
            self.last_failure = (node.path, node.feedback_message)
        for listener in self.status_listeners:
            listener(node, status)
