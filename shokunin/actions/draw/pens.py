"""Handling a pen (thesis §3.5.2): its common grasps, picking it, showing it to the camera and
putting it back."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from shokunin import lazy
from shokunin.actions.cell_action import CellAction
from shokunin.actions.draw.common import PenJob, planner_world
from shokunin.actions.figures import FIGURES
from shokunin.runtime.clock import Event
from shokunin.runtime.ports import In, Out
from shokunin.runtime.registry import register
from shokunin.scene import collision_world
from shokunin.skills.draw import drawing
from shokunin.skills.motion.grasps import pen_grasps
from shokunin.skills.motion.planning import cartesian_path, plan_motion

pin = lazy.load("pinocchio")

APPROACH = 0.05  # m: the hand's pre-grasp stand-off along its approach axis
LIFT = 0.06  # m: how high a picked pen is lifted before moving on


@register
class ReasonGrasps(CellAction):
    """The common grasps of a pen (§3.5.2, :func:`drawing.pen_job_grasps`): the pre-annotated
    side grasps feasible at its pose in the tray, at the estimation pose and along all its
    strokes; best (least joint travel) first. FAILURE when there is none, saying which leg
    allows none and what stopped its grasps (out of reach, joint limits, what collided)."""

    PORTS = (
        In("job", PenJob, doc="the pen and its strokes"),
        In("pens", dict, doc="pen name -> pose"),
        Out("grasps", list, "PenGrasps, best first"),
        FIGURES,
    )

    def work(self, inputs: dict[str, Any], cancel: Event) -> dict[str, Any] | bool:
        started = time.perf_counter()
        job, pens = inputs["job"], inputs["pens"]
        pen = self.scene.pen(job.pen)
        candidates = pen_grasps(pen.length, 2 * pen.radius)
        world = planner_world(self.scene, self.robot, job.pen, candidates[0].object_T_tcp.inverse(), touching=True)
        strokes = {stroke.index: stroke.poses for stroke in job.strokes}
        plans, found = drawing.pen_job_grasps(
            self.robot, world, candidates, pens[job.pen], strokes, self.q(cancel), job.pen
        )
        self.measured.append("common_grasps", len(plans))
        self.add_time("planning_s", started)
        if not plans:
            why = drawing.no_common_grasp(found, list(strokes))
            self.feedback_message = f"no common grasp for the {job.pen} pen: {why}"
            return False
        return {"grasps": plans}


def approach_pose(grasp_tcp: pin.SE3) -> pin.SE3:
    """The pre-grasp: the hand backed off ``APPROACH`` along its approach axis."""
    return grasp_tcp * pin.SE3(np.eye(3), np.array([0.0, 0.0, -APPROACH]))


def lifted_pose(grasp_tcp: pin.SE3) -> pin.SE3:
    """The grasp ``LIFT`` straight up: where a picked pen is lifted to, and a returned one lowered from."""
    return pin.SE3(np.eye(3), np.array([0.0, 0.0, LIFT])) * grasp_tcp


@register
class PickPen(CellAction):
    """Pick the pen with the first of ``grasps``: RRT-Connect to the pre-grasp, straight in,
    close, straight up. FAILURE (naming why) when a motion cannot be planned or the gripper
    closes on nothing."""

    PORTS = (
        In("job", PenJob, doc="the pen to pick"),
        In("pens", dict, doc="pen name -> pose"),
        In("grasps", list, doc="common grasps, the one to use first"),
    )

    def work(self, inputs: dict[str, Any], cancel: Event) -> bool:
        job, plan = inputs["job"], inputs["grasps"][0]
        grasp_tcp = inputs["pens"][job.pen] * plan.grasp.object_T_tcp
        world = collision_world(self.scene, self.robot)
        start = self.q(cancel)
        self.bus.request("gripper", "open")
        pre = cartesian_path(self.robot, grasp_tcp, approach_pose(grasp_tcp), plan.tray_q)
        if not pre.success:
            raise RuntimeError(f"no straight approach to the {job.pen} pen: {pre.reason}")
        motion = plan_motion(world, start, pre.configurations[-1])
        if not motion.success:
            raise RuntimeError(f"no path to the {job.pen} pen's pre-grasp: {motion.reason}")
        if not self.move(motion.path, cancel) or not self.move(pre.configurations[::-1], cancel):
            return False
        closed = self.bus.request("gripper", "close")
        if closed.get("holding") != job.pen:
            raise RuntimeError(f"the gripper closed on {closed.get('holding')!r}, not the {job.pen} pen")
        up = cartesian_path(self.robot, grasp_tcp, lifted_pose(grasp_tcp), plan.tray_q)
        return up.success and self.move(up.configurations, cancel)


@register
class ShowPen(CellAction):
    """Move the held pen to the in-hand estimation pose (RRT-Connect), in the camera's view."""

    PORTS = (In("job", PenJob, doc="the pen held"), In("grasps", list, doc="the grasp held first"))

    def work(self, inputs: dict[str, Any], cancel: Event) -> bool:
        job, plan = inputs["job"], inputs["grasps"][0]
        world = planner_world(self.scene, self.robot, job.pen, plan.grasp.object_T_tcp.inverse())
        motion = plan_motion(world, self.q(cancel), plan.show_q)
        if not motion.success:
            raise RuntimeError(f"no path to the in-hand estimation pose: {motion.reason}")
        return self.move(motion.path, cancel)


@register
class ReturnPen(CellAction):
    """Put the held pen back where it was picked from (RRT-Connect above it, straight down, open,
    straight up), and go home, out of the camera's view."""

    PORTS = (
        In("job", PenJob, doc="the pen held"),
        In("pens", dict, doc="pen name -> pose"),
        In("grasps", list, doc="the grasp held first"),
    )

    def work(self, inputs: dict[str, Any], cancel: Event) -> bool:
        job, plan = inputs["job"], inputs["grasps"][0]
        grasp_tcp = inputs["pens"][job.pen] * plan.grasp.object_T_tcp
        above = lifted_pose(grasp_tcp)
        world = planner_world(self.scene, self.robot, job.pen, plan.grasp.object_T_tcp.inverse())
        down = cartesian_path(self.robot, above, grasp_tcp, plan.tray_q)
        if not down.success:
            raise RuntimeError(f"no straight way down to put the {job.pen} pen back: {down.reason}")
        motion = plan_motion(world, self.q(cancel), down.configurations[0])
        if not motion.success:
            raise RuntimeError(f"no path back to the {job.pen} pen's place: {motion.reason}")
        if not self.move(motion.path, cancel) or not self.move(down.configurations, cancel):
            return False
        self.bus.request("gripper", "open")
        if not self.move(down.configurations[::-1], cancel):
            return False
        home = plan_motion(collision_world(self.scene, self.robot), self.q(cancel), self.robot.home)
        return home.success and self.move(home.path, cancel)  # out of the camera's view
