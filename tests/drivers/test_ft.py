"""The contact model and the simulated F/T sensor: pressing, losing contact and sliding show up
in the wrench as the thesis describes."""

import numpy as np
import pinocchio as pin
import pytest
from support import Lockstep

from shokunin.drivers.ft import FRICTION, STIFFNESS
from shokunin.faults import load_faults
from shokunin.skills.geometry.contact import contact_force, signed_distance
from shokunin.skills.motion.kinematics import solve_ik


@pytest.mark.parametrize(
    "kind,size,point,distance,normal",
    [
        ("box", {"x": 0.1, "y": 0.1, "z": 0.1}, [0.06, 0.0, 0.0], 0.01, [1, 0, 0]),
        ("box", {"x": 0.1, "y": 0.1, "z": 0.1}, [0.0, 0.0, 0.049], -0.001, [0, 0, 1]),
        ("cylinder", {"radius": 0.05, "length": 0.05}, [0.0, 0.052, 0.0], 0.002, [0, 1, 0]),
        ("cylinder", {"radius": 0.05, "length": 0.05}, [0.0, 0.0, 0.024], -0.001, [0, 0, 1]),
        ("sphere", {"radius": 0.05}, [0.03, 0.0, 0.04], 0.0, [0.6, 0, 0.8]),
        ("sphere_cap", {"radius": 0.08, "height": 0.04}, [0.0, 0.0, 0.042], 0.002, [0, 0, 1]),
    ],
)
def test_signed_distance_known_answers(kind, size, point, distance, normal):
    d, n = signed_distance(kind, size, np.array(point))
    assert d == pytest.approx(distance, abs=1e-9) and np.allclose(n, normal)


def test_contact_force_is_a_spring_with_coulomb_friction():
    up = np.array([0.0, 0.0, 1.0])
    assert np.allclose(contact_force(-0.001, up, np.zeros(3), 5000, 0.3), 0.0)  # apart: nothing
    pressing = contact_force(0.001, up, np.zeros(3), 5000, 0.3)
    assert np.allclose(pressing, [0, 0, 5.0])
    sliding = contact_force(0.001, up, np.array([0.1, 0.0, 0.0]), 5000, 0.3)
    assert np.allclose(sliding, [-1.5, 0.0, 5.0])  # friction against the motion


@pytest.fixture()
def lockstep():
    """The cylinder cell in lockstep with the test: it waits on simulated time, whatever the load."""
    cell = Lockstep(scene="cylinder")
    yield cell
    cell.close()


@pytest.fixture()
def cell(lockstep):
    return lockstep.host, lockstep.client


PEN_IN_HAND = pin.SE3(
    pin.utils.rotate("x", np.pi), np.array([0.0, 0.0, 0.10])
)  # tip 10 cm past the tcp, body back through the hand


def pen_tip_at(host, xyz):
    """A configuration putting the held pen's tip at ``xyz``, the pen upright (tip down)."""
    robot = host.arm.robot
    pen_pose = pin.SE3(np.eye(3), np.array(xyz))  # pen z (tip to end) up
    result = solve_ik(robot, pen_pose * PEN_IN_HAND.inverse(), seed=robot.home)
    assert result.success
    return result.q


def test_pressing_the_surface_pushes_back_along_the_tool_axis_and_losing_it_drops_the_force(lockstep):
    host, client = lockstep.host, lockstep.client
    host.world.held, host.world.in_hand = "black", PEN_IN_HAND
    top = host.scene.surface.pose.translation[2] + 0.025
    pressing = pen_tip_at(host, [0.36, 0.0, top - 0.001])
    force, torque, contact = host.ft.wrench(pressing, 0.002)
    assert contact and np.linalg.norm(force) == pytest.approx(STIFFNESS * 0.001, rel=1e-3)
    assert force[2] == pytest.approx(-STIFFNESS * 0.001, rel=1e-3)  # along the tool axis, towards the flange
    assert np.linalg.norm(torque) < 1e-3  # pushed along the lever: no torque
    lifted = pen_tip_at(host, [0.36, 0.0, top + 0.005])
    force, _, contact = host.ft.wrench(lifted, 0.002)
    assert not contact and np.allclose(force, 0.0)
    with host.arm.lock:
        host.arm.q = pressing
    lockstep.advance(0.1)  # the sensor's states from the pressing arm
    measured = np.array(client.state("ft").message["force"])
    assert np.linalg.norm(measured - [0, 0, -5.0]) < 2.0  # the published wrench, with the sensor's noise


def test_sliding_while_pressing_adds_friction_and_a_torque_about_the_sensor(cell):
    host, _ = cell
    host.world.held, host.world.in_hand = "black", PEN_IN_HAND
    top = host.scene.surface.pose.translation[2] + 0.025
    first = pen_tip_at(host, [0.36, 0.0, top - 0.001])
    second = pen_tip_at(host, [0.36, 0.002, top - 0.001])  # 2 mm along +y in 2 ms: 1 m/s
    force, torque, _ = host.ft.wrench(second, 0.002, previous_q=first)
    flange = host.arm.robot.fk(second, "flange")
    friction_world = flange.rotation @ force
    assert friction_world[1] == pytest.approx(-FRICTION * STIFFNESS * 0.001, rel=0.05)  # against the sliding
    assert np.linalg.norm(torque) > 0.1  # friction at the tip, 0.24 m from the sensor


def test_force_mode_follows_the_path_holding_the_commanded_force(lockstep):
    host, client = lockstep.host, lockstep.client
    host.world.held, host.world.in_hand = "black", PEN_IN_HAND
    top = host.scene.surface.pose.translation[2] + 0.025
    start = pen_tip_at(host, [0.36, -0.01, top + 0.002])  # 2 mm above the surface
    with host.arm.lock:
        host.arm.q = start
    tcp = host.arm.robot.fk(start)
    path = [tcp.translation + [0.0, dy, 0.0] for dy in (0.0, 0.01, 0.02)]
    reply = client.request(
        "arm",
        "follow",
        {"positions": [p.tolist() for p in path], "orientation": tcp.rotation.tolist(), "speed": 0.02, "force": 3.0},
    )
    forces = []

    def done():  # sampling the axial force every 20 ms of simulated time on the way
        if client.state("arm").message["done"] >= reply["trajectory"]:
            return True
        with host.arm.lock:
            q = host.arm.q.copy()
        forces.append(-host.ft.wrench(q, 0.002)[0][2])
        return False

    lockstep.wait_until(done, simulated_s=5.0, step_s=0.02)
    assert client.state("arm").message["done"] >= reply["trajectory"], client.state("arm").message["error"]
    settled = forces[len(forces) // 2 :]
    assert np.mean(settled) == pytest.approx(3.0, abs=0.5)  # it found the surface and holds 3 N
    final_tip = (host.arm.robot.fk(host.arm.q) * PEN_IN_HAND).translation
    assert final_tip[1] == pytest.approx(0.01, abs=1e-3)  # it followed the path to its end
    assert final_tip[2] == pytest.approx(top - 3.0 / STIFFNESS, abs=3e-4)  # pressed 0.6 mm in, as the spring says


def test_force_mode_turns_the_tool_through_the_orientations_given_per_point(lockstep):
    host, client = lockstep.host, lockstep.client
    host.world.held, host.world.in_hand = "black", PEN_IN_HAND
    top = host.scene.surface.pose.translation[2] + 0.025
    start = pen_tip_at(host, [0.36, -0.01, top + 0.002])
    with host.arm.lock:
        host.arm.q = start
    tcp = host.arm.robot.fk(start)
    turns = [
        tcp.rotation @ pin.utils.rotate("z", np.radians(angle)) for angle in (0.0, 10.0, 20.0)
    ]  # about the tool axis
    path = [tcp.translation + [0.0, dy, 0.0] for dy in (0.0, 0.01, 0.02)]
    reply = client.request(
        "arm",
        "follow",
        {
            "positions": [p.tolist() for p in path],
            "orientation": tcp.rotation.tolist(),
            "orientations": [r.tolist() for r in turns],
            "speed": 0.02,
            "force": 3.0,
        },
    )
    lockstep.wait_until(lambda: client.state("arm").message["done"] >= reply["trajectory"], simulated_s=5.0)
    assert client.state("arm").message["done"] >= reply["trajectory"], client.state("arm").message["error"]
    final = host.arm.robot.fk(host.arm.q).rotation
    assert np.degrees(np.linalg.norm(pin.log3(turns[-1].T @ final))) < 0.5  # it ends turned 20°, as the last point says
    with pytest.raises(Exception, match="one 3 x 3 rotation per point"):
        client.request(
            "arm",
            "follow",
            {
                "positions": [p.tolist() for p in path],
                "orientation": tcp.rotation.tolist(),
                "orientations": [turns[0].tolist()],
                "speed": 0.02,
                "force": 3.0,
            },
        )


def test_force_mode_refuses_a_path_that_does_not_start_at_the_tool(cell):
    host, client = cell
    host.world.held, host.world.in_hand = "black", PEN_IN_HAND
    with pytest.raises(Exception, match="does not start at the tool"):
        client.request(
            "arm",
            "follow",
            {
                "positions": [[0.3, 0.0, 0.3], [0.3, 0.1, 0.3]],
                "orientation": np.eye(3).tolist(),
                "speed": 0.02,
                "force": 3.0,
            },
        )


# -- injected faults, each a change of the true world where the tip is when it fires ------------


def faulty_cell(tmp_path, text):
    """The cylinder cell in lockstep with the test, with ``text``'s faults."""
    path = tmp_path / "faults.yaml"
    path.write_text("faults:\n" + text)
    return Lockstep(scene="cylinder", faults=load_faults(path))


def draw_line(lockstep, length=0.03, speed=0.02, force=3.0, stroke=None):
    """Force-mode a straight line on the cylinder's top along +y, sampling the noise-free wrench
    (flange frame), contact and the published F/T state every 10 ms of simulated time as it goes."""
    host, client = lockstep.host, lockstep.client
    host.world.held, host.world.in_hand = "black", PEN_IN_HAND
    top = host.scene.surface.pose.translation[2] + 0.025
    start = pen_tip_at(host, [0.36, -0.015, top - force / STIFFNESS])
    with host.arm.lock:
        host.arm.q = start
    tcp = host.arm.robot.fk(start)
    path = [tcp.translation + [0.0, dy, 0.0] for dy in np.linspace(0.0, length, 16)]  # a point every 2 mm
    request = {
        "positions": [p.tolist() for p in path],
        "orientation": tcp.rotation.tolist(),
        "speed": speed,
        "force": force,
    }
    if stroke is not None:
        request["stroke"] = stroke
    reply = client.request("arm", "follow", request)
    samples = []

    def done():
        with host.arm.lock:
            q = host.arm.q.copy()
            force_now, torque_now, contact = host.ft.wrench(q, 0.002)
        tip = (host.arm.robot.fk(q) * host.world.in_hand).translation
        published = client.state("ft")
        samples.append((tip[1], force_now, torque_now, contact, published.message if published else None))
        state = client.state("arm")
        return state is not None and state.message["done"] >= reply["trajectory"] and not state.message["moving"]

    lockstep.wait_until(done, simulated_s=length / speed + 3.0, step_s=0.01)
    return samples


def line_with_fault(tmp_path, fault: str, **line):
    """A force-mode line drawn on a cell with ``fault`` injected: the host (its true world
    after the line) and the samples."""
    lockstep = faulty_cell(tmp_path, fault)
    try:
        return lockstep.host, draw_line(lockstep, **line)
    finally:
        lockstep.close()


def test_lost_surface_is_a_gap_where_the_stroke_point_is_and_the_axial_force_drops(tmp_path):
    host, samples = line_with_fault(
        tmp_path, "  - {driver: ft, kind: lost_surface, when: {stroke: 0, point: 5}, radius: 0.004}\n"
    )
    (gap,) = host.world.gaps
    assert gap.centre[1] == pytest.approx(-0.015 + 5 * 0.002, abs=0.0015)  # where point 5 is
    inside = [s for s in samples if 0 < s[0] - gap.centre[1] < 0.003]  # past where it fired, still in the gap
    before = [s for s in samples if s[0] < gap.centre[1] - 0.006]
    assert inside and not any(s[3] for s in inside)  # no contact in the gap
    assert (
        all(abs(s[1][2]) < 0.1 for s in inside) and np.mean([-s[1][2] for s in before[3:]]) > 2.0
    )  # the axial force drops


def test_blocked_puts_a_block_ahead_of_the_tip_and_the_lateral_force_rises(tmp_path):
    host, samples = line_with_fault(tmp_path, "  - {driver: ft, kind: blocked, when: {count: 1}, height: 0.004}\n")
    assert len(host.world.blocks) == 1
    lateral = [np.linalg.norm(s[1][:2]) for s in samples if s[3]]
    assert max(lateral) > 3 * np.median(lateral[:5]) and max(lateral) > 5.0  # it runs into the block


def test_in_hand_slip_turns_the_pen_against_the_motion_with_a_torque_about_the_opening_axis(tmp_path):
    fault = "  - {driver: ft, kind: in_hand_slip, when: {stroke: 3, point: 4}, angle_deg: 6, duration_s: 0.2}\n"
    host, samples = line_with_fault(tmp_path, fault, stroke=3)
    before, after = PEN_IN_HAND, host.world.in_hand
    turn = before.rotation.T @ after.rotation
    assert np.degrees(np.linalg.norm(pin.log3(turn))) == pytest.approx(6.0, abs=0.3)
    assert np.allclose(np.cross(pin.log3(after.rotation @ before.rotation.T), [0, 1, 0]), 0, atol=1e-6)  # about tcp y
    tip_shift = after.translation - before.translation  # in the tcp frame
    motion_in_tcp = host.arm.robot.fk(host.arm.q).rotation.T @ np.array([0.0, 1.0, 0.0])
    assert tip_shift @ motion_in_tcp < 0  # the tip trails the motion
    torques = [s[4]["torque"][1] for s in samples if s[4] is not None]
    assert max(abs(t) for t in torques) > 0.4  # the grip's torque about the hand-opening axis, seen on the bus


def test_noise_widens_the_published_wrench(tmp_path):
    lockstep = faulty_cell(tmp_path, "  - {driver: ft, kind: noise, when: {after_s: 1.0}, force_n: 3.0}\n")
    client = lockstep.client
    try:
        forces = []

        def sampled_to(t_s):  # the published force every 6 ms of simulated time, until t_s
            state = client.state("ft").message
            forces.append((state["t"], state["force"][0]))
            return state["t"] >= t_s

        lockstep.wait_until(lambda: sampled_to(1.6), simulated_s=2.0, step_s=0.006)
    finally:
        lockstep.close()
    quiet = [f for t, f in forces if t < 1.0]
    loud = [f for t, f in forces if t > 1.05]
    assert len(quiet) > 20 and len(loud) > 20 and np.std(loud) > 4 * max(np.std(quiet), 0.35)
