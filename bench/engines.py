"""The same draw and scan on both engines, native and MuJoCo (docs/engines.md), in one run.

    python bench/engines.py [--quick] [--captures 5] [--steps 2000]

- ``rate_native``, ``rate_mujoco`` (goal: MuJoCo ≥ 2): simulated seconds per wall second of
  ``shokunin run draw`` (the circle on the cylinder, embedded drivers in lockstep, ``--rate max``)
  and of ``shokunin run scan`` (NBC on ``plate_nbc``; ``scan_rate_native``, ``scan_rate_mujoco``),
  in this process: the run's simulated duration over the wall seconds around it, the cell's start
  included; the simulated clock stands still while a tick plans, so the planning counts in full
  (native runs first: it also pays the process's first loads). ``rate_ratio``: MuJoCo's over
  native's, the draw's.
- ``coverage_native``, ``coverage_mujoco``: the draw's coverage of its goal; ``captures_native``,
  ``captures_mujoco``: the scan's captures to 0.95 coverage (goal: MuJoCo's within 10 % of
  native's, each). A scan that fails on an engine prints its message; its figures are null.
- ``capture_s_native``, ``capture_s_mujoco`` (goal: MuJoCo < 0.2 s): the median seconds of
  ``--captures`` captures of 1032 × 772 (the cylinder cell's camera, ``SimCamera.cloud``: the
  ray cast, or MuJoCo's render, and the sensor model), after one to warm up;
  ``capture_ratio``: MuJoCo's over native's.
- ``mj_step_us``: one ``MujocoCell(scene).step()`` of the draw cell (the cylinder), the mean of
  ``--steps``.

``--quick``: the draw alone (no scan) and 3 captures.

On two quiet CPU cores (Mesa's software renderer), the latest run: the draw at 2.96 × real time
natively, 2.06 × on MuJoCo (ratio 0.70; earlier runs 0.80–1.06: the machine's own spread);
coverage 1.0 on both; the scan (plate_nbc's cfp:0) 2 captures natively (coverage 0.989), on MuJoCo
a FAILURE after 10 (0.924: its grip, docs/engines.md); a capture 0.28 s natively, 0.33 s on
MuJoCo; mj_step 47 µs.
"""

from __future__ import annotations

import argparse
import io
import statistics
import tempfile
import time
from pathlib import Path

from report import report

from shokunin.bus import free_endpoint
from shokunin.cell import Cell
from shokunin.drivers.host import DriverHost
from shokunin.engines.mujoco.physics import MujocoCell
from shokunin.runtime.loader import load_tree
from shokunin.runtime.runner import run_tree
from shokunin.scene import load_scene

ENGINES = ("native", "mujoco")


def run(tree: str, engine: str, params: dict | None = None) -> tuple[object, float]:
    """``shokunin run TREE --rate max --engine ENGINE`` in this process: its result and wall seconds."""
    spec = load_tree(tree, params)
    started = time.perf_counter()
    result = run_tree(spec, stream=io.StringIO(), resources=Cell.for_tree(spec, rate=None, engine=engine))
    return result, time.perf_counter() - started


def draw(engine: str) -> dict:
    result, wall = run("draw", engine)
    coverage = result.figures.get("coverage")
    print(
        f"draw on {engine}: {result.status}, {result.duration_s:.1f} simulated s in {wall:.1f} wall s "
        f"({result.duration_s / wall:.2f} x real time), coverage {coverage}"
        + (f": {result.message}" if result.message else "")
    )
    return {"rate": round(result.duration_s / wall, 3), "coverage": coverage}


def scan(engine: str) -> dict:
    """The scan's figures, or None for each where it failed (its message printed)."""
    with tempfile.TemporaryDirectory() as folder:
        try:
            params = {"output": str(Path(folder) / "plate.ply"), "stop": "coverage"}  # captures to 0.95
            result, wall = run("scan", engine, params)
        except Exception as exc:  # noqa: BLE001 (a broken engine is a figure of its own: say it, go on)
            print(f"scan on {engine}: FAILED: {type(exc).__name__}: {exc}")
            return {"scan_rate": None, "captures": None}
    coverage = result.figures.get("coverage") or []
    ok = result.status == "SUCCESS"
    print(
        f"scan on {engine}: {result.status}, {result.duration_s:.1f} simulated s in {wall:.1f} wall s "
        f"({result.duration_s / wall:.2f} x real time), {len(coverage)} captures, "
        f"coverage {coverage[-1] if coverage else 0.0:.3f}" + ("" if ok else f": FAILED: {result.message}")
    )
    return {"scan_rate": round(result.duration_s / wall, 3) if ok else None, "captures": len(coverage) if ok else None}


def capture_s(engine: str, captures: int) -> float:
    """Median seconds of a 1032 × 772 capture of the cylinder cell's camera on ``engine``."""
    host = DriverHost([free_endpoint()], scene="cylinder", engine=engine)
    try:
        camera = host.camera
        assert (camera.scanner.camera.width, camera.scanner.camera.height) == (1032, 772)
        camera.cloud()  # warm up: the renderers, the ray cast's scene
        times = []
        for _ in range(captures):
            started = time.perf_counter()
            camera.cloud()
            times.append(time.perf_counter() - started)
    finally:
        host.close()
    return statistics.median(times)


def mj_step_us(steps: int) -> float:
    cell = MujocoCell(load_scene("cylinder"))
    for _ in range(100):
        cell.step()
    started = time.perf_counter()
    for _ in range(steps):
        cell.step()
    return (time.perf_counter() - started) / steps * 1e6


def within(mujoco: float | None, native: float | None, share: float = 0.1) -> str:
    if mujoco is None or native is None:
        return "n/a"
    return "ok" if abs(mujoco - native) <= share * abs(native) else "MISSED"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="the draw alone, 3 captures")
    parser.add_argument("--captures", type=int, default=None, help="captures timed per engine (default 10, quick 3)")
    parser.add_argument("--steps", type=int, default=2000, help="mj_step calls timed")
    args = parser.parse_args()
    captures = args.captures or (3 if args.quick else 10)

    draws = {engine: draw(engine) for engine in ENGINES}
    scans = {engine: scan(engine) for engine in ENGINES} if not args.quick else {}
    capture = {engine: capture_s(engine, captures) for engine in ENGINES}
    for engine in ENGINES:
        print(f"capture on {engine}: {capture[engine]:.3f} s median of {captures}")
    step_us = mj_step_us(args.steps)
    print(f"mj_step of the draw cell: {step_us:.1f} us (mean of {args.steps})")

    result = {
        "rate_native": draws["native"]["rate"],
        "rate_mujoco": draws["mujoco"]["rate"],
        "rate_ratio": round(draws["mujoco"]["rate"] / draws["native"]["rate"], 3),
        "capture_s_native": round(capture["native"], 4),
        "capture_s_mujoco": round(capture["mujoco"], 4),
        "capture_ratio": round(capture["mujoco"] / capture["native"], 3),
        "mj_step_us": round(step_us, 1),
        "coverage_native": draws["native"]["coverage"],
        "coverage_mujoco": draws["mujoco"]["coverage"],
    }
    if scans:
        result.update(
            {
                "scan_rate_native": scans["native"]["scan_rate"],
                "scan_rate_mujoco": scans["mujoco"]["scan_rate"],
                "captures_native": scans["native"]["captures"],
                "captures_mujoco": scans["mujoco"]["captures"],
            }
        )
    print(
        f"\ngoals: MuJoCo draw >= 2 x real time: {result['rate_mujoco']} "
        f"({'ok' if result['rate_mujoco'] >= 2 else 'MISSED'}); "
        f"MuJoCo capture < 0.2 s: {result['capture_s_mujoco']} ({'ok' if capture['mujoco'] < 0.2 else 'MISSED'}); "
        f"coverage within 10 %: {within(result['coverage_mujoco'], result['coverage_native'])}"
        + (f"; captures within 10 %: {within(result['captures_mujoco'], result['captures_native'])}" if scans else "")
    )
    report(result)


if __name__ == "__main__":
    main()
