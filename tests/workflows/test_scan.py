"""The scan workflow: the whole tree on the simulated scan cell (an xArm7 holding a shiny plate
under a PhoXi M), the default run on a CFP and a CLAP test plate, and injected faults that its
loops must recover from (or fail cleanly on)."""

import dataclasses
import io
import json
import re

import numpy as np
import open3d as o3d
import pytest
from scipy.spatial import cKDTree

from shokunin.cell import Cell
from shokunin.cli import main
from shokunin.faults import load_faults
from shokunin.runtime.errors import LoadError
from shokunin.runtime.loader import BUILTIN_TREES, load_tree
from shokunin.runtime.runner import run_tree
from shokunin.scene import load_scene
from shokunin.skills.scan import plates

pytestmark = pytest.mark.slow


def run_scan(tmp_path, overrides=None, faults: str = "", tree="scan"):
    tmp_path.mkdir(exist_ok=True)
    log = tmp_path / "journal.jsonl"
    plan = None
    if faults:
        (tmp_path / "faults.yaml").write_text("faults:\n" + faults)
        plan = load_faults(tmp_path / "faults.yaml")
    spec = load_tree(tree, {"output": str(tmp_path / "plate.ply"), **(overrides or {})})
    cell = Cell.for_tree(spec, faults=plan, rate=None)
    result = run_tree(spec, journal_path=str(log), stream=io.StringIO(), resources=cell, timeout_s=600, seed=0)
    events = [json.loads(line) for line in log.read_text().splitlines()]
    return result, events


def of(events, kind):
    return [e for e in events if e["event"] == kind]


@pytest.mark.parametrize("plate", ["cfp:1", "clap:1"])
def test_the_tree_scans_a_held_test_plate_to_095_and_writes_its_mesh(tmp_path, plate):
    result, events = run_scan(tmp_path, {"plate": plate})
    assert result.status == "SUCCESS", result.message
    figures = events[-1]
    assert figures["coverage_sim"] >= 0.95 and figures["coverage"][-1] == figures["coverage_sim"]
    assert figures["views"] == figures["captures"] == len(figures["coverage"]) <= 10
    assert figures["chamfer_mm_sim"] < 3.0  # reported; the faces lie h/2 off the mid-surface truth
    mesh = o3d.io.read_triangle_mesh(str(tmp_path / "plate.ply"))
    cloud = o3d.io.read_point_cloud(str(tmp_path / "plate_cloud.ply"))
    assert len(mesh.triangles) == figures["mesh_triangles"] > 100 and len(cloud.points) > 1000
    decisions = of(events, "decision")
    assert len(decisions) == figures["views"] - 1  # one a view, but the last
    assert all(d["method"] == "proposed" and d["gain"] > 0 and len(d["q"]) == 7 for d in decisions)
    assert of(events, "recovery") == []
    coverage = [e["value"] for e in of(events, "figure") if e["name"] == "coverage"]
    assert coverage == figures["coverage"]  # each view's coverage journaled as it came, for a live view
    (picture,) = of(events, "geometry")
    vertices, triangles = (np.asarray(picture["meshes"]["mesh"][k]) for k in ("vertices", "triangles"))
    assert len(triangles) == figures["mesh_triangles"] and triangles.max() < len(vertices)
    truth = np.asarray(picture["points"]["true plate (sim)"])
    off = cKDTree(truth).query(vertices)[0]  # in one frame: the mesh lies on the true plate
    assert len(truth) > 1000 and np.median(off) < 0.003


def test_dropped_captures_are_taken_again(tmp_path):
    """The bus sends a capture again twice after a dropped frame (shokunin.bus.TRIES); three in a
    row fail the capture, and the tree's Retry captures again."""
    faults = "".join(f"  - {{driver: camera, kind: drop, when: {{capture: {n}}}}}\n" for n in (1, 2, 3))
    result, events = run_scan(tmp_path, {"plate": "cfp:1", "stop": "coverage"}, faults)  # 2 views to 0.95
    assert result.status == "SUCCESS", result.message
    assert [e["kind"] for e in of(events, "fault")] == ["drop", "drop", "drop"]
    dropped = [e for e in events if e.get("node", "").endswith("CaptureView") and e.get("status") == "FAILURE"]
    assert len(dropped) == 1 and "dropped" in dropped[0]["message"]
    assert events[-1]["captures"] == events[-1]["views"] == 2 and events[-1]["coverage_sim"] >= 0.95


def refused(events):
    return events[-1].get("refused", [])


def test_a_noisy_capture_is_not_merged_but_taken_again(tmp_path):
    """5 mm of noise and 10 % outliers in capture 2: merged, the scan ended SUCCESS with a mesh
    69 mm off (Chamfer); now the capture is refused and taken again where it was."""
    noise = "  - {driver: camera, kind: noise, sigma_m: 0.005, outliers: 0.1, when: {capture: 2}}\n"
    result, events = run_scan(tmp_path, {"plate": "cfp:1"}, noise)
    assert result.status == "SUCCESS", result.message
    figures = events[-1]
    assert [r["capture"] for r in refused(events)] == [2] and "too noisy" in refused(events)[0]["why"]
    assert figures["spread_mm"][1] > 0.8 > max(figures["spread_mm"][:1] + figures["spread_mm"][2:])
    assert figures["captures"] == figures["views"] + 1 and figures["chamfer_mm_sim"] < 3.0


def test_an_occluded_capture_is_not_merged_but_taken_again(tmp_path):
    """A disc of 8 cm hides the plate in capture 2: merged, the disc made 84 % of the cloud and
    the mesh 63 mm off; now the view fits the cloud neither as registered nor by ICP and is refused."""
    fault = "  - {driver: camera, kind: occlusion, radius: 0.08, when: {capture: 2}}\n"
    result, events = run_scan(tmp_path, {"plate": "cfp:1"}, fault)
    assert result.status == "SUCCESS", result.message
    (refusal,) = refused(events)
    assert refusal["capture"] == 2 and "0.00 by ICP" in refusal["why"]
    figures = events[-1]
    assert figures["chamfer_mm_sim"] < 3.0 and figures["misplaced_sim"] < 0.05 and figures["off_shape"] < 0.05
    (failed,) = [e for e in events if e.get("node", "").endswith("/Reregister") and e.get("status") == "FAILURE"]
    assert "refused, not misregistered" in failed["message"]  # the fallback merged nothing


def test_a_first_view_the_others_never_fit_fails_the_scan(tmp_path):
    """The disc hides most of the plate in capture 1, the base of the cloud: no later view fits
    it, each is refused, and the scan ends FAILURE (it was SUCCESS, its mesh 31 mm off)."""
    fault = "  - {driver: camera, kind: occlusion, radius: 0.05, when: {capture: 1}}\n"
    result, events = run_scan(tmp_path, {"plate": "cfp:1"}, fault)
    assert result.status == "FAILURE" and result.exit_code == 1 and "found 1.000 new" in result.message
    figures = events[-1]
    assert figures["views"] == 1 and [r["capture"] for r in refused(events)] == list(range(2, 11))


def test_the_result_fails_when_its_cloud_lies_off_its_completed_shape(tmp_path):
    """With the views' checks off, the occluding disc is merged: the cloud's own figure, the share
    of it off the completed shape, says so and the scan fails (the ground truth is not asked)."""
    unchecked = {"plate": "cfp:1", "min_overlap": 0.0, "max_spread": 0.1}
    fault = "  - {driver: camera, kind: occlusion, radius: 0.08, when: {capture: 2}}\n"
    result, events = run_scan(tmp_path, unchecked, fault)
    assert result.status == "FAILURE" and "ReconstructMesh" in result.message and "no plate" in result.message
    figures = events[-1]
    assert refused(events) == [] and figures["off_shape"] > 0.3 and figures["chamfer_mm_sim"] > 10
    assert (tmp_path / "plate.ply").exists()  # written, for a look


def test_a_plane_s_spread_is_its_noise():
    from shokunin.skills.scan.views import surface_spread

    rng = np.random.default_rng(0)
    grid = np.stack(np.meshgrid(np.arange(0, 0.1, 0.001), np.arange(0, 0.05, 0.001)), -1).reshape(-1, 2)
    spreads = [surface_spread(np.c_[grid, rng.normal(0, sigma, len(grid))]) for sigma in (0.0, 0.0002, 0.002)]
    assert spreads[0] < 1e-6 and 0.0001 < spreads[1] < 0.0003 and spreads[2] > 0.001


@pytest.mark.parametrize("kind", ["reject", "stall"])
def test_a_refused_or_stalled_move_falls_back_on_the_next_candidate(tmp_path, kind):
    fault = "  - {driver: arm, kind: " + kind + (", duration_s: 3" if kind == "stall" else "") + ", when: {count: 1}}\n"
    result, events = run_scan(tmp_path, {"plate": "cfp:1"}, fault)
    assert result.status == "SUCCESS", result.message
    fallbacks = [e for e in of(events, "recovery") if e["kind"] == "next_candidate"]
    assert len(fallbacks) == 1 and "MoveToCandidate" in fallbacks[0]["cause"]["node"]
    assert ("refused" if kind == "reject" else "did not finish") in fallbacks[0]["cause"]["message"]
    assert events[-1]["coverage_sim"] >= 0.95


def test_a_lost_camera_ends_the_run_within_200_ms_naming_it(tmp_path):
    result, events = run_scan(tmp_path, {"plate": "cfp:0"}, "  - {driver: camera, kind: crash, when: {capture: 2}}\n")
    assert result.exit_code == 3 and "camera" in result.message
    crash = of(events, "fault")[0]
    assert crash["kind"] == "crash" and events[-1]["t"] - crash["t"] <= 0.2  # simulated seconds


def test_a_plate_slipping_in_the_hand_is_reregistered_by_icp_else_the_mesh_doubles(tmp_path):
    """Without the check (``min_fit`` 0) the views after the slip are merged where the kinematics
    put them: the cloud, and the mesh, show the plate twice."""
    slip = "  - {driver: scene, kind: plate_slip, angle_deg: 6, when: {capture: 2}}\n"
    checked = {"plate": "cfp:0", "max_views": 4, "stop": "regions"}  # the thesis's rule, which rarely holds: 4 views
    result, events = run_scan(tmp_path / "with", checked, slip)
    unchecked = {**checked, "min_fit": 0.0}  # every view is taken as it is
    _, raw = run_scan(tmp_path / "without", unchecked, slip)
    reregistered = [e for e in of(events, "recovery") if e["kind"] == "reregister"]
    assert len(reregistered) == 1 and reregistered[0]["capture"] == 2 and reregistered[0]["turn_deg"] > 3.0
    assert "moved in the hand" in reregistered[0]["cause"]["message"]
    assert not [e for e in of(raw, "recovery") if e["kind"] == "reregister"]

    with_figures, without_figures = events[-1], raw[-1]
    assert without_figures["chamfer_mm_sim"] > 1.5 * with_figures["chamfer_mm_sim"]
    assert with_figures["misplaced_sim"] < 0.5 * without_figures["misplaced_sim"]  # measured 0.17 and 0.58


def test_bad_scan_parameters_are_refused_naming_them(tmp_path, capsys):
    with pytest.raises(LoadError, match="tree parameter 'plate'.*cfp:K"):
        Cell.for_tree(load_tree("scan", {"plate": "teapot:3"}))
    with pytest.raises(LoadError, match="no such mesh file"):
        Cell.for_tree(load_tree("scan", {"plate": str(tmp_path / "missing.stl")}))
    assert main(["run", "scan", "--set", "method=best"]) == 2
    assert "method 'best' is not one of proposed" in capsys.readouterr().err
    bad_ones = [("reach=.nan", "reach"), ("min_fit=2", "min_fit"), ("target=0", "target"), ("mode=nbx", "mode")]
    bad_ones += [("max_new=2", "max_new must be"), ("views=1.5", "views must be a whole"), ("stop=never", "stop")]
    for bad, named in bad_ones:
        assert main(["run", "scan", "--set", bad]) == 2, bad
        assert named in capsys.readouterr().err


def test_without_pytorch_the_tree_is_refused_at_load_naming_the_install(monkeypatch, capsys):
    """Before, the run captured ten times without moving and failed on coverage, the cause (No
    module named 'torch') only in the journal."""
    import sys

    monkeypatch.setitem(sys.modules, "torch", None)  # importlib.util.find_spec finds no torch
    install = "the scan workflow's network needs PyTorch: pip install -e '.[scan]'"
    with pytest.raises(LoadError, match=re.escape(install)):
        load_tree("scan")
    assert main(["run", "scan"]) == 2 and install in capsys.readouterr().err
    assert main(["validate", "scan"]) == 2 and install in capsys.readouterr().out


def test_a_part_in_millimetres_is_refused_naming_its_extent_in_metres_and_scale(tmp_path, capsys):
    """Before, a 180 mm part in millimetres read as 180 m failed after the drivers started (exit 3,
    no configuration holds it in view), naming no units."""
    millimetres = o3d.geometry.TriangleMesh(plates.bracket(2)).scale(1000.0, np.zeros(3))
    o3d.io.write_triangle_mesh(str(tmp_path / "bracket.stl"), millimetres)
    (tmp_path / "empty.stl").write_text("solid nothing\nendsolid nothing\n")
    named = r"bracket.stl: it is 180 × 16 × 52 m at scale 1; a scan cell takes a part 0.01–0.4 m across.*scale 0.001"
    with pytest.raises(LoadError, match=f"tree parameter 'plate'.*{named}"):
        Cell.for_tree(load_tree("scan", {"plate": str(tmp_path / "bracket.stl")}))
    with pytest.raises(LoadError, match="empty.stl: no triangles could be read from it"):
        Cell.for_tree(load_tree("scan", {"plate": str(tmp_path / "empty.stl")}))
    assert main(["validate", "scan", "--set", f"plate={tmp_path / 'bracket.stl'}"]) == 2
    assert "180 × 16 × 52 m" in capsys.readouterr().out
    shipped = (BUILTIN_TREES.parent / "scenes" / "plate_nbc.yaml").read_text()
    for scale, problem in (("", "180 × 16 × 52 m"), ("\n  scale: 0.000001", "0.00018 × 1.6e-05 × 5.2e-05 m")):
        (tmp_path / "cell.yaml").write_text(shipped.replace("part: cfp:0", f"part: bracket.stl{scale}"))
        with pytest.raises(LoadError, match=re.escape(problem)):
            load_scene(tmp_path / "cell.yaml")
    (tmp_path / "cell.yaml").write_text(shipped.replace("part: cfp:0", "part: bracket.stl\n  scale: 0.001"))
    assert load_scene(tmp_path / "cell.yaml").part.scale == 0.001  # in metres, it fits


def test_a_mode_the_cell_does_not_fit_fails_before_the_first_capture(tmp_path):
    result, events = run_scan(tmp_path, {"mode": "nbv", "scene": "plate_nbc"})
    assert result.status == "FAILURE" and result.exit_code == 1
    (failed,) = [e for e in events if e.get("node", "").endswith("StartScan")]
    needs = "mode nbv needs a scene that places a plate (placed:); scene 'plate_nbc' holds its plate"
    assert failed["message"] == needs
    assert not [e for e in events if e.get("node", "").endswith("CaptureView")]


def test_a_users_own_part_is_scanned_from_its_mesh_file(tmp_path):
    part = o3d.geometry.TriangleMesh.create_box(160.0, 20.0, 3.0)  # mm: a bar, held by one end
    o3d.io.write_triangle_mesh(str(tmp_path / "bar.stl"), part.compute_triangle_normals())
    scene = tmp_path / "bar_cell.yaml"
    shipped = (BUILTIN_TREES.parent / "scenes" / "plate_nbc.yaml").read_text()
    scene.write_text(shipped.replace("part: cfp:0", "part: bar.stl\n  scale: 0.001"))
    result, events = run_scan(tmp_path, {"scene": str(scene), "max_views": 4, "stop": "coverage"})  # stop: docs/scan.md
    coverage = events[-1]["coverage"]  # of a solid's whole surface, its underside too
    assert result.status == "SUCCESS", result.message  # 0.96 in 4 views; 0.80 when a region was one face of the two
    assert len(coverage) <= 4 and coverage[-1] >= 0.95 and coverage[-1] > coverage[0] + 0.3
    extent = np.sort(
        o3d.io.read_triangle_mesh(str(tmp_path / "plate.ply")).get_axis_aligned_bounding_box().get_extent()
    )
    assert extent[2] == pytest.approx(0.16, abs=0.02)  # the bar's length, as scanned (less what the fingers hide)


@pytest.mark.parametrize(("legs", "least"), [(1, 0.9), (2, 0.85)])
def test_a_bent_sheet_bracket_is_scanned_on_both_faces_of_its_sheet(tmp_path, legs, least):
    """Issue 38's part, no thin plate: 180 x 16 x 52 mm of 2 mm sheet bent as an L or a U, an STL in
    metres. Its coverage counts its whole surface, both faces of the sheet 2 mm apart, which the
    thesis's confidence (one face seen is the region seen: its plates' truth is their mid-surface)
    took for one (0.80): each region is a face now. Measured at seed 0, on the thesis's protocol
    (stop: coverage; the stop rule, calibrated on thin plates, stops a solid early): the L 0.973 in
    5 views, and 0.943 after 10 once the scan's ICP was rounded (a last-bit change that moves this
    chaotic scan), the U 0.891 after 10 (what is left: the 30 mm in the hand, left out of the
    decisions, and the faces still unseen; bench/scan.py --parts --brackets 10 for ten seeds)."""
    o3d.io.write_triangle_mesh(str(tmp_path / "bracket.stl"), plates.bracket(legs))
    result, events = run_scan(tmp_path, {"plate": str(tmp_path / "bracket.stl"), "stop": "coverage"})
    coverage = events[-1]["coverage"]
    assert coverage[-1] >= least and coverage[-1] > coverage[0] + 0.3 and len(coverage) <= 10
    if coverage[-1] >= 0.95:
        assert result.status == "SUCCESS", result.message
    else:  # the tree says how far it got
        assert result.exit_code == 1 and result.message.endswith(f"coverage {coverage[-1]:.3f} < 0.95")
        assert len(coverage) == 10
    assert all(d["gain"] > 0 for d in of(events, "decision"))  # every decision still saw something to gain


def test_nbv_the_arm_carries_the_camera_round_a_plate_on_a_stand(tmp_path):
    result, events = run_scan(tmp_path, {"mode": "nbv", "plate": "cfp:1"})
    assert result.status == "SUCCESS", result.message
    figures = events[-1]
    assert figures["coverage_sim"] >= 0.95 and figures["views"] >= 2 and figures["chamfer_mm_sim"] < 3.0
    decisions = of(events, "decision")
    assert decisions and all(d["gain"] > 0 and d["candidates"] >= 1 for d in decisions)
    moved = [e for e in events if e.get("node", "").endswith("MoveToCandidate") and e["status"] == "SUCCESS"]
    assert len(moved) == figures["views"] - 1  # each view after the first from where the arm took the camera


def test_the_tree_and_the_skill_loop_choose_the_same_first_configuration(tmp_path):
    """The loop's decision step (skills/scan/scanning.py: confidence without the regions in the
    fingers, Ω in the hand within the cell's collision world, next configurations from the arm's
    configuration), given the first view the tree registered, ranks the candidates the tree
    moved by: its actions lose nothing of the skills' decision."""
    from shokunin.scene import collision_world, load_scene
    from shokunin.skills.motion.robot import Robot
    from shokunin.skills.scan import pcn, scanning
    from shokunin.skills.scan.nbv import HeldPlate

    spec = load_tree("scan", {"plate": "cfp:1", "max_views": 1, "output": str(tmp_path / "plate.ply")})
    spec = dataclasses.replace(spec, result=("cloud", "directions", "hand_T_plate", "view", "candidates"))
    state = run_tree(spec, stream=io.StringIO(), resources=Cell.for_tree(spec, rate=None), timeout_s=600).figures
    cloud, hand_T_plate, q = state["cloud"], state["hand_T_plate"], state["view"].q
    assert len(cloud) > 1000 and len(state["directions"]) == 1 and len(state["candidates"]) == 3

    scene, robot = load_scene("plate_nbc"), Robot("xarm7")
    completed, found = scanning.confidence(pcn.load(), cloud, hand_T_plate.inverse().translation)
    held = HeldPlate(robot, scene.camera, hand_T_plate)
    world = collision_world(scene, robot)
    rng = np.random.default_rng(0)  # the proposed method draws nothing
    chosen = scanning.decide_configurations(
        "proposed", completed, found, cloud, held, world, q, state["directions"], rng, count=3
    )
    assert len(chosen) == 3
    for (loop_q, loop_gain), tree in zip(chosen, state["candidates"]):
        assert np.allclose(loop_q, tree.q, atol=1e-9) and loop_gain == pytest.approx(tree.gain)
