"""Time-optimal trajectories through joint waypoints with Ruckig, within velocity, acceleration
and jerk limits per joint.

Ruckig's community build plans through intermediate waypoints only by sending the problem to a
cloud service, which shokunin never does. Instead the path is chained segment by segment:

- ``blend=False``: the arm stops at every waypoint, and each segment is phase-synchronised, so
  all joints move in proportion and the motion stays on the straight joint-space segment that the
  planner checked for collisions. For sparse planner output (RRT waypoints).
- ``blend=True``: the arm passes through each inner waypoint with a velocity along the path
  (zero for a joint whose direction reverses there). Faster, but between two waypoints the motion
  may leave the straight segment slightly; use it on dense paths (IK sequences, tool paths).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from ruckig import InputParameter, Result, Ruckig, Synchronization
from ruckig import Trajectory as RuckigTrajectory

BLEND_SPEED = 0.5  # share of the velocity limit kept through an inner waypoint


@dataclass(frozen=True)
class Limits:
    velocity: np.ndarray  # rad/s per joint
    acceleration: np.ndarray  # rad/s²
    jerk: np.ndarray  # rad/s³


@dataclass(frozen=True)
class Trajectory:
    times: np.ndarray  # s, from 0
    positions: np.ndarray  # k × n
    velocities: np.ndarray
    accelerations: np.ndarray

    @property
    def duration(self) -> float:
        return float(self.times[-1])


def _waypoint_velocities(path: np.ndarray, limits: Limits, blend: bool) -> np.ndarray:
    velocities = np.zeros_like(path)
    if not blend or len(path) < 3:
        return velocities
    incoming, outgoing = path[1:-1] - path[:-2], path[2:] - path[1:-1]
    direction = (incoming + outgoing) / 2
    keep = np.sign(incoming) == np.sign(outgoing)  # a joint that turns back stops there
    scale = np.max(np.abs(direction) / limits.velocity, axis=1, keepdims=True)
    scale[scale == 0] = 1.0
    velocities[1:-1] = np.where(keep, BLEND_SPEED * direction / scale, 0.0)
    return velocities


def time_parameterize(path: np.ndarray, limits: Limits, dt: float = 0.004, blend: bool = False) -> Trajectory:
    """Sample a time-optimal trajectory through ``path`` (k × n waypoints) every ``dt`` s."""
    path = np.asarray(path, dtype=float)
    if path.ndim != 2 or len(path) < 2:
        raise ValueError("a path needs at least two waypoints (k × n)")
    n = path.shape[1]
    velocities = _waypoint_velocities(path, limits, blend)
    otg = Ruckig(n)
    segment = RuckigTrajectory(n)
    times, positions, speeds, accelerations = [0.0], [path[0]], [velocities[0]], [np.zeros(n)]
    start_time, acceleration = 0.0, np.zeros(n)
    for k in range(len(path) - 1):
        problem = InputParameter(n)
        problem.current_position, problem.current_velocity = path[k], velocities[k]
        problem.current_acceleration = acceleration
        problem.target_position, problem.target_velocity = path[k + 1], velocities[k + 1]
        problem.max_velocity, problem.max_acceleration, problem.max_jerk = limits.velocity, limits.acceleration, limits.jerk
        problem.synchronization = Synchronization.Phase if not blend else Synchronization.Time
        result = otg.calculate(problem, segment)
        if result not in (Result.Working, Result.Finished) and not blend:
            problem.synchronization = Synchronization.Time
            result = otg.calculate(problem, segment)
        if result not in (Result.Working, Result.Finished):
            raise ValueError(f"Ruckig could not time segment {k} ({result})")
        for t in np.arange(dt, segment.duration, dt):
            p, v, a = segment.at_time(t)
            times.append(start_time + t)
            positions.append(p)
            speeds.append(v)
            accelerations.append(a)
        p, v, acceleration = (np.array(x) for x in segment.at_time(segment.duration))
        start_time += segment.duration
        times.append(start_time)
        positions.append(p)
        speeds.append(v)
        accelerations.append(acceleration)
    return Trajectory(np.array(times), np.array(positions), np.array(speeds), np.array(accelerations))
