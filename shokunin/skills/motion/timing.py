"""Time-optimal trajectories through joint waypoints with Ruckig, within velocity, acceleration
and jerk limits per joint.

Ruckig's community build plans through intermediate waypoints only by sending the problem to a
cloud service, which shokunin never does. Instead the path is chained segment by segment: the arm
stops at each waypoint and every segment is phase-synchronised, so all joints move in proportion
and the motion stays on the straight joint-space segments (to Ruckig's precision, ~1e-6 rad) the planner checked for
collisions. Dense paths (IK sequences, tool paths) are first thinned with Douglas–Peucker within
``tolerance`` (rad), so the arm stops only where the path turns; the motion then stays within
``tolerance`` of the dense path.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from ruckig import InputParameter, Result, Ruckig
from ruckig import Trajectory as RuckigTrajectory


@dataclass(frozen=True)
class Limits:
    velocity: np.ndarray  # rad/s per joint
    acceleration: np.ndarray  # rad/s²
    jerk: np.ndarray  # rad/s³


@dataclass(frozen=True)
class Trajectory:
    times: np.ndarray  # s, from 0, every dt and the end
    positions: np.ndarray  # k × n
    velocities: np.ndarray
    accelerations: np.ndarray
    waypoints: np.ndarray  # the waypoints it stops at (the path after thinning)

    @property
    def duration(self) -> float:
        return float(self.times[-1])


def thin(path: np.ndarray, tolerance: float) -> np.ndarray:
    """Douglas–Peucker in joint space: the fewest waypoints whose segments stay within
    ``tolerance`` (Euclidean, rad) of every dropped waypoint."""
    keep = np.zeros(len(path), dtype=bool)
    keep[[0, -1]] = True
    stack = [(0, len(path) - 1)]
    while stack:
        first, last = stack.pop()
        if last - first < 2:
            continue
        chord = path[last] - path[first]
        length2 = chord @ chord
        inner = path[first + 1 : last] - path[first]
        along = np.clip(inner @ chord / length2, 0.0, 1.0) if length2 > 0 else np.zeros(len(inner))
        distances = np.linalg.norm(inner - np.outer(along, chord), axis=1)
        worst = int(np.argmax(distances))
        if distances[worst] > tolerance:
            keep[first + 1 + worst] = True
            stack += [(first, first + 1 + worst), (first + 1 + worst, last)]
    return path[keep]


def time_parameterize(path: np.ndarray, limits: Limits, dt: float = 0.004, tolerance: float = 0.0) -> Trajectory:
    """Sample a time-optimal trajectory through ``path`` (k × n waypoints) every ``dt`` s."""
    path = np.asarray(path, dtype=float)
    if path.ndim != 2 or len(path) < 2:
        raise ValueError("a path needs at least two waypoints (k × n)")
    waypoints = thin(path, tolerance) if tolerance > 0 else path
    otg = Ruckig(1)
    segments: list[tuple[RuckigTrajectory, np.ndarray, np.ndarray]] = []
    for k in range(len(waypoints) - 1):
        start, change = waypoints[k], waypoints[k + 1] - waypoints[k]
        moving = np.abs(change) > 0
        if not moving.any():
            continue
        # The segment as one coordinate s from 0 to 1, q = start + s * change: the motion stays on
        # the straight segment, and each joint's limit bounds s by its share of the change.
        problem = InputParameter(1)
        problem.current_position, problem.target_position = [0.0], [1.0]
        problem.max_velocity = [float(np.min(limits.velocity[moving] / np.abs(change[moving])))]
        problem.max_acceleration = [float(np.min(limits.acceleration[moving] / np.abs(change[moving])))]
        problem.max_jerk = [float(np.min(limits.jerk[moving] / np.abs(change[moving])))]
        segment = RuckigTrajectory(1)
        result = otg.calculate(problem, segment)
        if result not in (Result.Working, Result.Finished):
            raise ValueError(f"Ruckig could not time segment {k} ({result})")
        segments.append((segment, start, change))
    if not segments:
        raise ValueError("the path does not move")
    ends = np.cumsum([segment.duration for segment, _, _ in segments])
    times = np.append(np.arange(0.0, ends[-1], dt), ends[-1])
    index = np.minimum(np.searchsorted(ends, times), len(segments) - 1)
    begins = np.concatenate([[0.0], ends[:-1]])
    positions, velocities, accelerations = (np.empty((len(times), path.shape[1])) for _ in range(3))
    for row, (t, i) in enumerate(zip(times, index)):
        segment, start, change = segments[i]
        (s,), (ds,), (dds,) = segment.at_time(t - begins[i])
        positions[row], velocities[row], accelerations[row] = start + s * change, ds * change, dds * change
    return Trajectory(times, positions, velocities, accelerations, waypoints)
