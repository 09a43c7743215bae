"""The draw workflow's actions (thesis Fig. 3.3): thin layers that call the draw skills and the
motion skills and run the result on the cell's drivers over the bus.

Blackboard entries they share: ``surface`` (its detected pose) and ``pens`` (name → pose) from
:class:`DetectObjects`; ``jobs`` (one per pen, in drawing order) and ``goal`` from
:class:`MapStrokes`; per pen ``grasps`` (common grasps, best first), ``in_hand`` (the estimated
``tcp_T_pen``); per stroke ``progress`` (stroke → next point) and ``slip`` (the last slippage).
Figures for the ``result`` event go into ``context.figures``.
"""

from __future__ import annotations

import functools
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
from py_trees.common import Status

from ..async_action import AsyncAction
from ..blackboard import Binding
from ..drivers.camera import points_from_reply, shape_mesh
from ..node import Action
from ..ports import In, InOut, Out
from ..registry import register
from ..scene import collision_world
from ..skills import drawing, perception
from ..skills.collision import cylinder
from ..skills.grasps import pen_grasps
from ..skills.mapping import TargetSurface, map_strokes
from ..skills.meshes import RobotMeshes, pen_mesh, placed
from ..skills.planning import cartesian_path, plan_motion
from ..skills.strokes import Stroke, fit, load_strokes, resample, text_strokes
from .motion import arm_state, run_path, wait_done

APPROACH = 0.05  # m: the hand's pre-grasp stand-off along its approach axis
LIFT = 0.06  # m: how high a picked pen is lifted before moving on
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
        world.attach(held, cylinder(pen.radius, pen.length), in_hand, pin.SE3(np.eye(3), np.array([0.0, 0.0, pen.length / 2])))
        for obj in scene.objects:
            if touching or obj is not scene.surface:
                world.allow(held, obj.name)
    return world


class _DrawAction(AsyncAction):
    """Shared set-up: the bus, the scene and the arm model."""

    def setup(self, **kwargs: Any) -> None:
        self.bus = self.context.bus
        self.scene = self.context.scene
        self.robot = self.context.robot(self.scene.arm)

    def q(self, cancel: threading.Event) -> np.ndarray:
        return np.asarray(arm_state(self.bus, cancel)["q"])

    def move(self, path: np.ndarray, cancel: threading.Event) -> bool:
        """Run a joint path at the free-motion speed."""
        return run_path(self.bus, self.robot, path, cancel, MOTION_SPEED)

    @functools.cached_property
    def links(self) -> RobotMeshes:
        """The robot's meshes (read once, when first needed): the self filter."""
        return RobotMeshes(self.robot)

    def add_time(self, figure: str, since: float) -> None:
        """Add the seconds since ``since`` to a time figure of the result."""
        figures = self.context.figures
        figures[figure] = round(figures.get(figure, 0.0) + time.perf_counter() - since, 3)

    def capture(self) -> np.ndarray:
        """A capture of the scene's camera, in world coordinates."""
        pose = self.scene.camera.pose
        return points_from_reply(self.bus.request("camera", "capture", timeout_s=10.0)) @ pose.rotation.T + pose.translation


# -- perception ----------------------------------------------------------------------------------


@register
class DetectObjects(_DrawAction):
    """Capture the cell and find the drawing surface and the pens (§3.5.1): background removal
    (the table, the fixed objects, the robot itself), DBSCAN, RANSAC/FPFH + ICP with eq. 3.1 templates from each
    object's scene pose. Fails naming the object it cannot find."""

    PORTS = (
        Out("surface", pin.SE3, "the surface's detected pose (world)"),
        Out("pens", dict, "pen name -> detected pose (world)"),
        Out("surface_points", np.ndarray, "the capture's points of the surface (world, n x 3)"),
    )

    def work(self, inputs: dict[str, Any], cancel: threading.Event) -> dict[str, Any]:
        camera = self.scene.camera
        if camera is None:
            raise RuntimeError(f"scene {self.scene.name!r} has no camera to detect objects with")
        cloud = self.capture()
        surface = self.scene.surface
        fixtures = [placed(shape_mesh(o.shape), o.pose) for o in self.scene.objects if o is not surface]
        robot = self.links.at(self.q(cancel))  # the arm in view is not an object either
        parts = perception.clusters(perception.remove_background(cloud, camera.pose.translation, fixtures + robot))
        surface_mesh = shape_mesh(surface.shape)
        surface_points = perception.cluster_of(parts, surface_mesh, surface.pose, "surface")
        found = perception.detect(surface_mesh, surface_points, surface.pose, camera.pose.translation, what="surface")
        pens = {}
        for pen in self.scene.pens:
            mesh = pen_mesh(pen.length, pen.radius, pen.tip_length)
            cluster = perception.cluster_of(parts, mesh, pen.pose, f"{pen.name} pen")
            pens[pen.name] = perception.detect(mesh, cluster, pen.pose, camera.pose.translation, what=f"{pen.name} pen").pose
        figures = self.context.figures
        figures["robot"] = self.scene.arm
        figures["surface_found_mm"] = round(float(np.linalg.norm(found.pose.translation - surface.pose.translation)) * 1e3, 2)
        for pen in self.scene.pens:  # each detection: how far from its scene pose it was found
            off = float(np.linalg.norm(pens[pen.name].translation - pen.pose.translation)) * 1e3
            figures.setdefault(f"{pen.name}_found_mm", []).append(round(off, 2))
        return {"surface": found.pose, "pens": pens, "surface_points": surface_points}


@register
class EstimateInHand(_DrawAction):
    """Show the held pen to the camera and estimate its in-hand pose (§3.5.3): the cloud cropped
    around the gripper (its pose from FK), the robot filtered out, the pen registered from where
    the grasp says it is, corrected by eq. 3.2. ``error_mm``: how far the tip is from the plan."""

    PORTS = (
        In("pen", str, doc="the pen held"),
        In("grasps", list, doc="common grasps, the one held first"),
        Out("in_hand", pin.SE3, "the estimated tcp_T_pen"),
        Out("error_mm", float, "tip distance between the estimate and the grasp's plan, mm"),
    )

    def work(self, inputs: dict[str, Any], cancel: threading.Event) -> dict[str, Any]:
        pen = self.scene.pen(inputs["pen"])
        expected = inputs["grasps"][0].grasp.object_T_tcp.inverse()
        q = self.q(cancel)
        tcp = self.robot.fk(q)
        camera = self.scene.camera
        cloud = self.capture()
        near = perception.crop_around(cloud, tcp, np.full(3, pen.length + 0.03))
        links = self.links.at(q)
        estimate, _ = perception.in_hand_pose(pen_mesh(pen.length, pen.radius, pen.tip_length), perception.without(near, links),
                                              tcp, expected, camera.pose.translation, hand=links)  # fmt: skip
        error = float(np.linalg.norm(estimate.translation - expected.translation)) * 1e3
        self.context.figures.setdefault("in_hand_error_mm", []).append(round(error, 2))
        return {"in_hand": estimate, "error_mm": error}


# -- strokes -------------------------------------------------------------------------------------


def drawing_strokes(drawing: str, size: float, step: float, pens: list[str]) -> list[Stroke]:
    """The drawing a tree names: ``circle``, ``text:WORDS`` (each letter the next of ``pens``,
    in turn), or a stroke file (JSON or SVG); fitted into ``size`` × ``size`` m, resampled at
    ``step``."""
    if drawing == "circle":
        angles = np.linspace(0.0, 2 * np.pi, 181)
        strokes = [Stroke(np.column_stack([np.cos(angles), np.sin(angles)]))]
    elif drawing.startswith("text:"):
        strokes = text_strokes(drawing[5:], pens=pens)
    else:
        strokes = load_strokes(Path(drawing))
    return [resample(s, step) for s in fit(strokes, size, size)]


@register
class MapStrokes(_DrawAction):
    """Map the drawing onto the detected surface (§3.4, ``method``), centred at ``origin`` (the
    top of the surface by default), and plan the pen poses along every stroke; the strokes
    grouped by pen in the order the drawing first uses them (a pen is picked once). The target
    is the surface's model at its detected pose (``mesh``) or the camera's points of it
    (``cloud``: the thesis's point-cloud targets; what was measured, not what was modelled)."""

    PORTS = (
        In("drawing", str, "circle", "circle, text:WORDS, or a JSON/SVG stroke file"),
        In("size", float, 0.06, "the drawing is fitted into size x size, m"),
        In("step", float, 0.002, "resampling step, m"),
        In("method", str, "EI-P", "mapping method (projective, EI-P, EI-Q, EI-B, G-RBF, G-BP, SI, II)"),
        In("origin", list, [], "where the drawing's centre goes: [x, y, z] m in the surface's frame (the surface point nearest it); empty: the top above the surface's centre"),
        In("pens", dict, doc="pen name -> pose: the pens there are"),
        In("surface", pin.SE3, doc="the surface's detected pose"),
        In("target", str, "mesh", "map onto the surface's model at its detected pose (mesh) or onto its captured points (cloud)"),
        In("surface_points", np.ndarray, None, "the surface's captured points (world), for target cloud"),
        Out("jobs", list, "one PenJob per pen, in drawing order"),
        Out("goal", list, "the mapped points of every stroke (world), for scoring"),
    )

    @classmethod
    def check_ports(cls, ports: dict[str, Binding], n_children: int) -> list[str]:
        return cls.check_choice(ports, "target", ("mesh", "cloud"))

    def work(self, inputs: dict[str, Any], cancel: threading.Event) -> dict[str, Any]:
        started = time.perf_counter()
        strokes = drawing_strokes(inputs["drawing"], inputs["size"], inputs["step"], list(inputs["pens"]))
        mesh = placed(shape_mesh(self.scene.surface.shape), inputs["surface"])
        if inputs["target"] == "mesh":
            target = TargetSurface.from_mesh(mesh)
        elif inputs["surface_points"] is not None:
            target = TargetSurface.from_cloud(inputs["surface_points"], self.scene.camera.pose.translation)
        else:
            raise ValueError("target cloud needs the surface's captured points (surface_points)")
        if inputs["origin"]:
            if len(inputs["origin"]) != 3 or not all(isinstance(v, (int, float)) for v in inputs["origin"]):
                raise ValueError(f"origin must be [x, y, z] m in the surface's frame, got {inputs['origin']!r}")
            origin = inputs["surface"].act(np.asarray(inputs["origin"], dtype=float))
        else:
            origin = np.array([*inputs["surface"].translation[:2], mesh[0][:, 2].max()])
        mapping = map_strokes(strokes, target, inputs["method"], origin)
        names = list(inputs["pens"])
        jobs: dict[str, PenJob] = {}
        for index, (stroke, mapped) in enumerate(zip(strokes, mapping.strokes)):
            pen = stroke.pen if stroke.pen in inputs["pens"] else names[index % len(names)] if stroke.pen else names[0]
            job = jobs.setdefault(pen, PenJob(pen))
            reference = drawing.pen_reference(mapped.normals, inputs["surface"].translation)
            job.strokes.append(StrokeJob(index, pen, drawing.pen_poses(mapped.points, mapped.normals, reference)))
        self.context.figures.update(strokes=len(strokes), mapping_s=round(mapping.seconds, 3), mapping_method=inputs["method"],
                                    mapping_target=inputs["target"])
        self.add_time("planning_s", started)
        return {"jobs": list(jobs.values()), "goal": [m.points for m in mapping.strokes]}


# -- grasps and pen handling -----------------------------------------------------------------------


@register
class ReasonGrasps(_DrawAction):
    """The common grasps of a pen (§3.5.2, :func:`drawing.pen_job_grasps`): the pre-annotated
    side grasps feasible at its pose in the tray, at the estimation pose and along all its
    strokes; best (least joint travel) first. FAILURE when there is none, saying how many each
    leg allows."""

    PORTS = (
        In("job", PenJob, doc="the pen and its strokes"),
        In("pens", dict, doc="pen name -> pose"),
        Out("grasps", list, "PenGrasps, best first"),
    )

    def work(self, inputs: dict[str, Any], cancel: threading.Event) -> dict[str, Any] | bool:
        started = time.perf_counter()
        job, pens = inputs["job"], inputs["pens"]
        pen = self.scene.pen(job.pen)
        candidates = pen_grasps(pen.length, 2 * pen.radius)
        world = planner_world(self.scene, self.robot, job.pen, candidates[0].object_T_tcp.inverse(), touching=True)
        strokes = {stroke.index: stroke.poses for stroke in job.strokes}
        plans, per_leg = drawing.pen_job_grasps(self.robot, world, candidates, pens[job.pen], strokes, self.q(cancel), job.pen)
        self.context.figures.setdefault("common_grasps", []).append(len(plans))
        self.add_time("planning_s", started)
        if not plans:
            feasible = ", ".join(str(count) for count in per_leg)
            self.feedback_message = f"no common grasp for the {job.pen} pen (feasible per leg: {feasible})"
            return False
        return {"grasps": plans}


def approach_pose(grasp_tcp: pin.SE3) -> pin.SE3:
    """The pre-grasp: the hand backed off ``APPROACH`` along its approach axis."""
    return grasp_tcp * pin.SE3(np.eye(3), np.array([0.0, 0.0, -APPROACH]))


def lifted_pose(grasp_tcp: pin.SE3) -> pin.SE3:
    """The grasp ``LIFT`` straight up: where a picked pen is lifted to, and a returned one lowered from."""
    return pin.SE3(np.eye(3), np.array([0.0, 0.0, LIFT])) * grasp_tcp


@register
class PickPen(_DrawAction):
    """Pick the pen with the first of ``grasps``: RRT-Connect to the pre-grasp, straight in,
    close, straight up. FAILURE (naming why) when a motion cannot be planned or the gripper
    closes on nothing."""

    PORTS = (
        In("job", PenJob, doc="the pen to pick"),
        In("pens", dict, doc="pen name -> pose"),
        In("grasps", list, doc="common grasps, the one to use first"),
    )

    def work(self, inputs: dict[str, Any], cancel: threading.Event) -> bool:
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
class ShowPen(_DrawAction):
    """Move the held pen to the in-hand estimation pose (RRT-Connect), in the camera's view."""

    PORTS = (In("job", PenJob, doc="the pen held"), In("grasps", list, doc="the grasp held first"))

    def work(self, inputs: dict[str, Any], cancel: threading.Event) -> bool:
        job, plan = inputs["job"], inputs["grasps"][0]
        world = planner_world(self.scene, self.robot, job.pen, plan.grasp.object_T_tcp.inverse())
        motion = plan_motion(world, self.q(cancel), plan.show_q)
        if not motion.success:
            raise RuntimeError(f"no path to the in-hand estimation pose: {motion.reason}")
        return self.move(motion.path, cancel)


@register
class ReturnPen(_DrawAction):
    """Put the held pen back where it was picked from (RRT-Connect above it, straight down, open,
    straight up), and go home, out of the camera's view."""

    PORTS = (In("job", PenJob, doc="the pen held"), In("pens", dict, doc="pen name -> pose"),
             In("grasps", list, doc="the grasp held first"))  # fmt: skip

    def work(self, inputs: dict[str, Any], cancel: threading.Event) -> bool:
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


# -- drawing -------------------------------------------------------------------------------------


@register
class PlanStroke(_DrawAction):
    """The drawing motion for a stroke from its next point (``progress``), the pen held at the
    estimated ``in_hand`` pose (§3.5.2's IK sequence). FAILURE — the grasp cannot draw it — when
    a point is out of reach, off the joint limits, in collision or discontinuous. A stroke
    already drawn to its end plans nothing (``motion`` None) and succeeds."""

    PORTS = (
        In("stroke", StrokeJob, doc="the stroke"),
        In("in_hand", pin.SE3, doc="the estimated tcp_T_pen"),
        In("grasps", list, doc="common grasps, the one held first: its IK branch seeds the plan"),
        In("progress", dict, {}, "stroke index -> next point to draw"),
        In("force_control", bool, True, "plan for force control (the tip above the surface, pressed down) or position control (pressed in)"),
        Out("motion", object, "the StrokeMotion, or None when nothing is left"),
    )

    def work(self, inputs: dict[str, Any], cancel: threading.Event) -> dict[str, Any] | bool:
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
        self.context.figures.setdefault("first_drawing_motion_s", round(self.context.clock() - self.context.started, 3))
        return {"motion": motion}


@register
class DrawStroke(_DrawAction):
    """Draw a planned stroke under force control: move above its first point, then the arm's
    force mode along the path holding ``force`` N along the pen, while the F/T sensor is watched
    for slippage (Algorithm 2's lost surface, in-hand slip, blocked surface). On slippage the arm
    stops and the action fails with ``slip`` = {kind, point, force (world)}; done, the stroke's
    ``progress`` is its end. Without ``force_control`` the path is run as planned, unwatched."""

    PORTS = (
        In("stroke", StrokeJob, doc="the stroke"),
        In("motion", object, doc="its StrokeMotion (None: nothing left)"),
        In("in_hand", pin.SE3, doc="the estimated tcp_T_pen"),
        In("force", float, 3.0, "contact force along the pen, N"),
        In("speed", float, 0.02, "drawing speed, m/s"),
        In("force_control", bool, True, "press and watch the wrench; false: follow the planned path only"),
        InOut("progress", dict, {}, "stroke index -> next point to draw"),
        Out("slip", object, "the slippage that stopped the stroke, or None"),
    )

    def work(self, inputs: dict[str, Any], cancel: threading.Event) -> dict[str, Any]:
        try:
            return self._draw(inputs, cancel)
        except RuntimeError as exc:  # say which stroke was interrupted
            motion = inputs["motion"]
            raise RuntimeError(f"stroke {inputs['stroke'].index} from point {motion.first if motion else '-'}: {exc}") from exc

    def _draw(self, inputs: dict[str, Any], cancel: threading.Event) -> dict[str, Any]:
        stroke, motion = inputs["stroke"], inputs["motion"]
        progress = dict(inputs["progress"])
        if motion is None:
            return {"slip": None, "progress": progress}
        world = planner_world(self.scene, self.robot, stroke.pen, inputs["in_hand"])
        approach = plan_motion(world, self.q(cancel), motion.hover_q)
        if not approach.success:
            raise RuntimeError(f"no path above stroke {stroke.index} point {motion.first}: {approach.reason}")
        if not self.move(approach.path, cancel):
            return {"slip": None, "progress": progress}
        force = inputs["force"] if inputs["force_control"] else 0.0
        started = time.perf_counter()
        reply = self.bus.request("arm", "follow", {
            "positions": motion.positions.tolist(), "orientation": motion.orientations[0].tolist(),
            "orientations": motion.orientations.tolist(), "speed": inputs["speed"], "force": force,
            "compliant": inputs["force_control"], "axis": motion.axis.tolist(), "stroke": stroke.index,
            "first_point": motion.first - 1})  # fmt: skip  (the path's point 0 is the hover above the first)
        q = self.q(cancel)
        tcp_in_flange = self.robot.fk(q, "flange").actInv(self.robot.fk(q).translation)
        watcher = _SlipWatch(self.bus, inputs["in_hand"], force, tcp_in_flange) if inputs["force_control"] else None
        duration = float(reply["duration_s"])
        done = wait_done(self.bus, reply["trajectory"], duration + 1.0, cancel, watcher)
        self.add_time("drawing_s", started)
        self._lift(inputs["in_hand"], cancel)
        if done:
            progress[stroke.index] = len(stroke.poses)
            return {"slip": None, "progress": progress}
        if watcher is None or watcher.kind is None:
            return {"slip": None, "progress": progress}  # halted
        point = max(motion.first - 1 + watcher.point, motion.first)
        tcp = self.robot.fk(self.q(cancel))
        self.feedback_message = f"{watcher.kind} at stroke {stroke.index} point {point}"
        return {"slip": {"kind": watcher.kind, "point": point, "first": motion.first, "force": (tcp.rotation @ watcher.force).tolist()},
                "progress": progress}  # fmt: skip

    def _lift(self, in_hand: pin.SE3, cancel: threading.Event) -> None:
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


class _SlipWatch:
    """Watches the F/T state during force mode, averaged over the last ``WINDOW`` readings (the
    sensor's noise would otherwise look like slippage): once the tool is past the descent to the
    first point and the contact force has been reached, the first slippage
    :func:`drawing.slippage` sees on two readings running stops the stroke."""

    WINDOW = 10

    def __init__(self, bus, in_hand: pin.SE3, force: float, tcp_in_flange: np.ndarray):
        self.bus, self.in_hand, self.commanded, self.tcp_in_flange = bus, in_hand, force, tcp_in_flange
        self.touched, self.suspect = False, 0
        self.kind: str | None = None
        self.point, self.force = -1, np.zeros(3)
        self.readings: list[np.ndarray] = []

    def __call__(self, arm_state: dict[str, Any]) -> bool:
        latest = self.bus.state("ft")
        if latest is None:
            return False
        self.readings = [*self.readings[-self.WINDOW + 1 :], np.concatenate([latest.message["force"], latest.message["torque"]])]
        mean = np.mean(self.readings, axis=0)
        force, torque = mean[:3], mean[3:]
        along = float(force @ self.in_hand.rotation[:, 2])
        if not self.touched:  # judged only on the stroke itself, pressed as commanded (not on the way down)
            self.touched = arm_state.get("path_point", -1) >= 1 and len(self.readings) == self.WINDOW and along > 0.8 * self.commanded
            return False
        kind = drawing.slippage(force, torque, self.in_hand, self.commanded, self.tcp_in_flange)
        self.suspect = self.suspect + 1 if kind else 0
        if self.suspect >= 2:
            self.kind, self.point, self.force = kind, int(arm_state.get("path_point", -1)), force
            return True
        return False


def _recovery(node: Action, kind: str, **details: Any) -> None:
    """A ``recovery`` journal event, counted by kind in the result's ``recoveries``."""
    node.context.emit("recovery", node=node.path, kind=kind, **details)
    counts = node.context.figures.setdefault("recoveries", {})
    counts[kind] = counts.get(kind, 0) + 1


@register
class ResumeAfterSlip(Action):
    """Where to draw on after a slippage. ``search`` (Algorithm 2): the drawing goes on from the
    failed point with the pen's orientations taken from the point :func:`drawing.resume_point`
    finds — ahead of the plan (``skip_forward``) or behind it (``skip_backward``) — so the
    stroke's poses are updated; ``lift`` (the appendix): the failed points are skipped, ``step``
    ahead (``skip_forward``); ``search-lift``: Algorithm 2, and the appendix's skip where it is
    trapped (the appendix's remark) — it finds nowhere to resume, or the pen slips again at a
    point it already resumed from. When no point qualifies the rest of the stroke is given up
    (``skip_rest``). Writes a ``recovery`` event; always SUCCESS: the tree re-plans."""

    STRATEGIES = ("search", "lift", "search-lift")

    PORTS = (
        InOut("stroke", StrokeJob, doc="the stroke; Algorithm 2 updates its poses"),
        In("slip", dict, doc="{kind, point, first (the motion's first point), force (world)}"),
        In("strategy", str, "search-lift", "search (Algorithm 2), lift (skip ahead by `step` points), or search-lift (Algorithm 2, lift where it is trapped)"),
        In("step", int, 5, "points skipped by the lift strategy"),
        InOut("progress", dict, {}, "stroke index -> next point to draw"),
    )

    @classmethod
    def check_ports(cls, ports: dict[str, Binding], n_children: int) -> list[str]:
        return cls.check_choice(ports, "strategy", cls.STRATEGIES)

    def update(self) -> Status:
        stroke, slip, strategy = self.get("stroke"), self.get("slip"), self.get("strategy")
        kind, failed = slip["kind"], int(slip["point"])
        lift = strategy == "lift"
        resume = None if lift else drawing.resume_point(kind, failed, stroke.poses, np.asarray(slip["force"]), first=slip["first"])
        if strategy == "search-lift" and (resume is None or failed in stroke.searched_from):
            lift = True
        if lift:
            resume = drawing.skip_point(failed, len(stroke.poses), self.get("step"))
        progress = dict(self.get("progress"))
        if resume is None:
            progress[stroke.index], recovery = len(stroke.poses), "skip_rest"
        elif lift:
            progress[stroke.index], recovery = resume, "skip_forward"
        else:  # on from the failed point, the pen turned as at the point found
            progress[stroke.index], recovery = failed, "skip_forward" if resume > failed else "skip_backward"
            self.set("stroke", replace(stroke, poses=drawing.resumed_poses(stroke.poses, failed, resume),
                                       searched_from=(*stroke.searched_from, failed)))  # fmt: skip
        self.set("progress", progress)
        _recovery(self, recovery, slip=kind, stroke=stroke.index, failed_point=failed, resume_point=resume,
                  strategy="lift" if lift else "search", force_n=[round(f, 2) for f in slip["force"]])  # fmt: skip
        return Status.SUCCESS


@register
class InvalidateGrasp(Action):
    """Regrasp (Fig. 3.3): drop the grasp in use from ``grasps`` and write a ``regrasp``
    recovery event; FAILURE when none is left (the pen must be put down and picked again)."""

    PORTS = (InOut("grasps", list, doc="common grasps, the one in use first"), In("reason", str, "", "why, for the journal"))

    def update(self) -> Status:
        grasps = list(self.get("grasps"))
        dropped = grasps.pop(0) if grasps else None
        self.set("grasps", grasps)
        _recovery(self, "regrasp", grasp=dropped.grasp.name if dropped else None, left=len(grasps), reason=self.get("reason"))
        return Status.SUCCESS if grasps else Status.FAILURE


@register
class ScoreDrawing(_DrawAction):
    """The result figures (Fig. 3.22): the true trace the pen tip drew (the simulation's
    ground truth) against the goal — its length, the share of the goal drawn within 2 mm, the
    registration fitness and RMSE — written to the ``result`` event; FAILURE when less than
    ``min_coverage`` of the goal was drawn (strokes given up after slippage count as done)."""

    PORTS = (
        In("goal", list, doc="the mapped strokes (world points)"),
        In("tolerance", float, 0.002, "m"),
        In("min_coverage", float, 0.5, "FAILURE when less of the goal than this was drawn"),
    )

    def work(self, inputs: dict[str, Any], cancel: threading.Event) -> bool:
        trace = np.asarray(self.bus.request("ft", "trace", {"clear": True})["points"]).reshape(-1, 3)
        score = drawing.score_trace(trace, inputs["goal"], inputs["tolerance"])
        self.context.figures.update(
            goal_length_mm=round(score.goal_length * 1e3, 1), drawn_length_mm=round(score.drawn_length * 1e3, 1),
            coverage=round(score.coverage, 3), trace_fitness=round(score.fitness, 3), trace_rmse_mm=round(score.rmse * 1e3, 3),
            trace_points=len(trace))  # fmt: skip
        if score.coverage < inputs["min_coverage"]:
            self.feedback_message = f"drew {score.coverage:.0%} of the goal (need {inputs['min_coverage']:.0%})"
            return False
        return True
