"""The drawing onto the surface (thesis §3.4): strokes in, pen poses along every stroke out,
grouped by pen."""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from shokunin import lazy
from shokunin.actions.cell_action import CellAction
from shokunin.actions.draw.common import PenJob, StrokeJob
from shokunin.actions.figures import FIGURES
from shokunin.runtime.blackboard import Binding
from shokunin.runtime.clock import Event
from shokunin.runtime.ports import In, Out
from shokunin.runtime.registry import register
from shokunin.skills.draw import drawing
from shokunin.skills.draw.mapping import METHODS, TargetSurface, map_strokes
from shokunin.skills.draw.strokes import (
    MAX_POINTS,
    NATIVE,
    Stroke,
    StrokeError,
    fit,
    load_strokes,
    resample,
    text_strokes,
)
from shokunin.skills.geometry.meshes import open3d_mesh, placed, shape_mesh
from shokunin.skills.geometry.raycast import facing_point

pin = lazy.load("pinocchio")


def drawing_strokes(drawing: str, size: float | str, step: float, pens: list[str]) -> list[Stroke]:
    """The drawing a tree names: ``circle``, ``text:WORDS`` (each letter the next of ``pens``,
    in turn, 20 mm tall), or a stroke file (JSON or SVG, relative to the current folder); fitted
    into ``size`` × ``size`` m (``native``: at its own size), centred, resampled at ``step``.
    StrokeError saying what cannot be drawn, before the work it would take."""
    if size != NATIVE and not positive(size):
        raise StrokeError(f"size must be a positive number of m or {NATIVE}, got {size!r}")
    if not positive(step):
        raise StrokeError(f"step must be a positive number of m, got {step!r}")
    if drawing == "circle":
        if size == NATIVE:
            raise StrokeError(f"the circle has no size of its own: give size in m, not {NATIVE}")
        angles = np.linspace(0.0, 2 * np.pi, 181)
        strokes = [Stroke(np.column_stack([np.cos(angles), np.sin(angles)]))]
    elif drawing.startswith("text:"):
        strokes = text_strokes(drawing[5:], pens=pens)
    else:
        strokes = load_strokes(Path(drawing))
    fitted = fit(strokes, size, size)
    points = sum(math.ceil(s.length / step) + 1 for s in fitted)
    if points > MAX_POINTS:
        raise StrokeError(f"{drawing}: {points} points at a step of {step * 1e3:g} mm (at most {MAX_POINTS})")
    return [resample(s, step) for s in fitted]


def positive(value) -> bool:
    """Whether ``value`` is a positive finite number (not a bool)."""
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value) and value > 0


def origin_problem(origin: Any) -> str | None:
    """What is wrong with an ``origin`` given to MapStrokes, or None: ``[]``, ``[x, y, z]`` or
    ``{towards: [x, y, z]}`` (a direction, not zero), finite numbers."""
    if isinstance(origin, dict) and set(origin) == {"towards"}:
        towards = origin["towards"]
        if _vector(towards) and np.linalg.norm(np.asarray(towards, dtype=float)) > 0:
            return None
        return f"origin's towards must be a direction [x, y, z], not zero, got {towards!r}"
    if origin == [] or _vector(origin):
        return None
    return f"origin must be [], [x, y, z] m in the surface's frame or {{towards: [x, y, z]}}, got {origin!r}"


def _vector(value: Any) -> bool:
    """Whether ``value`` is three finite numbers."""
    return (
        isinstance(value, list)
        and len(value) == 3
        and all(isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in value)
    )


def drawing_origin(origin: Any, mesh, surface: pin.SE3) -> np.ndarray:
    """Where the drawing's centre goes (world), from MapStrokes' ``origin``: a point in the
    surface's frame; the surface point facing a direction (surface frame) over the middle of its
    ``mesh`` (world); by default the one facing up, its top."""
    if (problem := origin_problem(origin)) is not None:
        raise ValueError(problem)
    if isinstance(origin, list) and origin:
        return surface.act(np.asarray(origin, dtype=float))
    towards = surface.rotation @ np.asarray(origin["towards"], dtype=float) if origin else np.array([0.0, 0.0, 1.0])
    point = facing_point(mesh, towards)
    if point is None:
        raise ValueError(f"no surface point faces {np.round(towards, 3).tolist()} over the surface's middle")
    return point


@register
class MapStrokes(CellAction):
    """Map the drawing onto the detected surface (§3.4, ``method``), centred at ``origin`` (the
    top of the surface by default), and plan the pen poses along every stroke; the strokes
    grouped by pen in the order the drawing first uses them (a pen is picked once). The target
    is the surface's model at its detected pose (``mesh``) or the camera's points of it
    (``cloud``: the thesis's point-cloud targets; what was measured, not what was modelled)."""

    PORTS = (
        In("drawing", str, "circle", "circle, text:WORDS, or a JSON/SVG stroke file"),
        In("size", object, 0.06, "the drawing is fitted into size x size, m; native: it keeps its own size"),
        In("step", float, 0.002, "resampling step, m"),
        In("method", str, "EI-P", "mapping method (projective, EI-P, EI-Q, EI-B, G-RBF, G-BP, SI, II)"),
        In(
            "origin",
            object,
            [],
            "where the drawing's centre goes: [x, y, z] m in the surface's frame (the surface point nearest it), "
            "or {towards: [x, y, z]}: the surface point facing that way (surface frame) over its middle; "
            "empty: the top above its middle",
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
        origin = ports.get("origin")
        if origin is not None and origin.key is None and (wrong := origin_problem(origin.literal)) is not None:
            problems.append(wrong)
        drawing, size, step = ports["drawing"], ports["size"], ports["step"]
        scale = cls.check_range(ports, "step", 0.0, above=True)
        if size.key is None and size.literal != NATIVE and not positive(size.literal):
            scale.append(f"size must be a positive number of m or {NATIVE}, got {size.literal!r}")
        if drawing.key is not None or scale:
            return problems + scale
        named = drawing.literal == "circle" or drawing.literal.startswith("text:")
        if not named and not Path(drawing.literal).is_file():
            return [*problems, f"drawing {drawing.literal!r} is not circle, text:WORDS, nor a stroke file"]
        try:  # read now as when the node runs (from the current folder), to refuse it at load
            if size.key is None and step.key is None:
                drawing_strokes(drawing.literal, size.literal, step.literal, ["black"])
            elif not named:
                load_strokes(drawing.literal)
        except StrokeError as exc:
            problems.append(f"drawing: {exc}")
        return problems

    @classmethod
    def check_scene(cls, ports: dict[str, Binding], scene) -> list[str]:
        """What the cell says before the run (shokunin.cell.check_cell): a surface to draw on, and
        one the method can map onto. Every method takes a mesh that is not closed or has holes
        (docs/draw-skills.md); SI and II unfold the surface round the origin, which needs an
        edge-manifold mesh."""
        surface = scene.surface
        if surface is None:
            return [f"scene {scene.id!r} has no surface to draw on (an object with role: surface)"]
        method, target = ports.get("method"), ports.get("target")
        unfolds = method is not None and method.key is None and method.literal in ("SI", "II")
        if unfolds and (target is None or target.key is not None or target.literal == "mesh"):
            if not open3d_mesh(shape_mesh(surface.shape)).is_edge_manifold():
                return [f"{method.literal} unfolds the surface, but {surface.name}'s mesh is not edge-manifold"]
        return []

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
        origin = drawing_origin(inputs["origin"], mesh, inputs["surface"])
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
