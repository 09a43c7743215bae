"""One bend of the bend tree (thesis Fig. 5.13): into the bending pose, the angle the springback
model says to command, the bend, a capture while the roller presses and one after release, the
springback measured from the two and the model updated (or the update skipped, and why); a
stalled bend retried once after the drive is reset and homed, else a safe stop."""

from __future__ import annotations

from typing import Any

import numpy as np
from py_trees.common import Status

from shokunin import lazy
from shokunin.actions.bend.job import BendJob
from shokunin.actions.cell_action import CellAction
from shokunin.actions.figures import FIGURES, recovery
from shokunin.runtime.clock import Event
from shokunin.runtime.errors import DeviceFault
from shokunin.runtime.node import Action
from shokunin.runtime.ports import In, Out
from shokunin.runtime.registry import register
from shokunin.skills.bend.wire_points import off_machine, off_rollers

pin = lazy.load("pinocchio")

STIFFNESS_N_M = 300.0  # N/m: a compliant hold's yield along the die
REPOSE_SHIFT = 0.06  # m: active measurement carries the lifted wire this far to one side
SEEN_TILT = np.radians(30.0)  # rad: a wire standing up is seen turned this much (shiny: within 60° of its normal)
SEAT_OFF = 0.0015  # m: a stretch seen within this of where the plan has it, end to end, is seated already
# (the groove holds a wire within 2 mm; the seen axis is good to about 1 mm: a pixel, 0.5 mm, and the band seen)
MAX_SEAT_SHIFT = 0.015  # m: a stretch further off is not the wire the plan has ...
MAX_SEAT_TURN = np.radians(15.0)  # rad: ... nor one turned more
REPOSE_SIDES = tuple(
    np.array(side, dtype=float) for side in ([-1, 0, 0], [0, -1, 0], [1, 0, 0], [0, 1, 0])
)  # machine axes
JOB = In("job", BendJob, doc="the plan")
STEP = In("step", int, doc="the step of the order")
REACHED = In("reached_deg", float, doc="the roller angle the bend went to")
TOUCH = In("touch_deg", float, doc="where the roller touched the wire")
MACHINE = In("machine", "pinocchio.SE3", doc="the machine's frame, as detected")


@register
class MoveToBend(CellAction):
    """Move the arm holding the wire into the bending pose of ``step``: the plan's motion from
    the pickup or the last bend (pulling the wire on between the rollers, or a pick-and-place).
    FAILURE naming why when the arm refuses or stalls (the tree prunes that step and re-plans)."""

    PORTS = (JOB, STEP)

    def work(self, inputs: dict[str, Any], cancel: Event) -> bool:
        self.bus.request("arm", "stiffen")  # a compliant hold ends before the arm moves
        plan, step = inputs["job"].plan, inputs["step"]
        if step == plan.first and plan.entry is not None:
            motion = plan.entry
        elif step > plan.first:
            motion = plan.motions[step - 1 - plan.first]
        else:
            raise RuntimeError(f"the plan has no motion into step {step} (it starts at step {plan.first})")
        return self.move(motion.path, cancel)


@register
class SeatWire(CellAction):
    """Seat the wire in the rollers as it is seen, not as the plan has it: a capture in the
    bending pose, the straight stretch of wire that should lie in the rollers at ``step`` (from
    the bend made nearest it on the hand's side to the next beyond) found in it by its axis, and
    the hand moved so that the axis lies where the plan puts it. The bends made lie as bent, not
    as planned, so a wire carried in by a pick-and-place through them can come out of the
    rollers; so can a wire turned in the fingers. It moves only when an end of the stretch lies
    more than ``SEAT_OFF`` off (the rollers' taper guides a wire that near), and with
    ``reseat`` (after a press that bent nothing) journals a ``wire_reseated`` recovery. FAILURE
    naming why when the stretch lies more than ``MAX_SEAT_SHIFT`` or ``MAX_SEAT_TURN`` off, or
    the hand cannot get there; a stretch not seen (end-on, hidden) is pressed as planned, but
    not re-seated."""

    PORTS = (
        JOB,
        STEP,
        MACHINE,
        In("reseat", bool, False, "a recovery: the press before bent nothing"),
        FIGURES,
    )

    def initialise(self) -> None:
        if self.get("reseat"):
            recovery(self, "wire_reseated", step=self.get("step"))
        super().initialise()

    def work(self, inputs: dict[str, Any], cancel: Event) -> bool:
        from shokunin.skills.bend.wire_points import seating, seen_stretch
        from shokunin.skills.geometry.transforms import transformed
        from shokunin.skills.motion.planning import cartesian_path

        self.bus.request("arm", "stiffen")
        job, step, machine = inputs["job"], inputs["step"], inputs["machine"]
        stretch, rest = job.stretch(step)
        q = self.q(cancel)
        here = self.robot.fk(q)
        planned = job.wire_in_world(self.robot.fk(job.plan.configurations[step - job.plan.first]))
        near, other = (transformed(points, job.wire_in_world(here)) for points in (stretch, rest))
        self.measured.add("captures", 1, digits=0)
        cloud = off_rollers(self.capture(), job.cell.bender, machine, 0.0)
        axis = seen_stretch(cloud, near, other, self.scene.camera.pose.translation, job.cell.bender.wire_radius)
        if axis is None:  # seen end-on, or hidden: pressed as planned (a press that bends nothing is caught)
            self.measured.append("seated", {"step": step, "seen": False})
            if inputs["reseat"]:
                raise RuntimeError("the wire's stretch into the rollers is not seen: nothing to seat it by")
            return True
        goal = transformed(stretch, planned)
        correction = seating(axis, goal)
        shift = float(np.linalg.norm(correction.inverse().act(goal.mean(axis=0)) - goal.mean(axis=0)))  # seen off goal
        turn = float(np.linalg.norm(pin.log3(correction.rotation)))
        ends = goal[[0, -1]] - axis[0]
        off = float(
            np.max(np.linalg.norm(ends - np.outer(ends @ axis[1], axis[1]), axis=1))
        )  # the goal's ends off the axis
        moving = off >= SEAT_OFF or inputs["reseat"]
        row = {
            "step": step,
            "seen": True,
            "off_mm": round(off * 1e3, 2),
            "shift_mm": round(shift * 1e3, 2),
            "turn_deg": round(float(np.degrees(turn)), 2),
            "moved": moving,
        }
        self.measured.append("seated", row)
        if shift > MAX_SEAT_SHIFT or turn > MAX_SEAT_TURN:
            raise RuntimeError(
                f"the wire lies {shift * 1e3:.1f} mm and {np.degrees(turn):.1f}° from where the plan has it in the "
                f"rollers, more than the {MAX_SEAT_SHIFT * 1e3:.0f} mm and {np.degrees(MAX_SEAT_TURN):.0f}° it is "
                "seated by"
            )
        if not moving:
            return True
        path = cartesian_path(self.robot, here, correction * here, q)
        if not path.success:
            raise RuntimeError(
                f"the hand cannot seat the wire ({shift * 1e3:.1f} mm, {np.degrees(turn):.1f}°): {path.reason}"
            )
        return self.move(path.configurations, cancel)


@register
class PredictBend(Action):
    """The roller angle for ``step``'s bend: where the bending roller touches the wire, plus the
    angle to bend it to, the goal's corrected by the springback model (θ with θ − f(θ) = θ_goal,
    eq. 5.6) once it has a measurement and ``compensate`` is on, else the goal's own."""

    PORTS = (
        JOB,
        STEP,
        In("springback", "shokunin.skills.bend.springback.SpringbackModel", doc="the springback model"),
        In("compensate", bool, True, "correct the angle for the springback"),
        Out("roller_deg", float, "the roller's angle to bend to, degrees from the machine's zero"),
        Out("touch_deg", float, "where the roller touches the wire, degrees"),
        Out("unmodelled", bool, "bent without a model: the two-time first bend presses again once it has one"),
    )

    def update(self) -> Status:
        job, model = self.get("job"), self.get("springback")
        step = self.get("step")
        goal = job.bending.bends[job.bend_at(step)].angle
        compensated = self.get("compensate") and model.ready
        angle = model.corrected_angle(goal) if compensated else goal
        touch = job.touch(step)
        self.set("roller_deg", float(np.degrees(touch + angle)))
        self.set("touch_deg", float(np.degrees(touch)))
        self.set("unmodelled", bool(self.get("compensate") and not model.ready))
        return Status.SUCCESS


@register
class HoldCompliant(CellAction):
    """Compliant holding (beyond the thesis, §5.6: its largest error came from the rollers
    dragging the held wire): with ``compliant``, the arm yields along the die's tangent at
    ``stiffness_n_m`` while the roller turns, so the wire is pulled through with the hand rather
    than through the fingers; the hand stays where the pull left it. First, with
    ``feed_forward``, the hand draws the wire back along the die by the pull the drag model
    predicts for this press, so the rollers pull the bend to where the plan has it. Without
    ``compliant``, the arm holds fast (and the wire may slide in its fingers); ``held`` is then
    None."""

    PORTS = (
        In("compliant", bool, True, "yield along the die's tangent while the roller turns"),
        In("stiffness_n_m", float, STIFFNESS_N_M, "the yield's stiffness"),
        In("drag", "shokunin.skills.bend.drag.DragModel", doc="the drag model (shokunin.skills.bend.drag)"),
        In("feed_forward", bool, True, "draw the wire back by the predicted pull first (not to press a bend again)"),
        In("roller_deg", float, doc="the roller angle the bend goes to"),
        TOUCH,
        MACHINE,
        Out("held", object, "the tcp (world) where the hold began: how far the hand yields is measured from it"),
        FIGURES,
    )

    @classmethod
    def check_ports(cls, ports, n_children: int) -> list[str]:
        return cls.check_range(ports, "stiffness_n_m", 50.0, 20_000.0)

    def work(self, inputs: dict[str, Any], cancel: Event) -> dict[str, Any] | bool:
        from shokunin.skills.motion.planning import cartesian_path

        if not inputs["compliant"]:
            return {"held": None}
        axis = inputs["machine"].rotation[:, 1]  # the die's tangent: the rollers pull the wire along +y
        q = self.q(cancel)
        here = self.robot.fk(q)
        pull = inputs["drag"].predict(np.radians(inputs["roller_deg"] - inputs["touch_deg"]))
        if inputs["feed_forward"] and pull > 0.0:
            back = pin.SE3(here.rotation, here.translation - axis * pull)
            path = cartesian_path(self.robot, here, back, q)
            if not path.success:
                raise RuntimeError(f"the wire cannot be drawn back {pull * 1e3:.2f} mm for the drag: {path.reason}")
            if not self.move(path.configurations, cancel):
                return False
            here = self.robot.fk(self.q(cancel))
            self.measured.append("drag_fed_mm", round(float(pull) * 1e3, 3))
        self.bus.request("arm", "comply", {"axis": axis.tolist(), "stiffness_n_m": inputs["stiffness_n_m"]})
        return {"held": here}


@register
class HoldFast(CellAction):
    """End a compliant hold: the arm holds where it stands."""

    def work(self, inputs: dict[str, Any], cancel: Event) -> bool:
        self.bus.request("arm", "stiffen")
        return True


@register
class ReadDrag(CellAction):
    """The rollers' drag on the held wire once the roller has pressed: the pull on the hand along
    the die's tangent (the wrist F/T sensor) and, held compliant, how far the hand yielded along
    it (the arm's joints), which the drag model learns from."""

    PORTS = (
        MACHINE,
        In("held", object, None, "the tcp where the compliant hold began (None: held fast)"),
        In("drag", "shokunin.skills.bend.drag.DragModel", doc="the drag model: updated"),
        REACHED,
        TOUCH,
        Out("drag_n", float, "N along the die's tangent"),
        Out("yield_mm", object, "how far the hand yielded along it, mm (None: held fast)"),
    )

    def work(self, inputs: dict[str, Any], cancel: Event) -> dict[str, Any]:
        state = self.bus.state("ft")
        if state is None:
            raise RuntimeError("no state from the F/T sensor")
        axis = inputs["machine"].rotation[:, 1]
        q = self.q(cancel)
        force = self.robot.fk(q, "flange").rotation @ np.asarray(state.message["force"])  # world
        yielded = None
        if inputs["held"] is not None:
            yielded = float(axis @ (self.robot.fk(q).translation - inputs["held"].translation))
            inputs["drag"].update(np.radians(inputs["reached_deg"] - inputs["touch_deg"]), yielded)
        return {
            "drag_n": round(float(force @ axis), 2),
            "yield_mm": None if yielded is None else round(yielded * 1e3, 3),
        }


@register
class CaptureWire(CellAction):
    """Capture the cell (world frame) with the arm where it stands: the wire, to measure its
    springback or its shape; with ``machine``, less the machine's own points (the bending
    roller at its zero). FAILURE when the frame is dropped."""

    PORTS = (
        In("machine", "pinocchio.SE3", None, "the machine's frame, as detected: drop its points"),
        In("job", BendJob, None, "the plan (its machine's rollers), with ``machine``"),
        Out("cloud", np.ndarray, "the capture, world frame (n x 3)"),
        Out("at", np.ndarray, "the arm's configuration at the capture"),
        FIGURES,
    )

    def work(self, inputs: dict[str, Any], cancel: Event) -> dict[str, Any]:
        self.measured.add("captures", 1, digits=0)
        cloud = self.capture()
        if inputs["machine"] is not None:
            cloud = off_rollers(cloud, inputs["job"].cell.bender, inputs["machine"], 0.0)
        return {"cloud": cloud, "at": self.q(cancel)}


@register
class FitSpringback(CellAction):
    """The springback of ``step``'s bend from the capture while the roller pressed and the one
    after release (Fig. 5.13(c)): the wire's points past the bend (off the rollers and the plate),
    the primitive of the straight stretch there as the plan has it fitted to each by a turn about
    the centre roller's axis, δθ the difference of the turns. Writes the measurement, or why there
    is none (the wire occluded, a capture lost, no straight stretch to fit)."""

    PORTS = (
        JOB,
        STEP,
        In("pressed", object, doc="the capture while the roller pressed (None: lost)"),
        In("pressed_at", np.ndarray, doc="the arm's configuration then"),
        In("released", object, doc="the capture after release (None: lost)"),
        In("released_at", np.ndarray, doc="the arm's configuration then"),
        REACHED,
        TOUCH,
        MACHINE,
        Out(
            "measurement",
            "shokunin.skills.bend.springback.SpringbackMeasurement",
            "the springback seen, or why not (shokunin.skills.bend.springback)",
        ),
    )

    def work(self, inputs: dict[str, Any], cancel: Event) -> dict[str, Any]:
        from shokunin.skills.bend.springback import SpringbackMeasurement, measure_springback
        from shokunin.skills.geometry.transforms import transformed

        job, step = inputs["job"], inputs["step"]
        wrapped = np.radians(inputs["reached_deg"] - inputs["touch_deg"])
        planned = job.plan.configurations[step - job.plan.first]  # where the plan put the wire in the rollers
        in_world = job.wire_in_world(self.robot.fk(planned))
        primitive, rest = (transformed(points, in_world) for points in job.segment(step, wrapped))
        if len(primitive) < 10:
            return {"measurement": SpringbackMeasurement(None, "no straight stretch past the bend to fit")}
        clouds = []
        for name, roller in (("pressed", inputs["reached_deg"]), ("released", 0.0)):  # released: back at its zero
            cloud = inputs[name]
            if cloud is None:
                return {"measurement": SpringbackMeasurement(None, f"the {name} capture was lost")}
            clouds.append(off_machine(cloud, job.cell.bender, inputs["machine"], np.radians(roller), primitive, rest))
        # The wire moves with the hand (a compliant hold yields while the roller presses): seen from where it pressed
        hand = self.robot.fk(inputs["pressed_at"]) * self.robot.fk(inputs["released_at"]).inverse()
        clouds[1] = transformed(clouds[1], hand)
        machine = inputs["machine"]
        pivot = (machine.translation, machine.rotation[:, 2])  # the centre roller's axis: the wire turns about it
        return {"measurement": measure_springback(primitive, *clouds, pivot=pivot)}


@register
class CaptureReposed(CellAction):
    """Active measurement: lift the wire out of the rollers (30 mm) and carry it REPOSE_SHIFT to
    one side (the first side with a straight, collision-free path), capture there, and put it
    back. With ``tilt_deg``, the hand also turns the wire that much there about the machine's x
    axis and then about its y axis (each either way, or else by SEEN_TILT, the first that can be
    reached), a capture at each, so stretches the camera sees end-on (a thin wire standing up) are seen too. The
    captures come back as the camera would have seen the wire in the bending pose (moved back
    with the hand, the machine's own points dropped first), for FitSpringback or FinalShape.
    FAILURE naming why when no side can be reached or a capture fails."""

    PORTS = (
        JOB,
        MACHINE,
        In("tilt_deg", float, 0.0, "more views with the wire turned this much about the machine's x and y (0: none)"),
        Out("cloud", np.ndarray, "the captures from the re-posed wire, as if in the bending pose (world)"),
        FIGURES,
    )

    @classmethod
    def check_ports(cls, ports, n_children: int) -> list[str]:
        return cls.check_range(ports, "tilt_deg", 0.0, 60.0)

    def work(self, inputs: dict[str, Any], cancel: Event) -> dict[str, Any] | bool:
        from shokunin.skills.bend.motion import LIFT
        from shokunin.skills.motion.planning import cartesian_path

        job, machine, world = inputs["job"], inputs["machine"], inputs["job"].cell.world
        q = self.q(cancel)
        here = self.robot.fk(q)
        up = machine.rotation[:, 2] * LIFT
        raised = pin.SE3(here.rotation, here.translation + up)
        lift = cartesian_path(self.robot, here, raised, q, world=world)
        if not lift.success:
            raise RuntimeError(f"the wire cannot be lifted out of the rollers: {lift.reason}")
        for side in REPOSE_SIDES:
            there = pin.SE3(here.rotation, raised.translation + machine.rotation @ side * REPOSE_SHIFT)
            carry = cartesian_path(self.robot, raised, there, lift.configurations[-1], world=world)
            if carry.success:
                break
        else:
            raise RuntimeError("no side to re-pose the wire to within a small motion")
        reposed = np.vstack([lift.configurations, carry.configurations[1:]])
        tilt = np.radians(inputs["tilt_deg"])
        tilts = []
        angles = [tilt, -tilt] + ([SEEN_TILT, -SEEN_TILT] if tilt > SEEN_TILT else [])
        for axis in machine.rotation[:, :2].T if tilt > 0.0 else ():  # about the machine's x, then its y
            for turn in (axis * angle for angle in angles):  # either way, then less: the first that can be reached
                turned = pin.SE3(pin.exp3(turn) @ there.rotation, there.translation)
                leg = cartesian_path(self.robot, there, turned, reposed[-1], world=world)
                if leg.success:
                    tilts.append(leg.configurations)
                    break
        if not self.move(reposed, cancel):
            return False
        try:
            clouds = [self._capture_back(job, machine, here, reposed[-1])]
            for leg in tilts:
                if not self.move(leg, cancel):
                    return False
                clouds.append(self._capture_back(job, machine, here, leg[-1]))
                if not self.move(leg[::-1], cancel):
                    return False
        finally:
            back = self.move(reposed[::-1], cancel)
        if not back:
            return False
        self.measured.append("reposed_views", len(clouds))
        return {"cloud": np.vstack(clouds)}

    def _capture_back(self, job: BendJob, machine: pin.SE3, here: pin.SE3, q: np.ndarray) -> np.ndarray:
        """A capture with the arm at ``q``, the machine's points dropped, moved back with the
        hand to where it holds the wire at ``here``."""
        from shokunin.skills.geometry.transforms import transformed

        self.measured.add("captures", 1, digits=0)
        seen = off_rollers(self.capture(), job.cell.bender, machine, 0.0)
        return transformed(seen, here * self.robot.fk(q).inverse())


@register
class UpdateSpringback(Action):
    """Feed the measured springback to the model (ridge regression, eq. 5.7) with the angle the
    roller bent the wire to. FAILURE, naming why, when there is no measurement (the tree skips
    the update); one more than 10° off the prediction is an outlier: journaled as a
    ``springback_outlier`` recovery and not used."""

    PORTS = (
        In(
            "measurement",
            "shokunin.skills.bend.springback.SpringbackMeasurement",
            doc="the springback seen, or why not",
        ),
        In("springback", "shokunin.skills.bend.springback.SpringbackModel", doc="the springback model: updated"),
        REACHED,
        TOUCH,
        In("reposed", bool, False, "the released capture was taken re-posed (active measurement): journaled"),
        FIGURES,
    )

    def update(self) -> Status:
        measurement, model = self.get("measurement"), self.get("springback")
        if not measurement.measurable:
            self.feedback_message = measurement.reason
            return Status.FAILURE
        if self.get("reposed"):
            recovery(self, "springback_reposed", measured_deg=round(float(np.degrees(measurement.angle)), 2))
        angle = float(np.radians(self.get("reached_deg") - self.get("touch_deg")))
        if not model.update(angle, measurement.angle):
            predicted = np.degrees(model.predict(angle))
            recovery(
                self,
                "springback_outlier",
                measured_deg=round(float(np.degrees(measurement.angle)), 2),
                predicted_deg=round(float(predicted), 2),
            )
        return Status.SUCCESS


@register
class SkipSpringbackUpdate(Action):
    """The springback could not be measured: the model stays as it was, and the next bend is
    compensated with it; a ``springback_update_skipped`` recovery names why."""

    PORTS = (
        In(
            "measurement",
            "shokunin.skills.bend.springback.SpringbackMeasurement",
            doc="why the springback was not measured",
        ),
        FIGURES,
    )

    def update(self) -> Status:
        recovery(self, "springback_update_skipped", reason=self.get("measurement").reason)
        return Status.SUCCESS


@register
class RecoverBender(CellAction):
    """The bend failed (a stall, the drive not answering): reset the drive's fault and home it,
    so the bend can be retried (or the run stopped with the drive homed); a ``bender_reset``
    recovery names why it failed."""

    PORTS = (FIGURES,)

    def initialise(self) -> None:
        recovery(self, "bender_reset")
        super().initialise()

    def work(self, inputs: dict[str, Any], cancel: Event) -> bool:
        from shokunin.actions.bend.machine import HOME_S

        end = self.bus.clock.now() + HOME_S
        while not cancel.wait(0.05):  # the driver may be re-homing the drive of itself (a stall)
            state = self.bus.state("bender")
            if state is not None and state.message["homed"] and not state.message["moving"]:
                return True
            if self.bus.clock.now() > end:
                break
        reply = self.bus.request("bender", "reset", timeout_s=5.0)
        while not cancel.wait(0.05):
            state = self.bus.state("bender")
            if state is not None and state.message["done"] >= reply["motion"]:
                return bool(state.message["homed"])
            if state is not None and state.message["failed"] >= reply["motion"]:
                raise RuntimeError(f"the bender could not be reset: {state.message['error']}")
        return False


@register
class SafeStop(CellAction):
    """The bend failed again: stop the roller, journal the wire's state (the bends made, the one
    that failed) and end the run as a fault (exit 3), with the reason."""

    PORTS = (JOB, In("step", int, doc="the step that failed"))

    def initialise(self) -> None:
        job, step = self.get("job"), self.get("step")
        failed = self.context.last_failure
        self.why = failed[1] if failed else "the bend failed"
        self.context.emit("wire_state", node=self.path, bends_made=list(job.done), failed_bend=job.bend_at(step))
        super().initialise()

    def work(self, inputs: dict[str, Any], cancel: Event) -> bool:
        self.bus.request("bender", "stop")
        raise DeviceFault("bender", f"bend {inputs['job'].bend_at(inputs['step'])} failed twice: {self.why}")


@register
class MarkBent(CellAction):
    """``step``'s bend is made: it joins the bends done, and the result gets its row: the goal,
    the angle bent to, the springback measured (None where skipped) and, in a simulated cell,
    the true one."""

    PORTS = (
        JOB,
        STEP,
        In(
            "measurement",
            "shokunin.skills.bend.springback.SpringbackMeasurement",
            doc="the springback seen, or why not",
        ),
        REACHED,
        TOUCH,
        In("springback", "shokunin.skills.bend.springback.SpringbackModel", doc="the springback model"),
        In("drag_n", float, None, "the pull on the hand while the roller pressed"),
        In("yield_mm", object, None, "how far the hand yielded to it, mm (None: held fast)"),
        FIGURES,
    )

    def work(self, inputs: dict[str, Any], cancel: Event) -> bool:
        job, step, measurement, model = inputs["job"], inputs["step"], inputs["measurement"], inputs["springback"]
        index = job.bend_at(step)
        job.done.append(index)
        row = {
            "bend": index,
            "goal_deg": round(float(np.degrees(job.bending.bends[index].angle)), 2),
            "commanded_deg": round(inputs["reached_deg"] - inputs["touch_deg"], 2),
            "springback_deg": round(float(np.degrees(measurement.angle)), 2) if measurement.measurable else None,
            "model": [round(model.a, 4), round(float(np.degrees(model.b)), 3)],
            "drag_n": inputs["drag_n"],
            "yield_mm": inputs["yield_mm"],
        }
        world = self.cell.simulated_world()
        wire = world.wire if world is not None else None
        if wire is not None and len(wire.bends) == len(job.done):  # the true wire took this bend: the latest
            true = wire.bends[-1]
            row.update(
                true_springback_deg=round(float(np.degrees(true.springback)), 2),
                true_angle_deg=round(float(np.degrees(true.angle)), 2),
                slipped_mm_sim=round(world.slipped * 1e3, 2),
            )
        self.measured.append("bends_made", row)
        return True
