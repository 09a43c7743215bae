"""Table 5.2, Fig. 5.17 and Tables 5.3–5.4 of the thesis: bending parameterization of random
200 mm 3D B-splines, uniform sampling against Douglas–Peucker pivots, before (e_c) and after (e_o)
the optimal refinement; the sequence planner's time to the first and the first ten feasible
orders of random bending sets, m = 3…8, θ_max π/4, π/2, π; and the whole task and motion
planning of three shapes on a 7-DoF and a 6-DoF arm.

    python bench/bend.py [--curves 20] [--sets 10] [--quick] [--parts parameterization sequence planning]
    python bench/bend.py --tree [--shapes pentagon polygon3d curve3d helix spiral]

r_w 0.75 mm, r_c 5 / 7.5 / 10 mm, ε 0.5 mm (Table 5.2). Uniform sampling takes as many interior
pivots as Douglas–Peucker found on the same curve. Errors: distance from the goal's points (every
0.1 mm) to the bent wire. RESULT carries ``dp_avg_err_mm_rc5`` and ``dp_max_err_mm_rc5`` (after
refinement; also rc7.5, rc10), ``dp_m_rc5`` … and the same with ``uniform_``, and the time per fit;
``refine_s_exact`` and ``refine_s_finite_differences``: the refinement's seconds with its exact
gradient and with SciPy's finite differences (SLSQP's default), and ``refine_speedup``.

Fig. 5.17's sets, as the thesis's public code draws them for §5.5.1: θ_i in [0.2 θ_max, θ_max],
α_i in [−π, π], 100 mm + πR of wire before the first bend, a straight drawn between 2R and R θ_max
between arcs (R the bend radius), 30 mm after the last arc; drawn again until each two
neighbouring bends, made alone in either order, are bendable (its ``inf_bend_check``). Checked
bend by bend in the machine's wire model (2.9 mm wire), and again with the thesis's code's checks
(the body and the centre and die pillars 1 mm slimmer; not the bending roller, not a table). For
m ≤ 6 every order is searched, so a set with none truly has none; for m > 6 none within
``SEQUENCE_TIMEOUT``. RESULT: ``seq_first_s_m<m>`` and ``seq_ten_s_m<m>`` (mean over the sets
with an order), ``seq_none_m<m>``; the same with ``_thesis_checks``.

Tables 5.3–5.4: the pentagon (50 mm sides), the 3D polygon (40 mm cube edges) and the random 3D
curve (spline seed 0, 200 mm), fitted with ε 0.5 mm on the machine's rollers (2.9 mm steel wire
on both arms; the thesis bent 6 mm aluminium with YuMi), a 60 mm handle added, planned by
:func:`~shokunin.skills.bend.motion.plan_bending` on the xArm7 (standing in for YuMi) and the
UR3 (for the UR3e), ``PLANNING_TIMEOUT`` each. RESULT: ``total_s_<shape>_<robot>`` (None: no
solution), ``max_force_n_<shape>_<robot>`` (the best rated common grasp's least bearable load).

``--tree``: the tree's named shapes (the pentagon, the 3D polygon, the 3D curve, the helix and the
spiral) bent through the shipped bend tree on the simulated cell (Fig. 5.22), on both arms, with
compensation; on the xArm7 also without it and with active measurement off. RESULT:
``rmse_mm_<shape>_<robot>`` (the camera's ICP RMSE),
``rmse_true_mm_<shape>_<robot>`` (the true wire's, sim only), ``planning_s_<shape>_<robot>``,
``rmse_uncompensated_mm_<shape>``, ``updates_skipped_<shape>``, ``updates_recovered_active_<shape>``
and ``updates_skipped_passive_<shape>`` (active measurement off); held compliant (the tree's
default) against held fast, the same plan: ``drag_n_<hold>_<shape>`` (the most pull on the hand
read while a roller pressed), ``slipped_mm_<hold>_<shape>`` (the wire slid in the fingers by the
end, sim only), ``rmse_mm_<hold>_<shape>`` and ``rmse_true_mm_<hold>_<shape>``.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from shokunin.actions.bend.job import SHAPES as TREE_SHAPES
from shokunin.skills.bend import goals as bend_goals
from shokunin.skills.bend import parameters as bend_parameters
from shokunin.skills.bend.bender import Bender
from shokunin.skills.bend.motion import BendingCell, plan_bending, with_handle
from shokunin.skills.bend.sequence import SequencePlanner
from shokunin.skills.bend.wire import Bend, BendingSet, Wire
from shokunin.skills.motion.robot import Robot

WIRE_RADIUS = 0.00075
ROLLERS = (0.005, 0.0075, 0.01)
TOLERANCE = 5e-4
# Table 5.2: r_c (mm) -> method -> (m, avg e_c, avg e_o, max e_c, max e_o), mm
THESIS = {
    "5": {"uniform": (12.90, 0.50, 0.18, 1.81, 0.72), "dp": (11.65, 0.46, 0.18, 1.19, 0.78)},
    "7.5": {"uniform": (13.25, 0.50, 0.19, 1.79, 0.88), "dp": (11.40, 0.48, 0.18, 1.23, 0.75)},
    "10": {"uniform": (11.40, 0.70, 0.19, 2.34, 0.86), "dp": (11.30, 0.52, 0.19, 1.41, 0.86)},
}


SEQUENCE_TIMEOUT = 30.0  # s a set may take to its tenth order
THETA_MAX = (np.pi / 4, np.pi / 2, np.pi)  # Fig. 5.17's three groups
PLANNING_TIMEOUT = 120.0  # s for one shape on one arm
SHAPES = {
    "pentagon": bend_goals.pentagon,
    "polygon3d": bend_goals.polygon_3d,
    "curve3d": lambda: bend_goals.random_spline(0),
}
# Tables 5.3 (YuMi) and 5.4 (UR3e): robot -> shape -> (total planning s, max bearable force N); None: no solution
THESIS_PLANNING = {
    "xarm7": {"pentagon": (86.65, 27.09), "polygon3d": (112.93, 19.66), "curve3d": (228.40, 6.13)},
    "ur3": {
        "pentagon": (50.56, 186.22),
        "polygon3d": (508.53, None),
        "curve3d": (None, None),
    },  # 3D curve: none in 2000 s
}


LEAD = 0.1  # m: wire before the first bend, beyond a half turn of the bend radius (the thesis's code)
TAIL = 0.03  # m: wire after the last arc (ours: the thesis's code leaves it to its simulator)
EXHAUSTIVE_M = 6  # m up to this: every order is searched (m! at most), so a set with none truly has none
# what a pruned prefix's reason (Bender.check) names
CAUSES = (
    "reach the die",
    "reach the bending roller",
    "past its range",
    "into the die",
    "into the centre roller",
    "into the bending roller",
    "body",
    "table",
)
UNBENDABLE = ("reach the die", "reach the bending roller")  # the thesis's code's "unbendable": no contact found
# The thesis's code checks a bend against the machine's body and the centre and die pillars made
# 1 mm slimmer, not against the bending roller (it only finds where that touches) or a table.
THESIS_CODE_BENDER = Bender(obstacles=frozenset({"body", "centre roller", "die"}), clearance=5e-4)


def random_bending_set(rng: np.random.Generator, m: int, theta_max: float, radius: float) -> BendingSet:
    """A random bending set as the thesis's public code draws Fig. 5.17's (§5.5.1): θ_i in
    [0.2 θ_max, θ_max], α_i in [−π, π], ``LEAD`` + πR of wire before the first bend and, between
    one arc's end and the next bend, a straight drawn between 2R and R θ_max (R the bend radius);
    drawn again until each two neighbouring bends, made alone in either order, are bendable."""
    low, high = sorted((2 * radius, radius * theta_max))
    while True:
        bends, position = [], LEAD + np.pi * radius
        for _ in range(m):
            angle = float(rng.uniform(0.2 * theta_max, theta_max))
            bends.append(Bend(position, angle, float(rng.uniform(-np.pi, np.pi))))
            position += angle * radius + float(rng.uniform(low, high))
        bending = BendingSet(tuple(bends), bends[-1].position + bends[-1].angle * radius + TAIL, radius)
        if neighbours_bendable(bending, THESIS_CODE_BENDER):
            return bending


def neighbours_bendable(bending: BendingSet, bender: Bender) -> bool:
    """The thesis's code's test of a random set: no two neighbouring bends, made alone in either
    order on the straight wire, leave the machine without a contact for one of them."""
    rolls = bending.rolls()
    for i in range(len(bending.bends) - 1):
        for order in ((i, i + 1), (i + 1, i)):
            wire = Wire.straight(bending.length, 1e-3, bending.start, bending.frame)
            for k in order:
                bend = bending.bends[k]
                found = bender.check(wire, bend.position, bend.angle, rolls[k])
                if not found.feasible:
                    if any(phrase in found.reason for phrase in UNBENDABLE):
                        return False
                    break
                wire = wire.bent(bend.position, bend.angle, rolls[k], bending.radius)
    return True


def first_ten(planner: SequencePlanner, exhaustive: bool) -> tuple[float | None, float]:
    """Seconds to the first order (None: none) and to the tenth (or to the last there is);
    searched to the end when ``exhaustive``, else within ``SEQUENCE_TIMEOUT``."""
    started, found, first = time.perf_counter(), 0, None
    while found < 10:
        left = None if exhaustive else SEQUENCE_TIMEOUT - (time.perf_counter() - started)
        if (left is not None and left <= 0) or planner.next(timeout=left) is None:
            break
        found += 1
        first = first if first is not None else time.perf_counter() - started
    return first, time.perf_counter() - started


def _mean(values: list[float]) -> float:
    return float(np.mean(values)) if values else float("nan")


def sequence_planning(sets: int, result: dict[str, float]) -> None:
    """Fig. 5.17: time to the first and the first ten feasible orders, over the sets that have
    one; how many have none (every order searched for m ≤ EXHAUSTIVE_M) and what pruned them;
    on our machine model and on the thesis's code's checks, the same sets."""
    rng = np.random.default_rng(0)
    drawn = {
        m: [random_bending_set(rng, m, theta_max, Bender().radius) for theta_max in THETA_MAX for _ in range(sets)]
        for m in range(3, 9)
    }
    for label, bender, suffix in (
        ("our machine model", Bender(), ""),
        ("the thesis's code's checks", THESIS_CODE_BENDER, "_thesis_checks"),
    ):
        print(
            f"\nsequence planning on {label}, {sets} random sets per m and θ_max; s to the first / first ten"
            f" orders (fewer if fewer exist) over the sets with one; none: every order searched for"
            f" m ≤ {EXHAUSTIVE_M}, else none in {SEQUENCE_TIMEOUT:.0f} s"
        )
        print(
            f"{'m':>3} "
            + " ".join(f"{name:>22}" for name in ("θmax π/4", "θmax π/2", "θmax π"))
            + f" {'checked':>8} {'none':>5}  what pruned the sets with none"
        )
        for m, bendings in drawn.items():
            firsts, tens, checked, none, causes = {}, {}, [], 0, dict.fromkeys(CAUSES, 0)
            for index, bending in enumerate(bendings):
                planner = SequencePlanner(bending, bender)
                first, ten = first_ten(planner, exhaustive=m <= EXHAUSTIVE_M)
                checked.append(planner.checked)
                if first is None:
                    none += 1
                    for reason in planner.invalid.values():
                        cause = next((c for c in CAUSES if c in reason), None)
                        if cause:
                            causes[cause] += 1
                    continue
                firsts.setdefault(index // sets, []).append(first)
                tens.setdefault(index // sets, []).append(ten)
            cells = [f"{_mean(firsts.get(k, [])):8.3f} / {_mean(tens.get(k, [])):8.3f}" for k in range(len(THETA_MAX))]
            pruned = ", ".join(f"{cause} {count}" for cause, count in causes.items() if count) or "-"
            print(
                f"{m:>3} " + " ".join(f"{cell:>22}" for cell in cells) + f" {np.mean(checked):8.0f} {none:>5}  {pruned}"
            )
            every_first = [t for ts in firsts.values() for t in ts]
            every_ten = [t for ts in tens.values() for t in ts]
            result[f"seq_first_s_m{m}{suffix}"] = round(_mean(every_first), 4) if every_first else None
            result[f"seq_ten_s_m{m}{suffix}"] = round(_mean(every_ten), 4) if every_ten else None
            result[f"seq_none_m{m}{suffix}"] = none


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--curves", type=int, default=20, help="random B-splines (seeds 0…)")
    parser.add_argument("--sets", type=int, default=10, help="random bending sets per m and θ_max")
    parser.add_argument("--quick", action="store_true", help="3 curves, 2 sets")
    parts = ("parameterization", "sequence", "planning")
    parser.add_argument("--parts", nargs="+", choices=parts, default=parts, help="Table 5.2, Fig. 5.17, Tables 5.3-5.4")
    parser.add_argument(
        "--tree", action="store_true", help="instead: the shapes bent through the bend tree (Fig. 5.22)"
    )
    parser.add_argument("--shapes", nargs="+", choices=TREE_SHAPES, default=TREE_SHAPES, help="with --tree")
    args = parser.parse_args()
    if args.tree:
        result = {}
        bend_tree(args.shapes, result)
        print("RESULT " + json.dumps(result))
        return
    count = 3 if args.quick else args.curves
    sets = 2 if args.quick else args.sets
    result: dict[str, float] = {}
    if "parameterization" in args.parts:
        parameterization(count, result)
    if "sequence" in args.parts:
        sequence_planning(sets, result)
    if "planning" in args.parts:
        task_and_motion_planning(result)
    print("RESULT " + json.dumps(result))


def task_and_motion_planning(result: dict[str, float]) -> None:
    """Tables 5.3–5.4: each shape planned on each arm, beside the thesis's figures."""
    bender = Bender()
    bendings = {}
    for shape, make in SHAPES.items():
        _, fine = bend_parameters.parameterize(make(), bender.radius, TOLERANCE)
        bendings[shape] = with_handle(fine.bending)
    print(
        f"\ntask and motion planning, {PLANNING_TIMEOUT:.0f} s each; "
        "attempts and seconds per stage; thesis total s and force N"
    )
    print(
        f"{'robot':>6} {'shape':>10} {'m':>3} {'seq':>11} {'grasps':>15} {'motion':>11} {'total s':>8} {'thesis':>8} {'ratio':>6}"  # noqa: E501 (a table row)
        f" {'force N':>8} {'thesis':>7}  primitives"
    )
    for robot in THESIS_PLANNING:
        cell = BendingCell(Robot(robot), bender)
        for shape, bending in bendings.items():
            plan = plan_bending(cell, bending, timeout=PLANNING_TIMEOUT)
            thesis_s, thesis_force = THESIS_PLANNING[robot][shape]
            total = plan.total_s if plan.success else None
            ratio = f"{thesis_s / total:6.0f}" if total and thesis_s else f"{'-':>6}"
            primitives = " ".join(motion.kind for motion in plan.motions) if plan.success else f"failed: {plan.reason}"
            print(
                f"{robot:>6} {shape:>10} {len(bending.bends):>3} {plan.sequence_attempts:>3} {plan.sequence_s:7.2f}"
                f" {plan.grasps_common:>3}/{plan.grasps_total:<3} {plan.grasp_s:7.2f} {plan.motion_attempts:>3} {plan.motion_s:7.2f}"  # noqa: E501 (a table row)
                f" {plan.total_s:8.2f} {_or_dash(thesis_s):>8} {ratio} {plan.max_force:8.1f} {_or_dash(thesis_force):>7}  {primitives}"  # noqa: E501 (a table row)
            )
            result[f"total_s_{shape}_{robot}"] = round(total, 3) if total is not None else None
            result[f"max_force_n_{shape}_{robot}"] = round(plan.max_force, 2)


TREE_ROBOTS = ("xarm7", "ur3")


def run_bend_tree(shape: str, **params) -> tuple[str, dict, float]:
    """The shipped bend tree on the embedded simulated cell (lockstep): its status, its figures
    and its simulated seconds."""
    import io
    import tempfile

    from shokunin.cell import Cell
    from shokunin.runtime.loader import load_tree
    from shokunin.runtime.runner import run_tree

    spec = load_tree("bend", {"shape": shape, **params})
    with tempfile.TemporaryDirectory() as folder:
        journal = f"{folder}/journal.jsonl"
        outcome = run_tree(
            spec, journal_path=journal, stream=io.StringIO(), resources=Cell.for_tree(spec, rate=None), timeout_s=1800
        )
        with open(journal) as lines:
            events = [json.loads(line) for line in lines]
    found = events[-1]
    found["recovered"] = sum(1 for e in events if e.get("kind") == "springback_reposed")
    found["skipped"] = sum(1 for e in events if e.get("kind") == "springback_update_skipped")
    return outcome.status, found, float(found["t"])


def bend_tree(shapes: list[str], result: dict) -> None:
    """Fig. 5.22 and Tables 5.3–5.4 through the tree: each shape bent on each arm, planning and
    (simulated) execution seconds, each bend's commanded angle and springback measured against
    the true one; the final RMSE with compensation, without it (the xArm7), the updates that
    active measurement recovered against skipping alone (active measurement off), and the drag
    and the RMSE held compliant against held fast."""
    print("the bend tree on the simulated cell; seconds: planning wall time, execution simulated time")
    print(
        f"{'robot':>6} {'shape':>10} {'status':>8} {'plan s':>7} {'run s':>7} {'rmse mm':>8} {'true':>6}"
        "  bends: commanded°:springback° measured/true"
    )
    for shape in shapes:
        for robot in TREE_ROBOTS:
            status, found, seconds = run_bend_tree(shape, robot=robot)
            planning = sum(found.get(k, 0.0) for k in ("parameterize_s", "sequence_s", "grasp_s", "motion_s"))
            rows = " ".join(
                f"{row['commanded_deg']:.1f}:"
                + ("×" if row["springback_deg"] is None else f"{row['springback_deg']:.1f}")
                + f"/{row.get('true_springback_deg', float('nan')):.1f}"
                for row in found.get("bends_made", [])
            )
            print(
                f"{robot:>6} {shape:>10} {status:>8} {planning:7.2f} {seconds:7.1f}"
                f" {found.get('rmse_mm', float('nan')):8.3f} {found.get('rmse_mm_true_sim', float('nan')):6.3f}  {rows}"
            )
            result[f"rmse_mm_{shape}_{robot}"] = found.get("rmse_mm")
            result[f"rmse_true_mm_{shape}_{robot}"] = found.get("rmse_mm_true_sim")
            result[f"planning_s_{shape}_{robot}"] = round(planning, 3)
            result[f"status_{shape}_{robot}"] = status
            if robot == TREE_ROBOTS[0]:
                result[f"updates_skipped_{shape}"] = found["skipped"]
                result[f"updates_recovered_active_{shape}"] = found["recovered"]
                compliant = found
        _, plain, _ = run_bend_tree(shape, compensate=False, max_rmse_mm=1000.0)
        _, passive, _ = run_bend_tree(shape, active=False)
        _, rigid, _ = run_bend_tree(shape, compliant=False, max_rmse_mm=1000.0)
        result[f"rmse_uncompensated_mm_{shape}"] = plain.get("rmse_mm")
        result[f"rmse_uncompensated_true_mm_{shape}"] = plain.get("rmse_mm_true_sim")
        result[f"updates_skipped_passive_{shape}"] = passive["skipped"]
        print(
            f"{'xarm7':>6} {shape:>10}  without compensation: rmse {plain.get('rmse_mm', float('nan')):.3f} mm"
            f" (true {plain.get('rmse_mm_true_sim', float('nan')):.3f});"
            f" updates skipped {result[f'updates_skipped_{shape}']} with active measurement"
            f" ({result[f'updates_recovered_active_{shape}']} recovered by it), {passive['skipped']} without"
        )
        for name, run in (("compliant", compliant), ("rigid", rigid)):
            rows = run.get("bends_made", [])
            result[f"drag_n_{name}_{shape}"] = max((abs(row["drag_n"]) for row in rows), default=None)
            result[f"slipped_mm_{name}_{shape}"] = max((row.get("slipped_mm_sim", 0.0) for row in rows), default=None)
            result[f"rmse_mm_{name}_{shape}"] = run.get("rmse_mm")
            result[f"rmse_true_mm_{name}_{shape}"] = run.get("rmse_mm_true_sim")
            drag, slid = result[f"drag_n_{name}_{shape}"], result[f"slipped_mm_{name}_{shape}"]
            print(
                f"{'xarm7':>6} {shape:>10}  held {name:>9}: drag at most {_or_dash(drag)} N,"
                f" slid {_or_dash(slid)} mm in the fingers,"
                f" rmse {_or_dash(run.get('rmse_mm'))} mm (true {_or_dash(run.get('rmse_mm_true_sim'))})"
            )


def _or_dash(value: float | None) -> str:
    return f"{value:.2f}" if value is not None else "-"


def parameterization(count: int, result: dict[str, float]) -> None:
    """Table 5.2 on ``count`` random splines."""
    goals = [bend_goals.random_spline(seed) for seed in range(count)]
    print(
        f"{count} random 200 mm B-splines, r_w {WIRE_RADIUS * 1e3} mm, ε {TOLERANCE * 1e3} mm; "
        "errors mm, ± one standard deviation"
    )
    print(
        f"{'r_c':>5} {'method':>8} {'n':>12} {'m':>12} {'avg e_c':>12} {'avg e_o':>12} {'max e_c':>12} {'max e_o':>12} {'s/fit':>6}   thesis m, avg e_c, e_o, max e_c, e_o"  # noqa: E501 (a table row)
    )
    for roller in ROLLERS:
        radius = roller + WIRE_RADIUS
        rows: dict[str, list] = {"dp": [], "uniform": []}
        seconds = {"dp": 0.0, "uniform": 0.0}
        for goal in goals:
            started = time.perf_counter()
            rough = bend_parameters.coarse(goal, radius, TOLERANCE)
            fine = bend_parameters.refine(goal, rough)
            seconds["dp"] += time.perf_counter() - started
            rows["dp"].append(
                (
                    rough.pivots,
                    len(fine.bending.bends),
                    rough.mean_error,
                    fine.mean_error,
                    rough.max_error,
                    fine.max_error,
                )
            )
            started = time.perf_counter()
            rough_u = bend_parameters.coarse(goal, radius, TOLERANCE, uniform=rough.pivots)
            fine_u = bend_parameters.refine(goal, rough_u)
            seconds["uniform"] += time.perf_counter() - started
            rows["uniform"].append(
                (
                    rough_u.pivots,
                    len(fine_u.bending.bends),
                    rough_u.mean_error,
                    fine_u.mean_error,
                    rough_u.max_error,
                    fine_u.max_error,
                )
            )
        rc = f"{roller * 1e3:g}"
        for method in ("uniform", "dp"):
            table = np.array(rows[method], dtype=float)
            table[:, 2:] *= 1e3
            means, spreads = table.mean(axis=0), table.std(axis=0)
            cells = " ".join(f"{mu:6.2f}±{sd:<5.2f}" for mu, sd in zip(means, spreads))
            thesis = ", ".join(f"{v:.2f}" for v in THESIS[rc][method])
            print(f"{rc:>5} {method:>8} {cells} {seconds[method] / count:6.2f}   {thesis}")
            result[f"{method}_m_rc{rc}"] = round(float(means[1]), 2)
            result[f"{method}_avg_err_mm_rc{rc}"] = round(float(means[3]), 3)
            result[f"{method}_max_err_mm_rc{rc}"] = round(float(means[5]), 3)
            result[f"{method}_coarse_avg_err_mm_rc{rc}"] = round(float(means[2]), 3)
            result[f"{method}_coarse_max_err_mm_rc{rc}"] = round(float(means[4]), 3)
            result[f"{method}_fit_s_rc{rc}"] = round(seconds[method] / count, 2)
    refinement_gradients(goals, result)


def refinement_gradients(goals: list, result: dict[str, float]) -> None:
    """The refinement (r_c 5 mm, Douglas–Peucker) with its exact gradient beside SciPy's finite
    differences, what SLSQP takes when given none: seconds a refinement and the errors after."""
    radius = ROLLERS[0] + WIRE_RADIUS
    rows = {True: [], False: []}
    for goal in goals:
        rough = bend_parameters.coarse(goal, radius, TOLERANCE)
        for exact in rows:
            started = time.perf_counter()
            fine = bend_parameters.refine(goal, rough, exact_gradient=exact)
            rows[exact].append((time.perf_counter() - started, fine.mean_error * 1e3, fine.max_error * 1e3))
    print(f"the refinement, r_c {ROLLERS[0] * 1e3:g} mm, dp: {'gradient':>18} {'s':>6} {'avg e_o':>8} {'max e_o':>8}")
    for exact, name in ((True, "exact"), (False, "finite differences")):
        seconds, average, largest = np.mean(rows[exact], axis=0)
        print(f"{'':>31}{name:>18} {seconds:6.3f} {average:8.3f} {largest:8.3f}")
        result[f"refine_s_{name.replace(' ', '_')}"] = round(float(seconds), 3)
    result["refine_speedup"] = round(result["refine_s_finite_differences"] / result["refine_s_exact"], 1)
    print(f"{'':>31}finite differences / exact: {result['refine_speedup']}×")


if __name__ == "__main__":
    main()
