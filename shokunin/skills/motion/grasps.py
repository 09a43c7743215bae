"""Grasp sets, and the common grasps of a sequence of object poses (thesis §3.5.2).

A :class:`Grasp` is where the hand's tcp sits in the object's frame, with the jaw opening. A
*common grasp* of a sequence of object poses (a pen along a stroke, a wire through its bends) is
one that is reachable and collision-free at every pose, so the object need not be regrasped.
:func:`common_grasps` tests each grasp pose by pose, seeding each IK with the previous solution,
and rejects a grasp at its first failing pose, with the reason — cheap checks first (IK, batched
over the surviving grasps), the collision check only where IK succeeded.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from shokunin import lazy
from shokunin.skills.motion.collision import CollisionWorld
from shokunin.skills.motion.kinematics import IKOptions, IKReason, solve_ik, solve_ik_batch
from shokunin.skills.motion.robot import Robot

pin = lazy.load("pinocchio")


@dataclass(frozen=True)
class Grasp:
    name: str
    object_T_tcp: pin.SE3  # the tcp's pose in the object frame
    opening: float  # jaw opening, m


def pen_grasps(
    length: float,
    diameter: float,
    offsets: tuple[float, ...] = (-0.040, -0.020, 0.0),
    angles_deg: tuple[float, ...] = tuple(range(-45, 46, 15)),
    flips: bool = True,
) -> list[Grasp]:
    """Side grasps of a pen whose frame has its origin at the tip and +z along the body.

    Positions along the body (``offsets`` from the pen's middle, m) × rotations of the approach
    about the pen axis (degrees) × the hand turned over (``flips``). The tcp's x axis runs along
    the pen, its approach axis (z) points at the pen's axis and the fingers close across it; at
    angle 0 the hand comes from the pen frame's -x side.
    """
    base = np.array([[0.0, 0.0, 1.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0]])  # columns: tcp x, y, z in pen frame
    grasps = []
    for offset in offsets:
        for angle in angles_deg:
            spin = pin.SE3(pin.utils.rotate("z", np.radians(angle)), np.array([0.0, 0.0, length / 2 + offset]))
            for flipped in (False, True) if flips else (False,):
                turn = pin.utils.rotate("z", np.pi) if flipped else np.eye(3)
                pose = spin * pin.SE3(base @ turn, np.zeros(3))
                name = f"z{offset * 1000:+.0f}mm_a{angle:+d}{'_flip' if flipped else ''}"
                grasps.append(Grasp(name, pose, diameter))
    return grasps


@dataclass(frozen=True)
class Rejection:
    grasp: str
    pose_index: int  # the first object pose where the grasp failed
    reason: IKReason  # unreachable, joint_limits, collision or discontinuity
    detail: str = ""


@dataclass
class GraspPlan:
    grasp: Grasp
    configurations: np.ndarray  # one configuration per object pose
    joint_travel: float  # sum of joint motion along the sequence, rad (the ranking: less is better)


@dataclass
class CommonGrasps:
    plans: list[GraspPlan] = field(default_factory=list)  # common grasps, best first
    rejections: list[Rejection] = field(default_factory=list)
    cancelled: bool = False  # stopped by ``cancelled()``: no plans, whatever would have been found


def common_grasps(
    robot: Robot,
    world: CollisionWorld,
    grasps: list[Grasp],
    object_poses: list[pin.SE3],
    seed: np.ndarray,
    held: str | None = None,
    max_joint_step: float = 0.5,
    options: IKOptions = IKOptions(),
    seed_rng: int = 0,
    before_pose: Callable[[int], None] | None = None,
    cancelled: Callable[[], bool] | None = None,
) -> CommonGrasps:
    """Grasps feasible at every one of ``object_poses`` (world frame), ranked by joint travel.

    ``held`` names an object attached in ``world``; it is moved to each grasp before testing, so
    it is checked for collisions as held. A jump of more than ``max_joint_step`` (rad) between two
    consecutive poses is a discontinuity: the arm would swing, not follow the sequence.
    ``seed_rng`` seeds the IK restarts, so a result can be reproduced. ``before_pose(k)`` is
    called before the collision checks at pose k, to set the scene as it is there (a wire's
    shape changes from bend to bend).

    The first pose picks each grasp's IK branch: from ``seed``, then from random restarts, the
    first collision-free solution wins. The later poses follow, each seeded with the grasp's
    previous solution extrapolated along the sequence. Every stage solves all the grasps still in
    play at once (:func:`~shokunin.skills.motion.kinematics.solve_ik_batch`), then checks collisions
    grasp by grasp. ``cancelled()`` is asked before each of those batches: once it is true the
    result is empty, with ``cancelled`` set (a halted action stops within one batch).
    """
    along = replace(options, restarts=0)  # consecutive poses: the seed is enough
    result = CommonGrasps()
    stopped = cancelled if cancelled is not None else lambda: False
    if before_pose is not None:
        before_pose(0)
    paths = _first_pose(robot, world, grasps, object_poses[0], seed, held, options, seed_rng, result, stopped)
    for index, pose in enumerate(object_poses[1:], start=1):
        alive = list(paths)
        if not alive or stopped():
            break
        if before_pose is not None:
            before_pose(index)
        guesses = [2 * paths[n][-1] - paths[n][-2] if len(paths[n]) > 1 else paths[n][-1] for n in alive]
        solved, converged = solve_ik_batch(
            robot, [pose * grasps[n].object_T_tcp for n in alive], np.array(guesses), options=along
        )
        for number, q, ok in zip(alive, solved, converged):
            grasp, previous = grasps[number], paths[number][-1]
            rejection = None
            if not ok:  # the extrapolated seed may have overshot: try from the previous solution
                retry = solve_ik(
                    robot,
                    pose * grasp.object_T_tcp,
                    previous,
                    options=options,
                    rng=np.random.default_rng((seed_rng, number)),
                )
                q = retry.q
                if not retry.success:
                    rejection = Rejection(grasp.name, index, retry.reason)
            if rejection is None and np.max(np.abs(q - previous)) > max_joint_step:
                rejection = Rejection(
                    grasp.name, index, IKReason.DISCONTINUITY, f"joint step {np.max(np.abs(q - previous)):.2f} rad"
                )
            if rejection is None:
                _hold(world, held, grasp)
                if (contact := world.collision(q)) is not None:
                    rejection = Rejection(grasp.name, index, IKReason.COLLISION, str(contact))
            if rejection is None:
                paths[number].append(q)
            else:
                result.rejections.append(rejection)
                del paths[number]
    if stopped():
        return CommonGrasps(cancelled=True)
    for number, configurations in paths.items():
        qs = np.array(configurations)
        result.plans.append(GraspPlan(grasps[number], qs, float(np.abs(np.diff(qs, axis=0)).sum())))
    result.plans.sort(key=lambda plan: plan.joint_travel)
    return result


def _first_pose(
    robot, world, grasps, pose, seed, held, options, seed_rng, result, stopped
) -> dict[int, list[np.ndarray]]:
    """Solve the first pose for every grasp: all from ``seed`` at once, then, for the grasps that
    failed, all their restarts at once; the first collision-free solution of a grasp wins."""
    along = replace(options, restarts=0)
    targets = [pose * grasp.object_T_tcp for grasp in grasps]
    starts = [[np.asarray(seed, float)] for _ in grasps]
    for number, grasp_starts in enumerate(starts):
        rng = np.random.default_rng(
            (seed_rng, number)
        )  # each grasp's restarts its own: results do not depend on the others
        grasp_starts += [robot.random_configuration(rng) for _ in range(options.restarts)]
    paths: dict[int, list[np.ndarray]] = {}
    contacts: dict[int, str] = {}
    for attempt in range(options.restarts + 1):
        pending = [n for n in range(len(grasps)) if n not in paths]
        if not pending or stopped():
            return paths
        solved, converged = solve_ik_batch(
            robot, [targets[n] for n in pending], np.array([starts[n][attempt] for n in pending]), options=along
        )
        for number, q, ok in zip(pending, solved, converged):
            if not ok:
                continue
            _hold(world, held, grasps[number])
            contact = world.collision(q)
            if contact is None:
                paths[number] = [q]
            else:
                contacts.setdefault(number, str(contact))
    for number, grasp in enumerate(grasps):
        if number in paths:
            continue
        if number in contacts:
            result.rejections.append(Rejection(grasp.name, 0, IKReason.COLLISION, contacts[number]))
        else:  # unreachable, or only outside the limits: solve_ik tells which
            reason = solve_ik(robot, targets[number], seed, options=along).reason
            result.rejections.append(Rejection(grasp.name, 0, reason))
    return paths


def _hold(world: CollisionWorld, held: str | None, grasp: Grasp) -> None:
    """Put the held object (if any) in the hand as ``grasp`` holds it, fingers closed on it."""
    if held is not None:
        world.regrasp(held, grasp.object_T_tcp.inverse())
        world.set_opening(grasp.opening)
