"""Serving the simulated drivers on the bus: in the runner's process (embedded, the default of
``shokunin run``) or as a process of their own (``shokunin drivers --listen ENDPOINT``)."""

from __future__ import annotations

from ..bus import open_session
from ..faults import FaultPlan
from ..skills.robot import Robot
from .arm import SimArm


class DriverHost:
    """The simulated cell's drivers, listening on ``listen`` endpoints."""

    def __init__(self, listen: list[str], arm: str = "ur3", rate: float = 1.0, faults: FaultPlan | None = None):
        self.session = open_session(listen=listen)
        robot = Robot(arm)
        self.arm = SimArm(self.session, robot, robot.home, rate=rate, faults=faults)

    def close(self) -> None:
        self.arm.close()
        self.session.close()
