"""Deciding where to look next (thesis §4.5): the completion and its confidence, the next best
configuration of the arm holding the plate (or a baseline's), and moving there; a candidate the
arm cannot reach is dropped for the next one."""

from __future__ import annotations

import functools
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


@dataclass(frozen=True)
class Candidate:
    """A configuration to capture from next, and why."""

    q: np.ndarray  # rad
    method: str
    gain: float | None  # Algorithm 3's predicted gain (the proposed method's), None for a baseline


@functools.cache
def completion_network():
    """The shipped point completion network, loaded once a process."""
    try:
        import torch
    except ModuleNotFoundError:
        raise RuntimeError("the scan workflow's network needs PyTorch: pip install -e '.[scan]'") from None

    from shokunin.skills.scan import pcn

    torch.set_num_threads(1)  # the drivers and the runner share the cores
    return pcn.load()


@register
class CompleteShape(CellAction):
    """Complete the merged cloud with the point completion network (S*, aligned to the cloud by
    ICP) and rate its key regions' confidence by how densely the views cover them (eq. 4.2). The
    regions within ``in_hand`` of the hand are left out: the fingers hide them from every view,
    so they would never be confident and would draw every decision to the hand."""

    PORTS = (
        In("cloud", np.ndarray, doc="the merged views, plate frame"),
        In("hand_T_plate", "pinocchio.SE3", doc="the plate in the hand"),
        In("in_hand", float, 0.03, "m: the regions this close to the hand (the tcp) are hidden in the fingers"),
        Out("completed", np.ndarray, "S*, 2048 points, plate frame"),
        Out("regions", object, "S*'s key regions and their confidence (shokunin.skills.scan.nbv.Regions)"),
        FIGURES,
    )

    def work(self, inputs: dict[str, Any], cancel: Event) -> dict[str, Any]:
        from shokunin.skills.scan.nbv import Regions, align, regions
        from shokunin.skills.scan.pcn import complete

        started = time.perf_counter()
        cloud = inputs["cloud"]
        completed = align(complete(completion_network(), cloud), cloud)
        found = regions(cloud, completed)
        hand = inputs["hand_T_plate"].inverse().translation  # the tcp, plate frame
        seen = np.linalg.norm(found.centres - hand, axis=1) > inputs["in_hand"]
        found = Regions(found.centres[seen], found.normals[seen], found.counts[seen], found.confidence[seen])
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
        In("regions", object, doc="S*'s key regions"),
        In("directions", list, doc="the directions the views were seen from, plate frame"),
        In("hand_T_plate", "pinocchio.SE3", doc="the plate in the hand"),
        In("failed", list, [], "configurations that could not be reached (excluded)"),
        In("count", int, 3, "candidates kept"),
        Out("candidates", list, "Candidates, best first"),
        FIGURES,
    )

    @classmethod
    def check_ports(cls, ports, n_children: int) -> list[str]:
        return cls.check_choice(ports, "method", METHODS)

    def setup(self, **kwargs) -> None:
        super().setup(**kwargs)
        self.rng = np.random.default_rng((self.context.resources.seed, 22))  # the baselines' draws
        self.held = None

    def work(self, inputs: dict[str, Any], cancel: Event) -> dict[str, Any] | bool:
        from shokunin.skills.scan import scanning
        from shokunin.skills.scan.nbv import HeldPlate

        started = time.perf_counter()
        if self.held is None:
            self.held = HeldPlate(self.robot, self.scene.camera, pin.SE3.Identity())
        self.held.hand_T_plate = inputs["hand_T_plate"]
        self.held.world = plate_world(self.scene, self.robot, inputs["completed"], inputs["hand_T_plate"])
        q, cloud, failed = self.q(cancel), inputs["cloud"], [np.asarray(f) for f in inputs["failed"]]
        chosen = scanning.next_configurations(
            inputs["method"],
            inputs["completed"],
            inputs["regions"],
            cloud,
            self.held,
            cloud.mean(axis=0),
            q,
            inputs["directions"],
            self.rng,
            count=inputs["count"] + len(failed),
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
            "seconds": round(seconds, 3),
        }
        if not candidates:
            self.feedback_message = f"no configuration to capture from next ({len(failed)} failed)"
            return False
        return {"candidates": candidates}

    def finish(self, result: Any) -> Status:
        self.context.emit("decision", node=self.path, **self.decision)
        return super().finish(result)


def plate_world(scene, robot, completed: np.ndarray, hand_T_plate):
    """The scene's collision world with the plate in the hand, as Ω (the mesh over S*) shows it."""
    from shokunin.skills.motion.collision import mesh
    from shokunin.skills.scan.nbv import reconstruct

    omega = reconstruct(completed)
    world = collision_world(scene, robot)
    world.attach("plate", mesh(np.asarray(omega.vertices), np.asarray(omega.triangles)), hand_T_plate)
    return world


@register
class MoveToCandidate(CellAction):
    """Move the arm to the first of ``candidates``: RRT-Connect (the plate in the hand as Ω, the
    mesh over S*) and the arm's trajectory. FAILURE, naming why, when no collision-free motion is
    found, the arm refuses or stalls."""

    PORTS = (
        In("candidates", list, doc="Candidates, the one to move to first"),
        In("completed", np.ndarray, doc="S*, plate frame"),
        In("hand_T_plate", "pinocchio.SE3", doc="the plate in the hand"),
    )

    def work(self, inputs: dict[str, Any], cancel: Event) -> bool:
        from shokunin.skills.motion.planning import plan_motion

        goal = inputs["candidates"][0].q
        world = plate_world(self.scene, self.robot, inputs["completed"], inputs["hand_T_plate"])
        motion = plan_motion(world, self.q(cancel), goal)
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
