"""What the workflows' actions share: :class:`CellAction`, the base that reaches the cell (its bus,
scene and arm model), reads the arm, moves it, captures with the camera and notes figures."""

from __future__ import annotations

import functools
import time

import numpy as np
from py_trees.common import Status

from shokunin.actions.figures import Figures, record
from shokunin.actions.motion import arm_state, run_path
from shokunin.bus import points_from_reply
from shokunin.cell import cell_of
from shokunin.runtime.async_action import AsyncAction
from shokunin.runtime.clock import Event
from shokunin.skills.geometry.meshes import RobotMeshes

MOTION_SPEED = 0.5  # share of the joint velocity limits for free motions


class CellAction(AsyncAction):
    """Base of the workflows' actions: the cell's bus, scene and arm model, set up before the
    first tick; what the work measures (:attr:`measured`) goes into the run's figures, and what
    it notes for the journal (:meth:`note`: the pictures a report draws) into the journal, when
    it ends."""

    def setup(self, **kwargs) -> None:
        self.cell = cell_of(self)
        self.bus = self.cell.bus
        self.scene = self.cell.scene
        self.robot = self.cell.robot(self.scene.arm)

    def initialise(self) -> None:
        self.measured = Figures()  # written by the work, read on the tick thread once it is done
        self.noted: list[tuple[str, dict]] = []  # the same: journal events
        super().initialise()

    def update(self) -> Status:
        status = super().update()
        if status != Status.RUNNING:
            if self.measured:  # a node that measures has the FIGURES port
                record(self, self.measured)
            for event, fields in self.noted:
                self.context.emit(event, node=self.path, **fields)
            self.noted = []
        return status

    def note(self, event: str, **fields) -> None:
        """A journal event the work wants written (on the tick thread, when it ends)."""
        self.noted.append((event, fields))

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
        return self.captured()[0]

    def captured(self, q: np.ndarray | None = None) -> tuple[np.ndarray, dict]:
        """A capture of the scene's camera, in world coordinates (a camera on the hand where the
        arm's configuration ``q`` puts it), and the camera's reply."""
        reply = self.bus.request("camera", "capture", timeout_s=10.0)
        pose = self.scene.camera.pose if q is None else self.scene.camera_at(self.robot.fk(q)).pose
        return points_from_reply(reply) @ pose.rotation.T + pose.translation, reply
