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
from shokunin.skills.motion.planning import PlanReason, cartesian_path, plan_motion

pin = lazy.load("pinocchio")

APPROACH = 0.05  # m: the hand's pre-grasp stand-off along its approach axis
LIFT = 0.06  # m: how high a picked pen is lifted before moving on
GRIP_WAIT_S = 1.0  # s: how long the gripper's state may take to show an open or a close


@register
class ReasonGrasps(CellAction):
    """The common grasps of a pen (§3.5.2, :func:`drawing.pen_job_grasps`): the pre-annotated
    side grasps feasible at its pose in the tray, shown to the camera where the arm reaches
    and along all its strokes; best (the best view, then the least joint travel) first.
    FAILURE when there is none, saying which leg allows none and what stopped its grasps (out
    of reach, joint limits, what collided)."""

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
            self.robot,
            world,
            candidates,
            pens[job.pen],
            strokes,
            self.q(cancel),
            job.pen,
            self.scene.camera.pose,
            pen.length,
            cancel.is_set,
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


def grip(action: CellAction, command: str, cancel: Event) -> dict[str, Any]:
    """Open or close the gripper and wait until its state says so: a condition ticked next
    (``HoldingPen``, after a failed lift) reads the state, which publishes at 50 Hz."""
    reply = action.bus.request("gripper", command)
    end, shown = action.bus.clock.now() + GRIP_WAIT_S, (reply.get("holding"), reply["width"])
    while (state := action.bus.state("gripper")) is None or shown != (state.message["holding"], state.message["width"]):
        if action.bus.clock.now() > end:
            raise RuntimeError(f"the gripper's state does not show it {command}d after {GRIP_WAIT_S:g} s")
        cancel.wait(0.005)
    return reply


def held_pen(action: CellAction, cancel: Event) -> str | None:
    """What the gripper's state says it holds, waiting for a first state (its subscription may
    be new)."""
    end = action.bus.clock.now() + GRIP_WAIT_S
    while (state := action.bus.state("gripper")) is None:
        if action.bus.clock.now() > end:
            raise RuntimeError(f"the gripper shows no state after {GRIP_WAIT_S:g} s")
        cancel.wait(0.005)
    return state.message.get("holding")


def back_out(action: CellAction, world, cancel: Event, holding: bool) -> bool:
    """Leave a pose where no plan can start. A pick or return stopped in the tray (a refused
    move) leaves the fingers about a pen, in contact with it or its neighbours in the planner's
    world (the straight moves in and out are not checked against it): back out as a pick does,
    straight up with a pen held, back along the hand's approach without. A slip on a surface
    that is not where it was seen leaves the pen backed off the true surface but touching the
    planner's (a pen drawing on a box's side, level with its top edge): straight up too.
    RuntimeError naming the contact when that does not clear it, or when the hand, empty,
    touches the drawing surface."""
    q = action.q(cancel)
    contact = world.collision(q)
    if contact is None:
        return True
    if holding or action.scene.surface.name not in (contact.first, contact.second):
        tcp = action.robot.fk(q)
        out = cartesian_path(action.robot, tcp, lifted_pose(tcp) if holding else approach_pose(tcp), q)
        if out.success and world.collision(out.configurations[-1]) is None:
            return action.move(out.configurations, cancel)
    raise RuntimeError(f"no plan starts where the arm stands ({contact}), and backing out does not clear it")


@register
class PickPen(CellAction):
    """Pick the pen with the first of ``grasps``: back along the hand's approach if a pick
    stopped in the tray, RRT-Connect to the pre-grasp, straight in, close, straight up. FAILURE
    (naming why, and the grasp where it is the grasp's) when a motion cannot be planned or the
    gripper closes on nothing; and, before the gripper opens, when it still holds a pen (one
    that could not be put back), which opening would drop wherever the arm stands."""

    PORTS = (
        In("job", PenJob, doc="the pen to pick"),
        In("pens", dict, doc="pen name -> pose"),
        In("grasps", list, doc="common grasps, the one to use first"),
    )

    def work(self, inputs: dict[str, Any], cancel: Event) -> bool:
        job, plan = inputs["job"], inputs["grasps"][0]
        grasp_tcp = inputs["pens"][job.pen] * plan.grasp.object_T_tcp
        held = held_pen(self, cancel)
        if held is not None:  # a pen not put back (ReturnPen failed): opening would drop it where the arm stands
            raise RuntimeError(f"the hand still holds the {held} pen: a pick would drop it where the arm stands")
        world = collision_world(self.scene, self.robot)
        grip(self, "open", cancel)
        if not back_out(self, world, cancel, holding=False):
            return False
        pre = cartesian_path(self.robot, grasp_tcp, approach_pose(grasp_tcp), plan.tray_q)
        if not pre.success:
            raise RuntimeError(f"no straight approach to the {job.pen} pen with grasp {plan.grasp.name}: {pre.reason}")
        motion = plan_motion(world, self.q(cancel), pre.configurations[-1], cancelled=cancel.is_set)
        if not motion.success:  # named by its grasp unless the start fails them all alike
            grasp = "" if motion.reason == PlanReason.INVALID_START else f" {plan.grasp.name}"
            why = f"{motion.reason} ({motion.detail})" if motion.detail else motion.reason
            raise RuntimeError(f"no path to the {job.pen} pen's pre-grasp{grasp}: {why}")
        if not self.move(motion.path, cancel) or not self.move(pre.configurations[::-1], cancel):
            return False
        closed = grip(self, "close", cancel)
        if closed.get("holding") != job.pen:
            raise RuntimeError(f"the gripper closed on {closed.get('holding')!r}, not the {job.pen} pen")
        up = cartesian_path(self.robot, grasp_tcp, lifted_pose(grasp_tcp), plan.tray_q)
        return up.success and self.move(up.configurations, cancel)


@register
class ShowPen(CellAction):
    """Move the held pen to where its grasp shows it to the camera (RRT-Connect), for the
    in-hand estimation."""

    PORTS = (In("job", PenJob, doc="the pen held"), In("grasps", list, doc="the grasp held first"))

    def work(self, inputs: dict[str, Any], cancel: Event) -> bool:
        job, plan = inputs["job"], inputs["grasps"][0]
        world = planner_world(self.scene, self.robot, job.pen, plan.grasp.object_T_tcp.inverse())
        motion = plan_motion(world, self.q(cancel), plan.show_q, cancelled=cancel.is_set)
        if not motion.success:
            raise RuntimeError(f"no path to the in-hand estimation pose: {motion.reason}")
        return self.move(motion.path, cancel)


@register
class ReturnPen(CellAction):
    """Put the held pen back where it was picked from (straight up first if a lift stopped in the
    tray; RRT-Connect above it, straight down, open, straight up), and go home, out of the
    camera's view. A pen held as picked goes back by its grasp, the pick reversed; one that has
    turned in the fingers (``in_hand``: estimated again) is laid where it was picked, level, not
    askew."""

    PORTS = (
        In("job", PenJob, doc="the pen held"),
        In("pens", dict, doc="pen name -> pose"),
        In("grasps", list, doc="the grasp held first"),
        In("in_hand", object, None, "tcp_T_pen estimated after the pen turned in the fingers; None: held as picked"),
    )

    def work(self, inputs: dict[str, Any], cancel: Event) -> bool:
        job, plan = inputs["job"], inputs["grasps"][0]
        turned = inputs["in_hand"]
        pen_T_tcp = plan.grasp.object_T_tcp if turned is None else turned.inverse()
        grasp_tcp = inputs["pens"][job.pen] * pen_T_tcp
        above = lifted_pose(grasp_tcp)
        world = planner_world(self.scene, self.robot, job.pen, pen_T_tcp.inverse())
        down = cartesian_path(self.robot, above, grasp_tcp, plan.tray_q)
        if not down.success:
            raise RuntimeError(f"no straight way down to put the {job.pen} pen back: {down.reason}")
        if not back_out(self, world, cancel, holding=True):
            return False
        motion = plan_motion(world, self.q(cancel), down.configurations[0], cancelled=cancel.is_set)
        if not motion.success:
            raise RuntimeError(f"no path back to the {job.pen} pen's place: {motion.reason}")
        if not self.move(motion.path, cancel) or not self.move(down.configurations, cancel):
            return False
        grip(self, "open", cancel)
        if not self.move(down.configurations[::-1], cancel):
            return False
        home = plan_motion(
            collision_world(self.scene, self.robot), self.q(cancel), self.robot.home, cancelled=cancel.is_set
        )
        return home.success and self.move(home.path, cancel)  # out of the camera's view
