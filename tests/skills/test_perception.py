"""Perception: background removal, clustering, registration (eq. 3.1 templates) and in-hand
estimation (eq. 3.2) recover known poses from the simulated scanner's clouds."""

import numpy as np
import pinocchio as pin
import pytest

from shokunin.scene import load_scene
from shokunin.skills.draw import perception
from shokunin.skills.draw.drawing import show_poses
from shokunin.skills.geometry.meshes import RobotMeshes, pen_mesh, placed, shape_mesh
from shokunin.skills.geometry.scanner import Scanner
from shokunin.skills.motion.grasps import pen_grasps
from shokunin.skills.motion.kinematics import solve_ik
from shokunin.skills.motion.robot import Robot

SCENE = load_scene("cylinder")
CAMERA = SCENE.camera
SCANNER = Scanner(CAMERA)
EYE = CAMERA.pose.translation
FIXTURES = [placed(shape_mesh(o.shape), o.pose) for o in SCENE.objects if o.role != "surface"]
PEN = SCENE.pens[0]
PEN_MESH = pen_mesh(PEN.length, PEN.radius, PEN.tip_length)
SEEDS = tuple(range(6))  # enough trials that the comparison of templates is not noise


def axis_angle_deg(a: pin.SE3, b: pin.SE3) -> float:
    """The angle between the models' z axes: the pen's and the standing cylinder's symmetry axis."""
    return float(np.degrees(np.arccos(np.clip(a.rotation[:, 2] @ b.rotation[:, 2], -1.0, 1.0))))


def jittered(pose: pin.SE3, rng: np.random.Generator, shift: float = 0.005, turn_deg: float = 5.0) -> pin.SE3:
    turn = pin.utils.rotate("z", np.radians(rng.uniform(-turn_deg, turn_deg)))
    return pin.SE3(turn @ pose.rotation, pose.translation + np.r_[rng.uniform(-shift, shift, 2), 0.0])


def scan_cell(seed: int):
    """The cell with the surface and pens displaced from their scene poses: the scanner's cloud
    (world) and each object's (mesh, nominal, true pose)."""
    rng = np.random.default_rng(seed)
    objects = {"surface": (shape_mesh(SCENE.surface.shape), SCENE.surface.pose)}
    objects |= {pen.name: (pen_mesh(pen.length, pen.radius, pen.tip_length), pen.pose) for pen in SCENE.pens}
    truth = {name: (mesh, nominal, jittered(nominal, rng)) for name, (mesh, nominal) in objects.items()}
    meshes = FIXTURES + [placed(mesh, true) for mesh, _, true in truth.values()]
    return CAMERA.to_world(SCANNER.scan(meshes, rng)), truth


@pytest.fixture(scope="module")
def cells():
    return {seed: scan_cell(seed) for seed in SEEDS}


@pytest.fixture(scope="module")
def detections(cells):
    """Each object of each cell detected with the uneven (eq. 3.1) and the even template."""
    found = {}
    for seed, (cloud, truth) in cells.items():
        parts = perception.clusters(perception.remove_background(cloud, EYE, FIXTURES))
        for name, (mesh, nominal, true) in truth.items():
            cluster = perception.cluster_of(parts, mesh, nominal, name)
            for even in (False, True):
                found[seed, name, even] = (perception.detect(mesh, cluster, nominal, EYE, even=even, seed=seed), true)
    return found


def test_background_removal_leaves_one_cluster_per_object(cells):
    cloud, truth = cells[0]
    foreground = perception.remove_background(cloud, EYE, FIXTURES)
    assert len(foreground) < 0.1 * len(cloud)  # the table and the tray were most of the view
    parts = perception.clusters(foreground)
    assert len(parts) == 1 + len(SCENE.pens)  # the surface and each pen
    for name, (mesh, nominal, true) in truth.items():
        cluster = perception.cluster_of(parts, mesh, nominal, name)
        near = perception.without(cluster, [placed(mesh, true)], 0.002)
        assert len(near) < 0.02 * len(cluster), f"{name}'s cluster holds {len(near)} points off the {name}"


def test_detection_recovers_displaced_surface_and_pens(detections):
    for (seed, name, even), (found, true) in detections.items():
        if even:
            continue
        position = np.linalg.norm(found.pose.translation - true.translation)
        assert position < (0.0015 if name == "surface" else 0.0025), f"{name} seed {seed}: {position * 1e3:.2f} mm"
        assert axis_angle_deg(found.pose, true) < 0.5, f"{name} seed {seed}"
        assert found.fitness > perception.MIN_FITNESS


def test_uneven_template_registers_the_surface_at_least_as_precisely_as_even(detections):
    """On the drawing surface (a 100 mm cylinder, its top and the side the camera sees) eq. 3.1's
    template matches better. (On the pens it does not: the tip and end that fix a pen along its
    axis get fewer template points, see bench/perception.py and docs/draw-skills.md.)"""

    def surface(even: bool, measure) -> float:
        return float(np.mean([measure(*detections[seed, "surface", even]) for seed in SEEDS]))

    def position(found, true) -> float:
        return np.linalg.norm(found.pose.translation - true.translation)

    def tilt(found, true) -> float:
        return axis_angle_deg(found.pose, true)

    assert surface(False, position) <= surface(True, position)
    assert surface(False, tilt) <= surface(True, tilt)
    for seed in SEEDS:  # the template looks like the scan: more of it finds the cloud
        assert detections[seed, "surface", False][0].fitness > detections[seed, "surface", True][0].fitness + 0.1


def test_global_search_finds_a_pen_far_from_any_guess():
    rng = np.random.default_rng(7)
    nominal = pin.SE3(pin.utils.rotate("z", np.radians(20)) @ PEN.pose.rotation, np.array([0.36, 0.0, 0.005]))
    true = pin.SE3(pin.utils.rotate("z", np.radians(70)) @ nominal.rotation, nominal.translation + [0.03, -0.04, 0.0])
    cloud = CAMERA.to_world(SCANNER.scan([placed(PEN_MESH, true)], rng))
    found = perception.register(perception.view_template(PEN_MESH, nominal, EYE), cloud)
    assert np.linalg.norm(found.pose.translation - true.translation) < 0.003
    assert axis_angle_deg(found.pose, true) < 1.0


def test_a_model_that_is_not_in_its_cluster_fails_with_the_reason(cells):
    cloud, truth = cells[0]
    parts = perception.clusters(perception.remove_background(cloud, EYE, FIXTURES))
    surface_mesh = truth["surface"][0]
    pen_cluster = perception.cluster_of(parts, PEN_MESH, PEN.pose, "black pen")
    with pytest.raises(perception.PerceptionError, match="surface does not match its cluster"):
        perception.detect(surface_mesh, pen_cluster, PEN.pose, EYE, what="surface")
    far = pin.SE3(np.eye(3), np.array([0.0, 0.4, 0.0]))
    with pytest.raises(perception.PerceptionError, match="no cluster within .* where the red pen should be"):
        perception.cluster_of(parts, PEN_MESH, far, "red pen")


def test_in_hand_estimation_corrects_the_pen_pose_by_eq_3_2():
    robot = Robot("ur3")
    links = RobotMeshes(robot)
    grasp = next(g for g in pen_grasps(PEN.length, 2 * PEN.radius) if g.name == "z-40mm_a+0")
    shown = show_poses(CAMERA.pose, PEN.length)[0] * grasp.object_T_tcp  # the best view: level, held from below
    q = solve_ik(robot, shown, robot.home, rng=np.random.default_rng(0)).q
    tcp = robot.fk(q)
    expected = grasp.object_T_tcp.inverse()
    statics = [placed(shape_mesh(o.shape), o.pose) for o in SCENE.objects]
    for seed in SEEDS:
        rng = np.random.default_rng(seed)
        tilt = pin.utils.rotate("x", np.radians(rng.uniform(-10, 10))) @ pin.utils.rotate(
            "y", np.radians(rng.uniform(-10, 10))
        )
        true = expected * pin.SE3(tilt, np.r_[0.0, 0.0, rng.uniform(-0.01, 0.01)])  # slipped in the fingers
        cloud = CAMERA.to_world(SCANNER.scan(links.at(q) + statics + [placed(PEN_MESH, tcp * true)], rng))
        near_hand = perception.without(perception.crop_around(cloud, tcp, np.full(3, 0.2)), links.at(q))
        estimate, _ = perception.in_hand_pose(PEN_MESH, near_hand, tcp, expected, EYE, seed=seed, hand=links.at(q))
        end = np.array([0.0, 0.0, PEN.length])
        assert np.linalg.norm(expected.act(end) - true.act(end)) > 0.005  # the error to correct, at the pen's end
        assert np.linalg.norm(estimate.translation - true.translation) < 0.003, f"seed {seed}"
        assert axis_angle_deg(estimate, true) < 0.5, f"seed {seed}"
        turn = pin.log3(expected.rotation.T @ estimate.rotation)  # in the pen's frame
        assert abs(turn[2]) < 1e-9  # none about its own axis, which no view shows: the grasp's kept
