"""The true wire of the bend cell: the bending roller bends it only where it lies in the rollers,
to the roller's angle past where it first touched it, and it springs back by its material's
hidden line when the roller lets go; the camera sees the rollers where the drive turned them and
the wire as it really is."""

import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial import cKDTree
from support import Lockstep

from shokunin.bus import points_from_reply
from shokunin.drivers.wire import DRAG, NOISE, SPREAD, SPRINGBACK, TrueWire
from shokunin.runtime.errors import LoadError
from shokunin.scene import WIRE_MATERIALS, WireStock, load_scene
from shokunin.skills.bend.bender import ORBIT
from shokunin.skills.bend.grasps import wire_grasps
from shokunin.skills.geometry.transforms import transformed
from shokunin.skills.motion.kinematics import solve_ik

STEEL = WireStock("wire", "steel", 0.0029, 0.35, pin.SE3.Identity())


def press(wire: TrueWire, top_deg: float, machine_T_wire: pin.SE3, held_at: float = 0.01) -> list[float]:
    """The roller from its zero to ``top_deg`` and back, a degree a step; the wire's load on it
    (N·m) at each step."""
    loads = []
    for roller in np.radians(np.r_[np.arange(0.0, top_deg, 1.0), np.arange(top_deg, -1.0, -1.0)]):
        wire.roll(float(roller), machine_T_wire, held_at)
        loads.append(wire.load)
    return loads


def laid(wire: TrueWire, position: float, roll: float = 0.0) -> pin.SE3:
    """The wire's frame in the machine's when it lies there to be bent at ``position``."""
    return pin.SE3(*wire.bender.placement(wire.shape, position, roll))


def turn_beyond(wire: TrueWire) -> float:
    """How far the wire's end has turned from its start's direction (rad)."""
    first, last = wire.shape.frames[0][:, 1], wire.shape.frames[-1][:, 1]
    return float(np.arccos(np.clip(first @ last, -1.0, 1.0)))


def test_a_press_wraps_the_wire_past_the_rollers_touch_and_it_springs_back_by_the_hidden_line():
    wire = TrueWire(STEEL, np.random.default_rng(1))
    touch = wire.bender.straight_start_angle()
    loads = np.array(press(wire, 100.0, laid(wire, 0.1)))
    (bend,) = wire.bends
    # the roller bears the wire's plastic moment, σ_y d³ / 6, from its touch to its top, then eases off
    assert wire.plastic_moment == pytest.approx(350e6 * 0.0029**3 / 6)
    rising = np.arange(0.0, 100.0, 1.0)
    assert np.all(loads[: len(rising)][rising > np.degrees(touch) + 1] == wire.plastic_moment)
    assert np.all(loads[: len(rising)][rising < np.degrees(touch) - 1] == 0.0) and loads[-1] == 0.0
    assert bend.roll == pytest.approx(0.0, abs=1e-9)
    assert bend.position == pytest.approx(0.1 - DRAG * bend.pressed, abs=1e-6)  # the rollers pulled the wire through
    assert np.degrees(bend.pressed) == pytest.approx(100.0 - np.degrees(touch), abs=1.0)  # a degree a step
    assert bend.springback == pytest.approx(wire.springback(bend.pressed), abs=4 * NOISE)
    assert bend.angle == pytest.approx(bend.pressed - bend.springback)
    assert turn_beyond(wire) == pytest.approx(bend.angle, abs=1e-6)  # the wire beyond turned with it
    a, b = SPRINGBACK["steel"]
    assert abs(wire.a / a - 1) <= SPREAD and abs(wire.b / b - 1) <= SPREAD


def test_pressing_the_same_bend_again_bends_it_further_and_a_shallower_press_leaves_it():
    wire = TrueWire(STEEL, np.random.default_rng(2))
    where = laid(wire, 0.1)
    press(wire, 80.0, where)
    first = wire.bends[0].angle
    made = wire.bends[0]
    press(wire, 80.0 + 8.0, laid(wire, made.position))  # the two-time first bend: the same bend, further
    (again,) = wire.bends
    assert again.position == pytest.approx(made.position - DRAG * (again.pressed - made.angle), abs=1e-6)
    touch = np.degrees(wire.bender.straight_start_angle())
    assert np.degrees(again.pressed) == pytest.approx(88.0 - touch, abs=1.5)  # wrapped round the centre roller
    assert again.angle > first and turn_beyond(wire) == pytest.approx(again.angle, abs=1e-6)
    press(wire, 45.0, laid(wire, again.position))  # the roller stops short of the bent wire: nothing changes
    assert wire.bends == [again]


def test_the_roller_bends_nothing_where_the_wire_is_not_in_the_rollers():
    wire = TrueWire(STEEL, np.random.default_rng(3))
    off = pin.SE3(np.eye(3), np.array([0.004, 0.0, 0.0])) * laid(wire, 0.1)  # 4 mm off the groove
    loads = press(wire, 120.0, off)
    turned = pin.SE3(pin.utils.rotate("z", np.radians(30.0)), np.zeros(3)) * laid(wire, 0.1)  # across the rollers
    loads += press(wire, 120.0, turned)
    loads += press(wire, 120.0, laid(wire, 0.1), held_at=0.2)  # the hand beyond the bend
    assert wire.bends == [] and turn_beyond(wire) == 0.0
    assert max(loads) == 0.0  # nothing loads the roller: what the drive's torque tells the tree


def test_the_springback_is_the_materials_and_drawn_from_the_seed():
    steel = [TrueWire(STEEL, np.random.default_rng(seed)) for seed in (0, 0, 1)]
    assert steel[0].a == steel[1].a and steel[0].a != steel[2].a
    aluminium = TrueWire(WireStock("wire", "aluminium", 0.006, 0.35, pin.SE3.Identity()), np.random.default_rng(0))
    assert aluminium.springback(np.radians(80.0)) != steel[0].springback(np.radians(80.0))
    assert set(SPRINGBACK) == set(WIRE_MATERIALS)
    for seed in range(20):
        wire = TrueWire(STEEL, np.random.default_rng(seed))
        # the thesis's steel: about 4.9° at 12.6° and 10.5° at 177.7°
        assert 3.0 < np.degrees(wire.springback(np.radians(12.6))) < 7.0
        assert 8.0 < np.degrees(wire.springback(np.radians(177.7))) < 13.0


def test_a_scenes_wire_is_checked(tmp_path):
    body = "  - {name: bender, box: [120, 120, 100], pose: {xyz: [250, 250, 50]}, role: machine}\n"
    cases = {
        "wire: {name: wire, material: copper, diameter: 2.9, length: 350, pose: {}}": "wire.material",
        "wire: {name: wire, material: steel, diameter: 2.9, length: 350, pose: {xyz: [1, 2]}}": "wire.pose.xyz",
        "wire: {name: wire, material: steel, diameter: -1, length: 350, pose: {}}": "wire.diameter",
        "wire: {name: wire, material: steel, length: 350, pose: {}}": "missing 'diameter'",
    }
    for wire, named in cases.items():
        (tmp_path / "cell.yaml").write_text(f"scene: cell\nunits: mm\nobjects:\n{body}{wire}\n")
        with pytest.raises(LoadError, match=named):
            load_scene(tmp_path / "cell.yaml")
    (tmp_path / "cell.yaml").write_text(
        "scene: cell\nunits: mm\nwire: {name: wire, material: steel, diameter: 2.9, length: 350, pose: {}}\n"
    )
    with pytest.raises(LoadError, match="no object of role machine"):
        load_scene(tmp_path / "cell.yaml")
    round_machine = "  - {name: bender, cylinder: {radius: 60, length: 100}, role: machine}\n"
    (tmp_path / "cell.yaml").write_text(f"scene: cell\nunits: mm\nobjects:\n{round_machine}")
    with pytest.raises(LoadError, match="a machine's body is a box"):
        load_scene(tmp_path / "cell.yaml")
    shipped = load_scene("bend").wire
    assert (shipped.name, shipped.material) == ("wire", "steel")
    assert (shipped.diameter, shipped.length) == pytest.approx((0.0029, 0.35))


def test_the_bender_on_the_bus_bends_the_held_wire_and_the_camera_sees_the_roller_and_the_wire():
    """The cell's drivers: the arm holding the wire in the machine (put in its hand here: picking
    it up is the bend tree's), a client homes the bender,
    bends to 100°, captures while the roller presses, releases: the true wire is bent to the
    roller's angle past its touch and springs back; the capture shows the bending roller where
    the drive turned it and the wire's points where it really is."""
    lockstep = Lockstep(scene="bend", seed=5)  # the test waits on simulated time, whatever the load
    host, client = lockstep.host, lockstep.client
    try:
        world, wire, robot = host.world, host.world.wire, host.arm.robot
        grasp = next(g for g in wire_grasps(STEEL.diameter) if g.name == "a090_r000")  # square to the wire
        world.hold("wire", (pin.SE3(np.eye(3), np.array([0.0, 0.01, 0.0])) * grasp.object_T_tcp).inverse())
        tcp = world.machine * laid(wire, 0.1) * world.in_hand.inverse()
        ik = solve_ik(robot, tcp, robot.home, rng=np.random.default_rng(0))
        assert ik.success
        with host.arm.lock:
            host.arm.q = ik.q  # the arm holds the wire in the rollers (the bend tree's motion does this)

        def until_done(motion: int) -> dict:
            def done():
                state = client.state("bender").message
                return state["done"] >= motion and not state["moving"]

            assert lockstep.wait_until(done, simulated_s=60.0, step_s=0.01), f"motion {motion} not done"
            return client.state("bender").message

        until_done(client.request("bender", "home")["motion"])
        reply = client.request("bender", "bend", {"angle_deg": 101.0, "speed_deg_s": 45.0})
        assert reply["angle_deg"] == 100.0  # the machine's 2° step
        until_done(reply["motion"])
        assert wire.bends == [] and wire.press is not None  # pressed, not yet let go
        pressed = wire.press.wrapped
        capture = client.request("camera", "capture", timeout_s=30.0)
        cloud = transformed(points_from_reply(capture), world.scene.camera.pose)
        local = transformed(cloud, world.machine.inverse())
        top = (local[:, 2] > 0.03) & (local[:, 2] < 0.036)  # the rollers' tops, 35 mm on the plate
        for angle, seen in ((np.radians(100.0), True), (0.0, False)):
            centre = ORBIT * np.array([np.cos(angle), np.sin(angle)])
            near = np.linalg.norm(local[top, :2] - centre, axis=1) < 0.006
            assert near.any() == seen, (np.degrees(angle), near.sum())
        wire_points = transformed(wire.shape.points, world.pose("wire", robot.fk(host.arm.configuration())))
        distance, _ = cKDTree(cloud).query(wire_points[wire.shape.s > 0.2])  # beyond the machine, in the open
        assert np.median(distance) < 0.002  # seen where it really lies, bent

        until_done(client.request("bender", "retract")["motion"])
        (bend,) = wire.bends
        touch = wire.bender.straight_start_angle()
        assert np.degrees(pressed) == pytest.approx(100.0 - np.degrees(touch), abs=0.5)
        assert bend.pressed == pressed and bend.angle == pytest.approx(pressed - bend.springback)
        assert bend.springback == pytest.approx(wire.springback(pressed), abs=4 * NOISE)
    finally:
        lockstep.close()
