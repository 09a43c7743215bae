"""The simulated depth camera: a ray-cast cloud of the true scene, occluded by the robot and what
it holds, with a scanner's noise, missing points and outliers, and its injected faults."""

import numpy as np
import pinocchio as pin
import pytest

from shokunin.bus import BusClient, free_endpoint, open_session, points_from_reply
from shokunin.drivers.host import DriverHost
from shokunin.faults import load_faults
from shokunin.skills.motion.kinematics import solve_ik


def open_cell(tmp_path, faults=""):
    plan = None
    if faults:
        path = tmp_path / "faults.yaml"
        path.write_text("faults:\n" + faults)
        plan = load_faults(path)
    endpoint = free_endpoint()
    host = DriverHost([endpoint], scene="cylinder", faults=plan)
    client = BusClient(open_session(connect=[endpoint]))
    assert client.wait_alive("camera", 5.0)
    return host, client


@pytest.fixture()
def cell(tmp_path):
    host, client = open_cell(tmp_path)
    yield host, client
    shut(host, client)


def shut(host, client):
    client.close()
    client.session.close()
    host.close()


def capture_world(host, client):
    """A capture over the bus, in world coordinates."""
    points = points_from_reply(client.request("camera", "capture", timeout_s=10.0))
    pose = host.scene.camera.pose
    return points @ pose.rotation.T + pose.translation


def on_top(points, host, tolerance=0.0015):
    """The points on the cylinder's top face (50 mm radius, 50 mm up)."""
    centre = host.scene.surface.pose.translation
    radial = np.linalg.norm(points[:, :2] - centre[:2], axis=1)
    return points[(radial < 0.048) & (np.abs(points[:, 2] - (centre[2] + 0.025)) < tolerance)]


def test_a_capture_is_the_full_frame_cloud_of_the_true_scene_with_scanner_noise(cell):
    host, client = cell
    reply = client.request("camera", "capture", timeout_s=10.0)
    assert (reply["width"], reply["height"], reply["frame"]) == (1032, 772, "camera")
    points = points_from_reply(reply)
    assert 0.8 * 1032 * 772 < len(points) <= 1032 * 772  # the table fills the frame; a few are missing
    world = capture_world(host, client)
    top = on_top(world, host)
    camera, centre = host.scene.camera.pose.translation, host.scene.surface.pose.translation
    area_px = np.pi * 0.048**2 * (1100 / (camera[2] - 0.05)) ** 2  # the top face's image area, seen from above
    assert 0.9 * area_px < len(top) < 1.02 * area_px
    assert np.std(top[:, 2]) == pytest.approx(0.0002, rel=0.2)  # the depth noise, 0.2 mm
    side = np.abs(np.linalg.norm(world[:, :2] - centre[:2], axis=1) - 0.05) < 0.001
    walls = side & (world[:, 2] > 0.005) & (world[:, 2] < 0.045)
    assert walls.sum() < 10, walls.sum()  # the walls are seen at a grazing angle: no points but a stray outlier or two


def test_the_arm_and_the_pen_it_holds_occlude_the_surface(cell):
    host, client = cell
    seen = len(on_top(capture_world(host, client), host))
    robot = host.arm.robot
    top = host.scene.surface.pose.translation + [0.0, 0.0, 0.025]
    sight = host.scene.camera.pose.translation - top
    above = pin.SE3(pin.utils.rotate("x", np.pi), top + sight * 0.25 / np.linalg.norm(sight))  # on the line of sight
    result = solve_ik(robot, above, robot.home)
    assert result.success
    across = pin.SE3(pin.utils.rotate("y", np.pi / 2), np.array([-0.07, 0.0, 0.0]))  # held across the fingers, level
    with host.arm.lock:
        host.arm.q = result.q
    host.world.held, host.world.in_hand = "black", across
    world = capture_world(host, client)
    hidden = len(on_top(world, host))
    assert hidden < 0.5 * seen  # the arm reaching over the surface, under the camera, hides most of it
    beside = solve_ik(robot, pin.SE3(pin.utils.rotate("x", np.pi), np.array([0.25, -0.05, 0.12])), robot.home)
    assert beside.success
    with host.arm.lock:
        host.arm.q = beside.q
    world = capture_world(host, client)
    tip = (robot.fk(beside.q) * host.world.in_hand).translation
    end = (robot.fk(beside.q) * host.world.in_hand * pin.SE3(np.eye(3), np.array([0.0, 0.0, 0.14]))).translation
    axis = (end - tip) / np.linalg.norm(end - tip)
    offset = world - tip
    along = offset @ axis
    radial = np.linalg.norm(offset - along[:, None] * axis, axis=1)
    on_pen = (along > 0.0) & (along < 0.14) & (np.abs(radial - 0.005) < 0.001)
    assert on_pen.sum() > 50  # the held pen is in the cloud where it really is


def test_occlusion_noise_and_drop_faults(tmp_path):
    target = [0.36, 0.0, 0.05]
    host, client = open_cell(
        tmp_path,
        (
            f"  - {{driver: camera, kind: occlusion, when: {{capture: 2}}, radius: 0.02, target: {target}}}\n"
            "  - {driver: camera, kind: noise, when: {capture: 3}, sigma_m: 0.002, outliers: 0.0}\n"
            "  - {driver: camera, kind: drop, when: {count: 4}}\n"
        ),
    )
    try:
        clear = capture_world(host, client)
        occluded = capture_world(host, client)
        noisy = capture_world(host, client)
        retried = client.request("camera", "capture", timeout_s=10.0)  # its frame dropped, the capture is sent again
        after = capture_world(host, client)
    finally:
        shut(host, client)

    camera = host.scene.camera.pose.translation
    distance = np.linalg.norm(camera - target)

    def near(points):
        """The points seen along rays within 10 mm of the target (at its distance)."""
        rays = (points - camera) / np.linalg.norm(points - camera, axis=1, keepdims=True)
        return points[np.linalg.norm(np.cross(rays, target - camera), axis=1) < 0.01]

    assert np.mean(np.abs(near(clear)[:, 2] - 0.05) < 0.002) > 0.99  # the surface is there (but for an outlier)
    depth = np.linalg.norm(near(occluded) - camera, axis=1)
    assert np.mean(np.abs(depth - (distance - 0.15)) < 0.005) > 0.99  # hidden by the disc 15 cm in front of it
    assert len(on_top(occluded, host)) < len(on_top(clear, host))
    assert np.std(on_top(noisy, host, tolerance=0.01)[:, 2]) == pytest.approx(0.002, rel=0.2)
    assert np.std(on_top(after, host)[:, 2]) == pytest.approx(0.0002, rel=0.2)  # noise for one capture only
    assert retried["capture"] == 5 and retried["count"] > 0
