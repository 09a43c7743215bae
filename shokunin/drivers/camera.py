"""The simulated depth camera: a structured-light scanner's point cloud of the true scene.

Bus interface (device ``camera``; docs/bus.md):

- ``capture`` ``{}`` → a binary reply: the payload is the cloud, ``count`` × 3 little-endian
  float32 (x, y, z in metres, camera frame: z along the optical axis, x right, y down), and the
  attachment the JSON fields ``{"ok": true, "count": n, "encoding": "float32-le xyz",
  "frame": "camera", "width": px, "height": px, "t": s, "capture": n}``. Errors come back as
  ordinary JSON error replies.
- state at 5 Hz: ``{"captures": n}``.

Each capture ray casts (Open3D) every pixel of the scene's camera (1032 × 772 by default)
against the true world: the objects at their true poses, the pens (the held one in the hand),
and the robot's links at its current configuration, so the arm and what it holds occlude what
lies behind them. Like a PhoXi scanner, it returns no point where the surface is seen at a
grazing angle (over 80° from the ray) or at random (0.5 %), depth noise of 0.2 mm (1σ), and a
few outliers (0.1 %) scattered along their rays by up to 5 cm.

Faults (``shokunin.faults``; ``count`` or ``capture`` is the n-th capture): ``occlusion`` puts an
opaque disc of ``radius`` on the line of sight, 15 cm in front of ``target`` (a world point; by
default the held pen's tip, or the drawing surface's centre) for that capture; ``noise`` raises
the depth noise to ``sigma_m`` and the outliers to ``outliers`` for ``captures`` captures;
``drop`` fails that capture (no pattern decoded); ``crash`` ends the driver at that capture (its
liveliness goes). A ``scene`` ``plate_slip`` at capture n turns the held workpiece ``angle_deg``
in the fingers just before it (:meth:`~shokunin.drivers.world.TrueWorld.apply`).

What it sees is the true world's meshes (:class:`~shokunin.drivers.world.TrueMeshes`): a scan
cell's workpiece (the scene's ``held``, :mod:`shokunin.drivers.workpiece`) in the hand, as its
material looks (shiny metal: seen only within ψ̄ of its normal, specular holes, outliers;
:class:`~shokunin.skills.geometry.scanner.Material`); a bend cell's rollers, the bending roller
where its drive turned it, and its wire (:mod:`shokunin.drivers.wire`)
as it really is, thin and shiny (``SHINY_WIRE``: sparse, noisy points).

On MuJoCo (the host's ``engine``) MuJoCo renders what each pixel hits instead
(:mod:`shokunin.engines.mujoco.camera`: its depth, geoms and the normals from the depth), from its
camera where the model put it (on the hand for a scene's ``camera_on_tcp``), and the same sensor
model and materials make the cloud; the occluder is ray cast in front of the render.
"""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from typing import Any

import numpy as np

from shokunin import lazy
from shokunin.bus import CLOUD_ENCODING, Binary, CommandError, DriverEndpoint
from shokunin.drivers.arm import SimArm
from shokunin.drivers.workpiece import Workpiece
from shokunin.drivers.world import TrueMeshes, TrueWorld
from shokunin.faults import Fault, FaultKind, FaultPlan
from shokunin.runtime.clock import SimClock
from shokunin.scene import Camera, Shape
from shokunin.skills.geometry.meshes import Mesh, placed, shape_mesh
from shokunin.skills.geometry.scanner import Material, Scanner
from shokunin.skills.geometry.transforms import rotation_between, unit

pin = lazy.load("pinocchio")

STATE_PERIOD_S = 0.2  # simulated seconds between two of the camera's states (its capture count)
OCCLUDER_STANDOFF = 0.15  # m in front of the target


class SimCamera:
    def __init__(
        self,
        session,
        arm: SimArm,
        world: TrueWorld,
        camera: Camera,
        clock: SimClock,
        workpiece: Workpiece | None = None,
        cell: str = "sim",
        seed: int = 0,
        faults: FaultPlan | None = None,
        lockstep: bool = False,
        engine=None,
    ):
        self.arm, self.world, self.camera = arm, world, camera
        self.engine = engine  # a MujocoCell that renders the view, or None: ray cast the true world
        self.faults = faults if faults is not None else FaultPlan()
        self.rng = np.random.default_rng(seed)
        self.scanner = Scanner(camera)  # moved with the hand at each capture when on the tcp
        self.captures = 0
        self.noisy: tuple[Fault, int] | None = None  # a noise fault and the last capture it covers
        self.true_meshes = TrueMeshes(world, arm.robot, workpiece)
        self.workpiece = workpiece
        if engine is not None:
            from shokunin.engines.mujoco.camera import geom_materials

            looks = {workpiece.name: workpiece.material} if workpiece is not None and workpiece.material else {}
            self.geom_materials = geom_materials(engine.model, looks)
            # the renders in one thread: an EGL context is current in one thread only, requests come on any
            self._renders = ThreadPoolExecutor(max_workers=1, thread_name_prefix="camera-render")
        self._capture_lock = threading.Lock()
        self.endpoint = DriverEndpoint(
            session, "camera", {"capture": self._capture}, cell=cell, faults=faults, lockstep=lockstep, clock=clock
        )
        clock.every(STATE_PERIOD_S, self._tick, "camera")

    def _meshes(self, occluder: Mesh | None) -> tuple[list[Mesh], dict[int, Material]]:
        """Every mesh of the true scene now, in world coordinates (the occluder's too), and the
        materials of those that are not matte, by index."""
        meshes, materials = self.true_meshes.at(self.arm.configuration())
        return meshes + ([occluder] if occluder is not None else []), materials

    def _occluder(self, fault: Fault) -> Mesh:
        """A thin opaque disc across the line of sight to the fault's target."""
        target = np.array(fault.params["target"]) if fault.params["target"] else self._default_target()
        sight = unit(self.scanner.camera.pose.translation - target)
        rotation = rotation_between(np.array([0.0, 0.0, 1.0]), sight)  # the disc's axis along the sight
        disc = shape_mesh(Shape("cylinder", {"radius": fault.params["radius"], "length": 0.001}))
        return placed(disc, pin.SE3(rotation, target + sight * OCCLUDER_STANDOFF))

    def _default_target(self) -> np.ndarray:
        with self.world.lock:
            held, in_hand = self.world.held, self.world.in_hand
        if held is not None:
            return (self.arm.robot.fk(self.arm.configuration()) * in_hand).translation
        if self.workpiece is not None:
            return self.workpiece.pose.translation
        surface = self.world.surface
        return surface.pose.translation if surface is not None else np.zeros(3)

    def _capture(self, request: dict[str, Any]) -> Binary:
        with self._capture_lock:
            self.captures += 1
            if self.engine is not None:
                with self.engine.lock:
                    self.scanner = replace(self.scanner, camera=self.engine.camera())
            elif self.world.scene.camera_on_tcp:
                tcp = self.arm.robot.fk(self.arm.configuration())
                self.scanner = replace(self.scanner, camera=self.world.scene.camera_at(tcp))
            occlusion = None
            for fault in self.faults.fire("scene", self.arm.sim_time, self.captures, trigger="count"):
                self.endpoint.publish("fault", {"driver": "scene", **fault.event()})
                self.world.apply(fault)  # plate_slip: the held workpiece turns in the fingers
            for fault in self.faults.fire("camera", self.arm.sim_time, self.captures):
                self.endpoint.publish("fault", {"driver": "camera", **fault.event()})
                if fault.kind == FaultKind.CRASH:
                    self.endpoint.withdraw()  # gone from the bus at once, before any reply
                    raise CommandError("the camera crashed (injected fault 'crash')", lost=True)
                if fault.kind == FaultKind.DROP:
                    raise CommandError("no pattern decoded: frame dropped (injected fault 'drop')", transient=True)
                if fault.kind == FaultKind.OCCLUSION:
                    occlusion = fault
                if fault.kind == FaultKind.NOISE:
                    self.noisy = (fault, self.captures + int(fault.params["captures"]) - 1)
            noise = self.noisy[0] if self.noisy is not None and self.captures <= self.noisy[1] else None
            points = self.cloud(
                self._occluder(occlusion) if occlusion is not None else None,
                noise.params["sigma_m"] if noise else None,
                noise.params["outliers"] if noise else None,
            )
            fields = {
                "count": len(points),
                "encoding": CLOUD_ENCODING,
                "frame": "camera",
                "width": self.camera.width,
                "height": self.camera.height,
                "t": round(self.arm.sim_time, 6),
                "capture": self.captures,
            }
            return Binary(points.astype("<f4").tobytes(), fields)

    def cloud(
        self, occluder: Mesh | None = None, depth_sigma: float | None = None, outliers: float | None = None
    ) -> np.ndarray:
        """The points seen now (camera frame, m), ``count`` × 3."""
        if self.engine is not None:
            from shokunin.engines.mujoco.camera import view_hits

            with self.engine.lock:  # the clock steps it meanwhile; the render reads its state
                view = self._renders.submit(self.engine.view).result()
            scanner = replace(self.scanner, camera=view.camera)  # where it rendered from
            return scanner.sense(view_hits(view, occluder), self.rng, depth_sigma, outliers, self.geom_materials)
        meshes, materials = self._meshes(occluder)
        return self.scanner.scan(meshes, self.rng, depth_sigma, outliers, materials)

    def _tick(self, dt: float) -> None:
        self.endpoint.publish("state", {"captures": self.captures})

    def close(self) -> None:
        self.endpoint.close()
        if self.engine is not None:  # its renderers freed where they were made
            self._renders.submit(self.engine.close).result()
            self._renders.shutdown()
