"""Test nodes and a harness that ticks a tree one step at a time on a fake clock.

Imported by the tests, and by the runner's subprocess tests, so it registers its nodes once.
"""

from __future__ import annotations

import math
import shutil
import textwrap
import threading
import time
from pathlib import Path

import py_trees
import pytest
from py_trees.common import Status

from shokunin.runtime.async_action import AsyncAction
from shokunin.runtime.build import build
from shokunin.runtime.clock import STEP_S, Clock
from shokunin.runtime.context import RunContext
from shokunin.runtime.loader import load_tree
from shokunin.runtime.node import Action
from shokunin.runtime.ports import In, InOut, Out
from shokunin.runtime.registry import node_class, register

if node_class("Scripted") is None:

    @register
    class Scripted(Action):
        """Test leaf: returns the statuses in ``script`` one per tick (the last one repeats);
        counts its ticks and the halts that interrupted it while RUNNING."""

        PORTS = (In("script", list, doc="statuses, one per tick"),)

        def __init__(self, name: str):
            super().__init__(name)
            self.ticks = 0
            self.halts = 0
            self.step = 0

        def initialise(self) -> None:
            self.step = 0

        def update(self) -> Status:
            script = self.get("script")
            self.ticks += 1
            status = Status[script[min(self.step, len(script) - 1)]]
            self.step += 1
            return status

        def terminate(self, new_status: Status) -> None:
            if new_status == Status.INVALID and self.status == Status.RUNNING:
                self.halts += 1

    @register
    class SlowWork(AsyncAction):
        """Test async action: works for ``seconds`` (cancellable), then outputs ``seconds``
        doubled; raises when ``fail`` is set."""

        PORTS = (
            In("seconds", float, doc="how long the work takes, s"),
            In("fail", bool, False, "raise instead of finishing"),
            In("ignore_cancel", bool, False, "sleep the whole time, deaf to halts"),
            Out("doubled", float, doc="seconds * 2"),
        )
        active: set[str] = set()  # paths of nodes whose work is running now, across threads
        lock = threading.Lock()

        def work(self, inputs, cancel):
            with SlowWork.lock:
                SlowWork.active.add(self.path)
            try:
                if inputs["ignore_cancel"]:
                    time.sleep(inputs["seconds"])
                elif cancel.wait(inputs["seconds"]):
                    return False
                if inputs["fail"]:
                    raise RuntimeError("planner exploded")
                return {"doubled": inputs["seconds"] * 2}
            finally:
                time.sleep(0.05)  # cleanup takes a moment: halt must wait for it
                with SlowWork.lock:
                    SlowWork.active.discard(self.path)

    @register
    class FileSize(Action):
        """Test leaf: writes the size of the file at ``path`` (a Path port) to ``size``."""

        PORTS = (In("path", Path, doc="a file"), Out("size", int, doc="bytes"))

        def update(self) -> Status:
            self.set("size", self.get("path").stat().st_size)
            return Status.SUCCESS

    @register
    class Figure(Action):
        """Test leaf: records ``value`` as the run's figure ``figure``; SUCCESS."""

        PORTS = (
            In("figure", str, doc="figure name"),
            In("value", object, doc="figure value"),
            InOut("figures", dict, "{figures}", "the run's figures"),
        )

        def update(self) -> Status:
            self.set("figures", {**self.get("figures", {}), self.get("figure"): self.get("value")})
            return Status.SUCCESS

    @register
    class Lifecycle(Action):
        """Test leaf: records py_trees' setup and shutdown calls in ``Lifecycle.calls``; SUCCESS."""

        calls: list[str] = []

        def setup(self, **kwargs) -> None:
            Lifecycle.calls.append("setup")

        def shutdown(self) -> None:
            Lifecycle.calls.append("shutdown")

        def update(self) -> Status:
            Lifecycle.calls.append("tick")
            return Status.SUCCESS


def tree_text(root: str, extra: str = "") -> str:
    """A tree file around a root node written as YAML text."""
    return f"tree: t\n{textwrap.dedent(extra)}root:\n{textwrap.indent(textwrap.dedent(root), '  ')}"


class HandClock(Clock):
    """A clock that reads what the test set: ``harness.now``."""

    def __init__(self, harness: Harness):
        super().__init__()
        self.harness = harness

    def now(self) -> float:
        return self.harness.now

    def sleep_until(self, when: float, event=None, poll_s: float | None = None) -> bool:
        """Its time moves only when the test says: a wait lasts that long in wall time."""
        end = time.monotonic() + min(max(0.0, when - self.now()), poll_s if poll_s is not None else math.inf)
        with self.condition:
            while not (event is not None and event.is_set()) and (left := end - time.monotonic()) > 0:
                self.condition.wait(left)
        return event is not None and event.is_set()


class Harness:
    """A loaded and built tree, ticked by hand, on a clock the test moves; or, with
    ``resources`` that keep a clock (a Cell), on theirs."""

    def __init__(self, text: str, folder: Path, overrides: dict | None = None, name: str = "tree.yaml", resources=None):
        path = folder / name
        path.write_text(text)
        self.now = 0.0
        self.spec = load_tree(path, overrides)
        clock = getattr(resources, "clock", None) or HandClock(self)
        self.context = RunContext(resources, clock=clock)
        self.root = build(self.spec, self.context)
        self.tree = py_trees.trees.BehaviourTree(self.root)
        self.nodes = {node.path: node for node in self.root.iterate()}
        self.events: list[tuple[str, str]] = []
        self.journal: list[tuple[str, dict]] = []
        self.context.status_listeners.append(lambda node, status: self.events.append((node.path, status.name)))
        self.context.event_listeners.append(lambda event, **fields: self.journal.append((event, fields)))

    def tick(self, times: int = 1) -> Status:
        for _ in range(times):
            self.tree.tick()
        return self.root.status

    def tick_until_done(self, limit_s: float = 10.0) -> Status:
        """Tick until the root finishes (at most ``limit_s`` of wall time), waking early when work
        finishes; taking part in the clock's time (a Cell's simulation in lockstep waits for it)."""
        end = time.monotonic() + limit_s
        with self.context.time.participating():
            while self._tick_clearing_wakeup() == Status.RUNNING and time.monotonic() < end:
                self.context.time.sleep(0.01, self.context.wakeup)
        return self.root.status

    def _tick_clearing_wakeup(self) -> Status:
        """One tick, as the runner's: async work finishing from now on wakes the next."""
        self.context.wakeup.clear()
        self.tick()
        return self.root.status

    def __getitem__(self, path: str):
        return self.nodes[path]

    @property
    def blackboard(self):
        return self.context.blackboard.entries


CHROMIUM, CHROMEDRIVER = shutil.which("chromium"), shutil.which("chromedriver")
needs_browser = pytest.mark.skipif(
    CHROMIUM is None or CHROMEDRIVER is None,
    reason="no Chromium to load the page in: apt-get install -y chromium chromium-driver",
)


def harness(folder: Path, root: str, **entries) -> Harness:
    """A Harness of a tree whose root node is ``root`` (YAML text), ``entries`` written first."""
    h = Harness(tree_text(root), folder)
    for key, value in entries.items():
        h.context.blackboard.write(key, value)
    return h


def load_problems(folder: Path, text: str) -> list:
    """The problems of a tree file that must not load."""
    from shokunin.runtime.errors import LoadError

    (folder / "tree.yaml").write_text(text)
    with pytest.raises(LoadError) as caught:
        load_tree(folder / "tree.yaml")
    return caught.value.problems


# -- waiting in driver tests: on the state, never for a stretch of wall time ---------------------

WALL_GUARD_S = 30.0  # wall seconds before a wait counts as hung: a failure guard, never what a test measures


def eventually(predicate, wall_s: float = WALL_GUARD_S, poll_s: float = 0.002) -> bool:
    """Whether ``predicate()`` comes true within ``wall_s`` wall seconds (a failure guard): for
    what only the bus delivers, in its own time (a subscription matched, a liveliness token
    gone, a state of drivers paced at real time)."""
    end = time.monotonic() + wall_s
    while not predicate():
        if time.monotonic() >= end:
            return bool(predicate())
        time.sleep(poll_s)
    return True


class Lockstep:
    """Simulated drivers in lockstep with the test, and a client of theirs (``cell.bus``): an
    embedded cell's (shokunin.cell.Cell, ``rate=None``: ``--rate max``). Simulated time stands
    still but while the test waits on it (:meth:`wait_until`, :meth:`advance`): the test's
    thread is the clock's participant, so what the drivers do in a simulated second does not
    depend on the machine's load, and at every instant the test wakes at, every state the
    drivers sent until then has arrived. ``options``: the Cell's (scene, faults); ``seed``:
    the drivers' noise and grasp."""

    def __init__(self, seed: int | None = None, **options):
        from shokunin.cell import Cell

        self.cell = Cell(rate=None, **options)
        if seed is not None:
            self.cell.seed = seed
        self.clock = self.cell.clock
        self.clock.join()  # before the drivers start: nothing steps until the test waits
        self.clock.adopt()
        try:
            self.client = self.cell.bus
            self.host = self.cell._host  # the drivers, for what a test sets or reads in the true world
            self.endpoint = self.host.endpoints[0]
            devices = [driver.endpoint.device for driver in self.host.drivers]
            if not self.wait_until(lambda: all(self.client.state(d) for d in devices), simulated_s=1.0):
                raise AssertionError(f"no first state from every driver of {devices}")
        except BaseException:
            self.close()
            raise

    def wait_until(self, predicate, simulated_s: float, step_s: float = STEP_S, wall_s: float = WALL_GUARD_S) -> bool:
        """Advance simulated time ``step_s`` at a time until ``predicate()`` (looked at before the
        first step and at each instant, every state sent by then arrived) or ``simulated_s`` have
        passed; whether it came true. ``wall_s``: a guard for a clock that stopped, a step not
        taken in that many wall seconds (fails the test); a slow one only takes longer."""
        end = self.clock.now() + simulated_s
        while not predicate():
            if self.clock.now() >= end - 1e-9:
                return False
            instant = min(self.clock.now() + step_s, end)
            self.clock.sleep_until(instant, poll_s=wall_s)
            if self.clock.now() < instant - 1e-9:
                pytest.fail(f"simulated time stood still at {self.clock.now():.3f} s for {wall_s:g} wall seconds")
        return True

    def advance(self, simulated_s: float) -> None:
        """Let ``simulated_s`` of simulated time pass (the drivers step through it)."""
        self.wait_until(lambda: False, simulated_s, step_s=simulated_s)

    def close(self) -> None:
        self.clock.leave()
        self.cell.close()


UR5_ROBOT = """robot:
  urdf: package://example-robot-data/robots/ur_description/urdf/ur5_robot.urdf
  srdf: package://example-robot-data/robots/ur_description/srdf/ur5.srdf
  tcp: tool0
  home: [0, -1.2, 1.4, -1.8, -1.57, 0]
  gripper: {opening: 50}
"""


def ur5_cylinder_scene(folder: Path) -> Path:
    """A scene of a user's: the cylinder cell with example-robot-data's UR5, which the project
    ships no scene for, named by its URDF and SRDF."""
    from shokunin.scene import SCENES

    cylinder = (SCENES / "cylinder.yaml").read_text()
    scene = folder / "ur5.yaml"
    scene.write_text(cylinder.replace("robot: {arm: ur3, gripper: {opening: 50}}\n", UR5_ROBOT))
    return scene
