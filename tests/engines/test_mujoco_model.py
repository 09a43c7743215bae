"""The MuJoCo cell (shokunin/engines/mujoco): every shipped scene's model compiles, and its
physics does what the drivers will rely on. Simulated time only."""

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from shokunin.drivers.world import TrueMeshes, TrueWorld
from shokunin.engines.mujoco.mjcf import CAMERA, PEN_MASS, cell_model
from shokunin.engines.mujoco.physics import MujocoCell
from shokunin.runtime.clock import STEP_S
from shokunin.scene import SCENES, Pen, load_scene
from shokunin.skills.geometry.raycast import raycast
from shokunin.skills.motion.robot import Robot

SHIPPED = sorted(path.stem for path in SCENES.glob("*.yaml"))


@pytest.mark.parametrize("name", SHIPPED)
def test_every_shipped_scene_compiles(name):
    scene = load_scene(name)
    model, ids = cell_model(scene)
    assert model.opt.timestep == STEP_S
    assert len(ids.arm_qpos) == len(ids.arm_actuators) == len(ids.arm_joints) > 0
    assert set(ids.bodies) == {pen.name for pen in scene.pens} | ({scene.part.name} if scene.part else set())
    assert ids.camera == mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, CAMERA) >= 0
    for obj in scene.objects:
        assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, obj.name) >= 0


# The physics: the draw cell's arm, its hand pointing down over a clear part of the table -----------

CLEAR = pin.SE3(np.diag([1.0, -1.0, -1.0]), np.array([0.3, 0.2, 0.2]))  # tcp: tool axis down, 200 mm up
TILT = np.radians(25.0)  # a held pen's tilt: its tip 30 mm under the tcp, 63 mm back (the hand's body clear above)


@pytest.fixture(scope="module")
def draw_scene():
    return load_scene("cylinder")


def solve(cell: MujocoCell, tcp: pin.SE3, q: np.ndarray, iterations: int = 1) -> np.ndarray:
    """The arm's joints that put the tcp at ``tcp``, from ``q`` (Gauss–Newton on MuJoCo's own
    kinematics, in a scratch state)."""
    model, ids = cell.model, cell.ids
    data = mujoco.MjData(model)
    for _ in range(iterations):
        data.qpos[ids.arm_qpos] = q
        mujoco.mj_forward(model, data)
        rotation, position = data.site_xmat[ids.tcp_site].reshape(3, 3), data.site_xpos[ids.tcp_site]
        error = np.concatenate([tcp.translation - position, rotation @ pin.log3(rotation.T @ tcp.rotation)])
        linear, angular = np.zeros((3, model.nv)), np.zeros((3, model.nv))
        mujoco.mj_jacSite(model, data, linear, angular, ids.tcp_site)
        q = q + np.linalg.lstsq(np.vstack([linear, angular])[:, ids.arm_dofs], error, rcond=None)[0]
    return q


def held_pen(scene, tilt: float = 0.0) -> tuple[MujocoCell, Pen]:
    """The draw cell with its black pen in the closed fingers at CLEAR, across them (along tcp x,
    its middle at the tcp) tilted ``tilt`` about the pads' axis, tip down: put there and held
    until the fingers touch it (a hand-over), then left to the grip for 0.2 s."""
    cell = MujocoCell(scene)
    cell.reset(solve(cell, CLEAR, cell.arm_q(), iterations=50))
    pen = scene.pen("black")
    axis = np.array([np.cos(tilt), 0.0, -np.sin(tilt)])  # tip to back end, in the tcp frame (+z down): rising
    rotation = np.column_stack([np.cross([0.0, 1.0, 0.0], axis), [0.0, 1.0, 0.0], axis])
    in_hand = pin.SE3(rotation, -pen.length / 2 * axis)  # its middle at the tcp, its tip below
    cell.set_grip(True)
    while cell.finger_width() > 2 * pen.radius + 0.0005:
        cell.set_body_pose(pen.name, cell.tcp_pose() * in_hand)
        cell.step()
    run(cell, 0.2)
    return cell, pen


def run(cell: MujocoCell, seconds: float) -> None:
    for _ in range(round(seconds / STEP_S)):
        cell.step()


def pen_angle(cell: MujocoCell, pen: Pen) -> float:
    """The held pen's tilt about the pads' axis (tcp y), rad: its tip's side down."""
    axis = cell.in_hand(pen.name).rotation[:, 2]
    return float(np.arctan2(-axis[2], axis[0]))


def world_force(cell: MujocoCell) -> np.ndarray:
    force, _ = cell.wrench()
    return cell.flange_pose().rotation @ force


def test_the_arm_is_pinocchios(draw_scene):
    cell, robot = MujocoCell(draw_scene), Robot(draw_scene.arm)
    for q in (robot.home, robot.home + 0.3, robot.home - 0.5):
        cell.reset(q)
        assert np.allclose(cell.tcp_pose().homogeneous, robot.fk(q).homogeneous, atol=1e-9)
        assert np.allclose(cell.flange_pose().homogeneous, robot.fk(q, "flange").homogeneous, atol=1e-9)


@pytest.mark.parametrize("name, step", [("cylinder", -0.2), ("bend", 0.2)])  # the ur3, the xarm7: clear of the table
def test_the_arm_tracks_a_step_through_its_servos(name, step):
    cell = MujocoCell(load_scene(name))
    start = cell.arm_q()
    cell.set_arm_target(start + step)
    cell.step()
    moved = np.abs(cell.arm_q() - start)
    assert np.all(moved > 0) and np.all(moved < 0.01)  # where it is, not where it was told
    run(cell, 1.0 - STEP_S)
    assert np.abs(cell.arm_q() - (start + step)).max() < 1e-3
    assert np.abs(cell.arm_qd()).max() < 0.01


def test_a_held_pen_stays_put_in_the_hand_while_the_arm_moves(draw_scene):
    cell, pen = held_pen(draw_scene)
    assert 2 * pen.radius - 0.001 < cell.finger_width() < 2 * pen.radius
    before, start = cell.in_hand(pen.name), cell.arm_q()
    goal = start + np.array([0.6, -0.3, 0.3, 0.3, 0.4, 0.8])
    for k in range(500):  # 1 s, a smooth start and stop, then 0.2 s still
        cell.set_arm_target(start + (goal - start) * (0.5 - 0.5 * np.cos(np.pi * min(k / 400, 1.0))))
        cell.step()
    assert np.linalg.norm(cell.body_pose(pen.name).translation - cell.tcp_pose().translation) > 0.0  # it went along
    after = cell.in_hand(pen.name)
    assert np.linalg.norm(after.translation - before.translation) < 0.001
    assert np.degrees(np.linalg.norm(pin.log3(before.rotation.T @ after.rotation))) < 0.5


def test_the_wrist_reads_the_held_pens_weight(draw_scene):
    cell = MujocoCell(draw_scene)
    cell.reset(solve(cell, CLEAR, cell.arm_q(), iterations=50))
    assert np.allclose(cell.wrench()[0], 0.0, atol=1e-9)  # tared: the gripper's own weight is not read
    cell, pen = held_pen(draw_scene)
    weight = PEN_MASS * 9.81
    force, torque = cell.wrench()
    assert np.allclose(
        force, [0.0, 0.0, weight], atol=0.01 * weight
    )  # the flange's z points down: the weight pulls along it
    assert np.allclose(world_force(cell), [0.0, 0.0, -weight], atol=0.01 * weight)


def press(cell: MujocoCell, pen: Pen, force: float, hold: float = 1.0) -> float:
    """Lower the hand, its orientation kept, until the held pen's tip presses the table with
    ``force`` (N, read at the wrist: a force-mode loop), and hold that for ``hold`` s: the pen's
    in-hand angle (rad) it turned by."""
    start, tcp, q = pen_angle(cell, pen), cell.tcp_pose(), cell.arm_q()
    touched = None
    while touched is None or cell.time < touched + hold:
        up = world_force(cell)[2]
        if touched is None and up > force / 2:
            touched = cell.time
        speed = np.clip(0.02 * (force - up), -0.05, 0.05)  # m/s down
        tcp = pin.SE3(tcp.rotation, tcp.translation - [0.0, 0.0, speed * STEP_S])
        q = solve(cell, tcp, q)
        cell.set_arm_target(q)
        cell.step()
        assert cell.time < 10.0, "the tip never reached the table"
    return pen_angle(cell, pen) - start


def table_force_on(cell: MujocoCell, pen: Pen) -> np.ndarray:
    """The table's contact force on the pen (world, N), from MuJoCo's contacts."""
    model, data = cell.model, cell.data
    table = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "table")
    body = cell.ids.bodies[pen.name]
    total = np.zeros(3)
    for index, contact in enumerate(data.contact[: data.ncon]):
        pair = (contact.geom1, contact.geom2)
        if table in pair and body in (model.geom_bodyid[pair[0]], model.geom_bodyid[pair[1]]):
            local = np.zeros(6)
            mujoco.mj_contactForce(model, data, index, local)
            world = contact.frame.reshape(3, 3).T @ local[:3]  # on geom2, along the normal from geom1
            total += world if contact.geom2 != table else -world
    return total


def test_a_light_press_holds_the_pen_and_the_wrist_reads_it(draw_scene):
    cell, pen = held_pen(draw_scene, TILT)
    turned = press(cell, pen, 5.0)
    assert abs(np.degrees(turned)) < 0.2
    on_pen = table_force_on(cell, pen)
    assert on_pen[2] == pytest.approx(5.0 + PEN_MASS * 9.81, abs=0.5)
    assert np.allclose(world_force(cell), on_pen - [0.0, 0.0, PEN_MASS * 9.81], atol=0.5)


def test_a_hard_press_turns_the_pen_in_the_fingers(draw_scene):
    cell, pen = held_pen(draw_scene, TILT)
    turned = press(cell, pen, 45.0)
    assert np.degrees(turned) < -3.0  # its tip pushed up: it turns flatter


# The camera -----------------------------------------------------------------------------------


def test_the_depth_render_is_the_native_ray_cast(draw_scene):
    """The scene's camera in MuJoCo sees what the native camera's ray cast (TrueMeshes) does, at
    its resolution: the same depth within a few mm and the same object on nearly every pixel
    (edges, the cylinder's facets and the pens' tips drawn at another tessellation differ)."""
    cell, robot = MujocoCell(draw_scene), Robot(draw_scene.arm)
    meshes, _ = TrueMeshes(TrueWorld(draw_scene), robot).at(cell.arm_q())
    camera = draw_scene.camera
    hits = raycast(meshes, camera, unit=False)  # t: the depth along the optical axis
    native = np.full(camera.width * camera.height, np.nan)
    native[hits.pixels] = hits.t
    view = cell.view()
    assert view.depth.shape == (camera.height, camera.width)
    assert np.allclose(view.camera.pose.homogeneous, camera.pose.homogeneous, atol=1e-9)
    depth = view.depth.ravel()
    both = np.isfinite(native) & np.isfinite(depth)
    assert both.sum() > 0.95 * len(native)
    error = np.abs(depth[both] - native[both])
    assert np.median(error) < 1e-4 and np.percentile(error, 99) < 0.003
    assert np.mean(error < 0.005) > 0.995
    rays = view.rays[hits.pixels]
    hit_points = rays[:, :3] + rays[:, 3:] * depth[hits.pixels, None]  # the hit points, as the depths
    points = np.linalg.norm(hit_points - hits.points, axis=1)
    assert np.median(points) < 1e-4 and np.percentile(points, 99) < 0.003
    names = [g.name for g in robot.geometry.geometryObjects] + [o.name for o in draw_scene.objects]
    names += [pen.name for pen in draw_scene.pens]
    seen = [mujoco.mj_id2name(cell.model, mujoco.mjtObj.mjOBJ_GEOM, g) or "" for g in view.geoms[hits.pixels]]
    same = [names[mesh] == name or name == f"{names[mesh]}_tip" for mesh, name in zip(hits.mesh, seen)]
    assert np.mean(same) > 0.995
