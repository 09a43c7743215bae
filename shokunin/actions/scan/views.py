"""Capturing the held plate and registering its views (thesis §4.6.2): the camera's capture, the
plate's points in it, and their place in the merged cloud, by the arm's kinematics or, once the
plate has slipped in the hand, by ICP against the cloud."""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import numpy as np
from py_trees.common import Status

from shokunin import lazy
from shokunin.actions.cell_action import CellAction
from shokunin.actions.figures import FIGURES, recovery
from shokunin.cell import cell_of
from shokunin.runtime.clock import Event
from shokunin.runtime.node import Action
from shokunin.runtime.ports import In, InOut, Out
from shokunin.runtime.registry import register
from shokunin.skills.geometry.meshes import placed, shape_mesh
from shokunin.skills.geometry.transforms import in_frame, transformed
from shokunin.skills.scan.stopping import RULES, StopRule, new_share
from shokunin.skills.scan.views import plate_points, registration_check, surface_spread

pin = lazy.load("pinocchio")

SEEN_FROM = "each merged point's direction to the camera that saw it, plate frame (a solid part's faces)"
NEW_SHARES = "each merged view's share of points new to the cloud before it, in order (the stop rule's)"
ICP_BETTER = 0.3  # a misregistered view fits the cloud this much better after ICP


@dataclass(frozen=True)
class View:
    """One capture: its points (world) and the arm's configuration it was taken at."""

    points: np.ndarray  # (n, 3) m, world
    q: np.ndarray  # rad
    capture: int  # the camera's capture count


MODES = ("nbc", "nbv")  # the arm holds the plate before a fixed camera; the arm carries the camera to a placed plate


@register
class StartScan(Action):
    """The scan's state before its first view: no points merged, none seen from anywhere, the
    plate's frame the hand's; and the stop rule, its ``max_new`` and ``views`` or where either is
    None the set-up's calibrated one (:data:`~shokunin.skills.scan.stopping.RULES`).
    FAILURE, naming why, when the cell does not fit ``mode``: NBC needs a plate held (the scene's
    ``held:``), NBV one placed (``placed:``)."""

    PORTS = (
        In("mode", str, "nbc", "nbc (the arm holds the plate under a fixed camera) or nbv (the camera on the hand)"),
        In("max_new", object, None, "the stop rule: each last view found at most this share new (None: calibrated)"),
        In("views", object, None, "the stop rule: over this many last views (None: calibrated)"),
        Out("stop_rule", StopRule, "the stop rule"),
        Out("new_shares", list, NEW_SHARES),
        Out("cloud", np.ndarray, "the merged views, plate frame: none yet"),
        Out("directions", list, "the directions the views were seen from: none yet"),
        Out("hand_T_plate", "pinocchio.SE3", "the plate in the hand: identity"),
        Out("coverage", object, "the simulation's coverage: None yet"),
        Out("completed", np.ndarray, "S*, the cloud's completion: none yet"),
        InOut("seen_from", np.ndarray, "{=}", "each merged point's direction to the camera that saw it: none yet"),
    )

    @classmethod
    def check_ports(cls, ports, n_children: int) -> list[str]:
        def given(name: str) -> bool:  # set to a literal other than null (the calibrated value)
            return name in ports and ports[name].literal is not None

        problems = cls.check_choice(ports, "mode", MODES)
        if given("max_new"):
            problems += cls.check_range(ports, "max_new", 0.0, 1.0)
        if given("views"):
            views = ports["views"].literal
            problems += cls.check_range(ports, "views", 1, 100)
            if not isinstance(views, int) or isinstance(views, bool):
                problems.append(f"views must be a whole number of views, got {views!r}")
        return problems

    def setup(self, **kwargs) -> None:
        super().setup(**kwargs)
        self.scene = cell_of(self).scene

    def update(self) -> Status:
        mode, part = self.get("mode"), self.scene.part
        if part is None or part.held != (mode == "nbc"):
            needs = "holds a plate (held:)" if mode == "nbc" else "places a plate (placed:)"
            has = "has no workpiece" if part is None else f"{'holds' if part.held else 'places'} its plate"
            self.feedback_message = f"mode {mode} needs a scene that {needs}; scene {self.scene.id!r} {has}"
            return Status.FAILURE
        self.set("cloud", np.zeros((0, 3)))
        self.set("directions", [])
        self.set("hand_T_plate", pin.SE3.Identity())
        self.set("coverage", None)
        self.set("completed", np.zeros((0, 3)))
        self.set("seen_from", np.zeros((0, 3)))
        calibrated, max_new, views = RULES[mode], self.get("max_new"), self.get("views")
        self.set(
            "stop_rule",
            StopRule(calibrated.max_new if max_new is None else max_new, calibrated.views if views is None else views),
        )
        self.set("new_shares", [])
        return Status.SUCCESS


@register
class CaptureView(CellAction):
    """Capture the cell with the camera (its cloud in the world, by the scene's camera pose) where
    the arm holds the plate now. FAILURE when the capture fails (a dropped frame: capture again)."""

    PORTS = (Out("view", View, "the capture and the arm's configuration"), FIGURES)

    def work(self, inputs: dict[str, Any], cancel: Event) -> dict[str, Any]:
        if self.scene.camera is None:
            raise RuntimeError(f"scene {self.scene.id!r} has no camera to scan with")
        q = self.q(cancel)  # the arm stands still while the tree captures
        points, reply = self.captured(q)
        self.measured.add("captures", 1, digits=0)
        return {"view": View(points, q, int(reply["capture"]))}


@register
class KeepPlate(CellAction):
    """The plate's points of a capture, in the hand's frame (the world's for a placed plate):
    those within ``reach`` of the hand (its pose from the arm's kinematics; of the plate's place
    when it is placed), off the scene's fixed objects and the robot's own links
    (self filter), thinned to ``voxel``, in clusters (DBSCAN, 5 mm) of 30 points or more: stray
    points (the table's outliers above it) are no plate; an object in front of the plate within
    ``reach`` is kept with it. FAILURE when fewer than ``min_points``
    are left (the arm hid the plate, or it is out of view), or when they spread more than
    ``max_spread`` off their surface (:func:`surface_spread`; a sheet's is a few tenths of a
    millimetre): a noisy capture merged would blur the shape for good, so the view is taken again."""

    PORTS = (
        In("view", View, doc="the capture"),
        In("reach", float, 0.3, "m: the plate lies within this of the hand"),
        In("voxel", float, 0.001, "m: the kept points are thinned to one a voxel this size"),
        In("min_points", int, 50, "fewer plate points than this is no view"),
        In("max_spread", float, 0.0008, "m: plate points spreading more off their surface are too noisy to merge"),
        Out("points", np.ndarray, "the plate's points, hand frame (n x 3)"),
        FIGURES,
    )

    @classmethod
    def check_ports(cls, ports, n_children: int) -> list[str]:
        return (
            cls.check_range(ports, "reach", 0.0, 2.0, above=True)
            + cls.check_range(ports, "voxel", 0.0, 0.01, above=True)
            + cls.check_range(ports, "min_points", 1)
            + cls.check_range(ports, "max_spread", 0.0, 0.1, above=True)
        )

    @functools.cached_property
    def fixtures(self) -> list:
        """The scene's fixed objects' meshes (world), built once."""
        return [placed(shape_mesh(obj.shape), obj.pose) for obj in self.scene.objects]

    def finger_width(self, cancel: Event) -> float | None:
        """The fingers' width as the gripper reports it (waiting up to 2 s for its first state;
        None: none came): the self filter removes them where they are, closed on the plate
        (MuJoCo's), or open (the native cell's)."""
        end = self.bus.clock.now() + 2.0
        while (state := self.bus.state("gripper")) is None and self.bus.clock.now() < end and not cancel.is_set():
            cancel.wait(0.005)
        return None if state is None else float(state.message["width"])

    def work(self, inputs: dict[str, Any], cancel: Event) -> dict[str, Any] | bool:
        view = inputs["view"]
        frame = scan_frame(self.scene, self.robot, view.q)
        centre = frame.translation if self.scene.part.held else self.scene.part.at
        others = self.fixtures + self.links.at(view.q, self.finger_width(cancel))
        kept = plate_points(view.points, centre, inputs["reach"], others, inputs["voxel"])
        self.measured.append("plate_points", len(kept))
        if len(kept) < inputs["min_points"]:
            least = inputs["min_points"]
            self.feedback_message = f"only {len(kept)} plate points in capture {view.capture} (< {least})"
            return False
        spread = surface_spread(kept)
        self.measured.append("spread_mm", round(spread * 1e3, 3))
        if spread > inputs["max_spread"]:
            why = f"its points spread {spread * 1e3:.2f} mm off their surface (> {inputs['max_spread'] * 1e3:g} mm)"
            return refused(self, view, f"{why}: too noisy to merge")
        return {"points": in_frame(kept, frame)}


@register
class RegisterView(CellAction):
    """Add a view to the merged cloud by the arm's kinematics (the hand's frame, through
    ``hand_T_plate``), and the direction it was seen from. Checked first against the cloud: the
    share of its points within 4 mm of the cloud (a thin plate's two faces are as close), as
    registered and after ICP from there. When it fits less than ``min_fit`` and ICP fits it much
    better (by 0.3) the plate has moved in the hand, and this fails (with ``mismatch``, ICP's
    correction) for the fallback to re-register it. A view that fits less than ``min_overlap``
    either way is not the plate the cloud holds (something passed before the camera; the cloud
    or the view is wrong): it is not merged, and this fails with no ``mismatch``, for the tree to
    capture again. A view of new surface fits the cloud less, but no view of a plate seen before
    shares almost nothing with it."""

    PORTS = (
        In("view", View, doc="the capture (its configuration)"),
        In("points", np.ndarray, doc="its plate points, hand frame"),
        In("hand_T_plate", "pinocchio.SE3", doc="the plate in the hand (identity until it slips)"),
        In("min_fit", float, 0.5, "a view fitting the cloud less (and much better after ICP) is misregistered"),
        In("min_overlap", float, 0.3, "a view fitting the cloud less, registered and after ICP, is not merged"),
        InOut("cloud", np.ndarray, doc="the merged views, plate frame"),
        InOut("directions", list, doc="the directions each view was seen from, plate frame"),
        InOut("seen_from", np.ndarray, "{=}", SEEN_FROM),
        Out("mismatch", object, "ICP's correction of a misregistered view (pinocchio.SE3, plate frame); None: refused"),
        Out("coverage", object, "the simulation's coverage of the plate (sim only; None otherwise)"),
        InOut("new_shares", list, doc=NEW_SHARES),
        FIGURES,
    )

    @classmethod
    def check_ports(cls, ports, n_children: int) -> list[str]:
        return cls.check_range(ports, "min_fit", 0.0, 1.0) + cls.check_range(ports, "min_overlap", 0.0, 1.0)

    def work(self, inputs: dict[str, Any], cancel: Event) -> dict[str, Any] | pin.SE3 | bool:
        hand_T_plate, cloud, view = inputs["hand_T_plate"], inputs["cloud"], inputs["view"]
        points = transformed(inputs["points"], hand_T_plate.inverse())
        if len(cloud):
            correction, before, after = registration_check(points, cloud)
            turn = float(np.degrees(np.linalg.norm(pin.log3(correction.rotation))))
            self.measured.append(
                "registration", {"fit": round(before, 3), "fit_icp": round(after, 3), "turn_deg": round(turn, 2)}
            )
            fits = f"fits the merged cloud {before:.2f} by the arm's kinematics, {after:.2f} by ICP"
            if max(before, after) < inputs["min_overlap"]:
                return refused(self, view, f"it {fits} (< {inputs['min_overlap']}): not the plate the cloud holds")
            if before < inputs["min_fit"] and after - before > ICP_BETTER:
                self.feedback_message = (
                    f"view {view.capture} {fits} ({turn:.1f}°; < {inputs['min_fit']} as registered): "
                    "the plate moved in the hand"
                )
                return correction
        return self.merged(inputs, points, hand_T_plate)

    def finish(self, result: Any) -> Status:
        if isinstance(result, pin.SE3) or result is False:  # misregistered (ICP's correction) or refused
            self.set("mismatch", None if result is False else result)
            return Status.FAILURE
        return super().finish(result)

    def merged(self, inputs: dict[str, Any], points: np.ndarray, hand_T_plate: pin.SE3) -> dict[str, Any]:
        """The cloud, the directions and where each point was seen from with the view (plate
        frame) added, the view's new share, and the coverage."""
        q = inputs["view"].q
        plate = scan_frame(self.scene, self.robot, q) * hand_T_plate
        eye = plate.actInv(self.scene.camera_at(self.robot.fk(q)).pose.translation)
        cloud = np.vstack([inputs["cloud"], points]) if len(inputs["cloud"]) else points
        sight = eye - points
        seen_from = np.vstack([inputs["seen_from"], sight / np.linalg.norm(sight, axis=1, keepdims=True)])
        direction = eye - cloud.mean(axis=0)
        coverage = simulated_coverage(self.cell, cloud)
        solid = self.scene.part.solid  # a sheet's faces: seen from either side, each its own surface
        new = new_share(points, inputs["cloud"], *((eye, inputs["seen_from"]) if solid else ()))
        self.measured.add("views", 1, digits=0)
        self.measured.append("new_share", round(new, 4))
        if coverage is not None:
            self.measured.append("coverage", round(coverage, 4))
        return {
            "cloud": cloud,
            "directions": [*inputs["directions"], direction / np.linalg.norm(direction)],
            "coverage": coverage,
            "seen_from": seen_from,
            "new_shares": [*inputs["new_shares"], new],
        }


def refused(node: CellAction, view: View, why: str) -> bool:
    """Refuse a view, naming it and why (the node's message, the result's ``refused`` figure):
    False, its work's FAILURE."""
    node.feedback_message = f"capture {view.capture} not merged: {why}"
    node.measured.append("refused", {"capture": view.capture, "why": why})
    return False


def scan_frame(scene, robot, q: np.ndarray) -> pin.SE3:
    """world_T_frame of the frame the views are registered in: the hand's (tcp) at ``q`` when the
    plate is held (NBC), the world's when it stands still (NBV)."""
    return robot.fk(q) if scene.part.held else pin.SE3.Identity()


def simulated_coverage(cell, cloud: np.ndarray) -> float | None:
    """The share of the simulated plate's ground truth the cloud covers (the thesis's measure),
    when the cell is simulated in this process; None otherwise."""
    from shokunin.skills.scan.plates import coverage

    workpiece = cell.simulated_workpiece()
    if workpiece is None:
        return None
    return coverage(workpiece.truth, cloud, thickness=workpiece.thickness)


@register
class Reregister(RegisterView):
    """The fallback when a view disagrees with the merged cloud (the plate slipped in the hand):
    register it by ICP instead (``mismatch``), and from now on every view, by correcting
    ``hand_T_plate``. Writes a ``reregister`` recovery event. FAILURE, merging nothing, when
    RegisterView refused the view (no ``mismatch``)."""

    PORTS = (
        In("view", View, doc="the capture (its configuration)"),
        In("points", np.ndarray, doc="its plate points, hand frame"),
        In("mismatch", object, doc="RegisterView's ICP correction (pinocchio.SE3, plate frame); None: refused"),
        InOut("hand_T_plate", "pinocchio.SE3", doc="the plate in the hand, corrected"),
        InOut("cloud", np.ndarray, doc="the merged views, plate frame"),
        InOut("directions", list, doc="the directions each view was seen from, plate frame"),
        InOut("seen_from", np.ndarray, "{=}", SEEN_FROM),
        Out("coverage", object, "the simulation's coverage of the plate (sim only; None otherwise)"),
        InOut("new_shares", list, doc=NEW_SHARES),
        FIGURES,
    )

    def work(self, inputs: dict[str, Any], cancel: Event) -> dict[str, Any] | bool:
        mismatch, hand_T_plate = inputs["mismatch"], inputs["hand_T_plate"]
        if mismatch is None:
            self.feedback_message = f"capture {inputs['view'].capture} was refused, not misregistered"
            return False
        points = transformed(inputs["points"], hand_T_plate.inverse())
        moved = transformed(points, mismatch)
        corrected = hand_T_plate * mismatch.inverse()
        self.details = {
            "capture": inputs["view"].capture,
            "turn_deg": round(float(np.degrees(np.linalg.norm(pin.log3(mismatch.rotation)))), 2),
            "shift_mm": round(float(np.mean(np.linalg.norm(moved - points, axis=1))) * 1e3, 2),
        }
        return {**self.merged(inputs, moved, corrected), "hand_T_plate": corrected}

    def finish(self, result: Any) -> Status:
        if result is False:
            return Status.FAILURE
        status = super().finish(result)
        recovery(self, "reregister", **self.details)
        return status
