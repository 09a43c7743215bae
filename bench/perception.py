"""Pose detection on the simulated scanner (thesis §3.5.1): the uneven template of eq. 3.1 beside
the even one, on the cylinder cell with its surface and pens displaced at random.

    python bench/perception.py [--trials 10]

Each trial moves the surface and both pens by up to ±5 mm and ±5° about z from their scene poses,
scans the cell (1032 × 772 rays, 0.2 mm depth noise), removes the background, clusters, and
detects each object from its nominal pose. Printed per object and template: the mean and worst
position error, its mean parts along and across the model's symmetry axis (the pen's axis, the
standing cylinder's), the mean tilt of that axis, the fitness and the time; RESULT carries
`<object>_<template>_mm`, `_max_mm`, `_along_mm`, `_across_mm`, `_axis_deg`, `_fitness`, `_s` and
`uneven_over_even` (mean position error over all objects).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import pinocchio as pin

from shokunin.scene import load_scene
from shokunin.skills.draw import perception
from shokunin.skills.geometry.meshes import pen_mesh, placed, shape_mesh
from shokunin.skills.geometry.scanner import Scanner


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=10)
    args = parser.parse_args()
    scene = load_scene("cylinder")
    camera = scene.camera
    scanner = Scanner(camera)
    fixtures = [placed(shape_mesh(o.shape), o.pose) for o in scene.objects if o.role != "surface"]
    models = {"surface": (shape_mesh(scene.surface.shape), scene.surface.pose)}
    models |= {pen.name: (pen_mesh(pen.length, pen.radius, pen.tip_length), pen.pose) for pen in scene.pens}
    rows: dict[tuple[str, str], list[tuple[float, float, float, float]]] = {}
    for trial in range(args.trials):
        rng = np.random.default_rng(1000 + trial)
        true = {}
        for name, (_, nominal) in models.items():
            turn = pin.utils.rotate("z", np.radians(rng.uniform(-5, 5)))
            true[name] = pin.SE3(turn @ nominal.rotation, nominal.translation + np.r_[rng.uniform(-0.005, 0.005, 2), 0])
        meshes = fixtures + [placed(mesh, true[name]) for name, (mesh, _) in models.items()]
        cloud = camera.to_world(scanner.scan(meshes, rng))
        parts = perception.clusters(perception.remove_background(cloud, camera.pose.translation, fixtures))
        for name, (mesh, nominal) in models.items():
            cluster = perception.cluster_of(parts, mesh, nominal, name)
            for template in ("uneven", "even"):
                start = time.perf_counter()
                found = perception.detect(
                    mesh, cluster, nominal, camera.pose.translation, even=template == "even", seed=trial
                )
                elapsed = time.perf_counter() - start
                error = found.pose.translation - true[name].translation
                symmetry = true[name].rotation[:, 2]  # the pen's axis, the standing cylinder's
                along = abs(float(error @ symmetry))
                across = float(np.linalg.norm(error - error @ symmetry * symmetry))
                axis = float(np.degrees(np.arccos(np.clip(found.pose.rotation[:, 2] @ symmetry, -1, 1))))
                rows.setdefault((name, template), []).append(
                    (np.linalg.norm(error), along, across, axis, found.fitness, elapsed)
                )
    print(
        f"{'object':<8} {'template':<8} {'mean mm':>8} {'max mm':>7} {'along':>6} {'across':>7} {'axis °':>7} "
        f"{'fitness':>8} {'time s':>7}"
    )
    result = {}
    for (name, template), values in rows.items():
        position, along, across, axis, fitness, elapsed = np.array(values).T
        print(
            f"{name:<8} {template:<8} {position.mean() * 1e3:8.2f} {position.max() * 1e3:7.2f} {along.mean() * 1e3:6.2f} "  # noqa: E501 (a table row)
            f"{across.mean() * 1e3:7.2f} {axis.mean():7.3f} {fitness.mean():8.2f} {elapsed.mean():7.2f}"
        )
        key = f"{name}_{template}"
        result |= {
            f"{key}_mm": round(position.mean() * 1e3, 3),
            f"{key}_max_mm": round(position.max() * 1e3, 3),
            f"{key}_along_mm": round(along.mean() * 1e3, 3),
            f"{key}_across_mm": round(across.mean() * 1e3, 3),
            f"{key}_axis_deg": round(axis.mean(), 4),
            f"{key}_fitness": round(fitness.mean(), 3),
            f"{key}_s": round(elapsed.mean(), 3),
        }

    def mean_error(template: str) -> float:
        return float(np.mean([v[0] for (_, t), values in rows.items() if t == template for v in values]))

    result["uneven_over_even"] = round(mean_error("uneven") / mean_error("even"), 3)
    print(f"uneven / even mean position error: {result['uneven_over_even']:.2f}")
    print("RESULT " + json.dumps(result))


if __name__ == "__main__":
    main()
