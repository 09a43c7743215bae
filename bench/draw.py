"""The draw workflow's planning, beside Table 3.5 of the thesis; and the closed-loop DRAW task.

    python bench/draw.py [--tasks cylinder,helmet,cylinder-cloud,helmet-cloud] [--no-loop] [--surfaces]
    python bench/draw.py --slip [--seeds 3]

Tasks (Fig. 3.15): a 40 mm circle of 72 points, mapped by EI-P, on (a) the cylinder mesh (lying,
as in Table 3.2, across the arm's reach), (b) a non-convex mesh — the helmet, a dome with a
groove along its crown (there is no Stanford bunny here), (c, d) a simulated scan of each. Each surface rests where the
cylinder cell's surface stands, 360 mm in front of the UR3, among the cell's tray and pens.

Timed from the strokes to the first executable drawing motion, as the workflow plans: the EI-P
mapping; the black pen's common grasps (tray, in-hand estimation pose, stroke); then, grasp by
grasp in order until one works, the pick-up and move-to motions (RRT-Connect from home to the
pre-grasp, the straight approach and lift, on to the estimation pose and above the stroke's
first point) and the drawing motion (the IK sequence along the stroke). Printed beside Table 3.5's
mean totals, ratio = thesis / here; goal: under 1 s each.

The closed loop: ``shokunin run draw --rate 4 --set drawing=text:DRAW`` (four pens, four
colours, on the simulated cell); its coverage, RMSE, recoveries and times.

``--surfaces``: the draw tree on a mesh copy of the cylinder beside the cylinder itself (planning
seconds and coverage; goal: the mesh within 1.5 × the primitive's time, the same coverage), and
the F/T contact step on a 10k-triangle mesh beside the primitive's (goal: under 100 µs).

``--slip`` (alone): Fig. 3.21(b)–(d) and Fig. 3.28(a), the box moved once a 40 mm circle across
its edge starts, drawn by each recovery strategy (``search``, ``search-lift``, ``lift``) with
each seed; goal: 0.9 of the goal drawn within 2 mm in every run. RESULT:
``slip_coverage_<figure>_<strategy>`` (the mean) and ``slip_coverage_min_<figure>_<strategy>``.

RESULT carries ``plan_<task>_s``, ``ratio_<task>``, ``draw_coverage``, ``draw_rmse_m``; with
``--surfaces`` also ``<surface>_planning_s``, ``<surface>_coverage``, ``mesh_planning_ratio``,
``contact_step_mesh_us``, ``contact_step_primitive_us``.
"""

from __future__ import annotations

import argparse
import io
import json
import time

import numpy as np
import pinocchio as pin

from shokunin.actions.draw.common import planner_world
from shokunin.actions.draw.pens import approach_pose, lifted_pose
from shokunin.cell import Cell
from shokunin.runtime.loader import load_tree
from shokunin.runtime.runner import run_tree
from shokunin.scene import load_scene
from shokunin.skills.draw import drawing
from shokunin.skills.draw.mapping import TargetSurface, map_strokes
from shokunin.skills.draw.strokes import Stroke, resample
from shokunin.skills.geometry.meshes import drawing_surface, placed
from shokunin.skills.geometry.scanner import surface_cloud
from shokunin.skills.geometry.transforms import transformed
from shokunin.skills.motion.collision import mesh as collision_mesh
from shokunin.skills.motion.grasps import pen_grasps
from shokunin.skills.motion.planning import cartesian_path, plan_motion
from shokunin.skills.motion.robot import Robot

THESIS_TOTAL_S = {"cylinder": 15.33, "helmet": 43.55, "cylinder-cloud": 15.98, "helmet-cloud": 19.72}  # Table 3.5, mean
CIRCLE_DIAMETER, CIRCLE_POINTS = 0.04, 72
SCENE = load_scene("cylinder")
BOX_EDGE = {"scene": "box", "origin": [0.0, 0.035, 0.05], "size": 0.04}  # Fig. 3.21: a 40 mm circle across the +y edge
PEN = "black"


def task_surface(task: str, at: np.ndarray) -> tuple[TargetSurface, tuple[np.ndarray, np.ndarray]]:
    """The surface to map onto and its collision mesh, resting on the table at ``at``; the
    cylinder lies across the arm's reach (along y: lying along the reach, the UR3 finds no grasp
    common to the tray, the estimation pose and the stroke)."""
    name = task.removesuffix("-cloud")
    pose = pin.SE3(pin.utils.rotate("z", np.pi / 2 if name == "cylinder" else 0.0), at)
    if task.endswith("-cloud"):
        points = transformed(surface_cloud(name), pose)  # as scanned from above
        surface = TargetSurface.from_cloud(points, viewpoint=np.array([*at[:2], points[:, 2].max() + 0.5]))
        return surface, surface.view_mesh()  # the scan meshed over its image grid: what the planner can avoid
    mesh = placed(drawing_surface(name), pose)
    return TargetSurface.from_mesh(mesh), mesh


def circle() -> Stroke:
    """The thesis's circle: 72 points (a 360-gon resampled), not the workflow's 180-gon."""
    angles = np.linspace(0.0, 2 * np.pi, 361)
    dense = Stroke(CIRCLE_DIAMETER / 2 * np.column_stack([np.cos(angles), np.sin(angles)]))
    return resample(dense, np.pi * CIRCLE_DIAMETER / CIRCLE_POINTS)


def plan_task(task: str, robot: Robot) -> dict[str, float]:
    """Strokes to the first executable drawing motion; the seconds of each stage."""
    at = SCENE.surface.pose.translation * [1.0, 1.0, 0.0]
    surface, obstacle = task_surface(task, at)
    pen = SCENE.pen(PEN)
    candidates = pen_grasps(pen.length, 2 * pen.radius)
    world = planner_world(
        SCENE, robot, PEN, candidates[0].object_T_tcp.inverse(), touching=True
    )  # poses on the surface
    moving = planner_world(SCENE, robot, PEN, candidates[0].object_T_tcp.inverse())  # the pen held clear of it
    free = planner_world(SCENE, robot)  # the hand empty, on the way to the pen
    for each in (
        world,
        moving,
        free,
    ):  # the task's surface for the cell's (where the tip may touch it, allowed by name)
        each.remove("surface")
        each.add("surface", collision_mesh(*obstacle), pin.SE3.Identity())

    started = time.perf_counter()
    top = surface.points[np.argmax(surface.points[:, 2])]
    mapped = map_strokes([circle()], surface, "EI-P", np.array([*at[:2], top[2]])).strokes[0]
    poses = drawing.pen_poses(mapped.points, mapped.normals, drawing.pen_reference(mapped.normals, at))
    mapped_s = time.perf_counter()
    plans, found = drawing.pen_job_grasps(robot, world, candidates, pen.pose, {0: poses}, robot.home, PEN)
    reasoned_s = time.perf_counter()
    figures = {
        "points": len(poses),
        "common_grasps": len(plans),
        "mapping_s": mapped_s - started,
        "reasoning_s": reasoned_s - mapped_s,
    }
    failures = []
    for tried, plan in enumerate(plans, start=1):
        motion, failure = _first_motion(robot, world, moving, free, plan, pen.pose, poses)
        if motion is not None:
            done = time.perf_counter()
            figures.update(
                grasps_tried=tried, motion_s=motion, drawing_s=done - reasoned_s - motion, total_s=done - started
            )
            return figures
        failures.append(failure)
    why = "; ".join(failures) if failures else f"no common grasp: {drawing.no_common_grasp(found, [0])}"
    figures.update(grasps_tried=len(plans), total_s=float("nan"), failed=why)
    return figures


def _first_motion(robot, world, moving, free, plan, pen_pose, poses) -> tuple[float | None, str]:
    """The pick-up and move-to motions, then the drawing motion, with one grasp: the seconds the
    former took (None when any fails) and what failed."""
    started = time.perf_counter()
    for each in (world, moving):  # reasoning left the pen at the last grasp it tried
        each.regrasp(PEN, plan.grasp.object_T_tcp.inverse())
    grasp_tcp = pen_pose * plan.grasp.object_T_tcp
    pre = cartesian_path(robot, grasp_tcp, approach_pose(grasp_tcp), plan.tray_q)
    up = cartesian_path(robot, grasp_tcp, lifted_pose(grasp_tcp), plan.tray_q)
    if not (pre.success and up.success):
        return None, f"approach or lift: {pre.reason}, {up.reason}"
    for name, plan_world, start, goal in (
        ("pick-up", free, robot.home, pre.configurations[-1]),
        ("to the estimation pose", moving, up.configurations[-1], plan.show_q),
    ):
        motion = plan_motion(plan_world, start, goal)
        if not motion.success:
            return None, f"{name}: {motion.reason}"
    moved = time.perf_counter() - started
    try:
        stroke = drawing.stroke_motion(robot, world, poses, plan.grasp.object_T_tcp.inverse(), 0, plan.stroke_q[0])
    except drawing.DrawingInfeasible as exc:
        return None, f"drawing motion: {exc}"
    started = time.perf_counter()
    motion = plan_motion(moving, plan.show_q, stroke.hover_q)
    if not motion.success:
        return None, f"above the stroke: {motion.reason}"
    return moved + time.perf_counter() - started, ""


def closed_loop() -> dict[str, float]:
    """The DRAW task end to end on the simulated cell."""
    started = time.perf_counter()
    tree = load_tree("draw", {"drawing": "text:DRAW"})
    result = run_tree(
        tree, journal_path=None, stream=io.StringIO(), resources=Cell.for_tree(tree, rate=4.0), timeout_s=600
    )
    return {"status": result.status, "wall_s": time.perf_counter() - started, **result.figures}


SLIPS = {  # thesis Fig. 3.21: the box moved once drawing starts (the fault file's surface_offset)
    "b": ("-3 mm in y: the top ends before its edge as seen", {"translation": [0.0, -0.003, 0.0]}),
    "c": ("+3 mm in y: the top goes on past its edge as seen", {"translation": [0.0, 0.003, 0.0]}),
    "d": ("5° about z: one crossing before, one past", {"rpy": [0.0, 0.0, 5.0]}),
}
STRATEGIES = ("search", "search-lift", "lift")  # Algorithm 2; the tree's default; the appendix's (Fig. 3.28(a): c)


def slippage(seeds: int) -> dict[str, float]:
    """Fig. 3.21(b)–(d) and Fig. 3.28(a): a 40 mm circle across the box's +y edge, the box moved
    when stroke 0 reaches point 0, drawn by each recovery strategy with ``seeds`` seeds (the
    sensors' noise) at ``--rate max``: the share of the goal drawn within 2 mm (the tree's
    ``coverage``), the status and the recoveries' kinds. Goal: 0.9 in every run."""
    import tempfile
    from collections import Counter
    from pathlib import Path

    from shokunin.faults import load_faults

    figures: dict[str, float] = {}
    print(f"\n{'Fig. 3.21':<10}{'strategy':<13}{'coverage per seed':<26}{'status':<22}recoveries")
    with tempfile.TemporaryDirectory() as folder:
        for figure, (_, offset) in SLIPS.items():
            fault = {"driver": "scene", "kind": "surface_offset", **offset, "when": {"stroke": 0, "point": 0}}
            path = Path(folder) / f"{figure}.yaml"
            path.write_text("faults:\n  - " + json.dumps(fault) + "\n")
            for strategy in STRATEGIES:
                coverages, statuses, kinds = [], Counter(), Counter()
                for seed in range(seeds):
                    tree = load_tree("draw", {**BOX_EDGE, "strategy": strategy})
                    cell = Cell.for_tree(tree, faults=load_faults(path), rate=None)
                    run = run_tree(
                        tree, journal_path=None, stream=io.StringIO(), resources=cell, timeout_s=600, seed=seed
                    )
                    coverages.append(run.figures.get("coverage", 0.0))
                    statuses[run.status] += 1
                    kinds.update(run.figures.get("recoveries", {}))
                cells = " ".join(f"{c:.3f}" for c in coverages)
                status = ", ".join(f"{s} ×{n}" for s, n in statuses.items())
                print(f"({figure}){'':<7}{strategy:<13}{cells:<26}{status:<22}{dict(kinds)}")
                key = f"{figure}_{strategy.replace('-', '_')}"
                figures[f"slip_coverage_{key}"] = round(float(np.mean(coverages)), 3)
                figures[f"slip_coverage_min_{key}"] = round(float(np.min(coverages)), 3)
    print("(c) by lift is Fig. 3.28(a); " + "; ".join(f"({figure}) {what}" for figure, (what, _) in SLIPS.items()))
    return figures


def surfaces() -> dict[str, float]:
    """The draw tree on the shipped cylinder and on a mesh copy of it (the same cell otherwise),
    at ``--rate max``: planning seconds and coverage each; and the F/T contact model's step on a
    10k-triangle mesh against the primitive's, per query."""
    import tempfile
    from pathlib import Path

    import open3d as o3d

    from shokunin.scene import SCENES
    from shokunin.skills.geometry.contact import MeshSurface, contact_force, signed_distance
    from shokunin.skills.geometry.meshes import cylinder_mesh, open3d_mesh

    figures: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as folder:
        mesh = open3d_mesh(cylinder_mesh(0.05, 0.05))
        mesh.scale(1000.0, center=(0, 0, 0))
        mesh.compute_triangle_normals()
        o3d.io.write_triangle_mesh(str(Path(folder) / "cylinder.stl"), mesh)
        text = (SCENES / "cylinder.yaml").read_text()
        scene = Path(folder) / "mesh-cylinder.yaml"
        scene.write_text(text.replace("cylinder: {radius: 50, length: 50}", "mesh: {file: cylinder.stl, scale: 0.001}"))
        print(f"\n{'surface':<16}{'status':>9}{'planning s':>12}{'coverage':>10}{'wall s':>8}")
        for name, cell in (("cylinder", "cylinder"), ("mesh-cylinder", str(scene))):
            tree = load_tree("draw", {"scene": cell})
            started = time.perf_counter()
            run = run_tree(tree, journal_path=None, stream=io.StringIO(), resources=Cell.for_tree(tree), timeout_s=600)
            wall = time.perf_counter() - started
            f = run.figures
            planning, coverage = f.get("planning_s", float("nan")), f.get("coverage", 0.0)
            print(f"{name:<16}{run.status:>9}{planning:>12.3f}{coverage:>10.3f}{wall:>8.1f}")
            figures[f"{name.replace('-', '_')}_planning_s"] = f.get("planning_s")
            figures[f"{name.replace('-', '_')}_coverage"] = f.get("coverage")
    figures["mesh_planning_ratio"] = round(figures["mesh_cylinder_planning_s"] / figures["cylinder_planning_s"], 2)
    size = {"radius": 0.05, "length": 0.05}
    contact = MeshSurface(cylinder_mesh(0.05, 0.05, resolution=1000))  # 10,000 triangles
    rng = np.random.default_rng(0)
    angles = rng.uniform(0, 2 * np.pi, 2000)
    points = np.column_stack([0.0499 * np.cos(angles), 0.0499 * np.sin(angles), rng.uniform(-0.02, 0.02, 2000)])
    velocity = np.array([0.02, 0.0, 0.0])
    timings = {}
    for name, distance in (
        ("primitive", lambda p: signed_distance("cylinder", size, p)),
        ("mesh", contact.signed_distance),
    ):
        started = time.perf_counter()
        for point in points:
            depth, normal = distance(point)
            contact_force(-depth, normal, velocity, 5000.0, 0.3)
        timings[name] = (time.perf_counter() - started) / len(points)
    print(
        f"contact step: mesh of {len(contact.face_normals)} triangles {timings['mesh'] * 1e6:.1f} µs, "
        f"primitive {timings['primitive'] * 1e6:.1f} µs ({timings['mesh'] / timings['primitive']:.1f}x); goal < 100 µs"
    )
    print(f"mesh / primitive planning: {figures['mesh_planning_ratio']}x (goal <= 1.5x, the same coverage)")
    figures["contact_step_mesh_us"] = round(timings["mesh"] * 1e6, 1)
    figures["contact_step_primitive_us"] = round(timings["primitive"] * 1e6, 1)
    return figures


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tasks", default=",".join(THESIS_TOTAL_S))
    parser.add_argument("--no-loop", action="store_true", help="skip the closed-loop DRAW run")
    parser.add_argument("--slip", action="store_true", help="only the Fig. 3.21 / 3.28(a) runs, each recovery strategy")
    parser.add_argument("--seeds", type=int, default=3, help="with --slip: runs per figure and strategy")
    parser.add_argument(
        "--surfaces", action="store_true", help="also the draw tree on a mesh copy of the cylinder beside the cylinder"
    )
    args = parser.parse_args()
    if args.slip:
        print("RESULT " + json.dumps(slippage(args.seeds)))
        return
    robot = Robot(SCENE.arm, opening=SCENE.gripper_opening)
    result: dict[str, object] = {}
    print(
        f"{'task':<16}{'points':>7}{'grasps':>7}{'tried':>6}{'map s':>8}{'reason s':>9}{'motion s':>9}{'draw s':>8}"
        f"{'total s':>9}{'thesis s':>9}{'ratio':>8}"
    )
    for task in args.tasks.split(","):
        f = plan_task(task, robot)
        ratio = THESIS_TOTAL_S[task] / f["total_s"]
        print(
            f"{task:<16}{f['points']:>7}{f['common_grasps']:>7}{f['grasps_tried']:>6}{f['mapping_s']:>8.3f}{f['reasoning_s']:>9.3f}"
            f"{f.get('motion_s', float('nan')):>9.3f}{f.get('drawing_s', float('nan')):>8.3f}{f['total_s']:>9.3f}"
            f"{THESIS_TOTAL_S[task]:>9.2f}{ratio:>8.1f}" + (f"  {f['failed']}" if "failed" in f else "")
        )
        result[f"plan_{task.replace('-', '_')}_s"] = round(f["total_s"], 3)
        result[f"ratio_{task.replace('-', '_')}"] = round(ratio, 1)
    if not args.no_loop:
        loop = closed_loop()
        print(
            f"\nDRAW closed loop: {loop['status']} in {loop['wall_s']:.0f} s (rate 4): {loop.get('strokes')} strokes, "
            f"coverage {loop.get('coverage')}, RMSE {loop.get('trace_rmse_mm')} mm, "
            f"fitness {loop.get('trace_fitness')}, planning {loop.get('planning_s')} s, "
            f"drawing {loop.get('drawing_s')} s, recoveries {loop.get('recoveries', {})}"
        )
        result["draw_status"] = loop["status"]
        result["draw_coverage"] = loop.get("coverage")
        result["draw_rmse_m"] = loop["trace_rmse_mm"] / 1e3 if loop.get("trace_rmse_mm") is not None else None
    if args.surfaces:
        result.update(surfaces())
    print("RESULT " + json.dumps(result))


if __name__ == "__main__":
    main()
