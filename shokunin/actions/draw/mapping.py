"""The drawing onto the surface (thesis §3.4): strokes in, pen poses along every stroke out,
grouped by pen."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from shokunin import lazy
from shokunin.actions.cell_action import CellAction
from shokunin.actions.draw.common import PenJob, StrokeJob
from shokunin.actions.figures import FIGURES
from shokunin.drivers.camera import shape_mesh
from shokunin.runtime.blackboard import Binding
from shokunin.runtime.clock import Event
from shokunin.runtime.ports import In, Out
from shokunin.runtime.registry import register
from shokunin.skills.draw import drawing
from shokunin.skills.draw.mapping import METHODS, TargetSurface, map_strokes
from shokunin.skills.draw.strokes import Stroke, fit, load_strokes, resample, text_strokes
from shokunin.skills.geometry.meshes import placed

pin = lazy.load("pinocchio")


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
class MapStrokes(CellAction):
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
        In(
            "origin",
            list,
            [],
            "where the drawing's centre goes: [x, y, z] m in the surface's frame (the surface point nearest it); "
            "empty: the top above the surface's centre",
        ),
        In("pens", dict, doc="pen name -> pose: the pens there are"),
        In("surface", "pinocchio.SE3", doc="the surface's detected pose"),
        In(
            "target",
            str,
            "mesh",
            "map onto the surface's model at its detected pose (mesh) or onto its captured points (cloud)",
        ),
        In("surface_points", np.ndarray, None, "the surface's captured points (world), for target cloud"),
        Out("jobs", list, "one PenJob per pen, in drawing order"),
        Out("goal", list, "the mapped points of every stroke (world), for scoring"),
        FIGURES,
    )

    @classmethod
    def check_ports(cls, ports: dict[str, Binding], n_children: int) -> list[str]:
        problems = cls.check_choice(ports, "target", ("mesh", "cloud")) + cls.check_choice(ports, "method", METHODS)
        drawing = ports["drawing"]
        if drawing.key is None and drawing.literal != "circle" and not drawing.literal.startswith("text:"):
            if not Path(drawing.literal).is_file():
                problems.append(f"drawing {drawing.literal!r} is not circle, text:WORDS, nor a stroke file")
        return problems

    def work(self, inputs: dict[str, Any], cancel: Event) -> dict[str, Any]:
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
        self.measured.set(
            strokes=len(strokes),
            mapping_s=round(mapping.seconds, 3),
            mapping_method=inputs["method"],
            mapping_target=inputs["target"],
        )
        self.add_time("planning_s", started)
        return {"jobs": list(jobs.values()), "goal": [m.points for m in mapping.strokes]}
