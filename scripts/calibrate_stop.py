"""Calibrate the scan's stop rule (shokunin/skills/scan/stopping.py) on the training plates, per
set-up (NBC, NBV), and write its thresholds and figures to ``scripts/stop_rule.json``.

    python scripts/calibrate_stop.py [--plates 30] [--modes nbc nbv] [--split train] [--jobs 2] [--reuse]

Each of the first ``--plates`` training plates of each kind is scanned by the proposed method
(the skill loop, seeded as bench/scan.py seeds it) to its last view (NBC 10, NBV 6), the rule's
measure (each view's new share) and the true coverage noted after each capture; the stop that a
rule would make is then read off each run, since where the loop stops changes nothing before it.
Of the rules on a grid (``max_new``, over the last 1 or 2 views), the one that stops with the
fewest captures on average among those that stop ≥ ``SHARE`` of the plates truly covered (of the
plates that reach 0.95 at all) is chosen, the strictest of those that stop alike. ``SHARE`` lies
above issue 42's 97 % so that the test plates, which it never sees, are likelier to keep it. Test
plates are refused: they measure the rule (``bench/scan.py --stop rule``). The output keeps
each plate's run (coverage and new share per view, 4 decimals), so that ``--reuse`` calibrates
again from them without scanning.
"""

from __future__ import annotations

import argparse
import json
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import torch

from shokunin.skills.motion.robot import Robot
from shokunin.skills.scan import pcn, plates, scanning
from shokunin.skills.scan.stopping import StopRule, judged

OUTPUT = Path(__file__).with_name("stop_rule.json")
MODES = ("nbc", "nbv")
SHARE = 0.98  # of the training plates that reach the target, truly covered at the rule's stop
NEVER = StopRule(max_new=0.0, views=100)  # holds on no scan (at most 10 views): each runs to its last
MAX_NEW = np.round(np.arange(0.0025, 0.1001, 0.0025), 4)
VIEWS = (1, 2)


def record(mode: str, split: str, count: int, model: pcn.PCN) -> list[dict]:
    """Each plate's run to its last view: the coverage and the view's new share per capture."""
    if split != "train":
        raise ValueError(
            f"the stop rule is calibrated on the training plates only, not {split!r}: the test plates "
            "measure it (bench/scan.py --stop rule)"
        )
    arm = Robot("xarm7")
    runs = []
    for kind in plates.KINDS:
        for index in range(count):
            plate = plates.plate(kind, split, index)
            rng = np.random.default_rng((plates.KINDS.index(kind), index))
            if mode == "nbv":
                run = scanning.scan_nbv(plate, "proposed", model, rng, stop="rule", rule=NEVER)
            else:
                run = scanning.scan_nbc(scanning.HeldScan(plate, arm), "proposed", model, rng, stop="rule", rule=NEVER)
            runs.append(
                {
                    "kind": kind,
                    "split": split,
                    "index": index,
                    "coverage": [round(c, 4) for c in run.coverage],
                    "new": [round(n, 4) for n in run.new],
                }
            )
            print(f"{mode} {kind}:{index} coverage {[round(c, 3) for c in run.coverage]}", flush=True)
    return runs


def calibrate(runs: list[dict]) -> tuple[StopRule, dict]:
    """The grid's rule with the fewest mean captures of those covering ≥ SHARE of the reachable
    plates (the most covering if none does), and how it stops ``runs``."""
    if any(run["split"] != "train" for run in runs):
        raise ValueError("the stop rule is calibrated on the training plates only: a run on a test plate was given")
    best = None
    for max_new in MAX_NEW:
        for views in VIEWS:
            rule = StopRule(float(max_new), views)
            figures = judged([(run["coverage"], run["new"]) for run in runs], rule, scanning.TARGET)
            share = figures["covered_of_reachable"]
            strictness = (rule.max_new, -rule.views)  # of rules stopping alike, the strictest
            key = (0, figures["captures"], -share, *strictness) if share >= SHARE else (1, -share, figures["captures"])
            if best is None or key < best[0]:
                best = (key, rule, figures)
    return best[1], best[2]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--plates", type=int, default=30, help="training plates of each kind")
    parser.add_argument("--modes", nargs="+", choices=MODES, default=MODES)
    parser.add_argument("--split", default="train", help="the plates' split: train (test plates are refused)")
    parser.add_argument("--output", type=Path, default=OUTPUT)
    parser.add_argument("--jobs", type=int, default=2, help="set-ups calibrated at once, a process each")
    parser.add_argument("--reuse", action="store_true", help="calibrate from the runs in --output, scanning nothing")
    args = parser.parse_args(argv)
    if args.split != "train":
        print(
            f"calibrate_stop: --split {args.split}: the stop rule is calibrated on the training plates only; "
            "the test plates measure it (bench/scan.py --stop rule)",
            file=sys.stderr,
        )
        return 2
    if args.plates < 1 or args.jobs < 1:
        print(f"calibrate_stop: --plates and --jobs are 1 or more, got {args.plates} and {args.jobs}", file=sys.stderr)
        return 2
    found = json.loads(args.output.read_text()) if args.output.exists() else {}
    if args.reuse:
        missing = [mode for mode in args.modes if "runs" not in found.get(mode, {})]
        if missing:
            print(f"calibrate_stop: --reuse: {args.output} holds no runs of {', '.join(missing)}", file=sys.stderr)
            return 2
        recorded = [found[mode]["runs"] for mode in args.modes]
    else:
        with ProcessPoolExecutor(args.jobs) as pool:
            modes = len(args.modes)
            recorded = list(pool.map(record_mode, args.modes, [args.split] * modes, [args.plates] * modes))
    for mode, runs in zip(args.modes, recorded):
        rule, figures = calibrate(runs)
        found[mode] = {"max_new": rule.max_new, "views": rule.views, "training": figures, "runs": runs}
        print(f"{mode}: max_new {rule.max_new}, views {rule.views}: {figures}", flush=True)
    args.output.write_text(json.dumps(found, indent=1) + "\n")
    return 0


def record_mode(mode: str, split: str, count: int) -> list[dict]:
    """One set-up's runs (a worker process's share)."""
    torch.set_num_threads(1)
    return record(mode, split, count, pcn.load())


if __name__ == "__main__":
    raise SystemExit(main())
