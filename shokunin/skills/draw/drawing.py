"""Planning and judging a drawing (thesis §3.5.2–3.5.3, Algorithm 2, Fig. 3.22): pen poses along
mapped strokes, the drawing motion for a pen held at a known in-hand pose, what a wrench says
about slippage, where to resume after it, and the drawn trace scored against the goal.

Frames: a pen's origin is its tip, +z along the body (tip to end). Drawing, the pen stands on
the surface along its outward normal; the tcp follows ``pen_pose · tcp_T_pen⁻¹``.
"""

from __future__ import annotations

import itertools
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy

from shokunin import lazy
from shokunin.skills.geometry.registration import point_cloud
from shokunin.skills.motion.collision import CollisionWorld
from shokunin.skills.motion.grasps import CommonGrasps, Grasp, GraspPlan, common_grasps
from shokunin.skills.motion.kinematics import IKOptions
from shokunin.skills.motion.planning import ik_sequence

o3d = lazy.load("open3d")
pin = lazy.load("pinocchio")

HOVER = 0.02  # m: a stroke starts and ends this far above the surface along the pen
CONTACT_LIFT = 0.002  # m: the force-mode path runs this far above the surface; the compliance presses down to it
PEN_PRESS = 0.0006  # m: a path without force control runs the tip this deep into the surface, on the pen's spring
LOST_SHARE = 0.3  # force along the pen below this share of the commanded force: the surface is lost
SLIP_TORQUE = 0.3  # N·m about the hand-opening axis: the pen turns in the fingers
# N·m about the hand-opening axis at the pen's estimated tip, where a point contact has none: the
# tip has moved in the hand (10 mm at 6 N along the pen; held by a grip too weak to reach SLIP_TORQUE)
TIP_MOMENT = 0.06
TIP_SIGNIFICANCE = 4.0  # standard errors of the mean: noise alone passes it ~1 in 16 000 times
BLOCKED_FORCE = 3.0  # N across the pen (friction is ~1 N at 3 N): the tip runs into something
BENDS = 0.005  # mean squared sine of the normals' turn (about 4°): the surface bends along the stroke
# A pose takes a push within this of its axis: wider than the friction cone (atan 0.3 ≈ 17°)
# that tilts a sliding tip's push.
PUSH_CONE_DEG = 20.0
PIVOT_STEP_DEG = 5.0  # the most a pen turns between two poses of a stroke; more, over an edge, and it pivots on its tip
SHOW_DISTANCE = 0.38  # m: a held pen's middle is shown this far along the camera's optical axis
# The held pen's turns tried at the camera (§3.5.3), best view first: rolled about its own axis
# (a hand at grasp angle 0 comes from behind it, then from its side), tilted out of the image
# plane (the camera sees it whole, 13 % shorter at 30°), turned about the optical axis.
SHOW_ROLLS_DEG = (0, 45, -45, 90, -90)
SHOW_TILTS_DEG = (0, 30, -30)
SHOW_SPINS_DEG = tuple(range(0, 360, 45))


def pen_reference(normals: np.ndarray, at: np.ndarray) -> np.ndarray:
    """The x axis for the pens along a stroke with these ``normals``: the axis the normals turn
    about where the surface bends one way (a lying cylinder's axis, a box edge), so the pen tilts
    about its own x and a side grasp's hand, which sits on the pen's -x side, stays beside it and
    clear of the surface; elsewhere (a flat top, a dome) across the arm's reach at ``at`` (the
    base at the origin). Pointing away from the base: the hand is on the base's side."""
    n = normals / np.linalg.norm(normals, axis=1, keepdims=True)
    spread, axes = np.linalg.eigh(n.T @ n / len(n))  # ascending: axes[:, 0] is the one most across every normal
    reach = np.array([*at[:2], 0.0]) / np.linalg.norm(at[:2])
    if spread[1] > BENDS and spread[0] < 0.3 * spread[1]:
        axis = axes[:, 0]
    else:
        axis = np.array([-reach[1], reach[0], 0.0])
    return axis if axis @ reach >= 0 else -axis


def pen_poses(
    points: np.ndarray, normals: np.ndarray, reference: np.ndarray, max_turn_deg: float = PIVOT_STEP_DEG
) -> list[pin.SE3]:
    """The pen standing on each point along its normal, its x axis as close to ``reference``
    (world) as the normal allows, so the pen does not spin about itself along a stroke (for
    the grasps, which hold it from the side, the spin is free to choose). Where the normal turns
    more than ``max_turn_deg`` from one point to the next (over an edge) the pen pivots on its
    tip in steps of at most that much, so the arm turns it instead of jumping."""
    poses = [_standing(points[0], normals[0], reference)]
    for point, normal in zip(points[1:], normals[1:]):
        after = _standing(point, normal, reference)
        turn = pin.log3(poses[-1].rotation.T @ after.rotation)
        steps = int(np.ceil(np.degrees(np.linalg.norm(turn)) / max_turn_deg))
        start = poses[-1]
        for share in np.arange(1, steps) / steps:  # the tip moves on while it pivots, from one point to the next
            poses.append(
                pin.SE3(
                    start.rotation @ pin.exp3(share * turn), (1 - share) * start.translation + share * after.translation
                )
            )
        poses.append(after)
    return poses


def _standing(point: np.ndarray, normal: np.ndarray, reference: np.ndarray) -> pin.SE3:
    """The pen standing on ``point`` along ``normal``, its x axis towards ``reference``."""
    z = normal / np.linalg.norm(normal)
    x = reference - (reference @ z) * z
    if np.linalg.norm(x) < 1e-6:  # the reference along the normal: any perpendicular will do
        x = np.cross(z, [0.0, 1.0, 0.0] if abs(z[1]) < 0.9 else [1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    return pin.SE3(np.column_stack([x, np.cross(z, x), z]), np.asarray(point, dtype=float))


def show_poses(camera: pin.SE3, length: float) -> list[pin.SE3]:
    """Where a held pen of ``length`` may be shown to ``camera`` (world_T_camera) to estimate
    its in-hand pose, best view first (``SHOW_*``): its middle ``SHOW_DISTANCE`` along the
    optical axis, its body across the view, so the camera sees it whole, whatever arm holds it.
    The first lies along the image's x, its x axis towards the camera: a hand at grasp angle 0
    holds it from behind."""
    across = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # the first, in the camera frame
    middle = camera.act(np.array([0.0, 0.0, SHOW_DISTANCE]))
    poses = []
    for roll, tilt, spin in itertools.product(SHOW_ROLLS_DEG, SHOW_TILTS_DEG, SHOW_SPINS_DEG):
        turn = pin.utils.rotate("z", np.radians(spin)) @ pin.utils.rotate("y", np.radians(tilt))
        rotation = camera.rotation @ turn @ across @ pin.utils.rotate("z", np.radians(roll))
        poses.append(pin.SE3(rotation, middle - length / 2 * rotation[:, 2]))
    return poses


def hides_pen(pose: pin.SE3, grasp: Grasp, camera: np.ndarray, length: float) -> bool:
    """Whether the hand holding the pen at ``pose`` with ``grasp`` comes between it and the
    camera (world position): its approach points away from the camera, so the pen's visible
    side is behind the fingers and the registration has little of it to go on."""
    approach = pose.rotation @ grasp.object_T_tcp.rotation[:, 2]
    return bool(approach @ (camera - pose.act(np.array([0.0, 0.0, length / 2]))) < 0)


def show_grasps(
    robot,
    world: CollisionWorld,
    grasps: list[Grasp],
    camera: pin.SE3,
    length: float,
    seed: np.ndarray,
    held: str,
    needed: set[str],
    cancelled: Callable[[], bool] | None = None,
) -> tuple[CommonGrasps, dict[str, int]]:
    """Each grasp at the first of the pen's :func:`show_poses` to ``camera`` where it is
    feasible and the hand does not hide the pen (:func:`hides_pen`): the arm at hand reaches
    the view it can.
    The first pose is tried with all ``grasps``, the later ones with the ``needed`` still
    unplaced (those the job's other legs allow). Returns the plans, with the first pose's
    rejections of the grasps placed nowhere, and each plan's pose (its index there)."""
    placed: dict[str, tuple[int, GraspPlan]] = {}
    first = CommonGrasps()
    for index, show in enumerate(show_poses(camera, length)):
        trying = [
            g
            for g in grasps
            if (index == 0 or g.name in needed - placed.keys()) and not hides_pen(show, g, camera.translation, length)
        ]
        if not trying:
            continue
        found = common_grasps(robot, world, trying, [show], seed, held=held, cancelled=cancelled)
        if found.cancelled:
            return CommonGrasps(cancelled=True), {}
        first = found if index == 0 else first
        placed.update({plan.grasp.name: (index, plan) for plan in found.plans})
        if needed <= placed.keys():
            break
    rejections = [r for r in first.rejections if r.grasp not in placed]
    return CommonGrasps([plan for _, plan in placed.values()], rejections), {n: i for n, (i, _) in placed.items()}


@dataclass
class PenGrasp:
    """A common grasp of a pen and the configurations that realise it on each leg of the job."""

    grasp: Grasp
    tray_q: np.ndarray  # at the pen's pose in the tray
    show_q: np.ndarray  # with the pen shown to the camera (:func:`show_grasps`)
    stroke_q: dict[int, np.ndarray]  # stroke index -> above its first point: the IK branch to draw it in
    joint_travel: float


def hovering(pose: pin.SE3, height: float = HOVER) -> pin.SE3:
    """The pen ``height`` above a pose on the surface, along its normal: where a stroke starts."""
    return pin.SE3(pose.rotation, pose.translation + height * pose.rotation[:, 2])


def key_poses(poses: list[pin.SE3], max_step: float = 0.01, max_turn_deg: float = 5.0) -> list[pin.SE3]:
    """The poses of a stroke a grasp is checked at: the first, the last, and in between each
    pose that has moved ``max_step`` m or turned ``max_turn_deg`` from the last one kept — dense
    where the surface bends, so that IK continuity between them means the arm follows."""
    kept = [poses[0]]
    for pose in poses[1:-1]:
        moved = np.linalg.norm(pose.translation - kept[-1].translation)
        turned = np.degrees(np.linalg.norm(pin.log3(kept[-1].rotation.T @ pose.rotation)))
        if moved >= max_step or turned >= max_turn_deg:
            kept.append(pose)
    return [*kept, poses[-1]] if len(poses) > 1 else kept


def pen_job_grasps(
    robot,
    world: CollisionWorld,
    candidates: list[Grasp],
    pen_pose: pin.SE3,
    strokes: dict[int, list[pin.SE3]],
    seed: np.ndarray,
    held: str,
    camera: pin.SE3,
    length: float,
    cancelled: Callable[[], bool] | None = None,
) -> tuple[list[PenGrasp], list[CommonGrasps]]:
    """The common grasps of a pen's job (§3.5.2): feasible — IK within limits, collision free
    with the pen ``held`` (of ``length``) in ``world``, continuous — at its pose in the tray, at
    a pose shown to ``camera`` (:func:`show_grasps`) and along each stroke (above its first
    point, then its :func:`key_poses`); best first: the best view, then the least joint travel
    along the legs and between them (a grasp whose IK branch flips between two legs leaves
    RRT-Connect a long way round, or none). Each leg's configuration is turned by whole turns
    of its joints towards the last leg's (the same pose, a shorter way). Each leg is a motion
    of its own (RRT-Connect joins them), so each is checked on its own. ``cancelled()`` true
    stops the search (a halt): no grasps. Also returns each leg's grasps and rejections (tray,
    camera, then the strokes), to say which leg leaves none and why (:func:`no_common_grasp`)."""
    legs = [[pen_pose]] + [[hovering(poses[0]), *key_poses(poses)] for poses in strokes.values()]
    found = [common_grasps(robot, world, candidates, leg, seed, held=held, cancelled=cancelled) for leg in legs]
    elsewhere = set.intersection(*({plan.grasp.name for plan in leg.plans} for leg in found))
    shown, views = show_grasps(robot, world, candidates, camera, length, seed, held, elsewhere, cancelled)
    found.insert(1, shown)
    by_leg = [{plan.grasp.name: plan for plan in leg.plans} for leg in found]
    common = [plan.grasp.name for plan in found[0].plans if all(plan.grasp.name in leg for leg in by_leg[1:])]
    plans = []
    for name in common:
        chain = [np.asarray(seed)]  # the moves between the legs
        for leg in by_leg:
            chain.append(robot.nearest_turns(leg[name].configurations, chain[-1])[0])
        travel = sum(leg[name].joint_travel for leg in by_leg) + float(np.abs(np.diff(chain, axis=0)).sum())
        plans.append(PenGrasp(by_leg[0][name].grasp, chain[1], chain[2], dict(zip(strokes, chain[3:])), travel))
    plans.sort(key=lambda plan: (views[plan.grasp.name], plan.joint_travel))
    return plans, found


def no_common_grasp(found: list[CommonGrasps], strokes: list[int]) -> str:
    """Why no grasp serves every leg of a pen's job (:func:`pen_job_grasps`' ``found``): each
    leg that allows none, with what stopped its grasps, most often first (the reason, what
    collided, the first pose it happened at — 0 is above a stroke's first point, then its key
    poses — and a grasp it stopped); or, when every leg allows some, how many each does, none of
    them in all."""
    names = ["the tray", "the camera"] + [f"stroke {index}" for index in strokes]
    empty = [(name, leg) for name, leg in zip(names, found) if not leg.plans]
    if not empty:
        counts = ", ".join(f"{name} {len(leg.plans)}" for name, leg in zip(names, found))
        return f"no grasp is feasible at every leg (feasible: {counts})"
    said = []
    for name, leg in empty:
        causes = Counter((r.reason, r.detail) for r in leg.rejections)
        first = {}  # each cause's first rejection: its grasp and pose
        for r in leg.rejections:
            first.setdefault((r.reason, r.detail), r)
        top = "; ".join(
            f"{count} {reason}{' (' + detail + ')' if detail else ''} from pose {first[reason, detail].pose_index}"
            f" (grasp {first[reason, detail].grasp}{' and others' if count > 1 else ''})"
            for (reason, detail), count in causes.most_common(3)
        )
        said.append(f"at {name} none of {len(leg.rejections)} grasps: {top}")
    return "; ".join(said)


@dataclass
class StrokeMotion:
    """What the arm runs to draw points ``first``… of a stroke: a tcp path in force mode."""

    first: int  # the stroke's first point drawn
    hover_q: np.ndarray  # the arm above the first point, where it moves before force mode
    positions: (
        np.ndarray
    )  # tcp positions of the force-mode path, k × 3: the hover, then the points (CONTACT_LIFT above the surface)
    orientations: np.ndarray  # the tcp's rotation at each point of the path, k × 3 × 3
    axis: np.ndarray  # tool to tip in the tcp frame: the compliance axis
    configurations: np.ndarray  # the IK of every point, checked for reach, continuity and collisions


class DrawingInfeasible(ValueError):
    """No drawing motion for a stroke with this grasp: where and why."""


def stroke_motion(
    robot,
    world: CollisionWorld | None,
    poses: list[pin.SE3],
    tcp_T_pen: pin.SE3,
    first: int,
    seed: np.ndarray,
    lift: float = CONTACT_LIFT,
) -> StrokeMotion:
    """The drawing motion for pen poses ``first``… of a stroke, the pen held at ``tcp_T_pen``:
    each tcp pose solved in order (IK seeded by the last, within reach, continuous, collision
    free with the pen held), the pen along the normal at each point, its tip ``lift`` above the
    surface (force control presses it down; negative: pressed in, for position control). Raises
    :class:`DrawingInfeasible` naming the point and the reason."""
    pen_T_tcp = tcp_T_pen.inverse()
    tcp_poses = [pose * pen_T_tcp for pose in poses[first:]]
    if len(tcp_poses) < 2:
        raise DrawingInfeasible(f"point {first}: fewer than two points left to draw")
    # each point with its own tcp orientation (the pen along the normal there), lifted off the surface
    fixed = [
        pin.SE3(tcp.rotation, tcp.translation + lift * pose.rotation[:, 2])
        for tcp, pose in zip(tcp_poses, poses[first:])
    ]
    above = hovering(poses[first]) * pen_T_tcp
    path = [above, *fixed]
    sequence = ik_sequence(robot, path, seed, world=world, options=IKOptions(restarts=4))
    if not sequence.success:
        point = first + max(sequence.failed_index - 1, 0)
        raise DrawingInfeasible(
            f"point {point}: {sequence.reason}{' (' + sequence.detail + ')' if sequence.detail else ''}"
        )
    axis = tcp_T_pen.rotation @ np.array([0.0, 0.0, -1.0])
    return StrokeMotion(
        first,
        sequence.configurations[0],
        np.array([p.translation for p in path]),
        np.array([p.rotation for p in path]),
        axis,
        sequence.configurations[1:],
    )


def slippage(
    force: np.ndarray, torque: np.ndarray, tcp_T_pen: pin.SE3, commanded: float, tcp_in_flange: np.ndarray
) -> str | None:
    """What a wrench (flange frame, whose axes are the tcp's; torque about the flange) says
    while drawing, after contact was made: ``lost_surface`` (the force along the pen drops),
    ``in_hand_slip`` (a torque about the hand-opening axis, tcp y, taken at the fingers, where
    the push along the pen has no lever), ``blocked`` (a force across the pen), or None."""
    axis = tcp_T_pen.rotation[:, 2]  # the pen's body direction, tip to end, in the tcp frame
    along = float(force @ axis)  # the surface pushes the tip back up the pen
    at_fingers = torque - np.cross(tcp_in_flange, force)
    if abs(at_fingers[1]) > SLIP_TORQUE:
        return "in_hand_slip"
    if np.linalg.norm(force - along * axis) > BLOCKED_FORCE:
        return "blocked"
    if along < LOST_SHARE * commanded:
        return "lost_surface"
    return None


def turned_in_hand(readings: np.ndarray, tcp_T_pen: pin.SE3, tcp_in_flange: np.ndarray) -> bool:
    """Whether wrench readings (n × 6: force, torque; flange frame, as :func:`slippage`'s) have a
    moment about the hand-opening axis at the pen's tip as estimated in the hand: over
    TIP_MOMENT, and clear of the readings' noise (TIP_SIGNIFICANCE standard errors of their mean;
    the force's noise has a lever there). The surface touches the pen at its tip only, so there
    the moment is the tip's offset from its estimate times the force: a pen turning in a grip too
    weak to pass SLIP_TORQUE shows here, while friction across the pen, which has a lever about
    the fingers, has none about the tip."""
    at_tip = (readings[:, 3:] - np.cross(tcp_in_flange + tcp_T_pen.translation, readings[:, :3]))[:, 1]
    noise = float(np.std(at_tip)) / np.sqrt(len(at_tip))
    return abs(float(np.mean(at_tip))) > max(TIP_MOMENT, TIP_SIGNIFICANCE * noise)


def resume_point(
    kind: str,
    failed: int,
    poses: list[pin.SE3],
    force_dir: np.ndarray | None = None,
    back: int = 10,
    turn_deg: float = 10.0,
    push_deg: float = PUSH_CONE_DEG,
    first: int = 0,
) -> int | None:
    """Algorithm 2: where to resume a stroke after a slippage at point ``failed`` of a motion
    that started at point ``first``.

    The thesis's x is the pen's main axis (here the pen frame's z, along the normal). A lost
    surface searches forward for the first point where the main axis has turned more than
    ``turn_deg`` (the surface bends there, so the pen meets it again); an in-hand slip or a
    block searches backward ``back`` points (not before ``first``: the points this motion drew),
    then forward, for a point whose main axis lies within ``push_deg`` of the measured force
    ``force_dir`` (world) — a pose that takes the push along the pen instead of across the
    fingers. None: nowhere to resume."""
    x = np.array([pose.rotation[:, 2] for pose in poses])
    threshold = np.cos(np.radians(turn_deg))
    if kind == "lost_surface":
        for j in range(failed + 1, len(poses)):
            if x[failed] @ x[j] < threshold:
                return j
        return None
    if force_dir is None or np.linalg.norm(force_dir) < 1e-9:
        return None
    direction = force_dir / np.linalg.norm(force_dir)
    within = np.cos(np.radians(push_deg))
    for j in [*range(failed - 1, max(failed - back, first) - 1, -1), *range(failed + 1, len(poses))]:
        if x[j] @ direction > within:
            return j
    return None


def resumed_poses(poses: list[pin.SE3], failed: int, resume: int) -> list[pin.SE3]:
    """Algorithm 2's update: from point ``failed`` on, the pen keeps to the planned points but
    takes the orientations from point ``resume`` on — later: it turns ahead of the plan (the
    surface bends sooner than planned); earlier: it repeats a turn already made (the surface
    bends later) — until they meet the plan's again (where the surface stops bending), the
    plan's from there on. The force control along the pen finds the surface where it is."""
    last = len(poses) - 1
    resumed = list(poses[:failed])
    for k in range(failed, len(poses)):
        shifted = poses[min(max(resume + k - failed, 0), last)].rotation
        if np.degrees(np.linalg.norm(pin.log3(shifted.T @ poses[k].rotation))) < PIVOT_STEP_DEG / 2:
            return resumed + list(poses[k:])  # back on the plan
        resumed.append(pin.SE3(shifted, poses[k].translation))
    return resumed


def skip_point(failed: int, count: int, step: int = 5) -> int | None:
    """The appendix's alternative: lift, move on ``step`` points, draw again from there."""
    return failed + step if failed + step < count - 1 else None


@dataclass
class TraceScore:
    """The drawn trace against the goal (Fig. 3.22)."""

    goal_length: float  # m
    drawn_length: float  # m of the goal within ``tolerance`` of the trace
    coverage: float  # drawn_length / goal_length
    fitness: float  # share of trace points within ``tolerance`` of the goal
    rmse: float  # m, of those


def score_trace(trace: np.ndarray, goal_strokes: list[np.ndarray], tolerance: float = 0.002) -> TraceScore:
    """How much of the goal the trace drew: each goal segment counts when its midpoint lies
    within ``tolerance`` of a trace point; and how well the trace lies on the goal (Open3D's
    registration evaluation, in place: the drawing's error, not an offset fitted afterwards)."""
    segments = [(a, b) for stroke in goal_strokes for a, b in itertools.pairwise(stroke)]
    goal_length = float(sum(np.linalg.norm(b - a) for a, b in segments))
    if len(trace) == 0:
        return TraceScore(goal_length, 0.0, 0.0, 0.0, 0.0)
    tree = scipy.spatial.cKDTree(trace)
    mids = np.array([(a + b) / 2 for a, b in segments])
    near = tree.query(mids)[0] <= tolerance
    drawn = float(sum(np.linalg.norm(b - a) for (a, b), ok in zip(segments, near) if ok))
    dense = [
        a + t[:, None] * (b - a)
        for a, b in segments
        for t in [np.linspace(0, 1, max(2, int(np.linalg.norm(b - a) / 2e-4)))]
    ]
    fit = o3d.pipelines.registration.evaluate_registration(point_cloud(trace), point_cloud(np.vstack(dense)), tolerance)
    return TraceScore(
        goal_length, drawn, drawn / goal_length if goal_length else 0.0, float(fit.fitness), float(fit.inlier_rmse)
    )
