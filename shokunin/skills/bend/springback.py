"""Online springback compensation for wire bending (thesis §5.4.3, Fig. 5.13).

An elastoplastic wire springs back when the bending roller lets go: bent to θ, it ends at θ − δθ.
For a fixed bend radius the springback grows with the bend angle (the thesis cites [176]), so it
is modelled as a line, δθ = f(θ) = a·θ + b (eq. 5.6). The wire's material is taken as unknown:
a and b are fitted online by ridge regression (eq. 5.7) to every (θ, δθ) pair measured so far,
and each bend is commanded at the angle θ_cmd whose springback leaves the wire at the goal,
θ_cmd − f(θ_cmd) = θ_goal. A line needs few data and extrapolates tamely; the thesis found it
good enough from the first few bends on.

The springback is measured by vision (``measure_springback``): the wire primitive is fitted to a
cloud captured while the roller presses and to one captured after release; the springback is the
angle between the two fitted rotations. A wire hidden by the machine or the robot cannot be
fitted: the measurement then says "not measurable" and why, the model is not updated, and the
next bend is compensated with the latest model.

Two guards:

* Outliers. A misfit (the primitive snapped onto the wrong part of the wire) gives a springback
  that is far off, and one such point tilts a line fitted to a dozen. A measurement more than
  ``OUTLIER`` (10°) from the current prediction is rejected and leaves the model unchanged.
* The first bend. Before any measurement there is no model to compensate with, so the first bend
  is done twice (``SpringbackModel.first_bend``): bend to θ_goal, measure δθ₀, update, then bend
  again by the additional angle the updated model predicts. Later bends are done once.

Angles are radians, lengths metres, clouds n × 3 arrays in the machine frame.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from shokunin.skills.geometry.registration import icp, point_cloud
from shokunin.skills.geometry.transforms import rotation_between

OUTLIER = np.radians(10.0)  # rad: a measurement this far from the prediction is rejected
MEASUREMENT_NOISE = np.radians(0.5)  # rad, 1σ: a measured springback's scatter about the wire's line
SLOPE_SPREAD = 0.05  # 1σ of the slope a wire may have: steel's is about 0.034 (docs/reference.md)
RIDGE = (MEASUREMENT_NOISE / SLOPE_SPREAD) ** 2  # rad²: the slope's penalty, the noise's over its spread
MIN_POINTS = 30  # cloud points within reach of the primitive needed to fit it
MIN_FITNESS = 0.5  # share of the primitive's points that must find the cloud after the fit
REACH = 0.015  # m: how far a cloud point may lie from the primitive's nominal pose and still count
TOLERANCE = 0.003  # m: a fitted primitive point matches the cloud within this (about a sleeved wire's diameter)
MAX_TURN = np.radians(20.0)  # rad: a turn about the bend's axis is sought within this either way
TURN_GRID = np.radians(0.5)  # rad: ... first on a grid this fine


class SpringbackError(ValueError):
    """A springback model asked for what it cannot give: a prediction before any measurement, or a
    correction when the fitted slope makes the wire spring back by more than it is bent."""


class SpringbackModel:
    """δθ = a·θ + b, ridge-fitted (eq. 5.7) to every accepted (θ, δθ) pair, refitted on each update.

    The fit minimises Σ (δθᵢ − a·θᵢ − b)² + ``ridge``·a²; the penalty is on the slope only, so b
    is always the mean springback less a·mean(θ). With one pair the fit is a = 0, b = δθ₀: a
    constant springback (``ridge`` must be positive for this). θ is the angle the roller was
    commanded to, δθ the springback measured after that bend. The default ridge is the
    measurements' variance over the slope's prior one (``RIDGE``): a few bends a few degrees
    apart, whose measured springbacks differ by their noise, leave the slope near zero rather
    than fit the noise and extrapolate it to the longer bends after them.
    """

    def __init__(self, ridge: float = RIDGE):
        if not ridge > 0:
            raise ValueError(f"ridge must be positive (it fixes the slope while one bend is known), got {ridge}")
        self.ridge = float(ridge)
        self.a = 0.0
        self.b = 0.0
        self._angles: list[float] = []
        self._springbacks: list[float] = []

    @property
    def ready(self) -> bool:
        """Whether a springback has been measured, so that the model can predict."""
        return bool(self._angles)

    @property
    def measurements(self) -> int:
        """How many (θ, δθ) pairs the fit uses."""
        return len(self._angles)

    def predict(self, theta: float) -> float:
        """The springback of a bend to ``theta``: a·θ + b."""
        if not self.ready:
            raise SpringbackError("no springback measured yet: start with the two-time first bend (first_bend)")
        return self.a * theta + self.b

    def update(self, theta: float, springback: float) -> bool:
        """Add the measured ``springback`` of a bend to ``theta`` and refit; False, with the model
        unchanged, when it is an outlier (more than ``OUTLIER`` from the current prediction). A
        bend whose springback was not measurable is simply not passed here."""
        if not (np.isfinite(theta) and np.isfinite(springback)):
            raise ValueError(f"bend angle and springback must be finite, got {theta}, {springback}")
        if self.ready and abs(springback - self.predict(theta)) > OUTLIER:
            return False
        self._angles.append(float(theta))
        self._springbacks.append(float(springback))
        angles, springbacks = np.array(self._angles), np.array(self._springbacks)
        spread = angles - angles.mean()
        self.a = float(spread @ (springbacks - springbacks.mean()) / (spread @ spread + self.ridge))
        self.b = float(springbacks.mean() - self.a * angles.mean())
        return True

    def corrected_angle(self, theta_goal: float) -> float:
        """The angle to command so that the wire ends at ``theta_goal`` after springing back: the
        solution of θ − (a·θ + b) = θ_goal, θ = (θ_goal + b) / (1 − a)."""
        if not self.ready:
            raise SpringbackError("no springback measured yet: start with the two-time first bend (first_bend)")
        if self.a >= 1.0:
            raise SpringbackError(
                f"fitted slope a = {self.a:.3f} ≥ 1: the wire would spring back by more than "
                "any extra bend adds, so no commanded angle reaches the goal"
            )
        return (theta_goal + self.b) / (1.0 - self.a)

    def first_bend(self, theta_goal: float, measure: Callable[[float], float | None]) -> list[float]:
        """The two-time first bend (§5.4.3, experiment steps 1–5); returns the roller angles to command, in order.

        ``measure(theta)`` bends the roller to ``theta``, releases it and returns the measured
        springback (rad), or None when it is not measurable; it is called once, for the first bend.

        1. bend to θ_goal and measure δθ₀;
        2. update the model with (θ_goal, δθ₀): with one pair it is the constant a = 0, b = δθ₀;
        3. bend again to θ_goal + δθ₀, the additional angle the updated model predicts (for this
           model the same as ``corrected_angle(θ_goal)``). Its springback is not fed back.

        When δθ₀ is not measurable the model stays not ready and only [θ_goal] is returned.
        """
        springback = measure(theta_goal)
        if springback is None:
            return [theta_goal]
        self.update(theta_goal, springback)
        return [theta_goal, self.corrected_angle(theta_goal)]


@dataclass(frozen=True)
class SpringbackMeasurement:
    """The springback seen between a pressed and a released cloud, or why it could not be seen."""

    angle: float | None  # rad, ≥ 0; None when not measurable
    reason: str  # why it is not measurable; "" when measured

    @property
    def measurable(self) -> bool:
        return self.angle is not None


def measure_springback(
    primitive_points: np.ndarray,
    pressed_cloud: np.ndarray,
    released_cloud: np.ndarray,
    min_points: int = MIN_POINTS,
    min_fitness: float = MIN_FITNESS,
    reach: float = REACH,
    tolerance: float = TOLERANCE,
    pivot: tuple[np.ndarray, np.ndarray] | None = None,
) -> SpringbackMeasurement:
    """The springback between two captures of the bent wire (Fig. 5.13(c)).

    ``primitive_points`` sample the wire segment beyond the bend as it should lie while the roller
    presses; the clouds are the wire's points (segmented) while pressed and after release. The
    primitive is fitted to each cloud by point-to-point ICP from the identity, first with
    correspondences up to ``reach``, then ``tolerance``, giving R_p and R_r; translations are
    ignored and δθ = arccos((tr(R_pᵀ R_r) − 1) / 2).

    A straight primitive (all its points within ``tolerance`` of one line) looks the same rolled
    about its own axis, so the roll ICP returns for it is arbitrary and would add to δθ: each
    fitted rotation is then reduced to its swing, the least rotation that turns the axis the way
    the fit turned it, before δθ is taken.

    With the bend's ``pivot`` (a point on the centre roller's axis and its direction: the wire
    past the bend turns about it as it springs back), each fit is that one turn instead
    (:func:`fit_turn`), and δθ the difference of the two turns. A free rigid fit of a thin
    wire's sparse points slides along the wire and rolls about it; one turn about a known axis
    is pinned down by a straight stretch a few centimetres long.

    Not measurable (``angle`` None, ``reason`` says which cloud and why) when a cloud has fewer
    than ``min_points`` points within ``reach`` of the primitive, or when after the fit fewer than
    ``min_fitness`` of the primitive's points lie within ``tolerance`` of the cloud (the wire is
    occluded).
    """
    primitive = point_cloud(primitive_points)
    if not primitive.has_points():
        raise ValueError("the wire primitive has no points")
    axis = _straight_axis(np.asarray(primitive.points), tolerance)
    turns, rotations = [], []
    for name, points in (("pressed", pressed_cloud), ("released", released_cloud)):
        cloud = point_cloud(points)
        near = int(np.count_nonzero(np.asarray(cloud.compute_point_cloud_distance(primitive)) <= reach))
        if near < min_points:
            return SpringbackMeasurement(
                None,
                f"{name} cloud: {near} points within {reach * 1e3:g} mm of the "
                f"primitive, fewer than {min_points} (occluded)",
            )
        if pivot is not None:
            turn, fitness = fit_turn(np.asarray(primitive.points), np.asarray(cloud.points), pivot, reach, tolerance)
            turns.append(turn)
        else:
            fit = icp(primitive, cloud, (reach, tolerance))
            rotation, fitness = np.asarray(fit.transformation)[:3, :3].copy(), float(fit.fitness)
            rotations.append(rotation if axis is None else rotation_between(axis, rotation @ axis))  # its swing
        if fitness < min_fitness:
            return SpringbackMeasurement(
                None,
                f"{name} cloud: the fitted primitive finds the cloud at {fitness:.0%} "
                f"of its points, under {min_fitness:.0%} (occluded)",
            )
    if pivot is not None:
        return SpringbackMeasurement(abs(turns[0] - turns[1]), "")
    pressed, released = rotations
    cosine = (np.trace(pressed.T @ released) - 1.0) / 2.0
    return SpringbackMeasurement(float(np.arccos(np.clip(cosine, -1.0, 1.0))), "")


def fit_turn(
    primitive: np.ndarray,
    cloud: np.ndarray,
    pivot: tuple[np.ndarray, np.ndarray],
    reach: float = REACH,
    tolerance: float = TOLERANCE,
    span: float = MAX_TURN,
) -> tuple[float, float]:
    """The turn (rad, within ±``span``) of the primitive about the ``pivot`` axis that best lays it
    on the cloud's points within ``reach`` of it: least mean squared distance from those points
    to the turned primitive, each counted up to ``tolerance`` (an outlier weighs no more than a
    miss), on a TURN_GRID grid and then refined. Returns the turn and the share of the
    primitive's points then within ``tolerance`` of the cloud."""
    from scipy.optimize import minimize_scalar
    from scipy.spatial import cKDTree

    point, direction = np.asarray(pivot[0], dtype=float), np.asarray(pivot[1], dtype=float)
    direction = direction / np.linalg.norm(direction)
    steps = np.linspace(0.0, 1.0, 5)[:-1]
    dense = np.vstack([a + steps[:, None] * (b - a) for a, b in zip(primitive[:-1], primitive[1:])] + [primitive[-1:]])
    seen = cloud[cKDTree(primitive).query(cloud)[0] <= reach]

    def turned(angle: float) -> np.ndarray:
        return (dense - point) @ _about(direction, angle).T + point

    def cost(angle: float) -> float:
        return float(np.mean(np.minimum(cKDTree(turned(angle)).query(seen)[0], tolerance) ** 2))

    grid = np.arange(-span, span + TURN_GRID / 2, TURN_GRID)
    best = grid[int(np.argmin([cost(angle) for angle in grid]))]
    angle = float(
        minimize_scalar(cost, bounds=(best - TURN_GRID, best + TURN_GRID), method="bounded", options={"xatol": 1e-5}).x
    )
    fitness = float(np.mean(cKDTree(seen).query(turned(angle)[::4])[0] <= tolerance)) if len(seen) else 0.0
    return angle, fitness


def _about(axis: np.ndarray, angle: float) -> np.ndarray:
    """The rotation by ``angle`` about the unit ``axis``."""
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return np.eye(3) + np.sin(angle) * k + (1.0 - np.cos(angle)) * k @ k


def _straight_axis(points: np.ndarray, tolerance: float) -> np.ndarray | None:
    """The direction of the line the points lie within ``tolerance`` of, or None when they do not."""
    centred = points - points.mean(axis=0)
    direction = np.linalg.svd(centred, full_matrices=False)[2][0]
    off_line = centred - np.outer(centred @ direction, direction)
    return direction if np.linalg.norm(off_line, axis=1).max() <= tolerance else None
