"""Combined task and motion planning for bending (thesis §5.4, Fig. 5.7, Algorithm 5): an arm
holding a wire feeds it to the bending machine bend by bend.

The cell: the arm's base on the table at the world origin, the machine standing on the table at
``machine`` (its frame as in :mod:`~shokunin.skills.bend.bender`). The wire carries a straight
``HANDLE`` before its first bend; the hand holds it ``HOLD`` from its start with one grasp for the
whole sequence (a *common grasp*). At each bend the wire lies in the machine as the bends made so
far have shaped it, which fixes the hand's pose (a *bending pose*). Between two bends the arm
re-poses the wire by one of two primitives:

- *pulling* (the thesis's name): when the stretch between the bend just made and the next one
  is straight and the next lies nearer the hand, the hand feeds the wire on between the rollers
  and turns it about its axis, a straight tool path (IK-continuous);
- *pick-and-place*: otherwise it lifts the wire out of the rollers, moves it (RRT-Connect) and
  lowers it into place.

:func:`plan_bending` is Algorithm 5: orders from the sequence planner, cheapest first; the common
grasps of an order's bending poses (the wire as it lies at each checked against the arm and the
hand), rated by the load along the die's tangent they bear (eq. 5.5); the primitives planned
grasp by grasp, best rated first. An order with no common grasp, or whose motion fails for every
grasp, has its failing prefix pruned from the sequence planner; when no order is left, the
reason names the bends whose checks pruned them (:meth:`SequencePlanner.blame`).

Left out here: the bending roller's own sweep is not an obstacle for the arm, and while the wire
is lifted and carried only its held straight is checked, not the bent part beyond the rollers.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace

import numpy as np
import pinocchio as pin

from shokunin.skills.bend.bender import BODY_HALF, BODY_HEIGHT, CENTRE_RADIUS, DIE_RADIUS, PILLAR_HEIGHT, Bender
from shokunin.skills.bend.grasps import RatedGrasp, rate_grasps, wire_grasps
from shokunin.skills.bend.sequence import PLAN_STEP, SequencePlanner
from shokunin.skills.bend.wire import BendingSet, Wire
from shokunin.skills.geometry.meshes import tube_mesh
from shokunin.skills.geometry.transforms import transformed
from shokunin.skills.motion import collision as shapes
from shokunin.skills.motion.collision import CollisionWorld
from shokunin.skills.motion.grasps import Grasp, common_grasps
from shokunin.skills.motion.kinematics import IKOptions, solve_ik
from shokunin.skills.motion.planning import PlanReason, cartesian_path, plan_motion
from shokunin.skills.motion.robot import Robot

HANDLE = 0.06  # m of straight wire before the first bend, for the hand
HOLD = 0.01  # m from the wire's start: where the hand holds it
FINGER_ZONE = 0.015  # m either side of the holding point where the fingers close on the wire
HANDLE_GAP = 0.03  # m: the held straight, as checked in motion, ends this short of the first bend
LIFT = 0.03  # m: the wire lifted this high clears the rollers' tops
APPROACH = 0.05  # m: the hand comes in to take the wire from this far back along its tool axis
REACH_TIME_S = 5.0  # s RRT-Connect may take from the arm's start to a grasp's approach
PICKUP_ROLLS = np.radians(np.arange(0.0, 360.0, 15.0))  # the rolls of the lying wire a grasp is tried at
TUBE_STEP = 0.004  # m between the rings of the wire's collision tube
WIRE_SCENE, HELD_WIRE = "wire", "held_wire"
NONE_LEFT = "no feasible bending order left"
TIMED_OUT = "timed out"  # the reason of a plan out of time
CANCELLED = PlanReason.CANCELLED  # the reason of a plan whose ``cancelled()`` became true
REASONING_IK = IKOptions(restarts=4)  # the first bending pose: from home, then a few random restarts per grasp
MACHINE = pin.SE3(
    np.eye(3), np.array([0.25, 0.25, BODY_HEIGHT])
)  # the machine's frame in the world: ahead and to the side of the arm


def with_handle(bending: BendingSet, length: float = HANDLE) -> BendingSet:
    """The bending set with ``length`` m of straight wire added before its start."""
    bends = tuple(replace(bend, position=bend.position + length) for bend in bending.bends)
    start = bending.start - length * bending.frame[:, 1]
    return BendingSet(bends, bending.length + length, bending.radius, start, bending.frame)


@dataclass(frozen=True)
class BendingPose:
    """Where the wire lies while the machine makes one bend: the holding point's frame (world),
    the die's tangent along which the rollers pull the wire, and the wire before and after
    (beyond the fingers)."""

    hold: pin.SE3
    pull: np.ndarray
    before: np.ndarray  # the wire's points (world, k × 3), as it enters the bend
    after: np.ndarray  # ... and as the bend leaves it


class BendingCell:
    """The arm, the machine and the table as one collision world, for one wire."""

    def __init__(self, robot: Robot, bender: Bender | None = None, machine: pin.SE3 = MACHINE, seed: int = 0):
        self.robot, self.bender, self.machine = robot, bender if bender is not None else Bender(), machine
        bender = self.bender
        self.world = CollisionWorld(robot, seed)
        self.world.add("table", shapes.box((2.0, 2.0, 0.02)), pin.SE3(np.eye(3), np.array([0.0, 0.0, -0.011])))
        self.world.add(
            "machine_body",
            shapes.box((2 * BODY_HALF, 2 * BODY_HALF, BODY_HEIGHT)),
            machine * _at(0.0, 0.0, -BODY_HEIGHT / 2),
        )
        self.world.add(
            "centre_roller", shapes.cylinder(CENTRE_RADIUS, PILLAR_HEIGHT), machine * _at(0.0, 0.0, PILLAR_HEIGHT / 2)
        )
        die = bender.die_centre
        self.world.add(
            "die", shapes.cylinder(DIE_RADIUS, PILLAR_HEIGHT), machine * _at(die[0], die[1], PILLAR_HEIGHT / 2)
        )
        self._held = False
        self._rests: list[str] = []

    def add_rest(self, name: str, shape, pose: pin.SE3) -> None:
        """An obstacle the straight wire lies on at the start (the held wire may touch it)."""
        self.world.add(name, shape, pose)
        self._rests.append(name)

    @property
    def pull_direction(self) -> np.ndarray:
        """The die's tangent in the world: the rollers pull the wire along the machine's +y."""
        return self.machine.rotation[:, 1].copy()

    def poses(self, bending: BendingSet, order: tuple[int, ...]) -> list[BendingPose]:
        """The bending poses of ``order`` (bends of ``bending``, which starts with the handle)."""
        wire = Wire.straight(bending.length, PLAN_STEP, bending.start, bending.frame)
        rolls = bending.rolls()
        hold_in_wire = pin.SE3(bending.frame, bending.start + HOLD * bending.frame[:, 1])
        beyond = wire.s > HOLD + FINGER_ZONE
        poses = []
        for index in order:
            bend = bending.bends[index]
            after = wire.bent(bend.position, bend.angle, rolls[index], bending.radius)
            to_world = self.machine * pin.SE3(*self.bender.placement(wire, bend.position, rolls[index]))
            before_points, after_points = (
                transformed(wire.points[beyond], to_world),
                transformed(after.points[beyond], to_world),
            )
            poses.append(BendingPose(to_world * hold_in_wire, self.pull_direction, before_points, after_points))
            wire = after
        return poses

    @contextlib.contextmanager
    def empty_hand(self) -> Iterator[None]:
        """The cell with nothing in the hand, for the while: before the wire is taken."""
        self.world.remove(HELD_WIRE)
        self._held = False
        try:
            yield
        finally:
            self.hold_wire(self._bending)

    def hold_wire(self, bending: BendingSet) -> None:
        """Put the wire's held straight in the hand (placed per grasp when planning)."""
        self._bending = bending
        if self._held:
            self.world.remove(HELD_WIRE)
        end = bending.bends[0].position - HANDLE_GAP if bending.bends else bending.length
        radius = self.bender.wire_radius
        # The shape's axis (z) along the wire's y, from its start (HOLD behind the holding point) to ``end``.
        along = pin.SE3(pin.utils.rotate("x", -np.pi / 2), np.array([0.0, (end / 2) - HOLD, 0.0]))
        self.world.attach(HELD_WIRE, shapes.cylinder(radius, end), pin.SE3.Identity(), along)
        for rest in self._rests:
            self.world.allow(rest, HELD_WIRE)
        self._held = True

    def show_wire(self, pose: BendingPose | None) -> None:
        """The wire as it lies at ``pose`` (entering and leaving the bend) as an obstacle for the
        arm and the hand, apart from where the fingers hold it; None takes it away."""
        if WIRE_SCENE in self.world.kinds:
            self.world.remove(WIRE_SCENE)
        if pose is None:
            return
        tubes = [
            tube_mesh(points, self.bender.wire_radius, every=round(TUBE_STEP / PLAN_STEP))
            for points in (pose.before, pose.after)
        ]
        vertices = np.vstack([tubes[0][0], tubes[1][0]])
        triangles = np.vstack([tubes[0][1], tubes[1][1] + len(tubes[0][0])])
        self.world.add(WIRE_SCENE, shapes.mesh(vertices, triangles), pin.SE3.Identity())
        if (HELD_WIRE, WIRE_SCENE) not in self.world.allowed:
            self.world.allow(WIRE_SCENE, HELD_WIRE)  # the same wire: the held part runs into the rest


@dataclass
class Motion:
    """One primitive between two bends: ``kind`` pulling or pick-and-place, joint path."""

    kind: str
    path: np.ndarray


@dataclass
class Pickup:
    """Taking the wire where it lies: the tcp holding it there, its configuration, the joint path
    from where the arm starts to its approach (``APPROACH`` back along the tool axis), and in
    from there, fingers open."""

    tcp: pin.SE3
    q: np.ndarray
    reach: np.ndarray
    approach: np.ndarray


@dataclass
class BendPlan:
    """What :func:`plan_bending` found, with the figures of Tables 5.3–5.4. Re-planned from the
    bends made (``done``), its configurations and motions start at the last of them: pose
    ``first`` of ``order``."""

    success: bool
    reason: str = ""
    order: tuple[int, ...] = ()
    grasp: RatedGrasp | None = None
    configurations: np.ndarray = field(default_factory=lambda: np.empty((0, 0)))  # one per bend from ``first``
    motions: list[Motion] = field(default_factory=list)  # from each bending pose (from ``first``) to the next
    first: int = 0
    pickup: Pickup | None = None
    entry: Motion | None = None  # into the first bending pose: from the pickup, or from where the arm holds the wire
    sequence_attempts: int = 0
    sequence_s: float = 0.0
    grasps_total: int = 0
    grasps_common: int = 0  # of the order that succeeded (or of the last tried)
    grasp_s: float = 0.0
    motion_attempts: int = 0
    motion_s: float = 0.0
    max_force: float = 0.0  # N: the best rated grasp's least bearable load, over the orders tried
    pruned: dict[tuple[int, ...], str] = field(default_factory=dict)  # prefixes ruled out, and why

    @property
    def total_s(self) -> float:
        return self.sequence_s + self.grasp_s + self.motion_s


def plan_bending(
    cell: BendingCell,
    bending: BendingSet,
    grasps: list[Grasp] | None = None,
    timeout: float = 60.0,
    motion_time_s: float = 1.0,
    ik: IKOptions = REASONING_IK,
    lying: pin.SE3 | None = None,
    q_start: np.ndarray | None = None,
    done: tuple[int, ...] = (),
    q_now: np.ndarray | None = None,
    invalid: dict[tuple[int, ...], str] | None = None,
    cancelled: Callable[[], bool] | None = None,
) -> BendPlan:
    """Algorithm 5 for ``bending`` (which starts with the handle: see :func:`with_handle`).

    ``lying``: where the straight wire lies (its start, along its y, world): each grasp must take
    it there too (:class:`Pickup`), the arm coming from ``q_start`` (default: home).
    Re-planning mid-way: ``done`` the bends made, the arm at ``q_now`` in the last one's pose
    (or, with none made, holding the wire anywhere), holding it with the one grasp of
    ``grasps``; ``invalid`` the prefixes that failed when executed.

    ``cancelled()`` (a halted action's ``cancel.is_set``) is asked by every stage, the sequence
    planner's each prefix, the common grasps' each IK batch, each grasp rated, OMPL's each step:
    once it is true the plan fails at once with the reason ``cancelled``."""
    if not bending.bends:
        raise ValueError("the bending set has no bends to plan")
    if bending.bends[0].position < HOLD + HANDLE_GAP:
        raise ValueError(
            f"the first bend lies {bending.bends[0].position * 1e3:.1f} mm along the wire: the hand needs "
            f"{(HOLD + HANDLE_GAP) * 1e3:.0f} mm of straight before it (see with_handle)"
        )
    robot = cell.robot
    grasps = grasps if grasps is not None else wire_grasps(2 * cell.bender.wire_radius)
    if not grasps:
        raise ValueError("no grasps to reason over")
    stopped = cancelled if cancelled is not None else lambda: False
    planner = SequencePlanner(bending, cell.bender, done=done, invalid=invalid)
    first = max(len(done) - 1, 0)
    result = BendPlan(False, grasps_total=len(grasps), pruned=planner.invalid, first=first)
    began = time.perf_counter()
    cell.hold_wire(bending)
    while (left := timeout - (time.perf_counter() - began)) > 0:
        clock = time.perf_counter()
        order = planner.next(timeout=left, cancelled=stopped)
        result.sequence_s += time.perf_counter() - clock
        if order is None:
            blame = planner.blame()  # the bends that pruned the most orders (all of them, when none is left), and why
            if planner.timed_out:
                searched = f"{TIMED_OUT} searching the bending order ({planner.checked} prefixes checked)"
                result.reason = searched + (f"; most pruned: {blame}" if blame else "")
            else:
                result.reason = ": ".join(filter(None, (NONE_LEFT, blame)))
            break
        result.sequence_attempts += 1
        clock = time.perf_counter()
        poses = cell.poses(bending, order)
        common = common_grasps(
            robot,
            cell.world,
            grasps,
            [pose.hold for pose in poses[first:]],
            robot.home if q_now is None else q_now,
            held=HELD_WIRE,
            max_joint_step=np.inf,
            options=ik,
            before_pose=lambda k, poses=poses: cell.show_wire(poses[first + k]),
            cancelled=stopped,
        )
        cell.show_wire(None)
        rated = []
        for plan in common.plans:  # one by one, a linear programme each: asked between them
            if stopped():
                break
            rated += rate_grasps(robot, [plan], [pose.pull for pose in poses[first:]])
        rated.sort(key=lambda grasp: -grasp.force)
        result.grasp_s += time.perf_counter() - clock
        if stopped():
            break
        result.grasps_common = len(rated)
        if not rated:
            deepest = first + max(r.pose_index for r in common.rejections)
            planner.reject(order[: deepest + 1], f"no common grasp reaches bend {order[deepest]}")
            continue
        result.max_force = max(result.max_force, rated[0].force)
        clock = time.perf_counter()
        reached = None  # the furthest transition a grasp's motions got to
        for grasp in rated:
            if time.perf_counter() - began > timeout or stopped():
                break
            result.motion_attempts += 1
            pickup = entry = None
            if lying is not None and not done:
                start = robot.home if q_start is None else q_start
                taken = _pickup(cell, lying, start, poses[0], grasp, motion_time_s, stopped)
                if taken is None:
                    continue  # this grasp cannot take the wire where it lies
                pickup, entry = taken
            elif q_now is not None and not done:  # holding the wire, none bent yet
                entry = _carry(
                    cell,
                    q_now,
                    poses[0].hold * grasp.plan.grasp.object_T_tcp,
                    grasp.plan.configurations[0],
                    motion_time_s,
                    stopped,
                )
                if entry is None:
                    continue
            motions, configurations, failed = _primitives(cell, order, poses, grasp, motion_time_s, first, stopped)
            if failed < 0:
                result.motion_s += time.perf_counter() - clock
                result.success, result.order, result.grasp = True, order, grasp
                result.configurations, result.motions = configurations, motions
                result.pickup, result.entry = pickup, entry
                return result
            reached = failed if reached is None else max(reached, failed)
        result.motion_s += time.perf_counter() - clock
        if stopped():
            break
        if reached is None:
            planner.reject(order[:1], f"no common grasp takes the wire where it lies to bend {order[0]}")
        else:
            planner.reject(order[: reached + 2], f"no motion from bend {order[reached]} to bend {order[reached + 1]}")
    result.reason = CANCELLED if stopped() else result.reason or TIMED_OUT
    return result


def _primitives(
    cell: BendingCell,
    order: tuple[int, ...],
    poses: list[BendingPose],
    grasp: RatedGrasp,
    time_s: float,
    first: int,
    stopped: Callable[[], bool],
) -> tuple[list[Motion], np.ndarray, int]:
    """The motions between successive bending poses, from pose ``first``, holding with
    ``grasp``; the index of the transition that failed, or −1."""
    robot, world = cell.robot, cell.world
    tcp_in_hold = grasp.plan.grasp.object_T_tcp
    world.regrasp(HELD_WIRE, tcp_in_hold.inverse())
    world.set_opening(grasp.plan.grasp.opening)
    q = grasp.plan.configurations[0]
    configurations, motions = [q], []
    for k in range(first, len(poses) - 1):
        here, there = poses[k].hold * tcp_in_hold, poses[k + 1].hold * tcp_in_hold
        if _pulls(order, k):
            path = cartesian_path(robot, here, there, q, world=world)
            if not path.success:
                return motions, np.array(configurations), k
            motion = Motion("pulling", path.configurations)
        else:
            motion = _pick_and_place(cell, q, here, there, grasp.plan.configurations[k + 1 - first], time_s, stopped)
            if motion is None:
                return motions, np.array(configurations), k
        q = motion.path[-1]
        motions.append(motion)
        configurations.append(q)
    return motions, np.array(configurations), -1


def _pickup(
    cell: BendingCell,
    lying: pin.SE3,
    start: np.ndarray,
    first: BendingPose,
    grasp: RatedGrasp,
    time_s: float,
    stopped: Callable[[], bool],
) -> tuple[Pickup, Motion] | None:
    """Taking the straight wire lying at ``lying`` with ``grasp`` and carrying it to the first
    bending pose, or None. A straight wire is the same rolled about itself: the grasp takes it
    at the roll that brings the hand in most from above."""
    robot, world = cell.robot, cell.world
    tcp_in_hold = grasp.plan.grasp.object_T_tcp
    holds = [lying * pin.SE3(pin.utils.rotate("y", roll), np.array([0.0, HOLD, 0.0])) for roll in PICKUP_ROLLS]
    hold = min(holds, key=lambda h: (h * tcp_in_hold).rotation[2, 2])  # the tool axis most downward
    tcp = hold * tcp_in_hold
    world.regrasp(HELD_WIRE, tcp_in_hold.inverse())
    world.set_opening(grasp.plan.grasp.opening)
    there = first.hold * tcp_in_hold
    taken = solve_ik(robot, tcp, grasp.plan.configurations[0], world=world, options=REASONING_IK)
    if not taken.success:
        return None
    back = pin.SE3(tcp.rotation, tcp.translation - APPROACH * tcp.rotation[:, 2])
    world.set_opening(robot.gripper.max_opening)
    approach = cartesian_path(robot, tcp, back, taken.q, world=world)
    if not approach.success:
        return None
    with cell.empty_hand():
        reach = plan_motion(world, start, approach.configurations[-1], time_limit_s=REACH_TIME_S, cancelled=stopped)
    world.regrasp(HELD_WIRE, tcp_in_hold.inverse())
    world.set_opening(grasp.plan.grasp.opening)
    if not reach.success:
        return None
    motion = _pick_and_place(cell, taken.q, tcp, there, grasp.plan.configurations[0], time_s, stopped)
    if motion is None:
        return None
    return Pickup(tcp, taken.q, reach.path, approach.configurations[::-1]), motion


def _pulls(order: tuple[int, ...], k: int) -> bool:
    """Whether the wire can be fed on between the rollers from the k-th bend of ``order`` to the
    next: the next lies nearer the hand than every bend made, so the wire from the hand
    through the rollers to the bend just made is straight."""
    return order[k + 1] < order[k] == min(order[: k + 1])


def _pick_and_place(
    cell: BendingCell,
    q: np.ndarray,
    here: pin.SE3,
    there: pin.SE3,
    goal: np.ndarray,
    time_s: float,
    stopped: Callable[[], bool],
) -> Motion | None:
    """Lift the wire out of the rollers, carry it, lower it: None if any leg fails."""
    robot, world = cell.robot, cell.world
    up = cell.machine.rotation[:, 2] * LIFT
    lift = cartesian_path(robot, here, pin.SE3(here.rotation, here.translation + up), q, world=world)
    if not lift.success:
        return None
    carry = _carry(cell, lift.configurations[-1], there, goal, time_s, stopped)
    if carry is None:
        return None
    return Motion("pick_and_place", np.vstack([lift.configurations, carry.path[1:]]))


def _carry(
    cell: BendingCell, q: np.ndarray, there: pin.SE3, goal: np.ndarray, time_s: float, stopped: Callable[[], bool]
) -> Motion | None:
    """From ``q`` (the wire clear of the rollers) to above ``there`` (RRT-Connect) and down into
    it: None if either leg fails."""
    robot, world = cell.robot, cell.world
    raised = pin.SE3(there.rotation, there.translation + cell.machine.rotation[:, 2] * LIFT)
    above = solve_ik(robot, raised, goal, world=world, options=IKOptions(restarts=0))
    if not above.success:
        return None
    lower = cartesian_path(robot, raised, there, above.q, world=world)
    if not lower.success:
        return None
    carry = plan_motion(world, q, above.q, time_limit_s=time_s, cancelled=stopped)
    if not carry.success:
        return None
    return Motion("pick_and_place", np.vstack([carry.path, lower.configurations[1:]]))


def _at(x: float, y: float, z: float) -> pin.SE3:
    return pin.SE3(np.eye(3), np.array([x, y, z]))
