"""A halt stops planning within a step: work inside ``stoppable()`` is broken off at once, even
work that never looks at its cancel (a library's optimizer), and nowhere else; the planners ask
``cancelled()`` in their loops (the bending orders, the common grasps, the grasps' rating, OMPL)
and return a plan that failed, ``cancelled``; and a SIGTERM while the bend tree plans a helix
ends the run with no work left running (it was 5 s: the refinement and the orders never asked).
The scan's decisions ask it before each IK and each gain (COBYLA's objective) and decide
nothing; the scan tree loads its network at setup, so no completion waits for PyTorch's import."""

import json
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pinocchio as pin
import pytest
from py_trees.common import Status
from support import Harness, tree_text

from shokunin.actions.scan import decide
from shokunin.cell import Cell
from shokunin.runtime.async_action import AsyncAction, Cancelled, stoppable
from shokunin.runtime.ports import In
from shokunin.runtime.registry import node_class, register
from shokunin.skills.bend import goals, parameters
from shokunin.skills.bend.bender import Bender
from shokunin.skills.bend.motion import CANCELLED, BendingCell, plan_bending, with_handle
from shokunin.skills.bend.sequence import SequencePlanner
from shokunin.skills.geometry.camera import Camera, look_at
from shokunin.skills.motion.collision import CollisionWorld, box
from shokunin.skills.motion.grasps import common_grasps, pen_grasps
from shokunin.skills.motion.planning import plan_motion
from shokunin.skills.motion.robot import Robot
from shokunin.skills.scan import nbv, plates, scanning

BENDER = Bender()
UP = np.array([0.0, 0.0, 1.0])

if node_class("DeafLoop") is None:

    @register
    class DeafLoop(AsyncAction):
        """Test async action: counts for ``seconds`` in a loop that never looks at ``cancel``,
        inside ``stoppable()`` unless ``then_wait``: then the block is left at once and the work
        waits on ``cancel`` instead. ``DeafLoop.ended`` says how each run's work ended."""

        PORTS = (
            In("seconds", float, doc="how long the loop counts, s"),
            In("then_wait", bool, False, "leave the block at once, then wait on cancel"),
        )
        ended: dict[str, str] = {}

        def work(self, inputs, cancel):
            DeafLoop.ended[self.path] = "running"
            end, count = time.monotonic() + inputs["seconds"], 0
            try:
                with stoppable():
                    while not inputs["then_wait"] and time.monotonic() < end:
                        count += 1
                cancel.wait(inputs["seconds"])
                DeafLoop.ended[self.path] = "returned"
            except Cancelled:
                DeafLoop.ended[self.path] = "cancelled"
                raise
            return True


def start(tmp_path, **ports):
    h = Harness(tree_text(f"DeafLoop: {ports}"), tmp_path)
    assert h.tick() == Status.RUNNING
    while DeafLoop.ended.get("DeafLoop") != "running":
        time.sleep(0.01)
    time.sleep(0.1)  # inside the loop (or the wait) by now
    return h


def test_a_halt_breaks_off_a_loop_that_never_looks_at_its_cancel(tmp_path):
    h = start(tmp_path, seconds=60.0)
    h.root.stop(Status.INVALID)
    assert DeafLoop.ended["DeafLoop"] == "cancelled"  # stopped in the loop: the halt did not wait it out
    assert h.journal == []  # no "work still running 5.0 s after halt"


def test_the_halt_raises_only_inside_the_block(tmp_path):
    h = start(tmp_path, seconds=60.0, then_wait=True)
    h.root.stop(Status.INVALID)
    assert DeafLoop.ended["DeafLoop"] == "returned"  # out of the block, the work stopped as its cancel asked
    assert h.journal == []


def test_outside_a_worker_the_block_is_plain_code():
    with stoppable():
        done = True
    assert done


class Cancel:
    """``cancelled()`` that turns true at its ``at``-th ask; counts the asks."""

    def __init__(self, at: int):
        self.at, self.asks = at, 0

    def __call__(self) -> bool:
        self.asks += 1
        return self.asks >= self.at

    @property
    def after(self) -> int:
        """Asks after the first true one: how long the planner went on once cancelled."""
        return self.asks - self.at


@pytest.fixture(scope="module")
def pentagon():
    _, fine = parameters.parameterize(goals.pentagon(), BENDER.radius, tolerance=2e-3)
    return with_handle(fine.bending)


@pytest.mark.parametrize("at", [1, 10, 20, 100])  # in the orders, the first pose's IK, the later poses, the rating
def test_a_cancelled_bending_plan_fails_cancelled_within_a_few_asks(pentagon, at):
    cancel = Cancel(at)
    plan = plan_bending(BendingCell(Robot("xarm7"), BENDER), pentagon, timeout=60.0, cancelled=cancel)
    assert not plan.success and plan.reason == CANCELLED
    assert cancel.after <= 5  # each stage asks again on its way out; none goes on working


def test_the_sequence_planner_stops_when_cancelled_and_goes_on_later(pentagon):
    planner = SequencePlanner(pentagon, BENDER)
    assert planner.next(cancelled=lambda: True) is None and not planner.timed_out
    assert planner.checked == 0  # no prefix was checked once cancelled
    assert planner.next() == (3, 2, 1, 0)  # the search goes on where it stopped


def test_cancelled_common_grasps_are_none():
    robot = Robot("ur3")
    world = CollisionWorld(robot)
    poses = [pin.SE3(pin.utils.rotate("x", np.pi), np.array([0.3, 0.0, 0.1 + 0.01 * k])) for k in range(5)]
    cancel = Cancel(2)  # after the first pose's first batch
    found = common_grasps(robot, world, pen_grasps(0.14, 0.01), poses, robot.home, cancelled=cancel)
    assert found.cancelled and found.plans == [] and cancel.after <= 2
    assert common_grasps(robot, world, pen_grasps(0.14, 0.01), poses, robot.home).plans  # uncancelled: found


def test_ompl_asks_cancelled_as_it_plans():
    robot = Robot("ur3")
    world = CollisionWorld(robot)
    world.add("pillar", box([0.06, 0.06, 0.6]), pin.SE3(np.eye(3), np.array([0.25, 0.25, 0.3])))
    start, goal = robot.home, robot.home + np.array([2.5, 0.0, 0.0, 0.0, 0.0, 0.0])
    cancel = Cancel(1)
    plan = plan_motion(world, start, goal, time_limit_s=60.0, try_direct=False, cancelled=cancel)
    assert not plan.success and plan.reason == "cancelled"
    assert cancel.asks >= 2  # OMPL's termination condition asked, then plan_motion saw why it stopped


def test_sigterm_while_the_bend_tree_plans_a_helix_leaves_no_work_running(tmp_path):
    log = tmp_path / "j.jsonl"
    process = subprocess.Popen(
        [sys.executable, "-m", "shokunin.cli", "run", "bend", "--set", "shape=helix", "--journal", str(log)],
        stdout=subprocess.DEVNULL,
    )
    try:
        end = time.monotonic() + 120  # a loaded machine starts a process slowly
        while not (log.exists() and '"node":"bend/PlanBending","status":"RUNNING"' in log.read_text()):
            assert time.monotonic() < end and process.poll() is None, "PlanBending never ran"
            time.sleep(0.02)
        time.sleep(1.0)  # refining the helix's bends: half a minute of SciPy's optimizer
        process.send_signal(signal.SIGTERM)
        assert process.wait(timeout=60) == 128 + signal.SIGTERM
    finally:
        process.kill()
    events = [json.loads(line) for line in log.read_text().splitlines()]
    assert [e for e in events if e["event"] == "error"] == []  # no "work still running 5.0 s after halt"
    assert {"event": "status", "node": "bend/PlanBending", "status": "INVALID"} in [
        {k: e[k] for k in ("event", "node", "status") if k in e} for e in events
    ]
    assert events[-1]["event"] == "result" and events[-1]["status"] == "INTERRUPTED"


@pytest.fixture(scope="module")
def held_plate():
    """A test CFP in the scan cell's hand, half of it seen, the whole known (the completion an
    oracle: no network): what a decision takes."""
    plate = plates.plate("cfp", "test", 0)
    truth = plate.ground_truth
    along = np.linalg.eigh(np.cov((truth - truth.mean(axis=0)).T))[1][:, 2]
    seen = truth[(truth - truth.mean(axis=0)) @ along < 0]
    cell = scanning.HeldScan(plate)
    q = cell.handed_over(np.random.default_rng(3))
    return cell, truth, seen, nbv.regions(seen, truth), nbv.reconstruct(truth), q


@pytest.mark.parametrize(
    ("method", "at"),  # the proposed: in the turned starts' IK, scoring the starts, COBYLA's first run, its second
    [("proposed", 1), ("proposed", 3), ("proposed", 7), ("proposed", 30), ("proposed", 80), ("random", 2)],
)
def test_a_cancelled_next_configuration_is_none_within_a_few_asks(held_plate, method, at):
    cell, truth, seen, found, omega, q = held_plate

    def configurations(cancel):
        rng = np.random.default_rng(0)
        return scanning.decide_configurations(
            method, truth, found, seen, cell.held, cell.world(), q, [UP], rng, count=3, omega=omega, cancelled=cancel
        )

    cancel = Cancel(at)
    assert configurations(cancel) == []
    assert cancel.after <= 4  # the turned starts' last asks skip their IK; no gain is computed once cancelled
    never = Cancel(10**6)
    assert len(configurations(never)) == 3 and never.asks > at  # uncancelled: found, asking all along


@pytest.mark.parametrize("at", [1, 40, 120])  # scoring the candidate views, COBYLA
def test_a_cancelled_next_view_is_none_at_once(held_plate, at):
    _, truth, seen, found, omega, _ = held_plate
    centre = truth.mean(axis=0)
    camera = Camera.from_fov(look_at(centre + 0.4 * UP, centre))
    cancel = Cancel(at)
    views = scanning.next_views(
        "proposed", truth, found, seen, camera, [UP], None, count=3, omega=omega, cancelled=cancel
    )
    assert views == [] and cancel.after == 0


def test_the_scan_tree_loads_its_network_at_setup_not_in_the_first_completion(tmp_path, monkeypatch):
    """Importing PyTorch and reading the weights (1.5 s, 2.7 s on a loaded machine) was the first
    completion's work, which no halt breaks off: a SIGTERM then waited it out. The node's setup
    does it now, on the main thread, before the first tick."""
    loaded = []
    network = decide.completion_network
    monkeypatch.setattr(decide, "completion_network", lambda: loaded.append(threading.current_thread()) or network())
    text = tree_text('CompleteShape: {cloud: "{cloud}", hand_T_plate: "{hand_T_plate}"}')
    cell = Cell(scene="plate_nbc")
    try:
        Harness(text, tmp_path, resources=cell).tree.setup()
    finally:
        cell.close()
    assert loaded == [threading.main_thread()]
