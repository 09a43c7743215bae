"""Drawing a stroke (thesis §3.5.2, Algorithm 2): its motion planned with the pen as held, then
drawn under force control while the F/T sensor is watched for slippage."""

from __future__ import annotations

import time
from typing import Any

from py_trees.common import Status

from shokunin import lazy
from shokunin.actions.cell_action import CellAction
from shokunin.actions.draw.common import StrokeJob, planner_world
from shokunin.actions.draw.pens import back_out
from shokunin.actions.draw.slip_watch import SlipWatch
from shokunin.actions.figures import FIGURES
from shokunin.actions.motion import wait_done
from shokunin.bus import MAX_FORCE, MAX_TOOL_SPEED
from shokunin.runtime.clock import Event
from shokunin.runtime.ports import In, InOut, Out
from shokunin.runtime.registry import register
from shokunin.skills.draw import drawing
from shokunin.skills.motion.planning import cartesian_path, plan_motion

pin = lazy.load("pinocchio")


@register
class PlanStroke(CellAction):
    """The drawing motion for a stroke from its next point (``progress``), the pen held at the
    estimated ``in_hand`` pose (§3.5.2's IK sequence). FAILURE — the grasp cannot draw it — when
    a point is out of reach, off the joint limits, in collision or discontinuous. A stroke
    already drawn to its end plans nothing (``motion`` None) and succeeds."""

    PORTS = (
        In("stroke", StrokeJob, doc="the stroke"),
        In("in_hand", "pinocchio.SE3", doc="the estimated tcp_T_pen"),
        In("grasps", list, doc="common grasps, the one held first: its IK branch seeds the plan"),
        In("progress", dict, {}, "stroke index -> next point to draw"),
        In(
            "force_control",
            bool,
            True,
            "plan for force control (the tip above the surface, pressed down) or position control (pressed in)",
        ),
        Out("motion", object, "the StrokeMotion, or None when nothing is left"),
        FIGURES,
    )

    def work(self, inputs: dict[str, Any], cancel: Event) -> dict[str, Any] | bool:
        stroke = inputs["stroke"]
        first = inputs["progress"].get(stroke.index, 0)
        if first >= len(stroke.poses) - 1:
            return {"motion": None}
        started = time.perf_counter()
        world = planner_world(self.scene, self.robot, stroke.pen, inputs["in_hand"], touching=True)
        try:
            seed = inputs["grasps"][0].stroke_q[stroke.index]
            lift = drawing.CONTACT_LIFT if inputs["force_control"] else -drawing.PEN_PRESS
            motion = drawing.stroke_motion(self.robot, world, stroke.poses, inputs["in_hand"], first, seed, lift)
        except drawing.DrawingInfeasible as exc:
            self.feedback_message = f"stroke {stroke.index} {exc}"
            return False
        finally:
            self.add_time("planning_s", started)
        self.measured.first("first_drawing_motion_s", round(self.context.clock() - self.context.started, 3))
        return {"motion": motion}


@register
class DrawStroke(CellAction):
    """Draw a planned stroke under force control: move above its first point (first straight
    up, where the pen touches the surface as the planner has it: after a slip on a surface that
    is not where it was seen), then the arm's
    force mode along the path holding ``force`` N along the pen, while the F/T sensor is watched
    for slippage (Algorithm 2's lost surface, in-hand slip, blocked surface). On slippage the arm
    stops and the action fails with ``slip`` = {kind, point, force (world)}, the stroke's
    ``progress`` at that point (drawn up to it, whatever recovers next); done, at its end.
    Without ``force_control`` the path is run as planned, unwatched."""

    PORTS = (
        In("stroke", StrokeJob, doc="the stroke"),
        In("motion", object, doc="its StrokeMotion (None: nothing left)"),
        In("in_hand", "pinocchio.SE3", doc="the estimated tcp_T_pen"),
        In("force", float, 3.0, "contact force along the pen, N"),
        In("speed", float, 0.02, "drawing speed, m/s"),
        In("force_control", bool, True, "press and watch the wrench; false: follow the planned path only"),
        InOut("progress", dict, {}, "stroke index -> next point to draw"),
        Out("slip", object, "the slippage that stopped the stroke, or None"),
        FIGURES,
    )

    @classmethod
    def check_ports(cls, ports, n_children: int) -> list[str]:
        """The arm's force mode refuses what is outside its bounds after the pen has moved above the
        stroke; a literal is refused when the tree loads instead. Only a literal ``force_control``
        false lets the force be 0 (unused)."""
        control = ports.get("force_control")
        pressed = control is None or control.key is not None or control.literal
        return cls.check_range(ports, "speed", 0, MAX_TOOL_SPEED, above=True) + cls.check_range(
            ports, "force", 0, MAX_FORCE, above=pressed
        )

    def work(self, inputs: dict[str, Any], cancel: Event) -> dict[str, Any]:
        try:
            return self._draw(inputs, cancel)
        except RuntimeError as exc:  # say which stroke was interrupted
            motion = inputs["motion"]
            raise RuntimeError(
                f"stroke {inputs['stroke'].index} from point {motion.first if motion else '-'}: {exc}"
            ) from exc

    def _draw(self, inputs: dict[str, Any], cancel: Event) -> dict[str, Any]:
        stroke, motion = inputs["stroke"], inputs["motion"]
        progress = dict(inputs["progress"])
        if motion is None:
            return {"slip": None, "progress": progress}
        world = planner_world(self.scene, self.robot, stroke.pen, inputs["in_hand"])
        if not back_out(self, world, cancel, holding=True):  # after a slip the pen may touch the surface as seen
            return {"slip": None, "progress": progress}
        approach = plan_motion(world, self.q(cancel), motion.hover_q, cancelled=cancel.is_set)
        if not approach.success:
            raise RuntimeError(f"no path above stroke {stroke.index} point {motion.first}: {approach.reason}")
        if not self.move(approach.path, cancel):
            return {"slip": None, "progress": progress}
        force = inputs["force"] if inputs["force_control"] else 0.0
        started = self.context.clock()  # the robot's time (simulated in a simulation), not the computer's
        reply = self.bus.request(
            "arm",
            "follow",
            {
                "positions": motion.positions.tolist(),
                "orientation": motion.orientations[0].tolist(),
                "orientations": motion.orientations.tolist(),
                "speed": inputs["speed"],
                "force": force,
                "compliant": inputs["force_control"],
                "axis": motion.axis.tolist(),
                "stroke": stroke.index,
                "first_point": motion.first - 1,
            },
        )  # the path's point 0 is the hover above the first
        q = self.q(cancel)
        tcp_in_flange = self.robot.fk(q, "flange").actInv(self.robot.fk(q).translation)
        watcher = SlipWatch(self.bus, inputs["in_hand"], force, tcp_in_flange) if inputs["force_control"] else None
        duration = float(reply["duration_s"])
        try:
            done = wait_done(self.bus, reply["trajectory"], duration + 1.0, cancel, watcher)
        except RuntimeError:  # the arm stopped force mode (a jump, out of reach): the pen comes off first
            self._lift(inputs["in_hand"], cancel)
            raise
        self.measured.add("drawing_s", self.context.clock() - started)
        slipped = not done and watcher is not None and watcher.kind is not None
        point = max(motion.first - 1 + watcher.point, motion.first) if slipped else None
        if watcher is not None:
            self._note_force(stroke, motion.first, watcher, point)
        self._lift(inputs["in_hand"], cancel)
        if done:
            progress[stroke.index] = len(stroke.poses)
            return {"slip": None, "progress": progress}
        if not slipped:
            return {"slip": None, "progress": progress}  # halted
        tcp = self.robot.fk(self.q(cancel))
        progress[stroke.index] = point
        self.feedback_message = f"{watcher.kind} at stroke {stroke.index} point {point}"
        return {
            "slip": {
                "kind": watcher.kind,
                "point": point,
                "first": motion.first,
                "force": (tcp.rotation @ watcher.force).tolist(),
            },
            "progress": progress,
        }

    def _note_force(self, stroke: StrokeJob, first: int, watcher: SlipWatch, point: int | None) -> None:
        """The journal's ``stroke_force``: the force along and across the pen as the stroke was
        drawn from its point ``first``, and the slippage that stopped it at stroke point ``point``
        (its kind and time)."""
        slip = None
        if point is not None:
            times = watcher.profile["sensor_t"]
            slip = {"kind": watcher.kind, "point": point, "sensor_t": times[-1] if times else None}
        self.note(
            "stroke_force",
            stroke=stroke.index,
            first_point=first,
            pen=stroke.pen,
            commanded_n=watcher.commanded,
            slip=slip,
            **watcher.profile,
        )

    def _lift(self, in_hand: pin.SE3, cancel: Event) -> None:
        """Take the pen off the surface: back along itself, as far as a stroke starts above its
        first point (straight up would drag a pen tilted over an edge along the face beside it)."""
        q = self.q(cancel)
        here = self.robot.fk(q)
        back = here.rotation @ in_hand.rotation[:, 2] * drawing.HOVER  # the pen's axis points from the tip to its end
        lift = cartesian_path(self.robot, here, pin.SE3(here.rotation, here.translation + back), q)
        if lift.success:
            self.move(lift.configurations, cancel)

    def finish(self, result: Any) -> Status:
        super().finish(result)
        return Status.FAILURE if result["slip"] is not None else Status.SUCCESS
