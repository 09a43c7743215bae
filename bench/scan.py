"""Tables 4.2–4.4 of the thesis on held-out synthetic plates: the point completion network's
Chamfer distance and EMD (single- and multi-view partials of CFP and CLAP test shapes), and the
scanning loop's average captures to 0.95 coverage and success within 6 views (NBV) / 10 (NBC)
for the proposed method and the three baselines, views registered exactly (as the simulated cell
registers them), and the proposed method again with every view after the first registered 1° and
1.5 mm off (``reg_`` figures).

    python bench/scan.py [--shapes 200] [--quick] [--parts [pcn nbv nbc]] [--tree N] [--brackets N]
    python bench/scan.py --stop rule [--shapes 200] [--parts nbv nbc]

``--tree N`` scans test plates 0…N−1 of each kind through ``shokunin/trees/scan.yaml`` on the
simulated scan cells (embedded drivers in lockstep, ``stop: coverage``; NBC, 10 views, on
``plate_nbc`` and NBV, 6, on ``plate_nbv``: ``mode=nbc`` / ``mode=nbv``), beside the skill loop
(:func:`scanning.scan_nbc`, :func:`scanning.scan_nbv`) on the same plates: captures, successes,
seconds per decision (the completion and the next configuration) and wall seconds per scan (the
cell's start included);
RESULT adds ``tree_captures_cfp``, ``tree_success_cfp``, ``tree_loop_captures_cfp``, … and
``tree_scan_s``, ``tree_decision_s`` (NBC), the same with ``tree_nbv_`` (NBV). The journals of
the plates the tree fails on are kept under ``build/scan-tree/``.

``--brackets N`` scans a part that is no thin plate through the tree N times (seeds 0…N−1: the
grasp and the handover differ; ``--parts --brackets N`` for those alone): issue 38's bracket,
180 × 16 × 52 mm of 2 mm sheet bent as a U and as an L (:func:`plates.bracket`), given as an STL
in metres (``plate=``) on ``plate_nbc``, 10 views, its coverage of the whole surface (both faces
of the sheet); RESULT adds ``bracket_coverage_u`` (the mean final coverage), ``bracket_success_u``
(≥ 0.95), the same for ``_l``, and ``bracket_coverage_u_min``.

``--stop rule`` instead scans the test plates by the proposed method (the skill loop) until both
the stop rule (:mod:`~shokunin.skills.scan.stopping`, calibrated on the training plates by
``scripts/calibrate_stop.py``) and the ground truth's 0.95 (the oracle's stop) have held, or the
last view (NBV 6, NBC 10), and judges the rule's stop against the oracle's
(:func:`stopping.judged`), per mode and kind: RESULT ``rule_covered_<mode>_<kind>`` (the share of
plates truly covered where the rule stops; goal ≥ 0.97), ``rule_captures_<mode>_<kind>`` (mean
captures there), ``oracle_captures_<mode>_<kind>`` (the oracle's, over the plates that reach 0.95;
goal: the rule's within 0.5 of it), ``rule_beyond_<mode>_<kind>`` (captures past the oracle's stop
where the rule stops later) and ``rule_early_<mode>_<kind>`` (plates it stops before the oracle).

Shapes are the "test" split (never trained on), shape k of each kind for k < --shapes; every run
is seeded by (kind, k). As in the thesis, the average captures are over the successful runs.
CD and EMD are in mm (EMD exact, by assignment, on 2048 points). RESULT carries ``pcn_cd``,
``pcn_emd`` (CFP single-view, Table 4.2's first row) and per kind and view type; for NBV and NBC
``nbv_captures_cfp``, ``nbv_success_cfp`` (successes / shapes), … and each baseline's with
``b1_`` (random icosphere), ``b2_`` (local dimensional information), ``b3_`` (least-confident
normal) and ``reg_`` (proposed, registration 1° and 1.5 mm off) before them; ``decision_s``, the
proposed NBC's mean seconds per decision.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch

from shokunin.skills.motion.robot import Robot
from shokunin.skills.scan import pcn, plates, scanning, stopping

METHODS = {"proposed": "", "random": "b1_", "dimensional": "b2_", "least_confident": "b3_"}
KINDS = plates.KINDS
# Table 4.2: (kind, view type) -> (CD, EMD); Tables 4.3-4.4: mode -> method -> kind -> (captures, successes of 200)
THESIS_PCN = {
    ("cfp", "single"): (2.62, 6.78),
    ("cfp", "multi"): (1.75, 4.02),
    ("clap", "single"): (2.12, 7.53),
    ("clap", "multi"): (1.81, 6.69),
}
THESIS_SCAN = {
    "nbv": {
        "random": {"cfp": (2.88, 199), "clap": (2.24, 200)},
        "dimensional": {"cfp": (3.23, 177), "clap": (2.52, 183)},
        "least_confident": {"cfp": (2.59, 189), "clap": (2.14, 200)},
        "proposed": {"cfp": (2.36, 200), "clap": (2.11, 200)},
    },
    "nbc": {
        "random": {"cfp": (7.34, 104), "clap": (3.60, 193)},
        "dimensional": {"cfp": (4.20, 178), "clap": (2.66, 197)},
        "least_confident": {"cfp": (3.89, 179), "clap": (2.61, 195)},
        "proposed": {"cfp": (3.43, 197), "clap": (2.45, 200)},
    },
}
MAX_VIEWS = {"nbv": 6, "nbc": 10}
REGISTRATION_ERROR = (plates.ROTATION_ERROR, plates.TRANSLATION_ERROR)  # the "proposed, reg." row: 1°, 1.5 mm a view


def completion(model: pcn.PCN, shapes: int, result: dict) -> None:
    """Table 4.2: the network's output against the ground truth, mm."""
    print(f"\nPCN on {shapes} test shapes per kind (mm)      CD        EMD   thesis CD, EMD")
    for kind in KINDS:
        for views in ("single", "multi"):
            cd, emd = [], []
            for index in range(shapes):
                partial, truth = plates.training_pair(kind, "test", index, 0, views == "multi")
                completed = pcn.complete(model, partial)
                pair = torch.from_numpy(completed[None]).float(), torch.from_numpy(np.asarray(truth)[None]).float()
                cd.append(1e3 * float(pcn.chamfer_distance(*pair)[0]))
                emd.append(1e3 * pcn.earth_movers_distance(completed, truth))
            thesis = THESIS_PCN[(kind, views)]
            print(
                f"  {kind:>4} {views:>6}-view {np.mean(cd):18.2f} {np.mean(emd):10.2f}   {thesis[0]:.2f}, {thesis[1]:.2f}"  # noqa: E501 (a table row)
            )
            result[f"pcn_cd_{kind}_{views}"], result[f"pcn_emd_{kind}_{views}"] = (
                round(float(np.mean(cd)), 3),
                round(float(np.mean(emd)), 3),
            )
    result["pcn_cd"], result["pcn_emd"] = result["pcn_cd_cfp_single"], result["pcn_emd_cfp_single"]


def scan_test_plate(
    mode: str, kind: str, index: int, method: str, model: pcn.PCN, arm: Robot, **options
) -> scanning.ScanRun:
    """Test plate ``index`` of ``kind`` scanned by ``method`` in ``mode``'s skill loop to its
    MAX_VIEWS, seeded by (kind, index); ``options`` to :func:`scanning.scan_nbv` / ``scan_nbc``."""
    plate = plates.plate(kind, "test", index)
    rng = np.random.default_rng((KINDS.index(kind), index))
    if mode == "nbv":
        return scanning.scan_nbv(plate, method, model, rng, MAX_VIEWS[mode], **options)
    return scanning.scan_nbc(scanning.HeldScan(plate, arm), method, model, rng, MAX_VIEWS[mode], **options)


def scanning_table(mode: str, model: pcn.PCN, shapes: int, result: dict) -> None:
    """Table 4.3 (NBV) or 4.4 (NBC): captures to 0.95 coverage and successes, per method and kind."""
    limit = MAX_VIEWS[mode]
    print(
        f"\n{mode.upper()} on {shapes} test shapes per kind, success within {limit} views; "
        "thesis captures, successes of 200"
    )
    print(f"{'method':>16} {'kind':>5} {'captures':>9} {'success':>9} {'decision s':>11}   thesis")
    decisions = []
    arm = Robot("xarm7")  # the one HeldScan would load per run; nothing changes it
    rows = [(method, method, prefix, (0.0, 0.0)) for method, prefix in METHODS.items()]
    rows.append(("proposed", "proposed, reg.", "reg_", REGISTRATION_ERROR))
    for method, label, prefix, error in rows:
        for kind in KINDS:
            runs = []
            for index in range(shapes):
                runs.append(scan_test_plate(mode, kind, index, method, model, arm, registration_error=error))
            done = [run for run in runs if run.success]
            captures = float(np.mean([run.captures for run in done])) if done else float("nan")
            seconds = [s for run in runs for s in run.decision_s]
            if prefix == "" and mode == "nbc":
                decisions += seconds
            thesis = THESIS_SCAN[mode][method][kind]
            print(
                f"{label:>16} {kind:>5} {captures:9.2f} {len(done):>4}/{len(runs):<4} {np.mean(seconds) if seconds else 0.0:11.3f}"  # noqa: E501 (a table row)
                f"   {thesis[0]:.2f}, {thesis[1]}/200"
            )
            result[f"{prefix}{mode}_captures_{kind}"] = round(captures, 3)
            result[f"{prefix}{mode}_success_{kind}"] = f"{len(done)}/{len(runs)}"
    if decisions:
        result["decision_s"] = round(float(np.mean(decisions)), 3)


def tree_table(mode: str, model: pcn.PCN, shapes: int, result: dict) -> None:
    """The scan tree on the simulated cell (NBC: scenes/plate_nbc.yaml; NBV: plate_nbv.yaml) beside
    the skill loop, on the same test plates; the journals of the plates it fails on are kept
    under build/scan-tree/."""
    import io
    import shutil
    import tempfile
    from pathlib import Path

    from shokunin.cell import Cell
    from shokunin.runtime.loader import load_tree
    from shokunin.runtime.runner import run_tree

    limit, scene = MAX_VIEWS[mode], f"plate_{mode}"
    kept = Path("build/scan-tree")
    print(
        f"\nThe scan tree ({mode.upper()}, {scene}) on {shapes} test plates per kind beside the skill loop, "
        f"{limit} views"
    )
    print(
        f"{'kind':>5} {'tree captures':>14} {'loop captures':>14} {'tree ok':>8} {'loop ok':>8} "
        f"{'decision s':>11} {'scan s':>7}"
    )
    arm, walls, decisions = Robot("xarm7"), [], []
    with tempfile.TemporaryDirectory() as folder:
        for kind in KINDS:
            tree_runs, loop_runs = [], []
            for index in range(shapes):
                params = {"mode": mode, "plate": f"{kind}:{index}", "max_views": limit, "stop": "coverage"}
                spec = load_tree("scan", {**params, "output": str(Path(folder) / "plate.ply")})
                journal = Path(folder) / f"{mode}_{kind}_{index}.jsonl"
                began = time.perf_counter()
                run = run_tree(
                    spec,
                    journal_path=str(journal),
                    stream=io.StringIO(),
                    resources=Cell.for_tree(spec, rate=None),
                    seed=index,
                )
                walls.append(time.perf_counter() - began)
                figures = run.figures
                decisions += [a + b for a, b in zip(figures.get("completion_s", []), figures.get("decision_s", []))]
                tree_runs.append((run.status == "SUCCESS", len(figures.get("coverage", []))))
                if run.status != "SUCCESS":
                    kept.mkdir(parents=True, exist_ok=True)
                    shutil.copy(journal, kept / journal.name)
                rng = np.random.default_rng((KINDS.index(kind), index))
                plate = plates.plate(kind, "test", index)
                if mode == "nbv":
                    loop_runs.append(scanning.scan_nbv(plate, "proposed", model, rng, max_views=limit))
                else:
                    loop_runs.append(
                        scanning.scan_nbc(scanning.HeldScan(plate, arm), "proposed", model, rng, max_views=limit)
                    )
            ok = [captures for success, captures in tree_runs if success]
            tree_captures = float(np.mean(ok)) if ok else float("nan")
            loop_ok = [r.captures for r in loop_runs if r.success]
            loop_captures = float(np.mean(loop_ok)) if loop_ok else float("nan")
            print(
                f"{kind:>5} {tree_captures:14.2f} {loop_captures:14.2f} {len(ok):>4}/{shapes:<3} "
                f"{len(loop_ok):>4}/{shapes:<3} {np.mean(decisions):11.3f} {np.mean(walls):7.1f}"
            )
            prefix = "tree_" if mode == "nbc" else "tree_nbv_"
            result[f"{prefix}captures_{kind}"] = round(tree_captures, 3)
            result[f"{prefix}success_{kind}"] = f"{len(ok)}/{shapes}"
            result[f"{prefix}loop_captures_{kind}"] = round(loop_captures, 3)
    result[f"{prefix}scan_s"] = round(float(np.mean(walls)), 2)
    result[f"{prefix}decision_s"] = round(float(np.mean(decisions)), 3) if decisions else None


def bracket_table(runs: int, result: dict) -> None:
    """The scan tree on the U and the L bracket (plates.bracket, an STL in metres), NBC, 10 views,
    seeds 0…runs−1: the final coverage of each run."""
    import io
    import tempfile
    from pathlib import Path

    import open3d as o3d

    from shokunin.cell import Cell
    from shokunin.runtime.loader import load_tree
    from shokunin.runtime.runner import run_tree

    print(f"\nThe scan tree (NBC, plate_nbc, 10 views) on a 180 x 16 x 52 mm bracket of 2 mm sheet, {runs} seeds")
    with tempfile.TemporaryDirectory() as folder:
        for name, legs in (("u", 2), ("l", 1)):
            mesh = Path(folder) / f"bracket_{name}.stl"
            o3d.io.write_triangle_mesh(str(mesh), plates.bracket(legs))
            final, views = [], []
            for seed in range(runs):
                params = {"plate": str(mesh), "output": str(Path(folder) / "part.ply"), "stop": "coverage"}
                spec = load_tree("scan", params)
                run = run_tree(spec, stream=io.StringIO(), resources=Cell.for_tree(spec, rate=None), seed=seed)
                coverage = run.figures.get("coverage") or [0.0]
                final.append(coverage[-1])
                views.append(len(coverage))
            print(f"{name.upper()}: coverage " + " ".join(f"{c:.3f}" for c in final) + f" (views {views})")
            result[f"bracket_coverage_{name}"] = round(float(np.mean(final)), 3)
            result[f"bracket_coverage_{name}_min"] = round(float(np.min(final)), 3)
            result[f"bracket_success_{name}"] = f"{sum(c >= 0.95 for c in final)}/{runs}"


def stop_rule_table(mode: str, model: pcn.PCN, shapes: int, result: dict) -> None:
    """The stop rule against the oracle's stop on the test plates (module docstring)."""
    rule, limit = stopping.RULES[mode], MAX_VIEWS[mode]
    print(f"\n{mode.upper()} stop rule ({rule}) on {shapes} test shapes per kind, at most {limit} views")
    print(f"{'kind':>5} {'covered':>8} {'captures':>9} {'oracle':>7} {'beyond':>7} {'early':>6}")
    arm = Robot("xarm7")
    for kind in KINDS:
        runs = []
        for index in range(shapes):
            run = scan_test_plate(mode, kind, index, "proposed", model, arm, stop="both")
            runs.append((run.coverage, run.new))
        figures = stopping.judged(runs, rule, scanning.TARGET)
        print(
            f"{kind:>5} {figures['covered']:8.3f} {figures['captures']:9.2f} {figures['oracle_captures'] or 0:7.2f}"
            f" {figures['beyond_oracle']:7.2f} {figures['early']:>6}"
        )
        for key, name in (
            ("covered", "rule_covered"),
            ("captures", "rule_captures"),
            ("oracle_captures", "oracle_captures"),
            ("beyond_oracle", "rule_beyond"),
            ("early", "rule_early"),
        ):
            result[f"{name}_{mode}_{kind}"] = figures[key]


def tables(args: argparse.Namespace, model: pcn.PCN, shapes: int, result: dict) -> None:
    """The thesis's tables, the tree's and the brackets', as the arguments ask."""
    if "pcn" in args.parts:
        completion(model, shapes, result)
    for mode in ("nbv", "nbc"):
        if mode in args.parts:
            scanning_table(mode, model, shapes, result)
    for mode in ("nbc", "nbv") if args.tree else ():
        tree_table(mode, model, args.tree, result)
    if args.brackets:
        bracket_table(args.brackets, result)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--shapes", type=int, default=200, help="test shapes per kind")
    parser.add_argument("--quick", action="store_true", help="5 shapes per kind")
    parts = ("pcn", "nbv", "nbc")
    parser.add_argument("--parts", nargs="*", choices=parts, default=parts, help="none with --parts alone")
    parser.add_argument("--tree", type=int, default=0, metavar="N", help="also scan N plates a kind through the tree")
    parser.add_argument("--brackets", type=int, default=0, metavar="N", help="also scan a U and an L bracket N times")
    parser.add_argument("--stop", choices=["rule"], help="instead: the stop rule against the oracle's stop")
    args = parser.parse_args()
    shapes = 5 if args.quick else args.shapes
    torch.set_num_threads(1)
    model = pcn.load()
    result: dict = {}
    began = time.perf_counter()
    if args.stop:
        for mode in ("nbc", "nbv"):
            if mode in args.parts:
                stop_rule_table(mode, model, shapes, result)
    else:
        tables(args, model, shapes, result)
    print(f"\n{time.perf_counter() - began:.0f} s")
    print("RESULT " + json.dumps(result))


if __name__ == "__main__":
    main()
