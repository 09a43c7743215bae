"""The camera on MuJoCo (shokunin/engines/mujoco/camera.py): MuJoCo's render feeds the scanner's
sensor model as the native ray cast does, so both see the same cloud, materials and occluders;
and the native capture's sensor model is as it was before the split."""

import hashlib

import numpy as np
import pytest
from scipy.spatial import cKDTree

from shokunin.bus import BusClient, free_endpoint, open_session, points_from_reply
from shokunin.drivers.host import DriverHost
from shokunin.drivers.workpiece import hand_over, place
from shokunin.drivers.world import TrueMeshes, TrueWorld
from shokunin.engines.mujoco.camera import OCCLUDER, geom_materials, view_hits
from shokunin.engines.mujoco.physics import MujocoCell
from shokunin.faults import load_faults
from shokunin.scene import Shape, load_scene
from shokunin.skills.geometry.camera import Camera, look_at
from shokunin.skills.geometry.meshes import placed, shape_mesh
from shokunin.skills.geometry.raycast import Hits, raycast
from shokunin.skills.geometry.scanner import SHINY_METAL, Scanner
from shokunin.skills.motion.robot import Robot


def fixed_hits(camera: Camera) -> Hits:
    """A made-up render: every pixel but one in seven hits, at depths rising across the image,
    its normal turning from facing the camera (top row) to grazing (bottom); the right half
    mesh 1."""
    v, u = np.divmod(np.arange(camera.width * camera.height), camera.width)
    keep = (u + v) % 7 != 0
    v, u = v[keep], u[keep]
    x, y = (u + 0.5 - camera.cx) / camera.fx, (v + 0.5 - camera.cy) / camera.fy
    directions = np.column_stack([x, y, np.ones(u.size)])
    t = 0.5 + 0.001 * u + 0.0005 * v
    angle = np.radians(v * 90.0 / camera.height)
    normals = np.column_stack([np.sin(angle), np.zeros(u.size), -np.cos(angle)])
    rays = np.column_stack([np.zeros((u.size, 3)), directions]).astype(np.float32)
    mesh = (u >= camera.width // 2).astype(np.int64)
    return Hits(np.flatnonzero(keep), rays[:, 3:] * t[:, None], normals, mesh, t, rays)


def test_the_native_sensor_model_is_as_before_the_split():
    """The points Scanner.scan gave before the renderer and the sensor model were apart, for
    these hits and this seed (count and hash at 1 nm, taken from that code)."""
    camera = Camera(64, 48, 60.0, 60.0, 32.0, 24.0)
    hits, rng = fixed_hits(camera), np.random.default_rng(3)
    for (sigma, outliers), (count, digest) in zip(
        [(None, None), (0.001, 0.01)], [(2142, "fb4e940dec4a2f98"), (2147, "5fbb49fab1c447f4")]
    ):
        points = Scanner(camera).sense(hits, rng, sigma, outliers, {1: SHINY_METAL})
        assert len(points) == count
        assert hashlib.sha256(np.round(points, 9).tobytes()).hexdigest()[:16] == digest


def cell(name: str):
    """The scene in MuJoCo and natively, the same: the arm where it starts, a workpiece in the
    hand or placed as the driver host has it. Returns the cell, the native camera, the true
    meshes and their materials, and the cell's materials by geom."""
    scene = load_scene(name)
    robot, world, engine = Robot(scene.arm, opening=scene.gripper_opening), TrueWorld(scene), MujocoCell(scene)
    workpiece, q = None, robot.home
    if scene.part is not None:
        workpiece = (hand_over if scene.part.held else place)(scene, robot, 0)
        q = workpiece.q0
        engine.reset(q)
        if scene.part.held:
            world.hold(workpiece.name, workpiece.in_hand)
            engine.set_body_pose(workpiece.name, engine.tcp_pose() * workpiece.in_hand)
        else:
            world.place(workpiece.name, workpiece.pose)
            engine.set_body_pose(workpiece.name, workpiece.pose)
    meshes, materials = TrueMeshes(world, robot, workpiece).at(q)
    looks = {workpiece.name: workpiece.material} if workpiece is not None and workpiece.material else {}
    return engine, scene.camera_at(robot.fk(q)), meshes, materials, geom_materials(engine.model, looks)


@pytest.fixture(scope="module", params=["cylinder", "plate_nbc", "plate_nbv"])
def both(request):
    engine, camera, meshes, materials, by_geom = cell(request.param)
    view = engine.view()
    yield view, camera, meshes, materials, by_geom
    engine.close()


def test_mujocos_camera_is_the_native_one_and_its_normals_agree(both):
    view, camera, meshes, _, _ = both
    assert np.allclose(view.camera.pose.homogeneous, camera.pose.homogeneous, atol=1e-9)  # on the hand too
    native, mine = raycast(meshes, camera, unit=False), view_hits(view)
    _, a, b = np.intersect1d(native.pixels, mine.pixels, return_indices=True)
    assert len(a) > 0.99 * len(native.pixels)
    angle = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", native.normals[a], mine.normals[b]), -1.0, 1.0)))
    assert np.median(angle) < 2.0 and np.mean(angle < 10.0) > 0.98  # toward the camera, as the native ones


def only(hits: Hits, on: np.ndarray) -> Hits:
    return Hits(hits.pixels[on], hits.points[on], hits.normals[on], hits.mesh[on], hits.t[on], hits.rays[on])


def test_a_shiny_plate_on_mujoco_loses_points_as_the_material_model_says(both):
    view, camera, meshes, materials, by_geom = both
    if not materials:
        pytest.skip("a matte scene")
    (mesh,), (geom,) = materials, by_geom
    native = raycast(meshes, camera, unit=False)
    mine = view_hits(view)
    shiny = len(Scanner(camera).sense(only(mine, mine.mesh == geom), np.random.default_rng(0), materials=by_geom))
    matte = len(Scanner(camera).sense(only(mine, mine.mesh == geom), np.random.default_rng(0)))
    seen = len(Scanner(camera).sense(only(native, native.mesh == mesh), np.random.default_rng(0), materials=materials))
    assert shiny < 0.92 * matte  # ψ̄ and the specular holes (10 %)
    assert abs(shiny - seen) < 0.15 * seen


def test_the_cylinder_cells_cloud_on_mujoco_is_the_native_cloud():
    engine, camera, meshes, _, _ = cell("cylinder")
    view = engine.view()
    engine.close()
    mine = Scanner(camera).sense(view_hits(view), np.random.default_rng(1))
    native = Scanner(camera).scan(meshes, np.random.default_rng(1))
    assert abs(len(mine) - len(native)) < 0.01 * len(native)
    assert np.median(cKDTree(native).query(mine)[0]) < 0.001


def test_an_occluder_hides_what_is_behind_it_on_both():
    """A disc 15 cm in front of the surface, as the ``occlusion`` fault puts it: no point seen
    behind it on either renderer, but the disc's own."""
    engine, camera, meshes, _, _ = cell("cylinder")
    view = engine.view()
    engine.close()
    target = load_scene("cylinder").surface.pose.translation
    sight = camera.pose.translation - target
    centre = target + 0.15 * sight / np.linalg.norm(sight)
    disc = placed(shape_mesh(Shape("cylinder", {"radius": 0.05, "length": 0.001})), look_at(centre, target))
    hits = view_hits(view, disc)
    assert np.sum(hits.mesh == OCCLUDER) > 1000
    behind = camera.at(look_at(camera.pose.translation, centre))  # its axis through the disc's centre
    distance = np.linalg.norm(centre - camera.pose.translation)
    for cloud in (
        Scanner(camera).sense(hits, np.random.default_rng(2)),
        Scanner(camera).scan(meshes + [disc], np.random.default_rng(2)),
    ):
        local = behind.to_camera(camera.to_world(cloud))
        inside = np.hypot(local[:, 0], local[:, 1]) < 0.9 * 0.05 * local[:, 2] / distance  # seen through the disc
        far = local[inside, 2] > distance + 0.005
        assert inside.sum() > 1000 and np.mean(far) < 0.005  # only the outliers (0.1 %)


def test_the_camera_driver_on_mujoco_replies_as_the_native_one(tmp_path):
    """The eye-in-hand scan cell over the bus on both engines: the same reply, about the same
    cloud, the occlusion fault's too (requests come on the bus's threads; MuJoCo renders in one)."""
    faults = tmp_path / "faults.yaml"
    faults.write_text("faults:\n  - {driver: camera, kind: occlusion, when: {count: 2}, radius: 0.05}\n")
    replies = {}
    for engine in ("native", "mujoco"):
        endpoint = free_endpoint()
        host = DriverHost([endpoint], scene="plate_nbv", engine=engine, faults=load_faults(faults))
        client = BusClient(open_session(connect=[endpoint]))
        try:
            assert client.wait_alive("camera", 5.0)
            replies[engine] = [client.request("camera", "capture", timeout_s=30.0) for _ in range(2)]
        finally:
            client.close()
            client.session.close()
            host.close()
    for native, mine in zip(replies["native"], replies["mujoco"]):
        assert {k: v for k, v in mine.items() if k not in ("count", "data", "t")} == {
            k: v for k, v in native.items() if k not in ("count", "data", "t")
        }
        assert abs(mine["count"] - native["count"]) < 0.02 * native["count"]
        assert len(points_from_reply(mine)) == mine["count"]
    assert replies["mujoco"][1]["count"] > 1.5 * replies["mujoco"][0]["count"]  # the disc, near, fills the view
