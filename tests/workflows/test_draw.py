"""The draw workflow: its skills on hand-built cases, and the whole tree on the simulated cell —
the default run, and injected faults that its loops must recover from (or fail cleanly on)."""

import io
import itertools
import json
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from py_trees.common import Status
from support import Harness, tree_text

from shokunin.actions.draw.common import planner_world
from shokunin.bus import BusClient, free_endpoint, open_session
from shokunin.cell import Cell
from shokunin.faults import load_faults
from shokunin.runtime.errors import LoadError
from shokunin.runtime.loader import load_tree
from shokunin.runtime.runner import run_tree
from shokunin.scene import load_scene
from shokunin.skills.draw import drawing
from shokunin.skills.motion.grasps import pen_grasps
from shokunin.skills.motion.kinematics import IKOptions, solve_ik
from shokunin.skills.motion.robot import Robot

RATE = None  # --rate max: the embedded simulation in lockstep with the tree, as fast as it computes
DRIVERS_RATE = 4.0  # drivers served apart keep wall time: 4 × real time
BOX_EDGE = {
    "scene": "box",
    "origin": [0.0, 0.035, 0.05],
    "size": 0.04,
}  # thesis Fig. 3.21: a 40 mm circle across the box's +y edge
TCP_IN_FLANGE = np.array([0.0, 0.0, 0.142])


def flat_stroke(count: int = 50) -> list[pin.SE3]:
    points = np.column_stack([np.linspace(0, 0.049, count), np.zeros(count), np.zeros(count)])
    return drawing.pen_poses(points, np.tile([0.0, 0.0, 1.0], (count, 1)), np.array([0.0, 1.0, 0.0]))


def test_pen_poses_stand_on_the_points_along_the_normals_without_spinning():
    poses = flat_stroke()
    assert all(np.allclose(p.rotation[:, 2], [0, 0, 1]) for p in poses)
    assert all(np.allclose(p.rotation[:, 0], [0, 1, 0]) for p in poses)  # the reference, not a spin
    assert np.allclose(poses[7].translation, [7 * 0.001, 0, 0])


def test_over_an_edge_the_pen_pivots_on_its_tip_in_small_steps():
    points = np.array([[0.0, 0.049, 0.1], [0.0, 0.05, 0.099]])  # the last point on a box's top, the first on its side
    poses = drawing.pen_poses(points, np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0]]), np.array([1.0, 0.0, 0.0]))
    assert len(poses) == 2 + 17  # 90° in 5° steps
    assert np.allclose(poses[0].rotation[:, 2], [0, 0, 1]) and np.allclose(poses[-1].rotation[:, 2], [0, 1, 0])
    turns = [np.degrees(np.linalg.norm(pin.log3(a.rotation.T @ b.rotation))) for a, b in itertools.pairwise(poses)]
    assert max(turns) <= 5.0 + 1e-9 and np.allclose([p.rotation[:, 0] for p in poses], [1, 0, 0])  # about the edge only
    tips = np.array([p.translation for p in poses])
    assert np.all(np.diff(tips[:, 1]) > 0) and np.all(np.diff(tips[:, 2]) < 0)  # from one point to the next
    assert (
        len(drawing.pen_poses(points, np.array([[0.0, 0.0, 1.0]] * 2), np.array([1.0, 0.0, 0.0]))) == 2
    )  # nothing turns


def test_the_wrench_tells_the_three_slippages_apart():
    in_hand = pin.SE3(
        pin.utils.rotate("y", np.pi / 2), np.array([-0.07, 0.0, 0.0])
    )  # a side grasp: the pen along tcp x
    axis = in_hand.rotation[:, 2]  # tip to end, tcp frame
    pressing = 3.0 * axis  # the surface pushes the tip up the pen
    lever = np.cross(TCP_IN_FLANGE, pressing)  # its moment about the flange, none about the fingers
    assert drawing.slippage(pressing, lever, in_hand, 3.0, TCP_IN_FLANGE) is None
    assert (
        drawing.slippage(0.2 * axis, np.cross(TCP_IN_FLANGE, 0.2 * axis), in_hand, 3.0, TCP_IN_FLANGE) == "lost_surface"
    )
    turning = lever + np.array([0.0, 0.6, 0.0])
    assert drawing.slippage(pressing, turning, in_hand, 3.0, TCP_IN_FLANGE) == "in_hand_slip"
    across = pressing + np.array([0.0, 4.0, 0.0])
    assert drawing.slippage(across, np.cross(TCP_IN_FLANGE, across), in_hand, 3.0, TCP_IN_FLANGE) == "blocked"


def test_a_moment_at_the_pens_tip_says_it_turned_in_the_fingers_and_friction_across_it_does_not():
    in_hand = pin.SE3(pin.utils.rotate("y", np.pi / 2), np.array([-0.07, 0.0, 0.0]))  # the pen along tcp x
    axis = in_hand.rotation[:, 2]
    tip = TCP_IN_FLANGE + in_hand.translation  # in the flange frame
    dragged = 7.5 * axis + np.array([0.0, 0.0, 2.2])  # pressed, and friction across the pen (its lever: the fingers')
    moved = tip + np.array([0.0, 0.0, 0.01])  # the true tip 10 mm off its estimate, across the pen
    rng = np.random.default_rng(0)

    def readings(at: np.ndarray, noise_n: float) -> np.ndarray:
        """50 readings of the tip at ``at`` pushed by ``dragged``, each channel with its noise
        (the torque's 0.02 of the force's, the sensor's ratio)."""
        forces = dragged + rng.normal(0.0, noise_n, (50, 3))
        torques = np.cross(at, dragged) + rng.normal(0.0, 0.02 * noise_n, (50, 3))
        return np.hstack([forces, torques])

    assert not drawing.turned_in_hand(readings(tip, 0.35), in_hand, TCP_IN_FLANGE)
    assert drawing.turned_in_hand(readings(moved, 0.35), in_hand, TCP_IN_FLANGE)
    assert not drawing.turned_in_hand(readings(moved, 2.0), in_hand, TCP_IN_FLANGE)  # not told from this much noise
    assert (
        drawing.slippage(dragged, np.cross(moved, dragged), in_hand, 7.5, TCP_IN_FLANGE) is None
    )  # a weak grip's turn


def test_slipped_holds_for_a_slippage_of_the_kind_asked_and_an_unknown_kind_is_refused(tmp_path):
    for kind, slip, status in (
        ("", {"kind": "blocked"}, Status.SUCCESS),
        ("in_hand_slip", {"kind": "in_hand_slip"}, Status.SUCCESS),
        ("in_hand_slip", {"kind": "lost_surface"}, Status.FAILURE),  # it did not move the pen in the fingers
        ("in_hand_slip", None, Status.FAILURE),
    ):
        h = Harness(tree_text(f"Slipped: {{slip: '{{slip}}', kind: '{kind}'}}"), tmp_path)
        h.blackboard["slip"] = slip
        assert h.tick() == status, (kind, slip)
    with pytest.raises(LoadError, match="kind 'slid' is not one of lost_surface, in_hand_slip, blocked"):
        Harness(tree_text("Slipped: {slip: '{slip}', kind: slid}"), tmp_path)


def test_the_pens_tilt_about_the_axis_a_surface_bends_around_and_stand_across_the_reach_on_a_flat_top():
    turn = np.radians(np.linspace(-25, 25, 40))
    lying = np.column_stack([np.zeros(40), np.sin(turn), np.cos(turn)])  # the top of a cylinder lying along x
    at = np.array([0.36, 0.0, 0.05])
    assert np.allclose(drawing.pen_reference(lying, at), [1.0, 0.0, 0.0], atol=1e-9)  # away from the base
    assert np.allclose(
        drawing.pen_reference(np.tile([0.0, 0.0, 1.0], (40, 1)), at), [0.0, 1.0, 0.0]
    )  # across the reach
    edge = np.array([[0.0, 0.0, 1.0]] * 20 + [[0.0, 1.0, 0.0]] * 20)  # over a box edge along x
    assert np.allclose(np.abs(drawing.pen_reference(edge, at)), [1.0, 0.0, 0.0], atol=1e-9)


def test_a_held_pen_may_touch_the_drawing_surface_only_where_poses_are_drawn_on_it():
    scene = load_scene("cylinder")
    robot = Robot(scene.arm, opening=scene.gripper_opening)
    top = scene.surface.pose.translation + [
        0.02,
        0.01,
        0.025,
    ]  # on the standing cylinder's top face, off its axis (coal's GJK missed a coaxial overlap)
    upright = drawing.pen_poses(
        np.array([top - [0.0, 0.0, 0.001]]), np.array([[0.0, 0.0, 1.0]]), np.array([1.0, 0.0, 0.0])
    )[0]
    for grasp in pen_grasps(scene.pen("black").length, 2 * scene.pen("black").radius):  # the first that reaches it
        in_hand = grasp.object_T_tcp.inverse()
        drawing_world = planner_world(scene, robot, "black", in_hand, touching=True)
        ik = solve_ik(
            robot, upright * in_hand.inverse(), robot.home, world=drawing_world, options=IKOptions(restarts=4)
        )
        if ik.success:
            break
    assert ik.success and drawing_world.collision(ik.q) is None  # drawing, the tip 1 mm into the surface may touch it
    moving_world = planner_world(scene, robot, "black", in_hand)
    q = ik.q
    contact = moving_world.collision(q)
    assert contact is not None and "surface" in str(contact), contact  # a free motion keeps the pen clear


def test_algorithm_2_skips_forward_to_where_the_surface_turns_and_back_to_a_pose_that_takes_the_push():
    flat = flat_stroke(30)
    bent = drawing.pen_poses(
        np.zeros((20, 3)), np.tile([1.0, 0.0, 0.0], (20, 1)), np.array([0.0, 1.0, 0.0])
    )  # over an edge
    poses = flat + bent  # the pen's x axis stays along y: only its main axis (z) turns at the edge
    assert drawing.resume_point("lost_surface", 10, poses) == 30  # the first point past the edge
    assert drawing.resume_point("lost_surface", 35, poses) is None  # nothing turns after it
    push = bent[0].rotation[:, 2]  # the surface past the edge pushes up the pen's main axis there
    assert drawing.resume_point("in_hand_slip", 33, poses, push) == 32  # backward first
    assert drawing.resume_point("blocked", 20, poses, push) == 30  # none behind within m = 10: forward
    assert drawing.resume_point("in_hand_slip", 33, poses, push, first=33) == 34  # nothing this motion drew behind it
    sliding = pin.utils.rotate("y", np.radians(15)) @ push  # the push tilted by the friction of a sliding tip
    assert drawing.resume_point("in_hand_slip", 33, poses, sliding) == 32
    assert drawing.resume_point("in_hand_slip", 33, poses, -push) is None  # no pose takes a pull
    assert drawing.skip_point(10, 50) == 15 and drawing.skip_point(47, 50) is None


def test_algorithm_2_turns_the_pen_ahead_of_or_behind_the_plan_until_it_meets_the_plan_again():
    points = np.column_stack([np.zeros(20), np.linspace(0.0, 0.038, 20), np.full(20, 0.1)])
    normals = np.array([[0.0, 0.0, 1.0]] * 10 + [[0.0, 1.0, 0.0]] * 10)
    poses = drawing.pen_poses(points, normals, np.array([1.0, 0.0, 0.0]))  # a pivot of 17 poses after point 9
    tilt = [np.degrees(np.arccos(np.clip(p.rotation[2, 2], -1, 1))) for p in poses]
    behind = drawing.resumed_poses(poses, 14, 9)  # blocked at 25° into the turn: turn again from where it began
    assert [p.translation.tolist() for p in behind] == [p.translation.tolist() for p in poses]  # the points stay
    behind_tilt = [np.degrees(np.arccos(np.clip(p.rotation[2, 2], -1, 1))) for p in behind]
    assert np.allclose(behind_tilt[:14], tilt[:14]) and np.allclose(behind_tilt[14:32], tilt[9:27])  # five behind
    assert np.allclose(behind_tilt[32:], tilt[32:])  # on the side, turned, the plan's own orientations again
    ahead = drawing.resumed_poses(poses, 8, 12)  # the surface lost before the edge: the pen turns sooner
    ahead_tilt = [np.degrees(np.arccos(np.clip(p.rotation[2, 2], -1, 1))) for p in ahead]
    assert np.allclose(ahead_tilt[:8], tilt[:8]) and np.allclose(ahead_tilt[8:27], tilt[12:31])  # four ahead
    assert np.allclose(ahead_tilt[27:], tilt[27:])


def test_the_trace_score_counts_the_goal_drawn_within_the_tolerance():
    goal = [np.column_stack([np.linspace(0, 0.1, 51), np.zeros(51), np.zeros(51)])]
    half = np.column_stack([np.linspace(0, 0.05, 200), np.full(200, 0.0005), np.zeros(200)])  # 0.5 mm off, half of it
    score = drawing.score_trace(half, goal)
    assert score.goal_length == pytest.approx(0.1)
    assert score.coverage == pytest.approx(0.5, abs=0.03)
    assert score.fitness == 1.0 and score.rmse == pytest.approx(0.0005, abs=1e-4)
    assert drawing.score_trace(half + [0.0, 0.01, 0.0], goal).coverage == 0.0  # 10 mm off: nothing drawn
    assert drawing.score_trace(np.zeros((0, 3)), goal).coverage == 0.0


# -- the whole tree on the simulated cell --------------------------------------------------------


def run_draw(tmp_path, overrides=None, faults: str = "", connect=(), seed: int = 0):
    log = tmp_path / "journal.jsonl"
    plan = None
    if faults:
        (tmp_path / "faults.yaml").write_text("faults:\n" + faults)
        plan = load_faults(tmp_path / "faults.yaml")
    tree = load_tree("draw", overrides or {})
    cell = Cell.for_tree(tree, faults=plan, rate=RATE, connect=connect)
    result = run_tree(tree, journal_path=str(log), stream=io.StringIO(), resources=cell, timeout_s=240, seed=seed)
    events = [json.loads(line) for line in Path(log).read_text().splitlines()]
    return result, events


def recoveries(events):
    return [e for e in events if e["event"] == "recovery"]


def re_estimates(events):
    """The in-hand errors (mm) of the pen estimated again after a slippage, in order."""
    return [
        e["value"]
        for e in events
        if e["event"] == "figure" and e["node"].endswith("/estimate the pen again/EstimateInHand")
    ]


def assert_estimated_again_after_each_in_hand_slip(events):
    """After an in-hand slip the pen is estimated in the hand again before the tree goes on; not
    after a lost surface or a block, which do not move it in the fingers."""
    seen = [
        e["slip"]["kind"] if e["event"] == "stroke_force" else "estimate"
        for e in events
        if (e["event"] == "stroke_force" and e["slip"])
        or (e["event"] == "figure" and e["node"].endswith("/estimate the pen again/EstimateInHand"))
    ]
    slips = [kind for kind in seen if kind != "estimate"]
    assert seen == [k for kind in slips for k in ([kind, "estimate"] if kind == "in_hand_slip" else [kind])], seen


@pytest.fixture(scope="module")
def default_run(tmp_path_factory):
    return run_draw(tmp_path_factory.mktemp("draw"))


@pytest.mark.slow
def test_the_default_run_draws_the_circle_on_the_cylinder(default_run):
    result, events = default_run
    assert result.status == "SUCCESS", result.message
    figures = events[-1]
    assert figures["event"] == "result" and figures["strokes"] == 1
    assert figures["goal_length_mm"] == pytest.approx(np.pi * 60, rel=0.01)  # a 60 mm circle
    assert figures["coverage"] >= 0.95 and figures["trace_fitness"] >= 0.95
    assert figures["trace_rmse_mm"] < 1.0  # the tip presses 0.6 mm into the spring of its contact
    assert figures["in_hand_error_mm"][0] < 2.0 and figures["common_grasps"][0] > 0
    assert recoveries(events) == []  # nothing went wrong, nothing was recovered
    picked = [e["t"] for e in events if e.get("node", "").endswith("PickPen") and e["status"] == "SUCCESS"]
    returned = [e["t"] for e in events if e.get("node", "").endswith("Sequence/ReturnPen") and e["status"] == "SUCCESS"]
    assert len(picked) == 1 and len(returned) == 1 and returned[0] > picked[0]
    (stroke,) = [e for e in events if e["event"] == "stroke_force"]
    along = np.asarray(stroke["along_n"])
    assert stroke["slip"] is None and len(along) == len(stroke["sensor_t"]) > 100
    assert abs(np.median(along) - stroke["commanded_n"]) < 0.3  # pressed as commanded along the pen
    assert np.median(stroke["across_n"]) < 0.5 * stroke["commanded_n"]
    (picture,) = [e for e in events if e["event"] == "geometry"]
    (goal,) = picture["lines"]["goal"]
    drawn = np.linalg.norm(np.diff(goal, axis=0), axis=1).sum()
    assert drawn * 1e3 == pytest.approx(figures["goal_length_mm"], rel=0.01)
    trace = np.asarray(picture["points"]["true trace (sim)"])
    assert len(trace) == figures["trace_points"] and picture["figures"]["coverage"] == figures["coverage"]
    assert len(picture["meshes"]["surface"]["triangles"]) > 10


@pytest.mark.slow
def test_a_lost_surface_mid_stroke_traps_algorithm_2_on_a_flat_top_but_not_the_lift_strategy(tmp_path):
    """Thesis Fig. 3.28: on a surface that does not bend after the gap, Algorithm 2's forward
    search finds nowhere to resume and gives up the rest of the stroke; the appendix's
    alternative lifts, moves on and draws the rest; search-lift tries Algorithm 2 first and
    lifts where it is trapped."""
    gap = "  - {driver: ft, kind: lost_surface, when: {stroke: 0, point: 40}, radius: 0.004}\n"
    for strategy in ("search", "lift", "search-lift"):
        (tmp_path / strategy).mkdir()
    searched, search_events = run_draw(tmp_path / "search", {"strategy": "search"}, faults=gap)
    lifted, lift_events = run_draw(tmp_path / "lift", {"strategy": "lift"}, faults=gap)
    both, both_events = run_draw(tmp_path / "search-lift", {"strategy": "search-lift"}, faults=gap)
    assert lifted.status == "SUCCESS", lifted.message
    assert both.status == "SUCCESS", both.message
    first = recoveries(both_events)[0]
    assert (first["kind"], first["slip"], first["strategy"]) == ("skip_forward", "lost_surface", "lift"), (
        first
    )  # search found nowhere
    assert both_events[-1]["coverage"] > 0.85, both_events[-1]
    failed = [
        e["message"]
        for e in search_events
        if e["event"] == "status" and e.get("node") == "draw/ScoreDrawing" and "message" in e
    ]
    assert searched.status == "FAILURE" and "of the goal (need 50%)" in failed[0], failed  # too little drawn: exit 1
    assert [(e["kind"], e["slip"]) for e in recoveries(search_events)] == [("skip_rest", "lost_surface")]
    for events in (search_events, lift_events, both_events):
        assert re_estimates(events) == []  # a lost surface does not move the pen in the hand
    assert recoveries(lift_events) and all(e["kind"] == "skip_forward" for e in recoveries(lift_events))
    assert 38 <= recoveries(lift_events)[0]["failed_point"] <= 44  # where the gap is
    slipped, *rest = [e for e in lift_events if e["event"] == "stroke_force"]
    assert slipped["slip"]["kind"] == "lost_surface"
    assert slipped["slip"]["point"] == recoveries(lift_events)[0]["failed_point"]
    assert slipped["slip"]["sensor_t"] == slipped["sensor_t"][-1]
    along = np.asarray(slipped["along_n"])
    assert abs(np.median(along[len(along) // 2 :]) - 3.0) < 0.5 and np.mean(along[-3:]) < 1.5  # pressed, then lost
    assert rest and rest[-1]["slip"] is None  # the rest drawn from past the gap
    search_coverage, lift_coverage = search_events[-1]["coverage"], lift_events[-1]["coverage"]
    assert search_coverage < 0.6 and 0.85 < lift_coverage < 1.0, (search_coverage, lift_coverage)


@pytest.mark.slow
def test_an_in_hand_pen_offset_beyond_the_threshold_makes_the_tree_grasp_again(tmp_path):
    result, events = run_draw(
        tmp_path,
        {"max_in_hand_error_mm": 5.0},
        faults="  - {driver: scene, kind: pen_offset, pen: black, translation: [0, 0, 0.008]}\n",
    )
    assert result.status == "SUCCESS", result.message
    assert [e["kind"] for e in recoveries(events)] == ["regrasp"], recoveries(events)
    cause = recoveries(events)[0]["cause"]  # what failed in the branch it recovers from
    assert cause["node"].endswith("/in hand") and "'in_hand_error_mm <= 5.0' does not hold" in cause["message"], cause
    first, second = events[-1]["in_hand_error_mm"]
    assert 7.0 < first and second < 2.0  # seen off by 8 mm, grasped again, seen where the grasp says
    assert events[-1]["coverage"] >= 0.95


@pytest.mark.slow
def test_a_pen_turned_in_the_fingers_is_estimated_again_and_grasped_again_when_off_its_grasp(tmp_path):
    """An in-hand slip (the F/T fault: the pen turns about the hand-opening axis at stroke 0 point
    40) is estimated in the hand again before the re-plan: turned 8°, the tip is 9.6 mm off its
    grasp and the stroke goes on with the turned pose (skip_backward); turned 16°, 19.7 mm, past
    max_in_hand_error_mm (15): the pen is put back as it lies in the hand (level in the tray) and
    grasped again, 0.4 mm off, and the stroke drawn on from where it slipped."""
    for angle in (8, 16):
        (tmp_path / str(angle)).mkdir()
    slip = "  - {{driver: ft, kind: in_hand_slip, when: {{stroke: 0, point: 40}}, angle_deg: {}}}\n"
    small, small_events = run_draw(tmp_path / "8", faults=slip.format(8))
    large, large_events = run_draw(tmp_path / "16", faults=slip.format(16))
    assert small.status == "SUCCESS" and large.status == "SUCCESS", (small.message, large.message)
    for events in (small_events, large_events):
        assert_estimated_again_after_each_in_hand_slip(events)
        assert events[-1]["coverage"] >= 0.95, events[-1]
    (turned,) = re_estimates(small_events)
    assert 5.0 < turned < 15.0  # seen turned, within the threshold: drawn on with the turned pose
    assert [(r["kind"], r.get("slip")) for r in recoveries(small_events)] == [("skip_backward", "in_hand_slip")]
    assert re_estimates(large_events)[0] > 15.0  # off its grasp: leave the re-plan loop, regrasp
    assert large_events[-1]["in_hand_error_mm"][-1] < 2.0  # put back level: the next grasp holds it as planned
    (regrasp,) = recoveries(large_events)
    assert regrasp["kind"] == "regrasp" and regrasp["cause"]["node"].endswith("/estimate the pen again/in hand")
    slipped, after = [e for e in large_events if e["event"] == "stroke_force"]
    assert slipped["first_point"] == 0 and slipped["slip"]["point"] >= 40
    assert after["first_point"] == slipped["slip"]["point"]  # on from the slip, not drawn again from the start


@pytest.mark.slow
def test_a_stroke_the_first_grasp_cannot_plan_is_drawn_with_the_next_after_one_plan_attempt(tmp_path, monkeypatch):
    """A plan failure is not a slippage: the tree drops the grasp at once (a ``regrasp``), it does
    not re-plan the same stroke with the same grasp."""
    plan = drawing.stroke_motion
    calls = []

    def unreachable_with_the_first_grasp(robot, world, poses, in_hand, first, seed, *args, **kwargs):
        calls.append(np.array(seed))
        if len(calls) == 1:
            raise drawing.DrawingInfeasible("point 0 is out of reach")
        return plan(robot, world, poses, in_hand, first, seed, *args, **kwargs)

    monkeypatch.setattr(drawing, "stroke_motion", unreachable_with_the_first_grasp)
    result, events = run_draw(tmp_path)
    assert result.status == "SUCCESS", result.message
    plans = [
        e["status"]
        for e in events
        if e["event"] == "status" and e["node"].endswith("/PlanStroke") and e["status"] in ("SUCCESS", "FAILURE")
    ]
    assert plans[:2] == ["FAILURE", "SUCCESS"], plans  # one attempt with the first grasp, then the next grasp's
    assert [e["kind"] for e in recoveries(events)] == ["regrasp"], recoveries(events)
    cause = recoveries(events)[0]["cause"]
    assert cause["node"].endswith("/PlanStroke") and "point 0 is out of reach" in cause["message"], cause
    assert len(calls) == 2 and not np.allclose(calls[0], calls[1])  # planned from the second grasp's IK branch
    assert events[-1]["coverage"] >= 0.95


@pytest.mark.slow
def test_two_runs_with_the_same_seed_give_the_same_journal(default_run, tmp_path):
    """Every random generator of a run (IK restarts, OMPL, the camera's and the F/T sensor's noise)
    is drawn from the run's seed: the same seed, the same statuses and detections; another seed,
    other detections."""
    seen = {}
    for seed in (0, 1):
        (tmp_path / str(seed)).mkdir()
        seen[seed] = run_draw(tmp_path / str(seed), seed=seed)
    seen["default"] = default_run
    statuses, detections = {}, {}
    for name, (result, events) in seen.items():
        assert events[0]["event"] == "start" and events[0]["seed"] == (1 if name == 1 else 0)
        statuses[name] = [(e["node"], e["status"]) for e in events if e["event"] == "status"] + [result.status]
        detections[name] = {
            k: v for k, v in events[-1].items() if k.endswith(("_found_mm", "in_hand_error_mm", "common_grasps"))
        }
    assert statuses[0] == statuses["default"]
    assert detections[0] == detections["default"] and len(detections[0]) >= 4, detections
    assert detections[1]["surface_found_mm"] != detections[0]["surface_found_mm"]  # the camera's noise follows the seed


@pytest.mark.slow
def test_a_dropped_camera_frame_is_captured_again_and_detection_goes_on(tmp_path):
    (tmp_path / "detect.yaml").write_text(
        "tree: detect\nroot:\n  Sequence:\n    children:\n"
        "      - SetBlackboard: {output_key: figures, value: {}}\n      - DetectObjects\n"
    )
    (tmp_path / "faults.yaml").write_text("faults:\n  - {driver: camera, kind: drop, when: {count: 1}}\n")
    tree = load_tree(tmp_path / "detect.yaml")
    cell = Cell.for_tree(tree, faults=load_faults(tmp_path / "faults.yaml"), rate=RATE)
    result = run_tree(tree, journal_path=str(tmp_path / "j.jsonl"), stream=io.StringIO(), resources=cell, timeout_s=120)
    events = [json.loads(line) for line in (tmp_path / "j.jsonl").read_text().splitlines()]
    assert result.status == "SUCCESS", result.message
    assert [(e["driver"], e["kind"]) for e in events if e["event"] == "fault"] == [("camera", "drop")]


@pytest.mark.slow
def test_killing_the_drivers_mid_stroke_ends_the_run_at_once_naming_what_was_running(tmp_path):
    endpoint = free_endpoint()
    drivers = subprocess.Popen(
        [sys.executable, "-m", "shokunin.cli", "drivers", "--listen", endpoint, "--rate", str(DRIVERS_RATE)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    watcher = None
    try:
        assert "serving" in drivers.stdout.readline()
        watcher = BusClient(open_session(connect=[endpoint]))

        def kill_while_drawing():
            end = time.monotonic() + 200.0
            while time.monotonic() < end and not ((s := watcher.state("arm")) and s.message.get("path_point", -1) >= 5):
                time.sleep(0.01)
            drivers.send_signal(signal.SIGKILL)

        threading.Thread(target=kill_while_drawing, daemon=True).start()
        result, events = run_draw(tmp_path, connect=(endpoint,))
        assert result.exit_code == 3, result.message
        assert result.message.startswith("driver lost: arm") and "while " in result.message, result.message
        assert "/DrawStroke" in result.message and "arm" in events[-1]["lost"], result.message  # what it was doing
        failed = [e for e in events if e.get("status") == "FAILURE" and not e["node"].endswith("/not stuck/Stuck")]
        assert failed == []  # no Fallback tried around the loss (the pick's "not stuck" guard fails as it should)
    finally:
        if watcher is not None:  # closed even when an assertion failed: its zenoh threads would outlive the tests
            watcher.close()
            watcher.session.close()
        drivers.kill()
        drivers.wait()


@pytest.mark.slow
def test_draw_in_four_colours_picks_each_pen_in_turn_and_returns_it(tmp_path):
    result, events = run_draw(tmp_path, {"drawing": "text:DRAW"})
    assert result.status == "SUCCESS", result.message
    picked = [e for e in events if e.get("node", "").endswith("PickPen") and e["status"] == "SUCCESS"]
    returned = [
        e for e in events if e.get("node", "").endswith("draw_with_pen/Sequence/ReturnPen") and e["status"] == "SUCCESS"
    ]
    assert len(returned) == 4 and len(picked) >= 4  # a regrasp picks a pen again
    assert events[-1]["strokes"] > 4 and events[-1]["coverage"] >= 0.9, events[-1]
    assert events[-1]["trace_fitness"] >= 0.98, events[-1]  # the tip touches the cylinder only where it draws
    starts, ends = [e["t"] for e in picked], [e["t"] for e in returned]
    for put_back, next_back in itertools.pairwise(ends):  # one pen at a time: the next is picked after the last is back
        assert any(put_back < start < next_back for start in starts)


@pytest.mark.slow
def test_force_noise_and_a_refused_move_end_with_a_status_and_a_reason(tmp_path):
    (tmp_path / "noise").mkdir()
    (tmp_path / "reject").mkdir()
    noisy, noise_events = run_draw(
        tmp_path / "noise", faults="  - {driver: ft, kind: noise, when: {count: 1}, force_n: 2.0, torque_nm: 0.05}\n"
    )
    # 2 N of noise (six times the sensor's): drawn in full, or a false slippage gives up part of
    # the stroke and the run fails saying how much it drew — a status and a reason, never a hang
    figures = noise_events[-1]
    assert figures["event"] == "result" and noisy.status in ("SUCCESS", "FAILURE"), noisy.message
    if noisy.status == "FAILURE":
        assert "of the goal (need 50%)" in noisy.message or figures["coverage"] < 0.5, noisy.message
    else:
        assert figures["coverage"] >= 0.5
    refused, reject_events = run_draw(tmp_path / "reject", faults="  - {driver: arm, kind: reject, when: {count: 1}}\n")
    messages = [e.get("message", "") for e in reject_events if e["event"] == "status" and e["status"] == "FAILURE"]
    assert any("refused" in m or "reject" in m for m in messages), messages  # the refusal is in the journal, named
    assert refused.status == "SUCCESS", refused.message  # and the regrasp loop picks again


@pytest.mark.slow
def test_without_force_control_a_surface_off_its_detected_pose_loses_part_of_the_stroke(tmp_path):
    """Thesis Fig. 3.18: the cylinder's top tilts 2° once drawing starts (after the camera saw
    it level — what a calibration error looks like). Followed as planned, the pen loses the
    surface where it has dropped away; under force control it stays on it all the way round."""
    tilt = "  - {driver: scene, kind: surface_offset, rpy: [2, 0, 0], when: {stroke: 0, point: 0}}\n"
    (tmp_path / "force").mkdir()
    (tmp_path / "position").mkdir()
    pressed, force_events = run_draw(tmp_path / "force", faults=tilt)
    followed, position_events = run_draw(
        tmp_path / "position", {"force_control": False, "min_coverage": 0.0}, faults=tilt
    )
    assert pressed.status == "SUCCESS" and followed.status == "SUCCESS", (pressed.message, followed.message)
    assert any(e["event"] == "fault" and e["kind"] == "surface_offset" for e in position_events)  # the tilt happened
    with_force, without = force_events[-1]["coverage"], position_events[-1]["coverage"]
    assert with_force >= 0.95 and without <= 0.9, (
        with_force,
        without,
    )  # a section of the circle is lost (1.0 vs 0.85 here)


@pytest.mark.slow
def test_the_strokes_map_onto_the_cameras_points_of_the_surface_and_an_unknown_target_is_named(tmp_path):
    (tmp_path / "cloud").mkdir()
    result, events = run_draw(tmp_path / "cloud", {"target": "cloud"})
    assert result.status == "SUCCESS", result.message
    figures = events[-1]
    assert figures["mapping_target"] == "cloud" and figures["coverage"] >= 0.95 and figures["trace_rmse_mm"] < 1.0, (
        figures
    )
    with pytest.raises(LoadError, match="target 'voxels' is not one of mesh, cloud"):  # bad input: exit 2, nothing run
        load_tree("draw", {"target": "voxels"})
    with pytest.raises(LoadError, match="strategy 'jump' is not one of search, lift, search-lift"):
        load_tree("draw", {"strategy": "jump"})


@pytest.mark.slow
def test_another_arm_on_the_cells_base_draws_the_circle_and_an_unknown_one_is_named(tmp_path):
    (tmp_path / "xarm7").mkdir()
    result, events = run_draw(tmp_path / "xarm7", {"robot": "xarm7"})
    assert result.status == "SUCCESS", result.message
    assert events[-1]["robot"] == "xarm7" and events[-1]["coverage"] >= 0.95, events[-1]
    with pytest.raises(LoadError, match="tree parameter 'robot': unknown arm 'ur5'"):  # bad input: exit 2, nothing run
        run_draw(tmp_path, {"robot": "ur5"})


@pytest.mark.slow
def test_a_circle_across_the_box_edge_turns_the_pen_later_when_the_edge_lies_further_than_seen(tmp_path):
    """Thesis Fig. 3.21(c): a circle across the box's edge, the box 3 mm further along +y than
    the camera saw it once drawing starts, so the top goes on where the pen was planned to turn
    over the edge. The pen, tilted on the top, is pushed across its axis; Algorithm 2 turns it
    again from a pose behind (`skip_backward`) and the force control finds the real edge."""
    shifted = "  - {driver: scene, kind: surface_offset, translation: [0, 0.003, 0], when: {stroke: 0, point: 0}}\n"
    for strategy in ("search-lift", "lift"):
        (tmp_path / strategy).mkdir()
    result, events = run_draw(tmp_path / "search-lift", BOX_EDGE, faults=shifted)
    assert result.status == "SUCCESS", result.message
    found = recoveries(events)
    assert found and found[0]["kind"] == "skip_backward" and found[0]["slip"] in ("blocked", "in_hand_slip"), found
    assert_estimated_again_after_each_in_hand_slip(events)
    # measured 0.84-0.86: what a trace on the true box can reach of a goal mapped on the box as seen
    # (the thesis's goal, 0.9, cannot be met with this displacement: see docs/draw.md)
    assert events[-1]["coverage"] >= 0.8, events[-1]
    # thesis Fig. 3.28(a): the appendix's alternative on the same error only ever skips ahead
    lifted, lift_events = run_draw(tmp_path / "lift", {**BOX_EDGE, "strategy": "lift"}, faults=shifted)
    assert lifted.status == "SUCCESS", lifted.message
    skips = [(r["kind"], r["strategy"]) for r in recoveries(lift_events) if "slip" in r]  # (a regrasp may come between)
    assert skips and set(skips) == {("skip_forward", "lift")}, skips
    assert_estimated_again_after_each_in_hand_slip(lift_events)


@pytest.mark.slow
def test_a_circle_across_the_box_edge_skips_forward_when_the_edge_lies_before_where_it_was_seen(tmp_path):
    """Thesis Fig. 3.21(b): the box 3 mm back along -y, so the top ends before the planned
    edge: the surface is lost and Algorithm 2 skips forward to where the pen turns; the pen
    turned over the planned edge is then blocked again and again at the same point, where
    Algorithm 2 alone gives up the rest of the stroke and search-lift skips on."""
    back = "  - {driver: scene, kind: surface_offset, translation: [0, -0.003, 0], when: {stroke: 0, point: 0}}\n"
    for strategy in ("search", "search-lift"):
        (tmp_path / strategy).mkdir()
    searched, search_events = run_draw(tmp_path / "search", {**BOX_EDGE, "strategy": "search"}, faults=back)
    both, both_events = run_draw(tmp_path / "search-lift", BOX_EDGE, faults=back)
    first = recoveries(both_events)[0]
    assert (first["kind"], first["slip"], first["strategy"]) == ("skip_forward", "lost_surface", "search"), first
    assert searched.status == "FAILURE" and recoveries(search_events)[-1]["kind"] == "skip_rest"
    assert both.status == "SUCCESS", both.message
    assert any(r["strategy"] == "lift" for r in recoveries(both_events))  # trapped, it skipped on
    assert both_events[-1]["coverage"] > search_events[-1]["coverage"] + 0.3, (both_events[-1], search_events[-1])
    for events in (search_events, both_events):
        assert_estimated_again_after_each_in_hand_slip(events)


@pytest.mark.slow
def test_a_circle_across_the_box_edge_is_drawn_when_the_box_has_turned(tmp_path):
    """Thesis Fig. 3.21(d): the box turned 5° about z once drawing starts, so one crossing of
    the edge lies further than seen and the other before it."""
    turned = "  - {driver: scene, kind: surface_offset, rpy: [0, 0, 5], when: {stroke: 0, point: 0}}\n"
    result, events = run_draw(tmp_path, BOX_EDGE, faults=turned)
    assert result.status == "SUCCESS", result.message
    first = recoveries(events)[0]
    assert (first["kind"], first["slip"]) in (
        ("skip_backward", "blocked"),
        ("skip_backward", "in_hand_slip"),
        ("skip_forward", "lost_surface"),
    )
    assert_estimated_again_after_each_in_hand_slip(events)
