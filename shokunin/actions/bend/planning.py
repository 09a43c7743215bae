"""The bend tree's planning (thesis Fig. 5.7): the goal, the machine found by the camera, the
parameterization (Algorithm 4) and the task and motion plan (Algorithm 5), re-planned from the
bends made when a motion fails as it runs; and taking the wire where it lies.

A curve the machine cannot make is refused before the wire is taken: a curve file that is not
one when the tree loads (:func:`~shokunin.skills.bend.curve.read_curve`, exit 2), a fit further
from the goal than the run could pass when it is planned, naming where and why
(:func:`~shokunin.skills.bend.parameters.misfit`)."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from shokunin import lazy
from shokunin.actions.bend.job import SHAPES, BendJob, goal_curve, goal_file
from shokunin.actions.cell_action import CellAction
from shokunin.actions.figures import FIGURES, recovery
from shokunin.runtime.async_action import stoppable
from shokunin.runtime.clock import Event
from shokunin.runtime.node import Action
from shokunin.runtime.ports import In, InOut, Out
from shokunin.runtime.registry import register
from shokunin.skills.bend.fitting import fit_machine
from shokunin.skills.geometry.transforms import transformed

pin = lazy.load("pinocchio")

MIN_MACHINE_FIT = 0.5  # share of the model's points the fitted cloud must find
TOLERANCE = 5e-4  # m: ε, the parameterization's mean error (Table 5.2)
MAX_FIT_RMSE = 1.5e-3  # m: a fit further from the goal is refused: the run's final check (max_rmse_mm) could not pass
DP_START = 1e-3  # m: a fit that misses is tried again from the Douglas–Peucker polyline within this (the thesis's code)
PLANNING_TIMEOUT_S = 120.0


@register
class StartBend(Action):
    """The bend's goal and what is known before any bend: ``shape`` (a named goal or a curve
    file) as dense points; the springback and drag models, empty. FAILURE naming why when the cell has no
    bending machine or no wire, or the wire is too short for the goal and the hand's handle. A
    shape that is neither a name nor a readable curve file is refused when the tree loads."""

    PORTS = (
        In("shape", str, "pentagon", f"{', '.join(SHAPES)}, or a curve file (k x 3 points, mm: .npy, .csv, .txt)"),
        Out("goal", np.ndarray, "the goal's dense points (m, its own frame)"),
        Out(
            "springback",
            "shokunin.skills.bend.springback.SpringbackModel",
            "the springback model (shokunin.skills.bend.springback), nothing measured yet",
        ),
        Out(
            "drag",
            "shokunin.skills.bend.drag.DragModel",
            "the rollers' drag on the held wire (shokunin.skills.bend.drag), nothing measured yet",
        ),
    )

    @classmethod
    def check_ports(cls, ports, n_children: int) -> list[str]:
        binding = ports.get("shape")
        if binding is None or binding.key is not None:
            return []
        try:
            if binding.literal not in SHAPES:
                goal_file(str(binding.literal))  # read now, so that a file that is not a curve stops the load
        except ValueError as exc:
            return [str(exc)]
        return []

    def setup(self, **kwargs) -> None:
        from shokunin.cell import cell_of

        super().setup(**kwargs)
        self.scene = cell_of(self).scene

    def update(self):
        from py_trees.common import Status

        from shokunin.skills.bend.drag import DragModel
        from shokunin.skills.bend.motion import HANDLE
        from shokunin.skills.bend.springback import SpringbackModel

        scene = self.scene
        if scene.machine is None or scene.wire is None:
            self.feedback_message = f"scene {scene.id!r} has no bending machine and wire to bend (scenes/bend.yaml)"
            return Status.FAILURE
        try:
            goal = goal_curve(self.get("shape"))
        except ValueError as exc:  # a curve file that is not one (a shape from the blackboard: not checked at load)
            self.feedback_message = str(exc)
            return Status.FAILURE
        length = float(np.linalg.norm(np.diff(goal, axis=0), axis=1).sum())
        if length + HANDLE > scene.wire.length:
            self.feedback_message = (
                f"the goal needs {length * 1e3:.0f} mm of wire and the hand {HANDLE * 1e3:.0f} mm: "
                f"the wire is {scene.wire.length * 1e3:.0f} mm"
            )
            return Status.FAILURE
        self.set("goal", goal)
        self.set("springback", SpringbackModel())
        self.set("drag", DragModel())
        return Status.SUCCESS


@register
class DetectMachine(CellAction):
    """Find the bending machine with the camera (as the thesis's scanner does): the capture's
    points about the machine's place in the scene, fitted by ICP with its model (the top plate
    and the three rollers, the bending roller at its zero: home it first). ``machine`` is its
    frame where it really stands; the result notes how far that is from the scene's. FAILURE
    naming why when too little of the machine is seen."""

    PORTS = (Out("machine", "pinocchio.SE3", "the machine's frame (world), as detected"), FIGURES)

    def work(self, inputs: dict[str, Any], cancel: Event) -> dict[str, Any]:
        from shokunin.scene import machine_frame

        nominal = machine_frame(self.scene.machine)
        cloud = transformed(self.capture(), nominal.inverse())  # machine frame, as the scene has it
        fit = fit_machine(cloud, self.scene.wire.diameter / 2)
        if fit.fitness < MIN_MACHINE_FIT:
            raise RuntimeError(
                f"the machine is not where the scene has it: its model finds {fit.fitness:.0%} of its "
                f"points in the capture ({fit.near} points near it)"
            )
        found = nominal * fit.pose
        moved = nominal.actInv(found.translation)
        turned = np.degrees(np.linalg.norm(pin.log3(nominal.rotation.T @ found.rotation)))
        self.measured.set(
            machine_offset_mm=[round(float(v) * 1e3, 2) for v in moved],
            machine_turn_deg=round(float(turned), 2),
            machine_fit_rmse_mm=round(float(fit.rmse) * 1e3, 3),
        )
        return {"machine": found}


def bending_cell(scene, robot, machine: pin.SE3):
    """The planners' cell: the arm, the machine where it was detected, the table, and the wire's
    rest (which the held wire may touch)."""
    from shokunin.scene import collision_shape
    from shokunin.skills.bend.bender import Bender
    from shokunin.skills.bend.motion import BendingCell

    cell = BendingCell(robot, Bender(scene.wire.diameter / 2), machine)
    for obj in scene.objects:
        if obj.role == "obstacle" and obj.name != "table":
            cell.add_rest(obj.name, collision_shape(obj.shape), obj.pose)
    return cell


@register
class PlanBending(CellAction):
    """Algorithm 4 and 5: the goal parameterized (coarse to fine, ε 0.5 mm) for the machine's
    roller and the wire, the hand's straight handle added before it and the wire's length after;
    then bending orders, common grasps rated by the load they bear, and the motions (pulling, or
    pick-and-place), with taking the wire where it lies. The result notes each stage's seconds
    (Tables 5.3–5.4). FAILURE naming why when no plan is found."""

    PORTS = (
        In("goal", np.ndarray, doc="the goal's dense points"),
        In("machine", "pinocchio.SE3", doc="the machine's frame, as detected"),
        In("timeout_s", float, PLANNING_TIMEOUT_S, "s the planner may take"),
        Out("job", BendJob, "the plan and what it was planned for"),
        Out("steps", list, "the bends' places in the order, 0 to m - 1"),
        FIGURES,
    )

    @classmethod
    def check_ports(cls, ports, n_children: int) -> list[str]:
        return cls.check_range(ports, "timeout_s", 0.0, above=True)

    def work(self, inputs: dict[str, Any], cancel: Event) -> dict[str, Any]:
        from shokunin.skills.bend import parameters
        from shokunin.skills.bend.motion import plan_bending, with_handle
        from shokunin.skills.bend.wire import BendingSet

        started = time.perf_counter()
        cell = bending_cell(self.scene, self.robot, inputs["machine"])
        goal, radius = inputs["goal"], cell.bender.radius
        with stoppable():  # SciPy's optimizer takes no cancel, and refines a helix for half a minute
            _, fine = parameters.parameterize(goal, radius, TOLERANCE)
            if fine.rmse > MAX_FIT_RMSE:  # the stop rule may end at a pivot that fits worse where many more would fit
                _, again = parameters.parameterize(goal, radius, TOLERANCE, start=DP_START)
                fine = min(fine, again, key=lambda fit: fit.rmse)
        self.measured.set(parameterize_s=round(time.perf_counter() - started, 3), bends=len(fine.bending.bends))
        self.measured.set(fit_mean_error_mm=round(fine.mean_error * 1e3, 3), fit_rmse_mm=round(fine.rmse * 1e3, 3))
        problem = parameters.misfit(goal, fine, MAX_FIT_RMSE)
        if problem:
            raise RuntimeError(f"no bending plan: {problem}")
        if not fine.bending.bends:
            raise RuntimeError(
                f"no bending plan: the goal is straight within {MAX_FIT_RMSE * 1e3:g} mm, nothing to bend"
            )
        handled = with_handle(fine.bending)
        bending = BendingSet(
            handled.bends, self.scene.wire.length, handled.radius, handled.start, handled.frame
        )  # the wire as long as it is: its tail beyond the goal
        plan = plan_bending(
            cell,
            bending,
            timeout=inputs["timeout_s"],
            lying=self.scene.wire.pose,
            q_start=self.q(cancel),
            cancelled=cancel.is_set,
        )
        self._note(plan)
        if not plan.success:
            raise RuntimeError(f"no bending plan: {plan.reason}")
        job = BendJob(inputs["goal"], bending, cell, plan)
        return {"job": job, "steps": job.steps}

    def _note(self, plan) -> None:
        self.measured.add("sequence_s", plan.sequence_s)
        self.measured.add("grasp_s", plan.grasp_s)
        self.measured.add("motion_s", plan.motion_s)
        self.measured.set(
            order=list(plan.order),
            wire_grasp=plan.grasp.plan.grasp.name if plan.grasp else None,
            motions=[motion.kind for motion in plan.motions],
        )


@register
class Replan(PlanBending):
    """A motion failed as it ran: that bend after the bends made is pruned (fed to the sequence
    planner, Algorithm 5) and the rest planned again from where the arm holds the wire now, with
    the grasp it holds. A ``replan`` recovery event names the pruned prefix. FAILURE naming why
    when nothing is left to plan."""

    PORTS = (
        InOut("job", BendJob, doc="the plan that failed; the new one"),
        In("step", int, doc="the step whose motion failed"),
        In("timeout_s", float, PLANNING_TIMEOUT_S, "s the planner may take"),
        FIGURES,
    )

    def initialise(self) -> None:
        job, step = self.get("job"), self.get("step")
        pruned = tuple(job.plan.order[: step + 1])
        job.invalid[pruned] = (self.context.last_failure or ("", "the motion failed"))[1]
        recovery(self, "replan", pruned=list(pruned), done=list(job.done))
        super().initialise()

    def work(self, inputs: dict[str, Any], cancel: Event) -> dict[str, Any]:
        from shokunin.skills.bend.motion import plan_bending

        job = inputs["job"]
        plan = plan_bending(
            job.cell,
            job.bending,
            grasps=[job.plan.grasp.plan.grasp],
            timeout=inputs["timeout_s"],
            done=tuple(job.done),
            q_now=self.q(cancel),
            invalid=job.invalid,
            cancelled=cancel.is_set,
        )
        self._note(plan)
        if not plan.success:
            raise RuntimeError(f"no plan from the {len(job.done)} bends made: {plan.reason}")
        job.plan = plan
        return {"job": job}


@register
class PickWire(CellAction):
    """Take the wire where it lies with the plan's grasp: to its approach (the plan's RRT-Connect
    path), in with the fingers open, close. FAILURE naming why when the motion fails or the fingers close on no
    wire."""

    PORTS = (In("job", BendJob, doc="the plan"),)

    def work(self, inputs: dict[str, Any], cancel: Event) -> bool:
        pickup = inputs["job"].plan.pickup
        self.bus.request("gripper", "open")
        if not self.move(pickup.reach, cancel) or not self.move(pickup.approach, cancel):
            return False
        closed = self.bus.request("gripper", "close")
        if closed.get("holding") != self.scene.wire.name:
            raise RuntimeError(f"the gripper closed on {closed.get('holding')!r}, not the wire")
        return True
