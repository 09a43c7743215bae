"""The bend tree end to end on the simulated cell: the pentagon bent within the RMSE goal, the
springback model learning the hidden springback, the two-time first bend; the closed loops under
faults (a springback capture occluded or dropped, the roller stalled once and twice, the drive
not answering, its heartbeat lost, the machine displaced, a pick-and-place refused); and without
compensation the same plan bent measurably worse; a user's curve the machine cannot make refused
before the wire is taken, and a curve file that is not one refused when the tree loads."""

import contextlib
import io
import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from shokunin.actions.bend.job import SHIPPED
from shokunin.actions.bend.planning import TOLERANCE
from shokunin.cell import Cell
from shokunin.cli import main
from shokunin.faults import load_faults
from shokunin.runtime.errors import LoadError
from shokunin.runtime.loader import load_tree
from shokunin.runtime.runner import run_tree
from shokunin.scene import load_scene
from shokunin.skills.bend import goals, parameters
from shokunin.skills.bend.bender import Bender

RMSE_GOAL_MM = 1.5


def bend(tmp_path, faults: str = "", **params):
    """Run the shipped bend tree (embedded drivers, lockstep); its result, its journal's events
    and the simulation's true wire."""
    tmp_path.mkdir(parents=True, exist_ok=True)
    plan = None
    if faults:
        (tmp_path / "faults.yaml").write_text("faults:\n" + faults)
        plan = load_faults(tmp_path / "faults.yaml")
    spec = load_tree("bend", params)
    cell = Cell.for_tree(spec, faults=plan, rate=None)
    wire = cell.simulated_world().wire
    log = tmp_path / "journal.jsonl"
    result = run_tree(spec, journal_path=str(log), stream=io.StringIO(), resources=cell, timeout_s=600)
    return result, [json.loads(line) for line in log.read_text().splitlines()], wire


def figures(events) -> dict:
    """The run's figures: the result event's fields."""
    return [e for e in events if e["event"] == "result"][-1]


def model_springback(row: dict) -> float:
    """The springback (°) the model predicts for the angle a bend was commanded to (the model as
    it stood after the bend: for a bend not measured, the one it was made with)."""
    slope, offset_deg = row["model"]
    return slope * row["commanded_deg"] + offset_deg


def recoveries(events, kind: str) -> list[dict]:
    return [e for e in events if e["event"] == "recovery" and e["kind"] == kind]


@pytest.fixture(scope="module")
def pentagon(tmp_path_factory):
    return bend(tmp_path_factory.mktemp("pentagon"))


def test_the_pentagon_is_bent_end_to_end_within_the_rmse_goal(pentagon):
    result, events, wire = pentagon
    assert result.status == "SUCCESS", result.message
    found = figures(events)
    assert found["rmse_mm"] < RMSE_GOAL_MM and found["rmse_mm_true_sim"] < RMSE_GOAL_MM
    assert [row["bend"] for row in found["bends_made"]] == found["order"] and len(found["order"]) == 4
    assert len(wire.bends) == 4  # the true wire took every bend
    for true in wire.bends:  # each within a degree and a half of the goal's 72°
        assert abs(np.degrees(true.angle) - 72.0) < 1.5
    assert not recoveries(events, "springback_update_skipped")
    rows = [e["value"] for e in events if e["event"] == "figure" and e["name"] == "bends_made"]
    assert rows == found["bends_made"]  # each bend journaled as it was made, for a live view
    (picture,) = [e for e in events if e["event"] == "geometry"]
    assert picture["node"].endswith("FinalShape")
    assert picture["figures"] == {"rmse_mm": found["rmse_mm"], "rmse_mm_true_sim": found["rmse_mm_true_sim"]}
    (goal,), (true,) = picture["lines"]["goal (fitted)"], picture["lines"]["true wire (sim)"]
    seen = np.asarray(picture["points"]["wire as seen"])
    assert len(seen) > 1000 and len(goal) > 100
    gaps = [np.min(np.linalg.norm(seen - point, axis=1)) for point in np.asarray(goal)]
    assert np.sqrt(np.mean(np.square(gaps))) < 1.5e-3  # the goal drawn where it was fitted, on the wire seen
    assert np.isclose(np.linalg.norm(np.diff(true, axis=0), axis=1).sum(), wire.stock.length, rtol=0.02)


@pytest.mark.slow
@pytest.mark.parametrize("robot", ["xarm7", "ur3"])
def test_the_3d_curve_is_bent_within_the_rmse_goal_on_both_arms(tmp_path, robot):
    """The thesis's random 3D curve: ten bends of 10-30°, two of them placed by pick-and-place,
    most of their springback not measurable (no straight past the bend), so the model learnt from
    the few that are carries the rest."""
    result, events, wire = bend(tmp_path, shape="curve3d", robot=robot)
    assert result.status == "SUCCESS", result.message
    found = figures(events)
    assert found["rmse_mm"] < RMSE_GOAL_MM and found["rmse_mm_true_sim"] < RMSE_GOAL_MM, found
    assert len(found["bends_made"]) == len(wire.bends) == 10 and "pick_and_place" in found["motions"]
    for row in found["bends_made"]:
        if row["springback_deg"] is None:  # the model learnt from the bends measured carries the rest
            assert abs(model_springback(row) - row["true_springback_deg"]) < 1.5, row
        # each bend within the machine's 2° step (±1°) and the touch angle's error, about 1°:
        # measured at most 2.04° (bend 0 on the xArm7)
        assert abs(row["true_angle_deg"] - row["goal_deg"]) < 2.5, row


@pytest.mark.slow
@pytest.mark.parametrize("shape", ("helix", *SHIPPED))
def test_each_thesis_shape_is_bent_within_the_rmse_goal(tmp_path, shape):
    """The helix (18 bends) and the triangle, hook, heart and chair from their shipped curve
    files: arcs made of many small bends, a 90° dip between two arcs, corners in three planes."""
    result, events, wire = bend(tmp_path, shape=shape, robot="xarm7")
    assert result.status == "SUCCESS", result.message
    found = figures(events)
    assert found["rmse_mm"] < RMSE_GOAL_MM and found["rmse_mm_true_sim"] < RMSE_GOAL_MM, found
    assert len(found["bends_made"]) == len(wire.bends) >= 5


@pytest.mark.slow
def test_a_bend_placed_by_pick_and_place_is_seated_in_the_rollers_from_the_wire_as_seen(tmp_path):
    """Without compensation the 3D polygon's bends come out 5° short, and its fourth, placed by
    pick-and-place through them, would lie 5 mm and 10° out of the rollers as the plan has the
    wire (its press then bent nothing): seated from a capture, it is bent, and so is the fifth."""
    result, events, wire = bend(tmp_path, shape="polygon3d", compensate=False, max_rmse_mm=1000.0)
    assert result.status == "SUCCESS", result.message
    found = figures(events)
    seated = {row["step"]: row for row in found["seated"]}
    assert sorted(seated) == [0, 1, 2, 3, 4]  # looked at before each press
    assert seated[3]["shift_mm"] > 3.0 and seated[3]["turn_deg"] > 5.0, seated
    assert seated[3]["moved"] and not any(seated[step]["moved"] for step in (0, 1, 2)), seated  # as planned
    assert len(found["bends_made"]) == len(wire.bends) == 5 and not recoveries(events, "wire_reseated")
    assert found["rmse_mm_true_sim"] < 5.0  # it went on 20 mm off before a press that bent nothing was caught


def unseated(*counts: int) -> str:
    """The wire climbs out of the groove and turns 6° in the fingers as the drive takes each of
    these set-points (the 7th: the pentagon's third bend)."""
    return "".join(
        f"  - {{driver: bender, kind: wire_unseated, angle_deg: 6.0, when: {{count: {n}}}}}\n" for n in counts
    )


@pytest.mark.slow
def test_a_press_that_bends_nothing_is_re_seated_from_a_new_capture_and_pressed_again(tmp_path):
    result, events, wire = bend(tmp_path, unseated(7))
    assert result.status == "SUCCESS", result.message
    (reseated,) = recoveries(events, "wire_reseated")
    assert reseated["step"] == 2 and reseated["cause"]["node"].endswith("PressedWire")
    assert "pressed no wire" in reseated["cause"]["message"]
    found = figures(events)
    rows = [row for row in found["seated"] if row["step"] == 2]
    assert len(rows) == 2 and rows[0]["turn_deg"] < 1.0  # seated before the press, turned as it came on
    assert abs(rows[1]["turn_deg"] - 6.0) < 0.5 and rows[1]["shift_mm"] > 5.0, rows
    later = [row for row in found["seated"] if row["step"] == 3]
    assert abs(later[0]["turn_deg"] - 6.0) < 0.5  # the wire stays turned in the hand: seated again
    assert len(found["bends_made"]) == len(wire.bends) == 4
    assert found["rmse_mm"] < RMSE_GOAL_MM and found["rmse_mm_true_sim"] < RMSE_GOAL_MM, found


@pytest.mark.slow
def test_a_second_press_that_bends_nothing_ends_the_run_naming_it(tmp_path):
    result, events, wire = bend(tmp_path, unseated(7, 9))  # the 8th set-point is the roller backing off
    assert result.status == "FAILURE", result.message
    assert "re-seat and press again/PressedWire" in result.message and "pressed no wire" in result.message
    assert len(recoveries(events, "wire_reseated")) == 1
    made = [e["value"] for e in events if e["event"] == "figure" and e["name"] == "bends_made"]
    assert len(made) == len(wire.bends) == 2  # the third never bent
    assert not [e for e in events if e["event"] == "status" and e["node"].endswith("FinalShape")]


def test_the_first_bend_is_pressed_twice_and_the_model_learns_the_hidden_springback(pentagon):
    _, events, wire = pentagon
    rows = figures(events)["bends_made"]
    first = [e for e in events if e["event"] == "status" and e["status"] == "SUCCESS" and e["node"].endswith("/Bend")]
    assert "press again, corrected" in first[1]["node"]  # the two-time first bend: measured, then corrected
    assert rows[0]["commanded_deg"] > rows[0]["goal_deg"] + 2.0
    # Measured within 0.6° of the true (the first's measure is of its first press): over six seeds
    # the measurement's error spread 0.15° (1σ), at most 0.56°, on the default seed's second bend
    for row in rows[1:]:
        assert row["springback_deg"] == pytest.approx(row["true_springback_deg"], abs=0.6)
    a, b = rows[-1]["model"]
    at = np.radians(rows[-1]["commanded_deg"])
    learnt = a * at + np.radians(b)
    assert learnt == pytest.approx(wire.springback(at), abs=np.radians(0.5))  # the hidden line, where it bends


def test_without_compensation_the_same_plan_is_bent_measurably_worse(pentagon, tmp_path):
    result, events, _ = bend(tmp_path, compensate=False, max_rmse_mm=100.0)
    assert result.status == "SUCCESS", result.message
    found, compensated = figures(events), figures(pentagon[1])
    assert found["order"] == compensated["order"]
    assert all(row["commanded_deg"] == pytest.approx(row["goal_deg"], abs=1.0) for row in found["bends_made"])
    assert found["rmse_mm_true_sim"] > 2 * compensated["rmse_mm_true_sim"] + 1.0


def test_a_compliant_hold_has_the_rollers_drag_the_hand_not_the_wire_through_the_fingers(pentagon, tmp_path):
    """The same plan held fast: the rollers pull the wire through the fingers against their
    friction at every bend, and each side comes out longer by what slid while the bend before it
    was pressed. Held compliant, the hand yields at a newton or so, nothing slides, and from the
    second bend on the hand draws the wire back by the pull it learnt, so the sides come out as
    long as planned."""
    result, events, rigid_wire = bend(tmp_path, compliant=False, max_rmse_mm=100.0)
    assert result.status == "SUCCESS", result.message
    rigid, compliant = figures(events), figures(pentagon[1])
    assert rigid["order"] == compliant["order"]
    assert all(row["slipped_mm_sim"] == 0.0 and abs(row["drag_n"]) < 5.0 for row in compliant["bends_made"])
    assert all(row["drag_n"] == pytest.approx(30.0, abs=3.0) for row in rigid["bends_made"])  # the grip's friction
    assert rigid["bends_made"][-1]["slipped_mm_sim"] > 2.0  # 0.5 mm a radian, four bends of 79°
    yields = [row["yield_mm"] for row in compliant["bends_made"]]
    assert all(0.4 < y < 0.8 for y in yields) and all(row["yield_mm"] is None for row in rigid["bends_made"])
    assert compliant["drag_fed_mm"] == pytest.approx(yields[1:], abs=0.1)  # each bend after the first fed for

    def sides(wire) -> np.ndarray:
        return np.diff(sorted(b.position for b in wire.bends))[::-1]  # in the order bent: far end first

    scene = load_scene("bend")
    _, fit = parameters.parameterize(goals.pentagon(), Bender(scene.wire.diameter / 2).radius, TOLERANCE)
    planned = sides(fit.bending)
    held = sides(pentagon[2])
    assert np.abs(held[1:] - planned[1:]).max() < 0.1e-3  # fed for the drag: as long as planned
    assert held[0] < planned[0] - 0.4e-3  # the first bend, nothing learnt yet, pulled nearer the hand
    assert np.all(sides(rigid_wire) > held + 0.4e-3)  # each longer by what slid


def test_springback_captures_occluded_or_dropped_skip_or_retry_and_a_stall_is_retried(tmp_path):
    """Captures: 1 finds the machine; each bend has three, seating the wire, pressed and after
    release: 2–4 the first bend's, 5–7 the second's. The second bend's pressed capture (6) is
    occluded (its update skipped, naming why), the third's (9) dropped (captured again); the
    roller stalls at the fourth bend's press, the drive's 9th set-point (each press and release
    is one, the first bend pressed twice): reset, homed, bent again."""
    faults = (
        "  - {driver: camera, kind: occlusion, when: {count: 6}, radius: 0.08, target: [0.25, 0.25, 0.12]}\n"
        "  - {driver: camera, kind: drop, when: {count: 9}}\n"
        "  - {driver: bender, kind: stall, when: {count: 9}, duration_s: 0.5}\n"
    )
    result, events, wire = bend(tmp_path, faults)
    assert result.status == "SUCCESS", result.message
    (skipped,) = recoveries(events, "springback_update_skipped")
    assert "occluded" in skipped["reason"]
    rows = figures(events)["bends_made"]
    assert rows[1]["springback_deg"] is None and all(row["springback_deg"] is not None for row in rows[2:])
    assert [e["kind"] for e in events if e["event"] == "fault"] == ["occlusion", "drop", "stall"]
    (retried,) = recoveries(events, "bender_reset")
    assert "EMCY 8611h" in retried["cause"]["message"]
    assert len(wire.bends) == 4 and figures(events)["rmse_mm_true_sim"] < RMSE_GOAL_MM


def test_a_bend_that_stalls_twice_stops_the_run_safely_naming_the_bender(tmp_path):
    faults = (
        "  - {driver: bender, kind: stall, when: {count: 5}, duration_s: 0.5}\n"  # the second bend's press
        "  - {driver: bender, kind: stall, when: {count: 6}, duration_s: 0.5}\n"  # ... and its retry
    )
    result, events, wire = bend(tmp_path, faults)
    assert result.status == "FAULT" and result.exit_code == 3
    assert "failed twice" in result.message and "EMCY 8611h" in result.message
    (state,) = [e for e in events if e["event"] == "wire_state"]
    assert len(state["bends_made"]) == 1  # the first bend made, the second stopped
    assert len(recoveries(events, "bender_reset")) == 2  # after each failed press: the drive is left homed


def test_a_lost_heartbeat_ends_the_bend_naming_the_bender(tmp_path):
    result, _, _ = bend(tmp_path, "  - {driver: bender, kind: heartbeat_lost, when: {count: 1}}\n")
    assert result.status == "FAULT" and result.exit_code == 3
    assert "driver lost: bender" in result.message


def test_a_displaced_machine_is_found_and_bent_in_and_a_refused_pick_and_place_is_re_planned(tmp_path):
    faults = (
        "  - {driver: scene, kind: machine_offset, translation: [0.004, -0.003, 0.0], rpy: [0, 0, 2]}\n"
        "  - {driver: arm, kind: reject, when: {count: 3}}\n"  # the carry from the rest into the machine
        "  - {driver: bender, kind: can_timeout, when: {count: 7}, duration_s: 0.3}\n"  # the third bend's press
    )
    result, events, wire = bend(tmp_path, faults)
    assert result.status == "SUCCESS", result.message
    found = figures(events)
    assert found["machine_offset_mm"] == pytest.approx([4.0, -3.0, 0.0], abs=0.5)
    assert found["machine_turn_deg"] == pytest.approx(2.0, abs=0.3)
    (replanned,) = recoveries(events, "replan")
    assert len(replanned["pruned"]) == 1 and replanned["done"] == []
    assert "protective stop" in replanned["cause"]["message"]
    assert len(wire.bends) == 4 and found["rmse_mm_true_sim"] < RMSE_GOAL_MM


def test_an_occluded_capture_after_release_is_looked_at_again_from_a_re_posed_wire(tmp_path):
    """The second bend's capture after release (the 7th) hidden: the wire is lifted out of the
    rollers and carried aside for another view, which measures the springback; with active
    measurement off, the same occlusion skips the update."""
    occluded = "  - {driver: camera, kind: occlusion, when: {count: 7}, radius: 0.05, target: [0.25, 0.25, 0.12]}\n"
    result, events, _ = bend(tmp_path / "active", occluded)
    assert result.status == "SUCCESS", result.message
    (reposed,) = recoveries(events, "springback_reposed")
    rows = figures(events)["bends_made"]
    assert rows[1]["springback_deg"] == pytest.approx(rows[1]["true_springback_deg"], abs=0.5)
    assert not recoveries(events, "springback_update_skipped")
    result, events, _ = bend(tmp_path / "passive", occluded, active=False)
    assert result.status == "SUCCESS", result.message
    (skipped,) = recoveries(events, "springback_update_skipped")
    assert skipped["reason"].startswith("released cloud") and not recoveries(events, "springback_reposed")


def zig_zag(path, amplitude_mm: float, step_mm: float, teeth: int) -> str:
    """A 3D zig-zag curve file (mm): its points ``step_mm`` apart along y, every odd one
    ``amplitude_mm`` aside in -x, every even one after the first as far up or down in z, by turns."""
    i = np.arange(teeth + 1)
    z = amplitude_mm * (i % 2 == 0) * (i > 0) * (1 - 2 * (i % 4 == 2))
    np.savetxt(path, np.column_stack([-amplitude_mm * (i % 2), step_mm * i, z]), delimiter=",")
    return str(path)


def before_the_wire_is_taken(result, events, wire) -> bool:
    """The run stopped in planning: nothing taken, nothing bent, in a fraction of a simulated second."""
    moved = [e for e in events if e["event"] == "status" and ("PickWire" in e["node"] or e["node"].endswith("/Bend"))]
    return result.message.startswith("bend/PlanBending: ") and not moved and not wire.bends and result.duration_s < 1.0


def test_a_zig_zag_the_roller_cannot_follow_is_refused_when_planned_naming_where_and_why(tmp_path):
    """Corners 15 mm apart turning 117°: the roller's arcs (9.2 mm radius) need 30 mm between
    them, so no fit comes within the run's 1.5 mm; before, one bend was fitted and bent."""
    shape = zig_zag(tmp_path / "zig.csv", 10.0, 5.0, 8)
    result, events, wire = bend(tmp_path, shape=shape)
    assert result.status == "FAILURE" and before_the_wire_is_taken(result, events, wire), result.message
    assert figures(events)["fit_rmse_mm"] > 1.5
    message = result.message
    assert "no bending plan: fitted with" in message and "mm RMSE from the goal" in message
    assert re.search(
        r"misses the goal by more than 1.5 mm from [\d.]+ mm \(point \d+\) to [\d.]+ mm \(point \d+\)", message
    )
    assert "sharper than the roller's 9.2 mm radius allows, at " in message
    corners = [float(at) for at in re.findall(r"([\d.]+) mm \(point \d+\) by 11[0-9]°", message)]
    vertices = np.cumsum(np.linalg.norm(np.diff(np.loadtxt(shape, delimiter=","), axis=0), axis=1))
    assert corners and all(np.abs(vertices - at).min() < 0.2 for at in corners)  # at the file's corners


@pytest.mark.slow
def test_the_spiral_which_runs_into_the_die_fails_before_the_wire_is_taken_naming_why(tmp_path):
    """Its coils, in the rollers' plane, cross the wire's way into the machine whatever the order."""
    result, events, wire = bend(tmp_path, shape="spiral", planning_timeout_s=10.0)
    assert result.status == "FAILURE" and before_the_wire_is_taken(result, events, wire), result.message
    assert "timed out searching the bending order" in result.message
    assert re.search(r"most pruned: bend \d+ fails .* runs into the (die|centre roller)", result.message)


def test_a_zig_zag_the_machine_cannot_order_names_the_bends_that_pruned_every_order(tmp_path):
    result, events, wire = bend(tmp_path, shape=zig_zag(tmp_path / "zig.csv", 5.0, 10.0, 8))
    assert result.status == "FAILURE" and before_the_wire_is_taken(result, events, wire), result.message
    assert figures(events)["bends"] == 7 and figures(events)["fit_rmse_mm"] < 1.5  # it fits
    blamed = re.findall(r"bend (\d+) fails (\d+) of the (\d+) times it was tried \(after \[", result.message)
    assert "no feasible bending order left: bend " in result.message and len(blamed) == 3
    assert all(int(failed) <= int(tried) for _, failed, tried in blamed)
    assert re.search(
        r"runs into the (die|bending roller|centre roller)|hits the (table|machine's body)", result.message
    )


@pytest.mark.parametrize(
    "name, content, why",
    [
        ("nan.csv", "0,0,0\n10,0,0\nnan,10,0\n20,20,0\n", "point 2 (line 3) is not a finite number (NaN or infinite)"),
        ("inf.txt", "# x y z, mm\n0 0 0\n10 0 0\n20 inf 0\n", "point 2 (line 4) is not a finite number"),
        ("two.txt", "0 0 0\n10 0 0\n", "2 points: a curve to bend has 3 at least"),
        ("repeat.csv", "0,0,0\n10,0,0\n10,0,0\n20,20,0\n", "point 2 (line 3) repeats the point before it"),
        ("huge.csv", "0,0,0\n10,0,0\n1e308,10,0\n20,20,0\n", "point 2 (line 3) lies beyond ±10000 mm"),
        ("huge.npy", [[0, 0, 0], [10, 0, 0], [1e308, 10, 0], [20, 20, 0]], "point 2 lies beyond ±10000 mm"),
        ("line.csv", "0,0,0\n10,0,0\n20,0,0\n", "a straight line: it turns nowhere, nothing to bend"),
        ("flat.npy", [0.0, 10.0, 20.0], "its array has shape (3,), not (k, 3)"),
        ("words.csv", "0,0,0\n10,0\n", "line 2 is not three numbers separated by commas"),
    ],
)
def test_a_curve_file_that_is_not_a_curve_is_refused_when_the_tree_loads(tmp_path, name, content, why):
    path = tmp_path / name
    if name.endswith(".npy"):
        np.save(path, np.array(content))
    else:
        path.write_text(content)
    with pytest.raises(LoadError) as caught:
        load_tree("bend", {"shape": str(path)})
    assert re.fullmatch(
        rf".*bend\.yaml:\d+:\d+: bend/StartBend: shape {re.escape(str(path))}: {re.escape(why)}.*", str(caught.value)
    )


def test_a_file_that_is_not_a_curve_is_named_and_never_quoted(tmp_path):
    secret = Path("/etc/passwd")
    if not secret.is_file():
        pytest.skip("no /etc/passwd here")
    lines = [line for line in secret.read_text().splitlines() if line.strip()]
    copies = [tmp_path / f"passwd.{suffix}" for suffix in ("csv", "txt", "npy")]
    for copy in copies:
        shutil.copy(secret, copy)
    for path in (secret, *copies):
        with pytest.raises(LoadError) as caught:
            load_tree("bend", {"shape": str(path)})
        message = str(caught.value)
        assert str(path) in message and "StartBend" in message
        assert not any(line[:8] in message for line in lines), message  # not a line of it, nor the start of one
    said = io.StringIO()
    with contextlib.redirect_stderr(said), contextlib.redirect_stdout(said):
        assert main(["validate", "bend", "--set", f"shape={copies[0]}"]) == 2  # exit 2, at the node's file:line
    assert re.match(r".*bend\.yaml:\d+:\d+: bend/StartBend: ", said.getvalue()) and lines[0][:8] not in said.getvalue()
