"""Motion skills on a drawing cell, next to the thesis's figures (Tables 3.4, 3.5).

    python bench/motion.py [--trials 50]
    pip install roboplan  # the compiled peer, optional

The cell: a UR3 with a Hand-E on a table, a pen tray, and the 100 × 100 × 50 mm cylinder to
draw on. Figures: IK time and success over random reachable poses; common-grasp reasoning of the
pen grasps over a 110-pose stroke on the cylinder's side; RRT-Connect pick-up motions (with path
simplification and the planner's dense re-check) from home to random pens in the tray; the IK
sequence along the stroke. Goals: common grasps < 0.3 s, RRT-Connect median < 50 ms,
IK sequence < 0.1 s.

The peer a user could pick instead: roboplan's RRT-Connect (pinocchio and coal in C++, from
PyPI), where it is installed, on the same pick-up problems — the same URDF and SRDF, the
gripper's boxes where ours are, the scene's boxes and cylinders, exactly the pairs our world
checks, the same start, goals and 5 s limit, edges checked every 0.02 rad as ours. It checks the
URDF's meshes where ours checks their convex hulls, and does not shorten its paths; each of its
paths is re-checked in our world every 0.005 rad. RESULT adds ``roboplan_rrt_median_s``,
``roboplan_rrt_p95_s``, ``roboplan_paths_valid`` and ``rrt_ratio_vs_best_peer`` (ours / the peer's
median); ours is also run with its settings (no shortening, no finer re-check), and
``rrt_ratio_vs_best_peer_same_settings`` is that against the peer. MPLib and VAMP are not in it:
MPLib needs numpy < 2 (this project has 2), and VAMP's source build downloads its dependencies,
which this machine cannot.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np
import pinocchio as pin

from shokunin.scene import collision_world, load_scene
from shokunin.skills.motion.collision import CollisionWorld, cylinder
from shokunin.skills.motion.grasps import common_grasps, pen_grasps
from shokunin.skills.motion.kinematics import solve_ik
from shokunin.skills.motion.planning import ik_sequence, plan_motion
from shokunin.skills.motion.robot import Robot, data_root, locate

SCENE = load_scene("cylinder")  # the shipped drawing cell: table, pen tray, the 100 x 100 x 50 mm cylinder
PEN = SCENE.pen("black")
PEN_LENGTH, PEN_RADIUS = PEN.length, PEN.radius
SURFACE = SCENE.surface
CYLINDER_AT, CYLINDER_RADIUS = SURFACE.pose.translation[:2], SURFACE.shape.size["radius"]
CYLINDER_HEIGHT = SURFACE.shape.size["length"]
TRAY_AT = SCENE.regions["pen_tray"].pose.translation[:2]
PEER_SETTINGS = dict(try_direct=False, simplify=False, verify_resolution=0.02)  # roboplan's, as configured below
THESIS = {"common_grasps_s": 4.05, "rrt_s": (11.0, 41.0), "ik_sequence_s": 0.9}


def drawing_cell() -> tuple[Robot, CollisionWorld]:
    """The scene's planner world, with the scene's own pens taken out (the benchmark places
    pens itself) and one pen held."""
    world = collision_world(SCENE)
    for pen in SCENE.pens:
        world.remove(pen.name)
    world.attach(
        "pen",
        cylinder(PEN_RADIUS, PEN_LENGTH),
        pin.SE3.Identity(),
        pin.SE3(np.eye(3), np.array([0.0, 0.0, PEN_LENGTH / 2])),
    )
    world.allow("pen", SURFACE.name)  # the pen tip draws on it
    return world.robot, world


def pen_frame(tip: np.ndarray, axis: np.ndarray, down_side: np.ndarray) -> pin.SE3:
    """A pen pose: origin at the tip, z along the body (tip to end), x towards ``down_side``."""
    z = axis / np.linalg.norm(axis)
    x = down_side - (down_side @ z) * z
    x /= np.linalg.norm(x)
    return pin.SE3(np.column_stack([x, np.cross(z, x), z]), tip)


def stroke_on_cylinder(count: int = 110) -> list[pin.SE3]:
    """Pen poses along a 70° arc of the cylinder's side facing the robot, pen along the normal."""
    poses = []
    for angle in np.radians(np.linspace(180 - 35, 180 + 35, count)):
        normal = np.array([np.cos(angle), np.sin(angle), 0.0])
        tip = np.array([*CYLINDER_AT, CYLINDER_HEIGHT / 2]) + CYLINDER_RADIUS * normal
        poses.append(pen_frame(tip, normal, np.array([0.0, 0.0, -1.0])))  # hand approaches from above
    return poses


def pens_in_tray(rng: np.random.Generator, count: int) -> list[pin.SE3]:
    """Pens lying in the tray at random places and headings."""
    poses = []
    for _ in range(count):
        heading = rng.uniform(-np.pi / 6, np.pi / 6) + np.pi / 2
        axis = np.array([np.cos(heading), np.sin(heading), 0.0])
        centre = np.array([*TRAY_AT, 0.004 + PEN_RADIUS]) + [rng.uniform(-0.05, 0.05), rng.uniform(-0.02, 0.02), 0.0]
        poses.append(pen_frame(centre - axis * PEN_LENGTH / 2, axis, np.array([0.0, 0.0, -1.0])))
    return poses


def roboplan_scene(robot: Robot, world: CollisionWorld):
    """The cell as a roboplan scene (see the module's docstring); None without roboplan."""
    try:
        from roboplan.core import Box, Cylinder, Scene, loadTextFile, loadUrdfSceneDescription
    except ImportError:
        return None
    spec, share = robot.spec, data_root()
    scene = Scene("cell", loadUrdfSceneDescription(str(locate(spec.urdf, None)), package_paths=[str(share)]))
    scene.importSrdf(loadTextFile(str(locate(spec.srdf, None))))
    scene.addGroupFromChain("arm", "base_link", spec.flange)
    grey = np.array([0.5, 0.5, 0.5, 1.0])
    for geometry in robot.geometry.geometryObjects:
        if geometry.name in robot.gripper_geometry:  # placed in the tool joint's frame, as ours
            box = Box(*(2 * geometry.geometry.halfSide))
            scene.addBoxGeometry(geometry.name, spec.flange, box, geometry.placement.homogeneous, grey)
    for obj in SCENE.objects:
        size = obj.shape.size
        if obj.shape.kind == "box":
            scene.addBoxGeometry(obj.name, "universe", Box(size["x"], size["y"], size["z"]), obj.pose.homogeneous, grey)
        else:
            shape = Cylinder(size["radius"], size["length"])
            scene.addCylinderGeometry(obj.name, "universe", shape, obj.pose.homogeneous, grey)
    objects = world.geometry.geometryObjects
    named = {obj.name for obj in SCENE.objects} | set(robot.gripper_geometry)

    def body(geometry) -> str:  # a link's geometry belongs to its link; an added one is its own body
        return geometry.name if geometry.name in named else robot.model.frames[geometry.parentFrame].name

    bodies = sorted({body(g) for g in objects})
    checked = {tuple(sorted((body(objects[p.first]), body(objects[p.second])))) for p in world.geometry.collisionPairs}
    scene.setCollisions([(a, b) for i, a in enumerate(bodies) for b in bodies[i + 1 :]], False)
    scene.setCollisions(sorted(pair for pair in checked if pair[0] != pair[1]), True)
    return scene


def roboplan_pickups(scene, world: CollisionWorld, start: np.ndarray, goals: list[np.ndarray]):
    """roboplan's RRT-Connect from ``start`` to each goal: seconds, successes, and the paths our
    world finds collision-free when re-checked every 0.005 rad."""
    from roboplan.core import JointConfiguration
    from roboplan.rrt import RRT, RRTOptions

    names = scene.getJointNames()
    options = RRTOptions(
        group_name="arm",
        rrt_connect=True,
        max_planning_time=5.0,
        max_nodes=100_000,
        max_connection_distance=1.0,  # ours: step 1.0 rad
        collision_check_step_size=0.02,  # ours: resolution 0.02 rad
    )
    planner = RRT(scene, options)
    planner.setRngSeed(0)
    times, ok, valid = [], 0, 0
    for goal in goals:
        began = time.perf_counter()
        try:
            path = np.asarray(planner.plan(JointConfiguration(names, start), JointConfiguration(names, goal)).positions)
        except RuntimeError:
            path = np.zeros((0, len(start)))
        times.append(time.perf_counter() - began)
        if len(path):
            ok += 1
            dense = [
                a + t * (b - a)
                for a, b in zip(path[:-1], path[1:], strict=True)
                for t in np.linspace(0.0, 1.0, max(2, int(np.ceil(np.max(np.abs(b - a)) / 0.005)) + 1))
            ]
            valid += all(world.collision(q) is None for q in dense)
    return times, ok, valid


def bench_ik(robot: Robot, world: CollisionWorld, rng: np.random.Generator, count: int) -> tuple[float, float]:
    times, solved = [], 0
    while len(times) < count:
        q = robot.random_configuration(rng)
        if world.collision(q) is not None:
            continue
        start = time.perf_counter()
        solved += solve_ik(robot, robot.fk(q), world=world, rng=rng).success
        times.append(time.perf_counter() - start)
    return statistics.median(times), solved / count


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--trials", type=int, default=50)
    args = parser.parse_args()
    rng = np.random.default_rng(7)
    robot, world = drawing_cell()

    ik_median_s, ik_success = bench_ik(robot, world, rng, 200)
    print(f"IK (random reachable poses, collision-aware): median {ik_median_s * 1e3:.2f} ms, success {ik_success:.1%}")

    stroke = stroke_on_cylinder()
    grasps = pen_grasps(PEN_LENGTH, 2 * PEN_RADIUS, angles_deg=tuple(range(-50, 51, 10)))[:62]
    start = time.perf_counter()
    found = common_grasps(robot, world, grasps, stroke, robot.home, held="pen")
    common_s = time.perf_counter() - start
    reasons: dict[str, int] = {}
    for rejection in found.rejections:
        reasons[rejection.reason] = reasons.get(rejection.reason, 0) + 1
    print(
        f"common grasps: {len(grasps)} grasps x {len(stroke)} poses in {common_s:.3f} s -> {len(found.plans)} common, "
        f"rejected {reasons}; thesis {THESIS['common_grasps_s']} s (x{THESIS['common_grasps_s'] / common_s:.1f})"
    )

    ik_sequence_s, sequence_ok = float("nan"), False
    if found.plans:
        best = found.plans[0]
        world.regrasp("pen", best.grasp.object_T_tcp.inverse())
        start = time.perf_counter()
        sequence = ik_sequence(
            robot, [pose * best.grasp.object_T_tcp for pose in stroke], best.configurations[0], world=world
        )
        ik_sequence_s, sequence_ok = time.perf_counter() - start, sequence.success
        print(
            f"IK sequence ({len(stroke)} poses, collision-checked): {ik_sequence_s * 1e3:.1f} ms, ok={sequence_ok}; "
            f"thesis {THESIS['ik_sequence_s']} s (x{THESIS['ik_sequence_s'] / ik_sequence_s:.0f})"
        )

    world.remove("pen")  # picking up: the hand is empty
    top_grasp = pen_grasps(PEN_LENGTH, 2 * PEN_RADIUS, offsets=(0.0,), angles_deg=(0,), flips=False)[0]
    above = pin.SE3(np.eye(3), np.array([0.0, 0.0, -0.05]))  # 50 mm back along the approach
    goals = []
    for pose in pens_in_tray(rng, args.trials):
        pregrasp = solve_ik(robot, pose * top_grasp.object_T_tcp * above, seed=robot.home, world=world, rng=rng)
        if pregrasp.success:
            goals.append(pregrasp.q)
    low, high = THESIS["rrt_s"]
    figures = {}
    settings = {
        "planner (direct check first)": dict(try_direct=True),
        "RRT-Connect always": dict(try_direct=False),
        "RRT-Connect, the peer's settings (edges every 0.02 rad, not shortened)": PEER_SETTINGS,
    }
    for label, options in settings.items():
        times, ok, direct_count = [], 0, 0
        for goal in goals:
            plan = plan_motion(world, robot.home, goal, time_limit_s=5.0, **options)
            times.append(plan.planning_s)
            ok += plan.success
            direct_count += plan.detail == "direct"
        median, p95 = statistics.median(times), float(np.percentile(times, 95))
        figures[label] = (median, p95, ok / max(len(goals), 1))
        print(
            f"pick-up motions, {label} ({len(goals)} reachable of {args.trials} pens, {direct_count} direct): "
            f"median {median * 1e3:.1f} ms, p95 {p95 * 1e3:.1f} ms, success {ok}/{len(goals)}; "
            f"thesis {low:.0f}-{high:.0f} s (x{low / median:.0f}-x{high / median:.0f})"
        )
    rrt_median_s, rrt_p95_s, rrt_success = figures["RRT-Connect always"]
    same_settings_median_s = next(reversed(figures.values()))[0]
    peer = roboplan_scene(robot, world)
    if peer is None:
        print("roboplan: not installed (pip install roboplan), no peer on these problems")
    else:
        times, ok, valid = roboplan_pickups(peer, world, robot.home, goals)
        peer_median, peer_p95 = statistics.median(times), float(np.percentile(times, 95))
        print(
            f"pick-up motions, roboplan RRT-Connect (C++; not shortened): median {peer_median * 1e3:.1f} ms,"
            f" p95 {peer_p95 * 1e3:.1f} ms, success {ok}/{len(goals)}, {valid} of them collision-free in our world;"
            f" ours / roboplan: {rrt_median_s / peer_median:.2f},"
            f" with its settings {same_settings_median_s / peer_median:.2f}"
        )

    goals = {
        "common grasps < 0.3 s": common_s < 0.3,
        "RRT-Connect median < 50 ms": rrt_median_s < 0.05,
        "IK sequence < 0.1 s": sequence_ok and ik_sequence_s < 0.1,
    }
    for goal, met in goals.items():
        print(f"goal {goal}: {'met' if met else 'MISSED'}")
    result = {
        "ik_median_s": round(ik_median_s, 6),
        "ik_success": round(ik_success, 4),
        "common_grasps_s": round(common_s, 4),
        "common_grasps_found": len(found.plans),
        "grasps": len(grasps),
        "stroke_poses": len(stroke),
        "rrt_median_s": round(rrt_median_s, 4),
        "rrt_p95_s": round(rrt_p95_s, 4),
        "rrt_success": round(rrt_success, 4),
        "pickup_median_s": round(figures["planner (direct check first)"][0], 4),
        "pickup_p95_s": round(figures["planner (direct check first)"][1], 4),
        "rrt_peer_settings_median_s": round(same_settings_median_s, 5),
        "ik_sequence_s": round(ik_sequence_s, 4),
        "ik_sequence_ok": sequence_ok,
        "common_grasps_vs_thesis": round(THESIS["common_grasps_s"] / common_s, 2),
        "ik_sequence_vs_thesis": round(THESIS["ik_sequence_s"] / ik_sequence_s, 2) if sequence_ok else None,
        "rrt_vs_thesis_min": round(low / rrt_median_s, 1),
    }
    if peer is not None:
        result.update(
            roboplan_rrt_median_s=round(peer_median, 5),
            roboplan_rrt_p95_s=round(peer_p95, 5),
            roboplan_paths_valid=round(valid / max(ok, 1), 4),
            rrt_ratio_vs_best_peer=round(rrt_median_s / peer_median, 3),
            rrt_ratio_vs_best_peer_same_settings=round(same_settings_median_s / peer_median, 3),
        )
    print("RESULT " + json.dumps(result))


if __name__ == "__main__":
    main()
