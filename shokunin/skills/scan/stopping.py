"""When a scan can stop on what the cell sees, with no ground truth. The thesis's termination rule
(§4.5.3: every key region of S* holds more than a count of observed points) rarely holds: S* puts
points where the plate is not, and no view fills them. This rule asks the cloud alone: how much
**new** surface each view found, the share of its points (thinned to 1 mm) farther than
``NEW_DISTANCE`` from the cloud before it. A view of a plate seen whole finds little: it only
fills in. For a solid part (a sheet's two faces 2 mm apart) a point is new unless the cloud holds
one that near seen from the same side. The rule holds once each of the last ``views`` views found
at most ``max_new``.

Its thresholds are the cell's own, calibrated per set-up on the training plates (never the test
plates) by ``scripts/calibrate_stop.py``, whose output, ``scripts/stop_rule.json``, is what
:data:`RULES` holds (a test checks they agree).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from shokunin.skills.geometry.registration import thinned

VOXEL = 0.001  # m: a view thinned to this, as the scan tree keeps its views
NEW_DISTANCE = 0.003  # m: a view's point farther than this from the cloud is new surface
NEAREST = 16  # of a solid's cloud, the points nearest a view's point looked at for one on its side


def new_share(
    view: np.ndarray, cloud: np.ndarray, eye: np.ndarray | None = None, seen_from: np.ndarray | None = None
) -> float:
    """The share of ``view`` (n × 3, m, thinned to VOXEL) farther than NEW_DISTANCE from ``cloud``
    (the views before it, same frame): 1.0 for the first view, 0.0 for an empty one. For a solid
    part, ``eye`` (the camera that took the view) and ``seen_from`` (each cloud point's unit
    direction to the camera that saw it): a cloud point seen from the other side is not near."""
    from scipy.spatial import cKDTree

    points = thinned(view, VOXEL)
    if len(points) == 0:
        return 0.0
    if len(cloud) == 0:
        return 1.0
    if eye is None:
        distance, _ = cKDTree(cloud).query(points, distance_upper_bound=NEW_DISTANCE)
        return float(np.mean(~np.isfinite(distance)))
    _, nearest = cKDTree(cloud).query(points, k=min(NEAREST, len(cloud)), distance_upper_bound=NEW_DISTANCE)
    nearest = nearest.reshape(len(points), -1)
    found = nearest < len(cloud)
    sight = eye - points
    sight /= np.linalg.norm(sight, axis=1, keepdims=True)
    facing = np.einsum("nkj,nj->nk", seen_from[np.where(found, nearest, 0)], sight) > 0.0
    return float(np.mean(~(found & facing).any(axis=1)))


@dataclass(frozen=True)
class StopRule:
    """Stop once each of the last ``views`` views found at most ``max_new`` new surface."""

    max_new: float
    views: int = 1

    def __post_init__(self):
        if not 0.0 <= self.max_new <= 1.0:
            raise ValueError(f"a stop rule's max_new is a share in [0, 1], got {self.max_new}")
        if int(self.views) != self.views or self.views < 1:
            raise ValueError(f"a stop rule looks at 1 or more views, got {self.views}")

    def holds(self, new: Sequence[float]) -> bool:
        """Whether the rule holds after the views whose new shares are ``new``, in order."""
        return len(new) >= self.views and max(new[-self.views :]) <= self.max_new


RULES = {  # per set-up, as scripts/stop_rule.json holds them
    "nbc": StopRule(max_new=0.02, views=1),
    "nbv": StopRule(max_new=0.1, views=2),
}


def stop_at(new: Sequence[float], rule: StopRule) -> int | None:
    """The view (counted from 1) after which ``rule`` first holds on views of these new shares;
    None if it never does."""
    return next((i + 1 for i in range(len(new)) if rule.holds(new[: i + 1])), None)


def judged(runs: Sequence[tuple[Sequence[float], Sequence[float]]], rule: StopRule, target: float) -> dict:
    """How ``rule`` stops scans given as (coverage, new share) per view, each run to its last
    view or past both stops: the share truly covered (at least ``target``) where it stops (at the
    last view where it never holds), of all and of the runs that reach ``target`` at all; its
    mean views; the oracle's (the first view at ``target``, over the runs that reach it); the
    mean views past the oracle's where it stops later, and how many runs it stops early."""
    stops = [stop_at(new, rule) or len(coverage) for coverage, new in runs]
    covered = [coverage[stop - 1] >= target for (coverage, _), stop in zip(runs, stops)]
    oracle = [next((i + 1 for i, c in enumerate(coverage) if c >= target), None) for coverage, _ in runs]
    reachable = [c for c, o in zip(covered, oracle) if o is not None]
    later = [stop - o for stop, o in zip(stops, oracle) if o is not None and stop > o]
    return {
        "covered": round(float(np.mean(covered)), 4),
        "covered_of_reachable": round(float(np.mean(reachable)), 4) if reachable else 0.0,
        "captures": round(float(np.mean(stops)), 3),
        "oracle_captures": round(float(np.mean([o for o in oracle if o is not None])), 3) if reachable else None,
        "beyond_oracle": round(float(np.mean(later)), 3) if later else 0.0,
        "early": sum(o is not None and stop < o for stop, o in zip(stops, oracle)),
    }
