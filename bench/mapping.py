"""Table 3.3 of the thesis: every mapping method on every test surface, time and average errors,
beside the thesis's figures.

    python bench/mapping.py [--methods EI-P,G-RBF] [--surfaces box,cylinder]

Surfaces (Table 3.2): the box, cylinder and sphere meshes, and simulated scanner clouds of the
cylinder and of the helmet; lattices of 18 × 81 points on 80 × 80 mm (14 × 61 on 60 × 60 mm on the
sphere). Errors on a cloud are measured on its ball-pivoting mesh (the thesis's "(BP)" rows).
Goal: every method at least 20 × faster than the thesis's time, EI-P under 0.5 s on every
surface, errors no worse than the thesis's.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from shokunin.skills.draw.mapping import METHODS, MappingError, TargetSurface, ball_pivoting_mesh, map_strokes
from shokunin.skills.draw.stroke_metrics import mapping_errors
from shokunin.skills.draw.strokes import lattice
from shokunin.skills.geometry.meshes import drawing_surface
from shokunin.skills.geometry.scanner import surface_cloud

# Table 3.3: surface -> method -> (time s, e_l, e_g mm, e_alpha deg); None where the thesis has no figure
THESIS = {
    "box": {
        "projective": (2.120, None, None, None),
        "EI-P": (28.702, 0.0013, 0.1016, 0.0480),
        "EI-Q": (66.019, 0.0063, 0.6168, 0.0665),
        "EI-B": (11.025, 0.0199, 0.9390, 0.1750),
        "G-RBF": (42.211, 0.0006, 0.7947, 0.2862),
        "G-BP": (5.543, 0.0005, 0.2224, 0.0453),
        "SI": (1.959, 0.0, 0.0, 0.0),
        "II": (48.396, 0.0023, 0.0, 1.0178),
    },
    "cylinder": {
        "projective": (6.298, 0.0795, 0.0, 0.0),
        "EI-P": (28.892, 0.0010, 0.0026, 0.0074),
        "EI-Q": (65.364, 4.4e-5, 0.0084, 0.0087),
        "EI-B": (11.378, 4.8e-5, 0.0201, 0.0141),
        "G-RBF": (46.909, 0.0001, 0.0547, 0.0747),
        "G-BP": (10.533, 0.0, 0.0168, 0.0150),
        "SI": (2.249, 0.0, 0.0, 0.0013),
        "II": (186.513, 0.0018, 0.0, 1.3480),
    },
    "sphere": {
        "projective": (532.324, 0.0952, 0.0, 9.0984),
        "EI-P": (6.846, 0.0223, 2.4419, 0.5026),
        "EI-Q": (16.606, 8.4e-5, 2.3820, 0.5039),
        "EI-B": (14.476, 8.4e-5, 2.3829, 0.4935),
        "G-RBF": (300.777, 0.0003, 0.6052, 0.4354),
        "G-BP": (31.849, 0.0, 2.3833, 0.4941),
        "SI": (144.122, 0.2281, 0.0, 16.2798),
        "II": (365.971, 0.1696, 0.0, 0.5050),
    },
    "cylinder-cloud": {
        "projective": (236.751, 0.0782, 0.0, 0.7791),
        "EI-P": (3.276, 0.0085, 0.2994, 0.0286),
        "EI-Q": (14.806, 0.0033, 0.3626, 0.0235),
        "EI-B": (11.854, 0.0032, 0.2561, 0.0221),
        "G-RBF": (49.315, 0.0011, 0.3563, 1.0725),
        "G-BP": (20.054, 0.0007, 0.3057, 0.0565),
        "SI": (24.282, 0.0088, 0.0, 3.7820),
        "II": (17.713, 0.0557, 0.0, 1.6169),
    },
    "helmet-cloud": {
        "projective": (972.322, 0.0651, 0.0, 4.1355),
        "EI-P": (10.619, 0.0051, 1.9197, 0.2966),
        "EI-Q": (33.763, 0.0100, 2.7618, 0.3482),
        "EI-B": (31.211, 0.0050, 1.8226, 0.2769),
        "G-RBF": (379.583, 0.0007, 2.5763, 1.2382),
        "G-BP": (54.186, 0.0017, 3.4344, 0.4316),
        "SI": (264.103, 0.0960, 0.0, 3.8458),
        "II": (59.204, 0.0975, 0.0, 1.0038),
    },
}


def surface_for(name: str):
    """The target surface, the mesh errors are measured on, the drawing's origin and its lattice."""
    if name.endswith("-cloud"):
        points = surface_cloud(name.removesuffix("-cloud"))
        top = points[np.argmax(points[:, 2])]
        surface = TargetSurface.from_cloud(points, viewpoint=np.array([0.0, 0.0, top[2] + 0.5]))
        return (
            surface,
            ball_pivoting_mesh(surface.points, surface.normals, surface.spacing),
            np.array([0.0, 0.0, top[2]]),
            lattice(),
        )
    mesh = drawing_surface(name)
    origin = np.array([0.0, 0.0, mesh[0][:, 2].max()])
    return TargetSurface.from_mesh(mesh), mesh, origin, lattice(0.06, 7, 61) if name == "sphere" else lattice()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--methods", default=",".join(METHODS))
    parser.add_argument("--surfaces", default=",".join(THESIS))
    args = parser.parse_args()
    result: dict[str, float | str] = {}
    print(
        f"{'surface':15} {'method':10} {'time s':>8} {'thesis':>8} {'speed-up':>8}  {'e_l':>8} {'thesis':>8}  "
        f"{'e_g mm':>7} {'thesis':>7}  {'e_a deg':>7} {'thesis':>7}"
    )
    for name in args.surfaces.split(","):
        surface, mesh, origin, strokes = surface_for(name)
        for method in args.methods.split(","):
            thesis = THESIS[name][method]
            key = f"{method.replace('-', '').lower()}_{name.replace('-', '_')}"
            try:
                mapping = map_strokes(strokes, surface, method, origin)
            except MappingError as exc:
                print(f"{name:15} {method:10} failed: {exc}")
                result[f"{key}_failed"] = str(exc)
                continue
            errors = mapping_errors(mapping, mesh).averages()
            figures = [
                f"{mapping.seconds:8.3f} {thesis[0]:8.3f} {thesis[0] / mapping.seconds:7.0f}x",
                f"{errors['e_l']:8.5f} {_text(thesis[1], '8.4f')}",
                f"{errors['e_g'] * 1000:7.4f} {_text(thesis[2], '7.4f')}",
                f"{errors['e_alpha']:7.4f} {_text(thesis[3], '7.4f')}",
            ]
            print(f"{name:15} {method:10} " + "  ".join(figures), flush=True)
            result.update(
                {
                    f"{key}_s": round(mapping.seconds, 4),
                    f"{key}_el": round(errors["e_l"], 6),
                    f"{key}_eg_m": round(errors["e_g"], 7),
                    f"{key}_ealpha_deg": round(errors["e_alpha"], 5),
                    f"{key}_speedup_vs_thesis": round(thesis[0] / mapping.seconds, 1),
                }
            )
    print("RESULT " + json.dumps(result))


def _text(value: float | None, spec: str) -> str:
    return format(value, spec) if value is not None else format("-", ">" + spec.split(".")[0])


if __name__ == "__main__":
    main()
