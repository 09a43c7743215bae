"""Serving the simulated drivers on the bus: in the runner's process (embedded, the default of
``shokunin run``) or as a process of their own (``shokunin drivers --listen ENDPOINT``)."""

from __future__ import annotations

import time

from shokunin import lazy
from shokunin.bus import open_session
from shokunin.drivers.arm import SimArm
from shokunin.drivers.camera import SimCamera
from shokunin.drivers.ft import SimFT
from shokunin.drivers.gripper import SimGripper
from shokunin.drivers.world import TrueWorld
from shokunin.faults import FaultPlan
from shokunin.runtime.context import DEFAULT_SEED
from shokunin.scene import DEFAULT_SCENE, load_scene
from shokunin.security import BusSecurity
from shokunin.skills.motion.robot import Robot


class DriverHost:
    """The simulated cell's drivers, listening on ``listen`` endpoints; the scene gives the arm
    model and the true world (its pens); the sensors' noise is drawn from ``seed``; ``security``:
    who may reach them (shokunin.security)."""

    def __init__(
        self,
        listen: list[str],
        scene: str = DEFAULT_SCENE,
        rate: float = 1.0,
        faults: FaultPlan | None = None,
        arm: str | None = None,
        seed: int = DEFAULT_SEED,
        security: BusSecurity | None = None,
    ):
        lazy.load_all()  # before the drivers' threads start (shokunin.lazy)
        self.endpoints = list(listen)
        self.scene = load_scene(scene, arm)
        self.world = TrueWorld(self.scene, faults)
        if faults is not None:
            faults.started = time.monotonic()  # bus faults' after_s counts from the drivers' start
        self.session = open_session(listen=listen, security=security)
        robot = Robot(self.scene.arm, opening=self.scene.gripper_opening)
        self.arm = SimArm(self.session, robot, robot.home, rate=rate, faults=faults)
        self.gripper = SimGripper(self.session, self.arm, self.world, faults=faults)
        self.ft = SimFT(self.session, self.arm, self.world, rate=rate, faults=faults, seed=seed)
        self.arm.ft = self.ft  # force mode closes its loop on the same contact model
        self.camera = (
            SimCamera(self.session, self.arm, self.world, self.scene.camera, faults=faults, seed=seed)
            if self.scene.camera
            else None
        )

    def close(self) -> None:
        if self.camera is not None:
            self.camera.close()
        self.ft.close()
        self.gripper.close()
        self.arm.close()
        self.session.close()
