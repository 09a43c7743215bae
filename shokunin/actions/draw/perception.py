"""Seeing the cell (thesis §3.5.1, §3.5.3): the surface and the pens in the camera's capture, and
a held pen's pose in the hand."""

from __future__ import annotations

from typing import Any

import numpy as np

from shokunin import lazy
from shokunin.actions.cell_action import CellAction
from shokunin.actions.figures import FIGURES
from shokunin.runtime.clock import Event
from shokunin.runtime.ports import In, Out
from shokunin.runtime.registry import register
from shokunin.skills.draw import perception
from shokunin.skills.geometry.meshes import pen_mesh, placed, shape_mesh

pin = lazy.load("pinocchio")


@register
class DetectObjects(CellAction):
    """Capture the cell and find the drawing surface and the pens (§3.5.1): background removal
    (the table, the fixed objects, the robot itself), DBSCAN, RANSAC/FPFH + ICP with eq. 3.1 templates from each
    object's scene pose. Fails naming the object it cannot find."""

    PORTS = (
        Out("surface", "pinocchio.SE3", "the surface's detected pose (world)"),
        Out("pens", dict, "pen name -> detected pose (world)"),
        Out("surface_points", np.ndarray, "the capture's points of the surface (world, n x 3)"),
        FIGURES,
    )

    def work(self, inputs: dict[str, Any], cancel: Event) -> dict[str, Any]:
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
            pens[pen.name] = perception.detect(
                mesh, cluster, pen.pose, camera.pose.translation, what=f"{pen.name} pen"
            ).pose
        found_mm = float(np.linalg.norm(found.pose.translation - surface.pose.translation)) * 1e3
        self.measured.set(robot=self.scene.arm.name, surface_found_mm=round(found_mm, 2))
        for pen in self.scene.pens:  # each detection: how far from its scene pose it was found
            off = float(np.linalg.norm(pens[pen.name].translation - pen.pose.translation)) * 1e3
            self.measured.append(f"{pen.name}_found_mm", round(off, 2))
        return {"surface": found.pose, "pens": pens, "surface_points": surface_points}


@register
class EstimateInHand(CellAction):
    """Show the held pen to the camera and estimate its in-hand pose (§3.5.3): the cloud cropped
    around the gripper (its pose from FK), the robot filtered out, the pen registered from where
    the grasp says it is, corrected by eq. 3.2. ``error_mm``: how far the tip is from the plan."""

    PORTS = (
        In("pen", str, doc="the pen held"),
        In("grasps", list, doc="common grasps, the one held first"),
        Out("in_hand", "pinocchio.SE3", "the estimated tcp_T_pen"),
        Out("error_mm", float, "tip distance between the estimate and the grasp's plan, mm"),
        FIGURES,
    )

    def work(self, inputs: dict[str, Any], cancel: Event) -> dict[str, Any]:
        pen = self.scene.pen(inputs["pen"])
        expected = inputs["grasps"][0].grasp.object_T_tcp.inverse()
        q = self.q(cancel)
        tcp = self.robot.fk(q)
        camera = self.scene.camera
        cloud = self.capture()
        near = perception.crop_around(cloud, tcp, np.full(3, pen.length + 0.03))
        links = self.links.at(q)
        estimate, _ = perception.in_hand_pose(
            pen_mesh(pen.length, pen.radius, pen.tip_length),
            perception.without(near, links),
            tcp,
            expected,
            camera.pose.translation,
            hand=links,
        )
        error = float(np.linalg.norm(estimate.translation - expected.translation)) * 1e3
        self.measured.append("in_hand_error_mm", round(error, 2))
        return {"in_hand": estimate, "error_mm": error}
