"""Robot arms, from their URDF and SRDF, with a Robotiq Hand-E-sized gripper and tool frames.

An arm is an :class:`ArmSpec`: its files, the frame the gripper mounts on, where it stands in the
cell. The built-in ones (:data:`ARMS`) are in ``example-robot-data``; a scene may name any other
(:mod:`shokunin.scene`). A :class:`Robot` is Pinocchio's kinematic model of the arm plus the
gripper, with two tool frames: ``flange`` (the gripper's mount, z out of the arm) and ``tcp`` (the
centre between the fingertips, tool axis +z, fingers closing along y). Its collision geometry
(URDF meshes, the gripper's boxes) is the starting point of a
:class:`~shokunin.skills.motion.collision.CollisionWorld`. Units are SI: m, rad.
"""

from __future__ import annotations

import sys
import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from shokunin import lazy

coal = lazy.load("coal")
pin = lazy.load("pinocchio")

DATA_PACKAGE = "example-robot-data"
PACKAGE = "package://"


@dataclass(frozen=True)
class Placement:
    """A pose as numbers, xyz (m) and rpy (rad, about fixed x, y, z): hashable, so that an arm's
    spec keys the models a run loads once."""

    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def se3(self) -> pin.SE3:
        return pin.SE3(pin.rpy.rpyToMatrix(*self.rpy), np.array(self.xyz))


@dataclass(frozen=True)
class ArmSpec:
    """An arm: its URDF and SRDF (paths, or ``package://`` ones: :func:`locate`), where the
    gripper mounts on it, where it stands, and what of its own hand the Hand-E replaces."""

    name: str  # what runs and recordings call it: a built-in's name, or the URDF's stem
    urdf: str
    srdf: str
    flange: str  # the URDF frame the gripper is mounted on
    mount: Placement = Placement()  # the gripper's mount in that frame: z out of the arm
    base: Placement = Placement()  # the arm's base in the cell
    home: tuple[float, ...] = ()  # a collision-free configuration above the table, rad; (): the neutral one
    locked_joints: tuple[str, ...] = ()  # joints fixed at their neutral value (a hand we replace)
    dropped_geometry: tuple[str, ...] = ()  # link geometry the Hand-E replaces


ROBOTS = f"{PACKAGE}{DATA_PACKAGE}/robots/"
ARMS = {
    "ur3": ArmSpec(
        "ur3",
        f"{ROBOTS}ur_description/urdf/ur3_robot.urdf",
        f"{ROBOTS}ur_description/srdf/ur3_gripper.srdf",
        "tool0",
        home=(0.0, -1.2, 1.4, -1.8, -1.57, 0.0),
    ),
    "xarm7": ArmSpec(
        "xarm7",
        f"{ROBOTS}xarm_description/urdf/xarm7.urdf",
        f"{ROBOTS}xarm_description/srdf/xarm7.srdf",
        "link_eef",
        home=(0.0, -0.3, 0.0, 0.9, 0.0, 1.2, 0.0),
    ),
    "panda": ArmSpec(
        "panda",
        f"{ROBOTS}panda_description/urdf/panda.urdf",
        f"{ROBOTS}panda_description/srdf/panda.srdf",
        "panda_link8",
        home=(0.0, -0.5, 0.0, -2.2, 0.0, 1.7, 0.8),
        locked_joints=("panda_finger_joint1", "panda_finger_joint2"),
        dropped_geometry=("panda_hand", "panda_leftfinger", "panda_rightfinger"),
    ),
}


@dataclass(frozen=True)
class HandE:
    """Envelope of a Robotiq Hand-E parallel gripper, in the flange frame (z out of the flange).

    Approximate datasheet figures: a 75 × 65 × 112 mm body, 40 mm fingers 20 mm wide, 50 mm stroke.
    """

    body: tuple[float, float, float] = (0.075, 0.065, 0.112)
    finger: tuple[float, float, float] = (0.020, 0.010, 0.040)  # x (width), y (thickness), z (length)
    max_opening: float = 0.050
    pad_depth: float = 0.010  # the tcp sits this far back from the fingertips, mid-pad

    @property
    def tcp_offset(self) -> float:
        return self.body[2] + self.finger[2] - self.pad_depth


def data_root() -> Path:
    """``share/`` of the installed example-robot-data (its meshes resolve against it)."""
    for entry in sys.path:
        share = Path(entry) / "cmeel.prefix" / "share"
        if (share / DATA_PACKAGE / "robots").is_dir():
            return share
    raise FileNotFoundError("example-robot-data is not installed (pip install example-robot-data)")


def package_dirs(folder: Path | None) -> list[Path]:
    """Where ``package://P/...`` is looked for, as ROS would find package P: ``folder`` and its
    ancestors (an arm's own package), then example-robot-data's share."""
    dirs = [] if folder is None else [folder, *folder.parents]
    try:
        return [*dirs, data_root()]
    except FileNotFoundError:
        return dirs


def locate(filename: str, folder: Path | None) -> Path | None:
    """The file that a URDF's mesh or a scene's ``urdf``/``srdf`` names, or None where it is not:
    ``package://`` in :func:`package_dirs`, any other path from ``folder``."""
    if filename.startswith(PACKAGE):
        found = (d / filename.removeprefix(PACKAGE) for d in package_dirs(folder))
    else:
        found = iter([Path(folder or ".") / filename.removeprefix("file://")])
    return next((path.resolve() for path in found if path.is_file()), None)


class Robot:
    """An arm with a Hand-E gripper: model, data, collision geometry and tool frames."""

    def __init__(
        self,
        arm: str | ArmSpec = "ur3",
        gripper: HandE = HandE(),
        opening: float = HandE.max_opening,
        convex: bool = True,
    ):
        """``arm``: one of :data:`ARMS` or a spec (a scene's own arm). ``convex`` replaces each
        link mesh by its convex hull: a slightly larger, conservative envelope that coal checks
        several times faster (and measures distances to ~30× faster)."""
        if isinstance(arm, str) and arm not in ARMS:
            raise ValueError(f"unknown arm {arm!r} (known: {', '.join(ARMS)})")
        spec = ARMS[arm] if isinstance(arm, str) else arm
        urdf, srdf = locate(spec.urdf, None), locate(spec.srdf, None)
        if urdf is None or srdf is None:
            raise FileNotFoundError(f"{spec.name}: {spec.urdf if urdf is None else spec.srdf} not found")
        model, geometry, _ = pin.buildModelsFromUrdf(
            str(urdf), package_dirs=[str(d) for d in package_dirs(urdf.parent)]
        )
        geometry.addAllCollisionPairs()
        pin.removeCollisionPairs(model, geometry, str(srdf))
        self.srdf_disabled = _all_pairs(geometry) - _pairs(geometry)
        if spec.locked_joints:
            locked = [model.getJointId(name) for name in spec.locked_joints]
            model, geometry = pin.buildReducedModel(model, geometry, locked, pin.neutral(model))
        dropped = [g.name for g in geometry.geometryObjects if g.name.rsplit("_", 1)[0] in spec.dropped_geometry]
        for name in dropped:
            geometry.removeGeometryObject(name)
        if convex:
            for geom in geometry.geometryObjects:
                if isinstance(geom.geometry, coal.BVHModelBase):
                    geom.geometry.buildConvexHull(False, "Qt")
                    geom.geometry = geom.geometry.convex
        _place_base(model, geometry, spec.base.se3())
        self.spec = spec
        self.arm = spec.name
        self.home = np.array(spec.home) if spec.home else pin.neutral(model)
        self.gripper = gripper
        self.opening = min(max(opening, 0.0), gripper.max_opening)  # jaw opening the finger geometry was built at
        self.model = model
        mounted_on = model.getFrameId(spec.flange)
        self.tool_joint = model.frames[mounted_on].parentJoint
        flange = model.frames[mounted_on].placement * spec.mount.se3()
        self.flange_frame = model.addFrame(
            pin.Frame("hande_flange", self.tool_joint, mounted_on, flange, pin.FrameType.OP_FRAME)
        )
        self.frames = {"flange": self.flange_frame}
        tcp = pin.SE3(np.eye(3), np.array([0.0, 0.0, gripper.tcp_offset]))
        self.frames["tcp"] = model.addFrame(
            pin.Frame("tcp", self.tool_joint, self.flange_frame, flange * tcp, pin.FrameType.OP_FRAME)
        )
        self.gripper_geometry = _add_gripper(geometry, gripper, opening, self.tool_joint, self.flange_frame, flange)
        self.geometry = geometry
        self._local = threading.local()  # each thread's own Pinocchio data: threads share no buffers
        self._frames_added = 0
        self.lower = model.lowerPositionLimit.copy()
        self.upper = model.upperPositionLimit.copy()
        self.velocity_limit = model.velocityLimit.copy()
        self.effort_limit = model.effortLimit.copy()

    def add_tool_frame(self, name: str, tcp_T_frame: pin.SE3) -> int:
        """A frame fixed to the hand, e.g. the tip of a held pen; IK and FK accept its name."""
        if name in self.frames:
            self.model.frames[self.frames[name]].placement = (
                self.model.frames[self.frames["tcp"]].placement * tcp_T_frame
            )
        else:
            tcp = self.model.frames[self.frames["tcp"]]
            self.frames[name] = self.model.addFrame(
                pin.Frame(
                    name, self.tool_joint, self.frames["tcp"], tcp.placement * tcp_T_frame, pin.FrameType.OP_FRAME
                )
            )
            self._frames_added += 1  # every thread's data is made anew for the larger model
        return self.frames[name]

    @property
    def data(self) -> pin.Data:
        """This thread's Pinocchio data of the model: a driver's thread, a planner's worker and
        the tick thread may compute kinematics on one robot at once without sharing buffers."""
        local = self._local
        if getattr(local, "frames_added", -1) != self._frames_added:
            local.data, local.frames_added = self.model.createData(), self._frames_added
        return local.data

    @property
    def nq(self) -> int:
        return self.model.nq

    def frame_id(self, frame: str) -> int:
        return self.frames[frame] if frame in self.frames else self.model.getFrameId(frame)

    def fk(self, q: np.ndarray, frame: str = "tcp") -> pin.SE3:
        """Pose of ``frame`` in the world at configuration ``q``."""
        fid = self.frame_id(frame)
        data = self.data
        pin.forwardKinematics(self.model, data, q)
        return pin.updateFramePlacement(self.model, data, fid).copy()

    def jacobian(self, q: np.ndarray, frame: str = "tcp") -> np.ndarray:
        """6 × nq Jacobian of ``frame`` (linear rows first), in the world's axes at the frame's origin."""
        return pin.computeFrameJacobian(self.model, self.data, q, self.frame_id(frame), pin.LOCAL_WORLD_ALIGNED)

    def within_limits(self, q: np.ndarray, margin: float = 0.0) -> bool:
        return bool(np.all(q >= self.lower + margin) and np.all(q <= self.upper - margin))

    def nearest_turns(self, path: np.ndarray, reference: np.ndarray) -> np.ndarray:
        """``path`` (configurations, one a row) with each joint turned by the whole turns that
        bring its first row nearest ``reference``, where the limits allow along all of it: the
        same poses (every joint of these arms is revolute), a shorter way to them."""
        path = np.atleast_2d(path)
        shifted = path + 2 * np.pi * np.round((np.asarray(reference) - path[0]) / (2 * np.pi))
        allowed = np.all((shifted >= self.lower) & (shifted <= self.upper), axis=0)
        return np.where(allowed, shifted, path)

    def random_configuration(self, rng: np.random.Generator, span: float = np.pi) -> np.ndarray:
        """A uniform sample within the joint limits, each joint kept within ±``span`` of zero."""
        return rng.uniform(np.maximum(self.lower, -span), np.minimum(self.upper, span))


def _pairs(geometry: pin.GeometryModel) -> set[tuple[str, str]]:
    names = [g.name for g in geometry.geometryObjects]
    return {tuple(sorted((names[p.first], names[p.second]))) for p in geometry.collisionPairs}


def _all_pairs(geometry: pin.GeometryModel) -> set[tuple[str, str]]:
    names = sorted(g.name for g in geometry.geometryObjects)
    parents = {g.name: g.parentJoint for g in geometry.geometryObjects}
    return {(a, b) for i, a in enumerate(names) for b in names[i + 1 :] if parents[a] != parents[b]}


def _place_base(model: pin.Model, geometry: pin.GeometryModel, base: pin.SE3) -> None:
    """Stand the arm at ``base`` in the cell: what hangs on the world (the first joints, the
    fixed links' frames and geometry) moves with it."""
    for joint in range(1, model.njoints):
        if model.parents[joint] == 0:
            model.jointPlacements[joint] = base * model.jointPlacements[joint]
    for index in range(1, len(model.frames)):  # not the universe's own
        if model.frames[index].parentJoint == 0:
            model.frames[index].placement = base * model.frames[index].placement
    for geom in geometry.geometryObjects:
        if geom.parentJoint == 0:
            geom.placement = base * geom.placement


def _add_gripper(geometry, gripper: HandE, opening: float, joint: int, frame: int, flange: pin.SE3) -> list[str]:
    """Add the body and two fingers as boxes on the flange; returns their geometry names."""
    bx, by, bz = gripper.body
    fx, fy, fz = gripper.finger
    half = min(max(opening, 0.0), gripper.max_opening) / 2
    boxes = {
        "hande_body": (gripper.body, (0.0, 0.0, bz / 2)),
        "hande_finger_left": (gripper.finger, (0.0, half + fy / 2, bz + fz / 2)),
        "hande_finger_right": (gripper.finger, (0.0, -half - fy / 2, bz + fz / 2)),
    }
    for name, (size, centre) in boxes.items():
        placement = flange * pin.SE3(np.eye(3), np.array(centre))
        geometry.addGeometryObject(pin.GeometryObject(name, joint, frame, placement, coal.Box(*size)))
    return list(boxes)
