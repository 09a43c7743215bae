"""The scan's result: the plate's mesh reconstructed from the merged cloud, written with the cloud
beside it, and how it compares with the simulation's ground truth (sim only)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from shokunin import lazy
from shokunin.actions.cell_action import CellAction
from shokunin.actions.figures import FIGURES, geometry
from shokunin.runtime.clock import Event
from shokunin.runtime.ports import In
from shokunin.runtime.registry import register
from shokunin.skills.geometry.registration import point_cloud
from shokunin.skills.scan.views import FINAL_VOXEL

o3d = lazy.load("open3d")

CHAMFER_SAMPLES = 20_000  # points sampled on the mesh to compare it with the ground truth
MISPLACED = 0.003  # m: a cloud point this far off the true plate's faces is misplaced (a doubled view, outliers)
OFF_SHAPE = 0.01  # m: a cloud point this far from the completed shape S* is off it (S*'s own error is a few mm)


@register
class ReconstructMesh(CellAction):
    """Reconstruct the plate's mesh from the merged cloud (thinned to 1 mm, ball pivoting: a thin
    plate has no inside) and write it to ``output`` (PLY, STL or OBJ, plate frame: the hand's at the
    start), the cloud beside it (``<stem>_cloud.ply``). In a simulated cell the result also carries
    ``coverage_sim``, ``chamfer_mm_sim`` (the mesh's Chamfer distance to the ground truth) and
    ``misplaced_sim`` (the share of the cloud more than 3 mm off the true plate's faces). The
    journal's ``geometry`` event shows the mesh (and the true plate's points) in 3D.

    The result's own figure, needing no ground truth, is ``off_shape``: the share of the cloud
    more than 10 mm from the completed shape (S*; a plate's clean scan has under 3 %, a bent
    bracket's, a shape the network never learned, up to 21 %). Over ``max_off`` the cloud holds
    something that is no plate (a view merged wrongly, noise): the files are written, for a look,
    and this fails, naming it."""

    PORTS = (
        In("cloud", np.ndarray, doc="the merged views, plate frame"),
        In("completed", np.ndarray, doc="S*, the completion of the cloud, plate frame"),
        In("max_off", float, 0.3, "a larger share of the cloud off S* is no plate's scan"),
        In("output", str, "plate.ply", "where the mesh is written (from the working folder); its cloud beside it"),
        FIGURES,
    )

    @classmethod
    def check_ports(cls, ports, n_children: int) -> list[str]:
        return cls.check_range(ports, "max_off", 0.0, 1.0)

    def work(self, inputs: dict[str, Any], cancel: Event) -> bool:
        from scipy.spatial import cKDTree

        from shokunin.actions.scan.views import simulated_coverage
        from shokunin.skills.scan.nbv import reconstruct

        output = Path(inputs["output"])
        cloud = point_cloud(inputs["cloud"], FINAL_VOXEL)
        if len(cloud.points) < 4:
            raise RuntimeError(f"{len(cloud.points)} points are too few to build a mesh of")
        mesh = reconstruct(np.asarray(cloud.points))
        beside = output.with_name(f"{output.stem}_cloud.ply")
        output.parent.mkdir(parents=True, exist_ok=True)
        if not o3d.io.write_triangle_mesh(str(output), mesh) or not o3d.io.write_point_cloud(str(beside), cloud):
            raise RuntimeError(f"cannot write the mesh to {output} (a .ply, .stl or .obj file)")
        self.measured.set(mesh=str(output), cloud=str(beside), mesh_triangles=len(mesh.triangles))
        workpiece = self.cell.simulated_workpiece()
        self.note("geometry", **self.picture(mesh, workpiece))
        if workpiece is not None and len(mesh.triangles):
            surface = np.asarray(mesh.sample_points_uniformly(CHAMFER_SAMPLES).points)
            there = cKDTree(workpiece.truth).query(surface)[0].mean()
            back = cKDTree(surface).query(workpiece.truth)[0].mean()
            off = cKDTree(workpiece.truth).query(np.asarray(cloud.points))[0] > MISPLACED + workpiece.thickness / 2
            self.measured.set(
                coverage_sim=round(simulated_coverage(self.cell, inputs["cloud"]), 4),
                chamfer_mm_sim=round(float(there + back) / 2 * 1e3, 3),
                misplaced_sim=round(float(np.mean(off)), 4),
            )
        if len(inputs["completed"]):
            off = float(np.mean(cKDTree(inputs["completed"]).query(np.asarray(cloud.points))[0] > OFF_SHAPE))
            self.measured.set(off_shape=round(off, 4))
            if off > inputs["max_off"]:
                self.feedback_message = (
                    f"{off:.0%} of the merged cloud lies over {OFF_SHAPE * 1e3:g} mm from its completed shape "
                    f"(> {inputs['max_off']:.0%}): it holds something that is no plate"
                )
                return False
        return True

    def picture(self, mesh, workpiece) -> dict[str, Any]:
        """The reconstructed mesh, with the true plate's points where the simulation has them."""
        truth = {"true plate (sim)": workpiece.truth} if workpiece is not None else {}
        return geometry(
            "the reconstructed mesh (plate frame)",
            meshes={"mesh": (np.asarray(mesh.vertices), np.asarray(mesh.triangles))},
            points=truth,
            figures={"triangles": len(mesh.triangles)},
        )
