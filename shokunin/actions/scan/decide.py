"""Deciding where to look next (thesis §4.5): the completion and its confidence, the next best
configuration of the arm holding the plate (or a baseline's), and moving there; a candidate the
arm cannot reach is dropped for the next one."""

from __future__ import annotations

import functools
import importlib.util
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from py_trees.common import Status

from shokunin import lazy
from shokunin.actions.cell_action import CellAction
from shokunin.actions.figures import FIGURES, recovery
from shokunin.runtime.clock import Event
from shokunin.runtime.node import Action
from shokunin.runtime.ports import In, InOut, Out
from shokunin.runtime.registry import register
from shokunin.scene import collision_world

pin = lazy.load("pinocchio")

METHODS = ("proposed", "random", "dimensional", "least_confident")  # shokunin.skills.scan.scanning.METHODS
SAME_Q = 0.05  # rad: a candidate this close (every joint) to one that failed is that one again
VIEWS_PER_CANDIDATE = 4  # NBV: ranked views tried (by IK) for each candidate kept
IN_HAND = 0.03  # m: shokunin.skills.scan.scanning.IN_HAND
NO_TORCH = "the scan workflow's network needs PyTorch: pip install -e '.[scan]'"


@dataclass(frozen=True)
class Candidate:
    """A configuration to capture from next, and why."""

    q: np.ndarray  # rad
    method: str
    gain: float | None  # Algorithm 3's predicted gain (the proposed method's), None for a baseline


def torch_missing() -> list[str]:
    """For a node's check_ports: PyTorch, an optional dependency, named at load with the command
    that installs it (else the run fails at the first completion, each view). Looked up, not
    imported: loading a tree stays quick."""
    return [] if importlib.util.find_spec("torch") is not None else [NO_TORCH]


@functools.cache
def completion_network():
    """The shipped point completion network, loaded once a process."""
    try:
        import torch
    except ModuleNotFoundError:
        raise RuntimeError(NO_TORCH) from None

    from shokunin.skills.scan import pcn

    torch.set_num_threads(1)  # the drivers and the runner share the cores
    return pcn.load()


@register
class CompleteShape(CellAction):
    """Complete the merged cloud with the point completion network (S*, aligned to the cloud by
    ICP) and rate its key regions' confidence by how densely the views cover them (eq. 4.2). The
    regions within ``in_hand`` of the hand are left out: the fingers hide them from every view,
    so they would never be confident and would draw every decision to the hand. A part from a
    mesh file is a solid: each region is two, one a face, counting the points seen from its side
    (a test plate is its mid-surface: one face seen is the region seen)."""

    PORTS = (
        In("cloud", np.ndarray, doc="the merged views, plate frame"),
        In("hand_T_plate", "pinocchio.SE3", doc="the plate in the hand"),
        In("in_hand", float, IN_HAND, "m: the regions this close to the hand (the tcp) are hidden in the fingers"),
        In("seen_from", np.ndarray, "{=}", "each merged point's direction to its camera (a solid part's faces)"),
        Out("completed", np.ndarray, "S*, 2048 points, plate frame"),
        Out(
            "regions",
            "shokunin.skills.scan.nbv.Regions",
            "S*'s key regions and their confidence (shokunin.skills.scan.nbv)",
        ),
        FIGURES,
    )

    @classmethod
    def check_ports(cls, ports, n_children: int) -> list[str]:
        return cls.check_range(ports, "in_hand", 0.0, 0.2) + torch_missing()

    def setup(self, **kwargs) -> None:
        """Loads the network before the first tick, on the main thread: importing PyTorch and
        reading the weights (1.5 s, 3 s on a loaded machine) in the first completion's work
        was time no halt could break off."""
        super().setup(**kwargs)
        completion_network()

    def work(self, inputs: dict[str, Any], cancel: Event) -> dict[str, Any]:
        from shokunin.skills.scan.scanning import confidence

        started = time.perf_counter()
        hand = inputs["hand_T_plate"].inverse().translation if self.scene.part.held else None  # the tcp, plate frame
        seen_from = inputs["seen_from"] if self.scene.part.solid else None
        completed, found = confidence(completion_network(), inputs["cloud"], hand, inputs["in_hand"], seen_from)
        self.measured.append("min_region_count", int(found.counts.min()))
        self.measured.append("completion_s", round(time.perf_counter() - started, 3))
        return {"completed": completed, "regions": found}


@register
class NextConfiguration(CellAction):
    """The next best configuration (``proposed``: COBYLA on Algorithm 3's gain over the arm's
    joints, the arm occluding the plate, eq. 4.4) or a baseline's (``random``, ``dimensional``,
    ``least_confident``; thesis §4.6.2), as up to ``count`` candidates best first, none near one
    that ``failed``; the plate's collision model is Ω, the mesh over S*. Writes a ``decision``
    journal event: the method, the chosen configuration, its predicted gain, the candidates
    excluded. FAILURE when there is none."""

    PORTS = (
        In("method", str, "proposed", "proposed, random, dimensional or least_confident"),
        In("cloud", np.ndarray, doc="the merged views, plate frame"),
        In("completed", np.ndarray, doc="S*, plate frame"),
        In("regions", "shokunin.skills.scan.nbv.Regions", doc="S*'s key regions"),
        In("directions", list, doc="the directions the views were seen from, plate frame"),
        In("hand_T_plate", "pinocchio.SE3", doc="the plate in the hand"),
        In("failed", list, [], "configurations that could not be reached (excluded)"),
        In("count", int, 3, "candidates kept"),
        Out("candidates", list, "Candidates, best first"),
        Out("omega", "open3d.geometry.TriangleMesh", "Ω, the mesh over S* (plate frame): the plate's collision model"),
        FIGURES,
    )

    @classmethod
    def check_ports(cls, ports, n_children: int) -> list[str]:
        return cls.check_choice(ports, "method", METHODS) + cls.check_range(ports, "count", 1, 50)

    def setup(self, **kwargs) -> None:
        super().setup(**kwargs)
        self.rng = np.random.default_rng((self.cell.seed, 22))  # the baselines' draws
        self.held = None

    def work(self, inputs: dict[str, Any], cancel: Event) -> dict[str, Any] | bool:
        from shokunin.skills.scan import scanning
        from shokunin.skills.scan.nbv import HeldPlate, reconstruct

        started = time.perf_counter()
        omega = reconstruct(inputs["completed"])
        q, cloud, failed = self.q(cancel), inputs["cloud"], [np.asarray(f) for f in inputs["failed"]]
        count, self.unreachable = inputs["count"] + len(failed), 0
        if self.scene.part.held:  # NBC: the arm turns the plate before the fixed camera
            if self.held is None:
                self.held = HeldPlate(self.robot, self.scene.camera, pin.SE3.Identity())
            self.held.hand_T_plate = inputs["hand_T_plate"]
            chosen = scanning.decide_configurations(
                inputs["method"],
                inputs["completed"],
                inputs["regions"],
                cloud,
                self.held,
                collision_world(self.scene, self.robot),
                q,
                inputs["directions"],
                self.rng,
                count=count,
                omega=omega,
                cancelled=cancel.is_set,
            )
        else:  # NBV: the arm carries the camera to the next view
            camera = self.scene.camera_at(self.robot.fk(q))
            views = scanning.next_views(
                inputs["method"],
                inputs["completed"],
                inputs["regions"],
                cloud,
                camera,
                inputs["directions"],
                self.rng,
                count=VIEWS_PER_CANDIDATE * count,
                omega=omega,
                cancelled=cancel.is_set,
            )
            world = plate_world(self.scene, self.robot, omega, inputs["hand_T_plate"])
            camera_T_tcp = self.scene.camera.pose.inverse()
            chosen, self.unreachable = scanning.reachable_views(
                self.robot, views, q, world, camera_T_tcp, self.rng, count, cancel.is_set
            )
        fresh = [(x, gain) for x, gain in chosen if not any(np.max(np.abs(x - f)) < SAME_Q for f in failed)]
        candidates = [Candidate(np.asarray(x), inputs["method"], gain) for x, gain in fresh[: inputs["count"]]]
        seconds = time.perf_counter() - started
        self.measured.append("decision_s", round(seconds, 3))
        self.decision = {
            "method": inputs["method"],
            "q": [round(float(v), 4) for v in candidates[0].q] if candidates else None,
            "gain": None if not candidates or candidates[0].gain is None else round(candidates[0].gain, 2),
            "candidates": len(candidates),
            "excluded": len(chosen) - len(fresh),
            "unreachable": self.unreachable,
            "seconds": round(seconds, 3),
        }
        if not candidates:
            self.feedback_message = f"no configuration to capture from next ({len(failed)} failed)"
            return False
        return {"candidates": candidates, "omega": omega}

    def finish(self, result: Any) -> Status:
        self.context.emit("decision", node=self.path, **self.decision)
        return super().finish(result)


def plate_world(scene, robot, omega, hand_T_plate):
    """The scene's collision world with the plate, as Ω (the mesh over S*) shows it: in the hand,
    or standing in the world (a placed plate: the plate's frame is the world's)."""
    from shokunin.skills.motion.collision import mesh
    from shokunin.skills.scan.scanning import holding

    world = collision_world(scene, robot)
    if scene.part.held:
        return holding(world, omega, hand_T_plate)
    world.add("plate", mesh(np.asarray(omega.vertices), np.asarray(omega.triangles)), hand_T_plate)
    return world


@register
class MoveToCandidate(CellAction):
    """Move the arm to the first of ``candidates``: RRT-Connect (the plate in the hand as Ω, the
    mesh over S*) and the arm's trajectory. FAILURE, naming why, when no collision-free motion is
    found, the arm refuses or stalls."""

    PORTS = (
        In("candidates", list, doc="Candidates, the one to move to first"),
        In(
            "omega",
            "open3d.geometry.TriangleMesh",
            doc="Ω, the mesh over S* (plate frame), as NextConfiguration built it",
        ),
        In("hand_T_plate", "pinocchio.SE3", doc="the plate in the hand"),
    )

    def work(self, inputs: dict[str, Any], cancel: Event) -> bool:
        from shokunin.skills.motion.planning import plan_motion

        goal = inputs["candidates"][0].q
        world = plate_world(self.scene, self.robot, inputs["omega"], inputs["hand_T_plate"])
        motion = plan_motion(world, self.q(cancel), goal, cancelled=cancel.is_set)
        if not motion.success:
            raise RuntimeError(f"no collision-free motion to the next configuration: {motion.reason}")
        return self.move(motion.path, cancel)


@register
class DropCandidate(Action):
    """Drop the candidate that could not be reached (the draw tree's InvalidateGrasp pattern): it
    joins ``failed``, and a ``next_candidate`` recovery event is written. FAILURE when none is
    left (the tree decides again, without the failed ones)."""

    PORTS = (
        InOut("candidates", list, doc="Candidates, the failed one first"),
        InOut("failed", list, [], "configurations that could not be reached"),
        FIGURES,
    )

    def update(self) -> Status:
        candidates = list(self.get("candidates"))
        dropped = candidates.pop(0) if candidates else None
        self.set("candidates", candidates)
        if dropped is not None:
            self.set("failed", [*self.get("failed"), dropped.q.tolist()])
        recovery(self, "next_candidate", left=len(candidates))
        return Status.SUCCESS if candidates else Status.FAILURE
