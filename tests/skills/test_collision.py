"""Collision checks of hand-built scenes: touching against 1 mm apart, self, held objects, grasps."""

import numpy as np
import pinocchio as pin
import pytest

from shokunin.skills.motion.collision import CollisionWorld, box, cylinder, mesh, mesh_file
from shokunin.skills.motion.grasps import common_grasps, pen_grasps
from shokunin.skills.motion.kinematics import solve_ik
from shokunin.skills.motion.robot import Robot

DOWN = np.diag([1.0, -1.0, -1.0])  # tool z pointing down


@pytest.fixture()
def ur3_world():
    robot = Robot("ur3")
    return robot, CollisionWorld(robot)


def hand_down(robot, at):
    result = solve_ik(robot, pin.SE3(DOWN, np.asarray(at, float)), seed=np.array([0.0, -1.2, 1.4, -1.8, -1.57, 0.0]))
    assert result.success
    return result.q


def fingertip_height(robot, q):
    return robot.fk(q).translation[2] - robot.gripper.pad_depth


@pytest.mark.parametrize("gap,colliding", [(0.001, False), (-0.0005, True)])
def test_fingertips_touching_a_box_collide_and_one_millimetre_apart_do_not(ur3_world, gap, colliding):
    robot, world = ur3_world
    q = hand_down(robot, [0.3, 0.1, 0.2])
    top = fingertip_height(robot, q) - gap
    world.add("block", box([0.2, 0.2, 0.02]), pin.SE3(np.eye(3), np.array([0.3, 0.1, top - 0.01])))
    contact = world.collision(q)
    assert (contact is not None) is colliding
    if colliding:
        assert "block" in (contact.first, contact.second) and "hande_finger" in str(contact)
    distance, closest = world.distance(q, scene_only=True)
    assert distance == pytest.approx(gap, abs=2e-4)
    assert "block" in (closest.first, closest.second)


def test_self_collision_is_found_and_srdf_neighbours_are_not_checked(ur3_world):
    robot, world = ur3_world
    pairs = {tuple(sorted(p)) for p in world.checked_pairs()}
    assert ("shoulder_link_0", "upper_arm_link_0") not in pairs  # adjacent links, disabled by the SRDF
    assert robot.srdf_disabled
    folded = np.array([0.0, -1.57, 3.1, 0.0, 0.0, 0.0])  # forearm folded back onto the upper arm
    contact = world.collision(folded)
    assert contact is not None and world.kinds[contact.first] == world.kinds[contact.second] == "arm"
    assert world.collision(np.array([0.0, -1.57, 0.0, -1.57, 0.0, 0.0])) is None  # standing up


def test_a_held_object_collides_with_the_scene_unless_allowed(ur3_world):
    robot, world = ur3_world
    q = hand_down(robot, [0.3, -0.1, 0.25])
    world.attach("pen", cylinder(0.005, 0.14), pin.SE3(np.eye(3), np.array([0.0, 0.0, 0.05])))  # sticks out 0.12 m
    tip = robot.fk(q).translation[2] - 0.12
    world.add("paper", box([0.3, 0.3, 0.01]), pin.SE3(np.eye(3), np.array([0.3, -0.1, tip - 0.004])))
    contact = world.collision(q)
    assert contact is not None and {contact.first, contact.second} == {"pen", "paper"}
    world.allow("pen", "paper")
    assert world.collision(q) is None
    world.remove("pen")
    assert "pen" not in world.kinds


def pen_stroke(x0, count=10):
    """Pen poses (tip at the origin of the pen frame, body up) along a 5 cm stroke on y."""
    return [pin.SE3(np.eye(3), np.array([x0, y, 0.05])) for y in np.linspace(-0.025, 0.025, count)]


def reason_grasps(robot, wall_x):
    world = CollisionWorld(robot)
    world.attach(
        "pen", cylinder(0.005, 0.14), pin.SE3.Identity(), pin.SE3(np.eye(3), np.array([0.0, 0.0, 0.07]))
    )  # frame at the tip
    if wall_x is not None:
        world.add("wall", box([0.02, 0.6, 0.6]), pin.SE3(np.eye(3), np.array([wall_x, 0.0, 0.3])))
    seed = np.array([0.0, -1.2, 1.4, -1.8, -1.57, 0.0])
    return world, common_grasps(
        robot, world, pen_grasps(length=0.14, diameter=0.01), pen_stroke(0.30), seed, held="pen"
    )


def test_common_grasps_known_answer_with_a_wall_on_one_side():
    robot = Robot("ur3")
    assert len(pen_grasps(length=0.14, diameter=0.01)) == 42
    world, free = reason_grasps(robot, None)
    assert free.plans and len(free.plans) + len(free.rejections) == 42
    travel = [plan.joint_travel for plan in free.plans]
    assert travel == sorted(travel)
    for plan in free.plans:
        world.regrasp("pen", plan.grasp.object_T_tcp.inverse())
        for q, pose in zip(plan.configurations, pen_stroke(0.30)):
            assert np.allclose(robot.fk(q).translation, (pose * plan.grasp.object_T_tcp).translation, atol=1e-4)
            assert world.collision(q) is None
    # Every grasp approaches the pen from its -x side (±45°), where the robot stands: a wall
    # beyond the pen changes nothing, the same wall between robot and pen blocks every grasp.
    _, beyond = reason_grasps(robot, 0.35)
    assert [p.grasp.name for p in beyond.plans] == [p.grasp.name for p in free.plans]
    _, between = reason_grasps(robot, 0.23)
    assert not between.plans
    by_wall = [r for r in between.rejections if r.grasp in {p.grasp.name for p in free.plans}]
    assert sum(r.reason == "collision" and "wall" in r.detail for r in by_wall) >= len(by_wall) / 2


def test_a_grasp_is_rejected_at_the_first_pose_it_cannot_reach():
    robot = Robot("ur3")
    world = CollisionWorld(robot)
    seed = np.array([0.0, -1.2, 1.4, -1.8, -1.57, 0.0])
    stroke = pen_stroke(0.30, 4)
    common = {p.grasp.name for p in common_grasps(robot, world, pen_grasps(0.14, 0.01), stroke, seed).plans}
    assert common
    too_far = stroke + [pin.SE3(np.eye(3), np.array([1.5, 0.0, 0.05]))]
    found = common_grasps(robot, world, pen_grasps(0.14, 0.01), too_far, seed)
    assert not found.plans
    assert {(r.grasp, r.pose_index, r.reason) for r in found.rejections if r.grasp in common} == {
        (name, 4, "unreachable") for name in common
    }


def test_broadphase_check_agrees_with_checking_every_pair(ur3_world):
    robot, world = ur3_world
    world.add("table", box([1.5, 1.5, 0.02]), pin.SE3(np.eye(3), np.array([0.0, 0.0, -0.0101])))
    world.attach("pen", cylinder(0.005, 0.14), pin.SE3(np.eye(3), np.array([0.0, 0.0, 0.05])))
    rng = np.random.default_rng(3)
    verdicts = []
    for _ in range(300):
        q = robot.random_configuration(rng)
        every_pair = pin.computeCollisions(robot.model, world.data, world.geometry, world.geometry_data, q, False)
        verdicts.append(every_pair)
        assert world.in_collision(q) == every_pair
    assert 0.1 < np.mean(verdicts) < 0.9  # both kinds of configuration were seen


def test_a_held_object_collides_with_the_arm_holding_it(ur3_world):
    robot, world = ur3_world
    world.attach(
        "plate", box([0.02, 0.02, 0.6]), pin.SE3(np.eye(3), np.array([0.0, 0.0, -0.3]))
    )  # reaches back past the wrist
    q = np.array([0.0, -1.57, 0.0, -1.57, 0.0, 0.0])
    contact = world.collision(q)
    assert contact is not None and "plate" in (contact.first, contact.second)
    other = contact.second if contact.first == "plate" else contact.first
    assert world.kinds[other] == "arm"


def test_scene_only_distance_measures_against_the_scene(ur3_world):
    robot, world = ur3_world
    world.add("far_box", box([0.1, 0.1, 0.1]), pin.SE3(np.eye(3), np.array([0.0, 0.8, 0.3])))
    q = np.array([0.0, -1.57, 0.0, -1.57, 0.0, 0.0])
    distance, closest = world.distance(q, scene_only=True)
    assert "far_box" in (closest.first, closest.second) and distance > 0.3
    assert world.distance(q)[0] < distance  # the arm is nearer to itself than to the box


def test_meshes_from_arrays_and_files_collide_like_the_primitive(ur3_world, tmp_path):
    robot, world = ur3_world
    q = hand_down(robot, [0.3, 0.1, 0.2])
    top = fingertip_height(robot, q)
    corners = np.array([[x, y, z] for x in (-0.1, 0.1) for y in (-0.1, 0.1) for z in (-0.02, 0.0)])
    faces = np.array(
        [
            [0, 1, 3],
            [0, 3, 2],
            [4, 6, 7],
            [4, 7, 5],
            [0, 4, 5],
            [0, 5, 1],
            [2, 3, 7],
            [2, 7, 6],
            [0, 2, 6],
            [0, 6, 4],
            [1, 5, 7],
            [1, 7, 3],
        ]
    )
    (tmp_path / "slab.stl").write_text(
        "solid slab\n"
        + "".join(
            "facet normal 0 0 0\nouter loop\n"
            + "".join(f"vertex {x} {y} {z}\n" for x, y, z in corners[f] * 1000)
            + "endloop\nendfacet\n"
            for f in faces
        )
        + "endsolid slab\n"
    )
    for name, shape in (
        ("array_slab", mesh(corners, faces)),
        ("file_slab", mesh_file(tmp_path / "slab.stl", scale=0.001)),
    ):
        world.add(name, shape, pin.SE3(np.eye(3), np.array([0.3, 0.1, top + 0.0005])))  # top 0.5 mm into the fingers
        assert world.collision(q) is not None
        world.remove(name)
        world.add(name, shape, pin.SE3(np.eye(3), np.array([0.3, 0.1, top - 0.001])))
        assert world.collision(q) is None
        assert world.distance(q, scene_only=True)[0] == pytest.approx(0.001, abs=2e-4)
        world.remove(name)


@pytest.mark.parametrize("arm", ["xarm7", "panda"])
def test_other_arms_get_a_working_collision_world(arm):
    robot = Robot(arm)
    world = CollisionWorld(robot)
    world.add("table", box([1.5, 1.5, 0.02]), pin.SE3(np.eye(3), np.array([0.0, 0.0, -0.0101])))
    rng = np.random.default_rng(5)
    verdicts = [world.collision(robot.random_configuration(rng)) for _ in range(100)]
    assert 0.3 < sum(v is None for v in verdicts) / 100 < 1.0
    assert any(v is not None and "table" in str(v) for v in verdicts)


def test_a_pen_turning_a_quarter_round_at_once_is_a_discontinuity():
    robot = Robot("ur3")
    world = CollisionWorld(robot)
    stroke = pen_stroke(0.30, 4)
    spun = [pose * pin.SE3(pin.utils.rotate("z", np.pi / 2), np.zeros(3)) for pose in pen_stroke(0.30, 4)]
    seed = np.array([0.0, -1.2, 1.4, -1.8, -1.57, 0.0])
    found = common_grasps(robot, world, pen_grasps(0.14, 0.01), stroke + spun, seed)
    assert not found.plans
    assert any(r.reason == "discontinuity" and r.pose_index == 4 for r in found.rejections)


def test_closing_the_fingers_moves_their_geometry(ur3_world):
    robot, world = ur3_world
    q = hand_down(robot, [0.3, 0.1, 0.2])
    tcp = robot.fk(q)
    world.add("between", box([0.004, 0.02, 0.004]), tcp * pin.SE3(np.eye(3), np.zeros(3)))  # 20 mm wide across the jaw
    assert world.collision(q) is None  # open 50 mm: the fingers are 15 mm clear on each side
    world.set_opening(0.010)
    contact = world.collision(q)
    assert contact is not None and "hande_finger" in str(contact)
    world.set_opening(0.050)
    assert world.collision(q) is None


def test_a_batch_of_configurations_gets_the_answers_each_alone_gets_as_the_world_changes(ur3_world):
    """in_collision_batch (one call into pinocchio, a path's dense re-check) and
    any_in_collision (an edge's check, stopping at the first) agree with in_collision state by
    state, before and after the world changes: an object added, a pen attached and regrasped,
    the fingers opened."""
    robot, world = ur3_world
    rng = np.random.default_rng(3)
    states = np.array([robot.random_configuration(rng) for _ in range(300)])

    def agree() -> float:
        alone = np.array([world.in_collision(q) for q in states])
        assert np.array_equal(world.in_collision_batch(states), alone)
        for chunk in np.array_split(np.arange(len(states)), 30):  # stopping at the first: each 10's answer
            assert world.any_in_collision(states[chunk]) == alone[chunk].any()
        return float(alone.mean())

    before = agree()
    world.add("pillar", box((0.1, 0.1, 0.6)), pin.SE3(np.eye(3), np.array([0.25, 0.0, 0.3])))
    assert agree() > before  # the pillar is in the way of some
    world.attach("pen", cylinder(0.006, 0.14), pin.SE3.Identity())
    with_pen = agree()
    world.regrasp("pen", pin.SE3(np.eye(3), np.array([0.0, 0.0, 0.1])))
    world.set_opening(0.0)
    agree()
    assert with_pen >= before
    assert world.in_collision_batch(np.zeros((0, robot.nq))).shape == (0,)
