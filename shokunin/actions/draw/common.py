"""What the draw actions share: the jobs they pass along and the planner's collision world with a
held pen."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from shokunin import lazy
from shokunin.scene import collision_world
from shokunin.skills.motion.collision import cylinder

pin = lazy.load("pinocchio")


@dataclass
class StrokeJob:
    """One stroke to draw: its pen poses (world)."""

    index: int  # in the drawing
    pen: str
    poses: list[pin.SE3]  # the pen standing on each mapped point
    searched_from: tuple[int, ...] = ()  # the points Algorithm 2 resumed from after a slippage


@dataclass
class PenJob:
    """A pen and the strokes it draws, in order."""

    pen: str
    strokes: list[StrokeJob] = field(default_factory=list)


def planner_world(scene, robot, held: str | None = None, in_hand: pin.SE3 | None = None, touching: bool = False):
    """The scene's collision world; a held pen moves from the scene into the hand. The pen may
    touch the tray it lies on, and with ``touching`` the drawing surface (poses drawn on it);
    a free motion keeps it clear of the surface."""
    world = collision_world(scene, robot)
    if held is not None:
        pen = scene.pen(held)
        world.remove(held)
        world.attach(
            held, cylinder(pen.radius, pen.length), in_hand, pin.SE3(np.eye(3), np.array([0.0, 0.0, pen.length / 2]))
        )
        for obj in scene.objects:
            if touching or obj is not scene.surface:
                world.allow(held, obj.name)
    return world
