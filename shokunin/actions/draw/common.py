"""What the draw actions share: the jobs they pass along, the planner's collision world with a
held pen, and :class:`DrawAction`, the base that reaches the cell and notes figures."""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass, field

import numpy as np
from py_trees.common import Status

from shokunin import lazy
from shokunin.actions.figures import Figures, record
from shokunin.actions.motion import arm_state, run_path
from shokunin.cell import cell_of
from shokunin.drivers.camera import points_from_reply
from shokunin.runtime.async_action import AsyncAction
from shokunin.runtime.clock import Event
from shokunin.scene import collision_world
from shokunin.skills.geometry.meshes import RobotMeshes
from shokunin.skills.motion.collision import cylinder

pin = lazy.load("pinocchio")

MOTION_SPEED = 0.5  # share of the joint velocity limits for free motions


@dataclass
class StrokeJob:
    """One stroke to draw: its pen poses (world)."""

    index: int  # in the drawing
    pen: str
    poses: list[pin.SE3]  # the pen standing on each mapped point
    searched_from: tuple[int, ...] = ()  # the points Algorithm 2 resumed from after a slippage


@dataclass
class PenJob:
    """A pen and the strokes it draws, in order."""

    pen: str
    strokes: list[StrokeJob] = field(default_factory=list)


def planner_world(scene, robot, held: str | None = None, in_hand: pin.SE3 | None = None, touching: bool = False):
    """The scene's collision world; a held pen moves from the scene into the hand. The pen may
    touch the tray it lies on, and with ``touching`` the drawing surface (poses drawn on it);
    a free motion keeps it clear of the surface."""
    world = collision_world(scene, robot)
    if held is not None:
        pen = scene.pen(held)
        world.remove(held)
        world.attach(
            held, cylinder(pen.radius, pen.length), in_hand, pin.SE3(np.eye(3), np.array([0.0, 0.0, pen.length / 2]))
        )
        for obj in scene.objects:
            if touching or obj is not scene.surface:
                world.allow(held, obj.name)
    return world


class DrawAction(AsyncAction):
    """Base of the draw actions: the cell's bus, scene and arm model, set up before the first
    tick; what the work measures (:attr:`measured`) goes into the run's figures when it ends."""

    def setup(self, **kwargs) -> None:
        cell = cell_of(self)
        self.bus = cell.bus
        self.scene = cell.scene
        self.robot = cell.robot(self.scene.arm)

    def initialise(self) -> None:
        self.measured = Figures()  # written by the work, read on the tick thread once it is done
        super().initialise()

    def update(self) -> Status:
        status = super().update()
        if status != Status.RUNNING and self.measured:  # a node that measures has the FIGURES port
            record(self, self.measured)
        return status

    def q(self, cancel: Event) -> np.ndarray:
        return np.asarray(arm_state(self.bus, cancel)["q"])

    def move(self, path: np.ndarray, cancel: Event) -> bool:
        """Run a joint path at the free-motion speed."""
        return run_path(self.bus, self.robot, path, cancel, MOTION_SPEED)

    @functools.cached_property
    def links(self) -> RobotMeshes:
        """The robot's meshes (read once, when first needed): the self filter."""
        return RobotMeshes(self.robot)

    def add_time(self, figure: str, since: float) -> None:
        """Add the seconds of computation since ``since`` (``time.perf_counter``: wall time, which
        a simulation in lockstep does not count) to a time figure of the result."""
        self.measured.add(figure, time.perf_counter() - since)

    def capture(self) -> np.ndarray:
        """A capture of the scene's camera, in world coordinates."""
        pose = self.scene.camera.pose
        return (
            points_from_reply(self.bus.request("camera", "capture", timeout_s=10.0)) @ pose.rotation.T
            + pose.translation
        )
