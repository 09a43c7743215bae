"""Motion skills on a drawing cell, next to the thesis's figures (Tables 3.4, 3.5).

    python bench/motion.py [--trials 50]

The cell: a UR3 with a Hand-E on a table, a pen tray, and the 100 × 100 × 50 mm cylinder to
draw on. Figures: IK time and success over random reachable poses; common-grasp reasoning of the
pen grasps over a 110-pose stroke on the cylinder's side; RRT-Connect pick-up motions (with path
simplification and the planner's dense re-check) from home to random pens in the tray; the IK
sequence along the stroke. Goals: common grasps < 0.3 s, RRT-Connect median < 50 ms,
IK sequence < 0.1 s.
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
from shokunin.skills.motion.robot import Robot

SCENE = load_scene("cylinder")  # the shipped drawing cell: table, pen tray, the 100 x 100 x 50 mm cylinder
PEN = SCENE.pen("black")
PEN_LENGTH, PEN_RADIUS = PEN.length, PEN.radius
SURFACE = SCENE.surface
CYLINDER_AT, CYLINDER_RADIUS = SURFACE.pose.translation[:2], SURFACE.shape.size["radius"]
CYLINDER_HEIGHT = SURFACE.shape.size["length"]
TRAY_AT = SCENE.regions["pen_tray"].pose.translation[:2]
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
    for label, direct in (("planner (direct check first)", True), ("RRT-Connect always", False)):
        times, ok, direct_count = [], 0, 0
        for goal in goals:
            plan = plan_motion(world, robot.home, goal, time_limit_s=5.0, try_direct=direct)
            times.append(plan.planning_s)
            ok += plan.success
            direct_count += plan.detail == "direct"
        median, p95 = statistics.median(times), float(np.percentile(times, 95))
        figures[direct] = (median, p95, ok / max(len(goals), 1))
        print(
            f"pick-up motions, {label} ({len(goals)} reachable of {args.trials} pens, {direct_count} direct): "
            f"median {median * 1e3:.1f} ms, p95 {p95 * 1e3:.1f} ms, success {ok}/{len(goals)}; "
            f"thesis {low:.0f}-{high:.0f} s (x{low / median:.0f}-x{high / median:.0f})"
        )
    rrt_median_s, rrt_p95_s, rrt_success = figures[False]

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
        "pickup_median_s": round(figures[True][0], 4),
        "pickup_p95_s": round(figures[True][1], 4),
        "ik_sequence_s": round(ik_sequence_s, 4),
        "ik_sequence_ok": sequence_ok,
        "common_grasps_vs_thesis": round(THESIS["common_grasps_s"] / common_s, 2),
        "ik_sequence_vs_thesis": round(THESIS["ik_sequence_s"] / ik_sequence_s, 2) if sequence_ok else None,
        "rrt_vs_thesis_min": round(low / rrt_median_s, 1),
    }
    print("RESULT " + json.dumps(result))


if __name__ == "__main__":
    main()
