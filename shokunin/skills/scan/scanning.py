"""The scanning loop, in skills (thesis Fig. 4.2 and §4.6.2's protocol): capture, complete,
decide, move, repeat, until the views cover the plate.

Two set-ups, as the thesis evaluates them:

- **NBV**: the plate stands still (its own frame is the world) and the camera goes where the
  method says, 0.4 m from the plate;
- **NBC**: the xArm7 holds the plate by one end in front of a fixed camera above the table and
  moves it; the arm's links occlude the plate; clouds are registered into the plate's frame by
  the arm's kinematics.

Views are registered exactly, as the simulated cell registers them (the camera's pose, or the
arm's kinematics, is known there; the scan tree handles a plate that moves in the hand). A
``registration_error`` (rad, m) turns and shifts every view after the first by that much, in a
random direction (:func:`~shokunin.skills.scan.plates.merge_views`), to measure how the
method bears a registration that is off, as AR markers on the hand would leave it.

Each decision is made by one of four methods (§4.6.2):

- ``proposed``: the PCN completes the merged cloud, confidence and COBYLA on Algorithm 3's gain
  (:func:`~shokunin.skills.scan.nbv.next_best_view` / :func:`~shokunin.skills.scan.nbv.next_best_configuration`);
- ``random`` (baseline 1): a direction drawn from a level-1 icosphere's vertices;
- ``dimensional`` (baseline 2, after Kobayashi et al.): the normal at the observed point whose
  neighbourhood is most one-sided (the edge of what was seen), from local PCA of the cloud alone;
- ``least_confident`` (baseline 3): the normal of the PCN-confidence region least confident.

A baseline's direction becomes a camera looking along it at the plate (NBV), or the plate turned
so that the direction faces the camera, solved by IK (NBC; the thesis computed its baselines'
NBCs so too). Coverage is measured against the ground truth after every capture; a run succeeds
when it reaches ``target`` within ``max_views`` captures.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import open3d as o3d
import pinocchio as pin
from scipy.spatial import cKDTree

from shokunin.skills.geometry.camera import Camera, look_at
from shokunin.skills.geometry.registration import thinned
from shokunin.skills.geometry.transforms import transformed, unit
from shokunin.skills.motion import collision as shapes
from shokunin.skills.motion.collision import CollisionWorld
from shokunin.skills.motion.kinematics import IKOptions, solve_ik
from shokunin.skills.motion.robot import Robot
from shokunin.skills.scan.nbv import (
    RADIUS,
    HeldPlate,
    Regions,
    align,
    ranked_configurations,
    ranked_views,
    reconstruct,
    regions,
)
from shokunin.skills.scan.pcn import PCN, complete
from shokunin.skills.scan.plates import CAMERA_DISTANCE, Plate, end_grasp, merge_views, partial_view
from shokunin.skills.scan.stopping import RULES, StopRule, new_share, stop_at
from shokunin.skills.scan.views import FINAL_VOXEL

METHODS = ("proposed", "random", "dimensional", "least_confident")
TARGET = 0.95  # coverage that counts as scanned (docs/reference.md)
STOPS = ("coverage", "rule", "both")  # what ends a run (module docstring)
IN_HAND = 0.03  # m: S*'s regions this close to the hand (the tcp) are hidden in the fingers
ROLLS = np.radians([0.0, 90.0, 180.0, 270.0])  # rad: the camera's turns about its axis tried for a view's IK
NEEDS_PCN = ("proposed", "least_confident")
NBC_CAMERA_EYE = np.array([0.45, 0.0, 0.8])  # m: the fixed scanner, looking down at the plate's start
NBC_PLATE_CENTRE = np.array([0.45, 0.0, 0.35])
SCANNER_PIXELS = (
    320,
    240,
)  # the capturing camera: at 0.4 m about 0.9 mm between pixels, below the 1 mm coverage tolerance


@dataclass
class ScanRun:
    """One plate scanned by one method: after each capture the coverage and the view's new share
    (the stop rule's measure); decision times, and the mesh reconstructed from the final cloud."""

    method: str
    rule: StopRule
    coverage: list[float] = field(default_factory=list)
    new: list[float] = field(default_factory=list)
    decision_s: list[float] = field(default_factory=list)
    mesh: o3d.geometry.TriangleMesh | None = None
    target: float = TARGET

    @property
    def captures(self) -> int:
        """Captures until the target coverage (all of them if never reached): the oracle's stop."""
        reached = [i for i, c in enumerate(self.coverage) if c >= self.target]
        return reached[0] + 1 if reached else len(self.coverage)

    @property
    def success(self) -> bool:
        return any(c >= self.target for c in self.coverage)

    @property
    def rule_stop(self) -> int | None:
        """The capture (counted from 1) after which the stop rule first held; None if it never did."""
        return stop_at(self.new, self.rule)

    def stopped(self, stop: str) -> bool:
        """Whether ``stop`` (STOPS) has ended the run by now."""
        return {
            "coverage": self.success,
            "rule": self.rule_stop is not None,
            "both": self.success and self.rule_stop is not None,
        }[stop]


def scan_nbv(
    plate: Plate,
    method: str,
    model: PCN | None,
    rng: np.random.Generator,
    max_views: int = 6,
    target: float = TARGET,
    registration_error: tuple[float, float] = (0.0, 0.0),
    stop: str = "coverage",
    rule: StopRule = RULES["nbv"],
) -> ScanRun:
    """Scan a plate standing still, the camera moved by ``method``, until ``stop`` (STOPS)."""
    _check(method, model, stop)
    centre = plate.ground_truth.mean(axis=0)
    camera = [Camera.from_fov(look_at(centre + CAMERA_DISTANCE * unit(rng.normal(size=3)), centre), *SCANNER_PIXELS)]

    def capture() -> tuple[np.ndarray, np.ndarray]:
        return partial_view(plate.mesh, camera[0], rng), unit(camera[0].pose.translation - centre)

    def decide(completed, found, observed, directions) -> None:
        camera[0] = _next_camera(method, completed, found, observed, camera[0], directions, rng)

    run = ScanRun(method, rule, target=target)
    return _scan(run, plate, model, rng, max_views, capture, decide, registration_error, stop)


def _scan(
    run: ScanRun,
    plate: Plate,
    model: PCN | None,
    rng: np.random.Generator,
    max_views: int,
    capture,
    decide,
    registration_error: tuple[float, float],
    stop: str,
) -> ScanRun:
    """The loop both set-ups share: ``capture()`` gives a view (plate frame) and the direction it
    was seen from; the view is registered (off by ``registration_error`` after the first), the
    coverage and the stop rule's measure noted, and, until ``stop``, ``decide(completed, found,
    observed, directions)`` moves the camera or the arm."""
    views, directions = [], []
    while True:
        view, direction = capture()
        before = np.vstack(views) if views else np.zeros((0, 3))
        views.append(merge_views([view], rng, *registration_error) if views else view)
        directions.append(direction)
        observed = np.vstack(views)
        run.coverage.append(plate.coverage(observed))
        run.new.append(new_share(views[-1], before))
        began = time.perf_counter()
        completed, found = _confidence(run.method, model, observed)
        if run.stopped(stop) or len(views) == max_views:
            return _finished(run, observed)
        decide(completed, found, observed, directions)
        run.decision_s.append(time.perf_counter() - began)


class HeldScan:
    """The NBC cell: an xArm7 holding a plate by one end under a fixed camera."""

    def __init__(self, plate: Plate, robot: Robot | None = None):
        self.plate = plate
        self.robot = robot if robot is not None else Robot("xarm7")
        self.hand_T_plate = end_grasp(plate)
        camera = Camera.from_fov(look_at(NBC_CAMERA_EYE, NBC_PLATE_CENTRE, np.array([1.0, 0.0, 0.0])), *SCANNER_PIXELS)
        world = holding(self.world(), plate.mesh, self.hand_T_plate)  # the true plate: to hand it over
        self.held = HeldPlate(self.robot, camera, self.hand_T_plate, world)

    def world(self) -> CollisionWorld:
        """The cell's collision world: the arm and the table."""
        world = CollisionWorld(self.robot)
        world.add("table", shapes.box((2.0, 2.0, 0.02)), pin.SE3(np.eye(3), np.array([0.0, 0.0, -0.011])))
        return world

    def handed_over(self, rng: np.random.Generator) -> np.ndarray:
        """A configuration holding the plate at a random turn under the camera (a human hands it
        over), collision-free and with the plate in view."""
        return self.held.handed_over(self.plate.ground_truth.mean(axis=0), NBC_PLATE_CENTRE, rng, self.plate.mesh)


def scan_nbc(
    cell: HeldScan,
    method: str,
    model: PCN | None,
    rng: np.random.Generator,
    max_views: int = 10,
    target: float = TARGET,
    registration_error: tuple[float, float] = (0.0, 0.0),
    stop: str = "coverage",
    rule: StopRule = RULES["nbc"],
) -> ScanRun:
    """Scan a plate held by the arm, the arm moved by ``method``, until ``stop`` (STOPS); clouds in
    the plate's frame."""
    _check(method, model, stop)
    held, plate = cell.held, cell.plate
    q = [cell.handed_over(rng)]

    def capture() -> tuple[np.ndarray, np.ndarray]:
        pose = held.plate_pose(q[0])
        placed = o3d.geometry.TriangleMesh(plate.mesh).transform(pose.homogeneous)
        world_view = partial_view(placed, held.camera, rng, occluders=held.occluders(q[0]))
        inverse = pose.inverse()
        direction = unit(inverse.act(held.camera.pose.translation) - plate.ground_truth.mean(axis=0))
        return transformed(world_view, inverse), direction

    def decide(completed, found, observed, directions) -> None:
        q[0] = _next_configuration(method, completed, found, observed, cell, q[0], directions, rng)

    run = ScanRun(method, rule, target=target)
    return _scan(run, plate, model, rng, max_views, capture, decide, registration_error, stop)


def _confidence(method: str, model: PCN | None, observed: np.ndarray):
    """:func:`confidence` for the methods that use the network (None, None for the others, or
    when nothing was seen), every region counted (the thesis's protocol: the scan tree leaves
    out those in the fingers)."""
    if method not in NEEDS_PCN or len(observed) == 0:
        return None, None
    return confidence(model, observed)


def confidence(
    model: PCN,
    observed: np.ndarray,
    hand: np.ndarray | None = None,
    in_hand: float = IN_HAND,
    seen_from: np.ndarray | None = None,
) -> tuple[np.ndarray, Regions]:
    """S*, the network's completion of ``observed`` aligned to it, and its key regions'
    confidence; with ``hand`` (the tcp, in the cloud's frame), the regions within ``in_hand`` of
    it left out: the fingers hide them from every view, so they would never be confident and
    would draw every decision to the hand. ``seen_from``: a solid part's regions, a face each
    (:func:`~shokunin.skills.scan.nbv.regions`)."""
    completed = align(complete(model, observed), observed)
    found = regions(observed, completed, seen_from=seen_from)
    if hand is not None:
        found = found[np.linalg.norm(found.centres - hand, axis=1) > in_hand]
    return completed, found


def holding(world: CollisionWorld, plate_mesh: o3d.geometry.TriangleMesh, hand_T_plate: pin.SE3) -> CollisionWorld:
    """``world`` with the plate (its mesh in the plate's frame) in the hand."""
    vertices, triangles = np.asarray(plate_mesh.vertices), np.asarray(plate_mesh.triangles)
    world.attach("plate", shapes.mesh(vertices, triangles), hand_T_plate)
    return world


def _finished(run: ScanRun, observed: np.ndarray) -> ScanRun:
    """The run with the final cloud's mesh (thinned to ``FINAL_VOXEL``)."""
    if len(observed) >= 4:
        run.mesh = reconstruct(thinned(observed, FINAL_VOXEL))
    return run


def _next_camera(method, completed, found, observed, camera, directions, rng) -> Camera:
    return next_views(method, completed, found, observed, camera, directions, rng)[0][0]


def next_views(
    method: str,
    completed: np.ndarray | None,
    found: Regions | None,
    observed: np.ndarray,
    camera: Camera,
    directions: list[np.ndarray],
    rng: np.random.Generator,
    count: int = 1,
    omega: o3d.geometry.TriangleMesh | None = None,
    cancelled: Callable[[], bool] | None = None,
) -> list[tuple[Camera, float | None]]:
    """Up to ``count`` cameras to capture from next (NBV), best first, each with its predicted
    gain (None for a baseline): the proposed method's ranked views
    (:func:`~shokunin.skills.scan.nbv.ranked_views`, none once ``cancelled()``), or a
    baseline's direction looked along at the cloud's centre from CAMERA_DISTANCE (the second
    and later: random directions)."""
    if method == "proposed":
        omega = omega if omega is not None else reconstruct(completed)
        ranked = ranked_views(found, omega, camera, cancelled=cancelled)
        return [(decision.camera, decision.gain) for decision in ranked[:count]]
    centre = observed.mean(axis=0)
    chosen: list[tuple[Camera, float | None]] = []
    for _ in range(count):
        direction = _baseline_direction(method, found, observed, directions, rng)
        chosen.append((camera.at(look_at(centre + CAMERA_DISTANCE * direction, centre)), None))
        method = "random"
    return chosen


def reachable_views(
    robot: Robot,
    views: list[tuple[Camera, float | None]],
    q: np.ndarray,
    world: CollisionWorld,
    camera_T_tcp: pin.SE3,
    rng: np.random.Generator,
    count: int,
    cancelled: Callable[[], bool] = lambda: False,
) -> tuple[list[tuple[np.ndarray, float | None]], int]:
    """The configurations that put a camera on the hand (``camera_T_tcp``) at the first ``count``
    of ``views`` (with their gains) it can reach: IK from ``q``, collision-free in ``world``, the
    image turned by a quarter turn at a time about the optical axis (ROLLS) until one is found
    (the view sees the same); and how many views it could not reach at all (left out). None
    once ``cancelled()`` (asked before each IK)."""
    reached, unreachable = [], 0
    for camera, gain in views:
        for roll in ROLLS:
            if cancelled():
                return [], unreachable
            tcp = camera.pose * pin.SE3(pin.utils.rotate("z", roll), np.zeros(3)) * camera_T_tcp
            ik = solve_ik(robot, tcp, q, world=world, options=IKOptions(restarts=2), rng=rng)
            if ik.success:
                reached.append((ik.q, gain))
                break
        else:
            unreachable += 1
        if len(reached) == count:
            break
    return reached, unreachable


def _next_configuration(method, completed, found, observed, cell: HeldScan, q, directions, rng) -> np.ndarray:
    world = cell.world()
    chosen = decide_configurations(method, completed, found, observed, cell.held, world, q, directions, rng, cell.plate)
    return chosen[0][0] if chosen else q


def decide_configurations(
    method: str,
    completed: np.ndarray | None,
    found: Regions | None,
    observed: np.ndarray,
    held: HeldPlate,
    world: CollisionWorld,
    q: np.ndarray,
    directions: list[np.ndarray],
    rng: np.random.Generator,
    plate: Plate | None = None,
    count: int = 1,
    omega: o3d.geometry.TriangleMesh | None = None,
    cancelled: Callable[[], bool] | None = None,
) -> list[tuple[np.ndarray, float | None]]:
    """An NBC decision (the loop's and the tree's) with what the cell knows of the plate: the
    cloud's centre, and Ω (the mesh over S*, built here unless given) in the hand as its
    collision model in ``world`` (the cell's fixed objects); a baseline that completes nothing
    has no Ω and takes ``plate``'s own mesh (the simulation's: an allowance in its favour).
    :func:`next_configurations`."""
    if omega is None and completed is not None:
        omega = reconstruct(completed)
    if omega is None and plate is None:
        raise ValueError(f"the {method} decision needs the completion or the plate's mesh for its collision model")
    held.world = holding(world, omega if omega is not None else plate.mesh, held.hand_T_plate)
    centre = observed.mean(axis=0) if len(observed) else np.zeros(3)
    return next_configurations(
        method, completed, found, observed, held, centre, q, directions, rng, count, omega, cancelled
    )


def next_configurations(
    method: str,
    completed: np.ndarray | None,
    found: Regions | None,
    observed: np.ndarray,
    held: HeldPlate,
    centre: np.ndarray,
    q: np.ndarray,
    directions: list[np.ndarray],
    rng: np.random.Generator,
    count: int = 1,
    omega: o3d.geometry.TriangleMesh | None = None,
    cancelled: Callable[[], bool] | None = None,
) -> list[tuple[np.ndarray, float | None]]:
    """Up to ``count`` configurations to capture from next, best first, each with its predicted
    gain (the proposed method's; None for a baseline): the proposed method's ranked candidates
    (:func:`~shokunin.skills.scan.nbv.ranked_configurations`), or a baseline's direction turned
    to face the camera about the plate's point ``centre`` (IK; where it finds none, or for the
    second and later candidates, a random direction is drawn, at most 10 in all). ``observed``
    and the completion are in the plate's frame (``held.hand_T_plate``); with nothing observed
    the choice is random. ``omega``: Ω, the mesh over the completion, if it is built already.
    None once ``cancelled()`` (a halt), which is asked before each IK and each evaluation of the
    gain."""
    if len(observed) == 0:
        method = "random"  # nothing seen (the arm hid the plate): no cloud to reason on
    if method == "proposed":
        omega = omega if omega is not None else reconstruct(completed)
        ranked = ranked_configurations(found, omega, held, q, cancelled)
        return [(decision.q, decision.gain) for decision in ranked[:count]]
    chosen: list[tuple[np.ndarray, float | None]] = []
    for _ in range(10):
        if len(chosen) == count:
            break
        if cancelled is not None and cancelled():
            return []
        direction = _baseline_direction(method, found, observed, directions, rng)
        turned = held.turned(q, direction, centre)
        if turned is not None:
            chosen.append((turned, None))
        method = "random"  # the arm cannot turn that way, or another candidate: draw another
    return chosen


def _baseline_direction(method, found, observed, directions, rng) -> np.ndarray:
    """A baseline's viewing direction (unit, from the plate towards the camera)."""
    if method == "random":
        sphere = np.asarray(o3d.geometry.TriangleMesh.create_icosahedron().subdivide_loop(1).vertices)
        return unit(sphere[rng.integers(len(sphere))])
    if method == "dimensional":
        normal = _least_dimensional(observed)
    else:
        normal = found.normals[int(np.argmin(found.confidence))]
    normal = unit(normal)
    # Either side of a thin plate shows its mid-surface: take the one farther from the views so far.
    return max((normal, -normal), key=lambda d: min(np.arccos(np.clip(d @ v, -1, 1)) for v in directions))


def _least_dimensional(observed: np.ndarray, radius: float = RADIUS) -> np.ndarray:
    """Baseline 2: local PCA of the cloud; a point whose neighbours lie to one side (its
    neighbourhood's centroid far from it: the edge of what was seen) is least confident; its
    normal, the neighbourhood's least principal axis."""
    tree = cKDTree(observed)
    sample = observed[:: max(1, len(observed) // 500)]
    worst, normal = -1.0, np.array([0.0, 0.0, 1.0])
    for point, neighbours in zip(sample, tree.query_ball_point(sample, radius)):
        if len(neighbours) < 5:
            continue
        local = observed[neighbours]
        one_sided = np.linalg.norm(local.mean(axis=0) - point) / radius
        if one_sided > worst:
            _, vectors = np.linalg.eigh(np.cov((local - local.mean(axis=0)).T))
            worst, normal = one_sided, vectors[:, 0]
    return normal


def _check(method: str, model: PCN | None, stop: str) -> None:
    if stop not in STOPS:
        raise ValueError(f"unknown stop {stop!r} (known: {', '.join(STOPS)})")
    if method not in METHODS:
        raise ValueError(f"unknown scanning method {method!r} (known: {', '.join(METHODS)})")
    if method in NEEDS_PCN and model is None:
        raise ValueError(f"the {method} method needs the completion network (model)")
