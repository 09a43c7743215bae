"""The simulated cell's physics in MuJoCo: one :class:`MujocoCell` holds the model and its state,
steps it (one ``mj_step`` per :data:`~shokunin.runtime.clock.STEP_S`), drives the arm's servos
and the gripper, and reads what the drivers report: the arm's joints, the fingers' width, the
wrist's wrench, where the pens and the workpiece are, and what the camera sees. A bend cell's
wire and bending roller are laid where the native models have them (:meth:`MujocoCell.lay_wire`,
:meth:`MujocoCell.turn_roller`), and the wire's pull on the hand applied (:meth:`MujocoCell.pull`);
a `blocked` fault's block is put where the native world puts it (:meth:`MujocoCell.place_block`).

Poses are ``pin.SE3`` in the world; the wrench is in the flange frame (z out of the arm), about
the sensor's origin. SI units.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from shokunin import lazy
from shokunin.engines.mujoco.mjcf import GRIP_CLOSED, cell_model
from shokunin.scene import Scene, machine_frame
from shokunin.skills.bend.bender import ORBIT, PILLAR_HEIGHT
from shokunin.skills.bend.wire import Wire
from shokunin.skills.geometry.camera import Camera
from shokunin.skills.geometry.transforms import cross3
from shokunin.skills.motion.robot import ArmSpec, Robot

pin = lazy.load("pinocchio")
log = logging.getLogger(__name__)
mujoco.set_mju_user_warning(lambda text: log.warning("MuJoCo: %s", text))  # not a MUJOCO_LOG.TXT in the user's folder

HANDOVER_S = 1.0  # s: the longest the fingers may take to close on a workpiece handed over
# What MuJoCo resets the cell for (a state not finite or huge): the run's physics is gone
UNSTABLE = (mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL, mujoco.mjtWarning.mjWARN_BADQACC)
SETTLE_S = 0.1  # s the grip settles after both pads touch it (a plate squared between them: clap:1 0.09 s)


@dataclass(frozen=True, eq=False)
class View:
    """What the camera sees, one entry per pixel, row by row (v · width + u) as the native
    camera's rays (:meth:`~shokunin.skills.geometry.camera.Camera.rays`): the depth along the
    optical axis (m, NaN where nothing is hit), the pixel's ray (world: its origin and its
    direction of unit depth), the geom hit (-1: none): what a material model
    (:class:`~shokunin.skills.geometry.scanner.Material`) needs."""

    camera: Camera  # where it was, world_T_camera (z ahead, y down)
    depth: np.ndarray  # (height, width)
    rays: np.ndarray  # (height · width, 6)
    geoms: np.ndarray  # (height · width,)


class MujocoCell:
    """The scene's cell in MuJoCo (:func:`~shokunin.engines.mujoco.mjcf.cell_model`), at the arm's
    home with the gripper open as the scene says."""

    def __init__(self, scene: Scene, arm: ArmSpec | Robot | None = None, blocks: Sequence[float] = ()):
        self.scene = scene
        self.model, self.ids = cell_model(scene, arm, blocks)
        self.data = mujoco.MjData(self.model)
        self.open_width = scene.gripper_opening
        self.closed = False  # the fingers told to close
        self.loose = dict(self.ids.bodies)  # what the pads may hold, by name: the pens, the workpiece, the wire
        if scene.wire is not None:
            self.loose[scene.wire.name] = self.ids.wire
        self.lock = threading.RLock()  # drivers' commands drive it from the bus's threads while the clock steps it
        self._renderers: dict[str, mujoco.Renderer] = {}
        spec = arm.spec if isinstance(arm, Robot) else arm if arm is not None else scene.arm
        home = np.array(spec.home) if spec.home else self.data.qpos[self.ids.arm_qpos].copy()
        self.reset(home)
        self.set_grip(False)  # the fingers' servos hold them where they start

    @property
    def time(self) -> float:
        return float(self.data.time)

    def step(self) -> None:
        """One step of simulated time: STEP_S. RuntimeError when MuJoCo found its state not
        finite (it then resets the whole cell to its model's start, which no driver may carry on
        from: the cell is lost)."""
        mujoco.mj_step(self.model, self.data)
        for warning in UNSTABLE:
            if self.data.warning[warning].number:
                raise RuntimeError(
                    f"the MuJoCo cell went unstable at {self.data.time:.3f} s: "
                    f"{warning.name.removeprefix('mjWARN_BAD')} not finite at DOF {self.data.warning[warning].lastinfo}"
                )

    def reset(self, q: np.ndarray) -> None:
        """The arm at ``q`` at rest, its servos holding it there (e.g. to hand a plate over at the
        start): no time passes; the rest of the cell stays as it is."""
        ids = self.ids
        self.data.qpos[ids.arm_qpos] = q
        self.data.qvel[ids.arm_dofs] = 0.0
        self.data.ctrl[ids.arm_actuators] = q
        mujoco.mj_forward(self.model, self.data)

    def set_arm_target(self, q: np.ndarray) -> None:
        """The servos' setpoints (rad): the arm goes there as its dynamics let it."""
        self.data.ctrl[self.ids.arm_actuators] = q

    def arm_q(self) -> np.ndarray:
        return self.data.qpos[self.ids.arm_qpos].copy()

    def arm_qd(self) -> np.ndarray:
        return self.data.qvel[self.ids.arm_dofs].copy()

    def set_grip(self, closed: bool) -> None:
        """Close the fingers (each presses with the scene's grip force on what is between them) or open them to
        the scene's opening."""
        self.data.ctrl[self.ids.finger_actuators] = GRIP_CLOSED if closed else self.open_width / 2
        self.closed = closed

    def finger_width(self) -> float:
        """The distance between the pads (m)."""
        return float(self.data.qpos[self.ids.finger_qpos].sum())

    def tcp_pose(self) -> pin.SE3:
        site = self.ids.tcp_site
        return pin.SE3(self.data.site_xmat[site].reshape(3, 3).copy(), self.data.site_xpos[site].copy())

    def flange_pose(self) -> pin.SE3:
        return self._body(self.ids.hand)

    def wrench(self, tared: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Force (N) and torque (N·m) that the gripper, with what it holds and touches, exerts on
        the sensor, in the flange frame about its origin: the native F/T sensor's convention (a
        tip pressed on the table reads along the table's normal). MuJoCo's sensors give the
        opposite, the force on the child (the hand) from the parent. ``tared``: less the weight of
        the Hand-E and its fingers where they hang now, as a sensor zeroed with its gripper on;
        a held pen's weight then reads m·g down."""
        ids, data = self.ids, self.data
        force = -data.sensordata[ids.force : ids.force + 3].copy()
        torque = -data.sensordata[ids.torque : ids.torque + 3].copy()
        if tared:
            rotation = data.site_xmat[ids.ft_site].reshape(3, 3)
            mass = self.model.body_subtreemass[ids.hand]
            weight = rotation.T @ (mass * self.model.opt.gravity)
            lever = rotation.T @ (data.subtree_com[ids.hand] - data.site_xpos[ids.ft_site])
            force -= weight
            torque -= cross3(lever, weight)
        return force, torque

    def body_pose(self, name: str) -> pin.SE3:
        """Where a pen or the workpiece is: its frame in the world."""
        return self._body(self.ids.bodies[name])

    def set_body_pose(self, name: str, pose: pin.SE3) -> None:
        """Put a pen or the workpiece at ``pose``, at rest (a handover: in the hand at the start)."""
        body = self.ids.bodies[name]
        q = pin.Quaternion(pose.rotation)
        mocap = self.model.body_mocapid[body]
        if mocap >= 0:
            self.data.mocap_pos[mocap], self.data.mocap_quat[mocap] = pose.translation, [q.w, q.x, q.y, q.z]
        else:
            joint = self.model.body_jntadr[body]
            address, dof = self.model.jnt_qposadr[joint], self.model.jnt_dofadr[joint]
            self.data.qpos[address : address + 7] = [*pose.translation, q.w, q.x, q.y, q.z]
            self.data.qvel[dof : dof + 6] = 0.0
        mujoco.mj_forward(self.model, self.data)

    def in_hand(self, name: str) -> pin.SE3:
        """tcp_T_object of a pen or the workpiece: how it sits in the hand."""
        return self.tcp_pose().actInv(self.body_pose(name))

    def held(self) -> str | None:
        """The pen, workpiece or wire that both pads touch: what the fingers really hold, if anything."""
        left, right = self._touched_by_pads()
        return next((name for name, body in self.loose.items() if body in left and body in right), None)

    def _pads_on(self, body: int) -> int:
        """How many of the pads touch ``body``."""
        return sum(body in touched for touched in self._touched_by_pads())

    def _touched_by_pads(self) -> tuple[set[int], ...]:
        """The bodies each pad touches now (the left's, the right's)."""
        geom1, geom2, bodies = self.data.contact.geom1, self.data.contact.geom2, self.model.geom_bodyid
        return tuple(set(bodies[geom2[geom1 == pad]]) | set(bodies[geom1[geom2 == pad]]) for pad in self.ids.pads)

    def geom(self, name: str) -> int:
        """A geom's id by name (a scene object's is its name)."""
        return mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, name)

    def contacts(self, name: str, others: set[int] | None = None) -> np.ndarray:
        """Where the pen, workpiece or wire ``name`` touches the geoms ``others`` (None: anything but
        the pads), world (k × 3): each contact's point midway between the surfaces."""
        body = self.loose[name]
        geom1, geom2, bodies = self.data.contact.geom1, self.data.contact.geom2, self.model.geom_bodyid
        mine = (bodies[geom1] == body, bodies[geom2] == body)
        other = (geom2, geom1)
        keep = np.zeros(len(geom1), dtype=bool)
        for side in (0, 1):
            pads = (other[side] == self.ids.pads[0]) | (other[side] == self.ids.pads[1])
            touched = ~pads if others is None else np.isin(other[side], list(others))
            keep |= mine[side] & touched
        return self.data.contact.pos[keep].copy()

    def hand_over(self, name: str, in_hand: pin.SE3) -> None:
        """Start with ``name`` in the closed fingers at ``in_hand`` (tcp_T_object): held where it
        is put while the fingers close, let go when a pad touches it (held there, the pad would
        press on into it), its weight borne until both pads hold it (it would fall), then settling
        in the grip; the clock starts after (MuJoCo's time back at 0)."""
        body = self.loose[name]
        weight = -self.model.body_mass[body] * self.model.opt.gravity
        self.set_grip(True)
        touched = False
        for _ in range(round(HANDOVER_S / self.model.opt.timestep)):
            touched = touched or self._pads_on(body) > 0
            if touched:
                self.data.xfrc_applied[body, :3] = weight
            else:
                self.set_body_pose(name, self.tcp_pose() * in_hand)
            self.step()
            if self.held() == name:
                break
        else:
            raise RuntimeError(f"the fingers do not close on the {name} handed over")
        self.data.xfrc_applied[body] = 0.0
        for _ in range(round(SETTLE_S / self.model.opt.timestep)):
            self.step()
        self.data.time = 0.0

    # A bend cell ------------------------------------------------------------------------------

    def lay_wire(self, shape: Wire, pose: pin.SE3, held: bool) -> None:
        """Lay the wire's segments along ``shape`` (the native wire's, in its frame) at ``pose``:
        tcp_T_wire when ``held`` (they move with the hand), else world_T_wire (they stay there as
        the hand moves; laid each step, from the arm where this step starts)."""
        if held:
            site = self.ids.tcp_site
            rotation = np.empty(9)
            mujoco.mju_quat2Mat(rotation, self.model.site_quat[site])
            hand_T_wire = pin.SE3(rotation.reshape(3, 3), self.model.site_pos[site].copy()) * pose
        else:
            mujoco.mj_kinematics(self.model, self.data)
            hand_T_wire = self.flange_pose().actInv(pose)
        geoms = self.ids.wire_geoms
        ends = np.linspace(0.0, shape.length, len(geoms) + 1)
        points = np.column_stack([np.interp(ends, shape.s, shape.points[:, k]) for k in range(3)])
        points = points @ hand_T_wire.rotation.T + hand_T_wire.translation
        axes = np.diff(points, axis=0)
        axes /= np.linalg.norm(axes, axis=1, keepdims=True)
        quats = np.column_stack([1.0 + axes[:, 2], -axes[:, 1], axes[:, 0], np.zeros(len(axes))])  # z onto the axis
        quats[axes[:, 2] < -1.0 + 1e-9] = [0.0, 1.0, 0.0, 0.0]  # a half turn
        self.model.geom_pos[geoms] = (points[1:] + points[:-1]) / 2
        self.model.geom_quat[geoms] = quats / np.linalg.norm(quats, axis=1, keepdims=True)

    def turn_roller(self, angle: float) -> None:
        """The bending roller at ``angle`` rad from its homed zero, about the centre roller."""
        centre = np.array([ORBIT * np.cos(angle), ORBIT * np.sin(angle), PILLAR_HEIGHT / 2])
        self.data.mocap_pos[self.ids.bending_roller] = machine_frame(self.scene.machine).act(centre)

    def pull(self, force: np.ndarray | None) -> None:
        """The held wire's pull on the hand (N, world; None: none) at the tcp, as the native
        wire model has the rollers drag it: the wrist's sensor reads it."""
        hand, tcp = self.ids.hand, self.data.site_xpos[self.ids.tcp_site]
        force = np.zeros(3) if force is None else np.asarray(force, dtype=float)
        self.data.xfrc_applied[hand] = [*force, *np.cross(tcp - self.data.xipos[hand], force)]

    def place_block(self, k: int, pose: pin.SE3) -> None:
        """The k-th `blocked` fault's block at ``pose`` (world_T_block: its centre, x its face's
        normal, z up from the surface), where the native world puts it."""
        q = pin.Quaternion(pose.rotation)
        mocap = self.ids.blocks[k]
        self.data.mocap_pos[mocap], self.data.mocap_quat[mocap] = pose.translation, [q.w, q.x, q.y, q.z]

    def _body(self, body: int) -> pin.SE3:
        return pin.SE3(self.data.xmat[body].reshape(3, 3).copy(), self.data.xpos[body].copy())

    # The camera -----------------------------------------------------------------------------

    def camera(self) -> Camera:
        """The scene's camera where it is now (on the hand, it moves with it)."""
        view = self.ids.camera
        rotation = self.data.cam_xmat[view].reshape(3, 3) @ np.diag([1.0, -1.0, -1.0])  # back to z ahead, y down
        return self.scene.camera.at(pin.SE3(rotation, self.data.cam_xpos[view].copy()))

    def depth(self) -> np.ndarray:
        """The depth image (height × width, m along the optical axis; NaN: nothing within FAR)."""
        renderer = self._renderer("depth")
        renderer.update_scene(self.data, camera=self.ids.camera)
        depth = renderer.render().astype(np.float64)
        depth[depth >= self.model.vis.map.zfar * self.model.stat.extent * 0.999] = np.nan
        return depth

    def segmentation(self) -> np.ndarray:
        """The geom seen at each pixel (height × width; -1: none)."""
        renderer = self._renderer("segmentation")
        renderer.update_scene(self.data, camera=self.ids.camera)
        ids, kinds = np.moveaxis(renderer.render(), -1, 0)
        return np.where(kinds == int(mujoco.mjtObj.mjOBJ_GEOM), ids, -1).astype(np.int64)  # an int: numpy compares fast

    def view(self) -> View:
        """Depth, hit points and geoms of every pixel: the camera's image as its driver needs it."""
        camera = self.camera()
        depth, geoms = self.depth(), self.segmentation().ravel()
        geoms[np.isnan(depth.ravel())] = -1
        return View(camera, depth, camera.rays(unit=False), geoms)

    def _renderer(self, kind: str) -> mujoco.Renderer:
        """One offscreen renderer per kind, at the camera's resolution (made on first use)."""
        if kind not in self._renderers:
            camera = self.scene.camera
            renderer = mujoco.Renderer(self.model, int(camera.height), int(camera.width))
            if kind == "depth":
                renderer.enable_depth_rendering()
            else:
                renderer.enable_segmentation_rendering()
            self._renderers[kind] = renderer
        return self._renderers[kind]

    def close(self) -> None:
        for renderer in self._renderers.values():
            renderer.close()
        self._renderers.clear()
