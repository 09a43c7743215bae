"""The simulated cell as a MuJoCo model, built from a scene (:func:`shokunin.scene.load_scene`).

:func:`cell_spec` makes an ``mujoco.MjSpec``: the arm from its URDF (the scene's
:class:`~shokunin.skills.motion.robot.ArmSpec`: its locked joints fixed, its dropped geometry gone,
standing at its base) with a position actuator on each joint; the Hand-E on its flange, the wrist
F/T sensor's site between them, two fingers on slide joints squeezing with the scene's grip force
(``gripper: {force_n}``, ``GRIP_FORCE`` by default); the scene's objects as static geoms; its pens
and a held workpiece as free bodies, a placed one as a mocap body (a thin plate collides as tiles
on its surface); a bend cell's rollers (the bending roller a mocap body) and its wire (capsules the
driver host lays along the native wire's shape: MuJoCo has no plasticity); its camera. :func:`cell_model`
compiles it and names the ids a driver needs (:class:`CellIds`). One model step is one
:data:`~shokunin.runtime.clock.STEP_S`.

Frames as in :mod:`shokunin.skills.motion.robot`: the flange (z out of the arm), the tcp between
the fingertips (tool axis +z, fingers closing along y). SI units: m, kg, N, rad.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from xml.etree import ElementTree

import mujoco
import numpy as np

from shokunin import lazy
from shokunin.runtime.clock import STEP_S
from shokunin.scene import Part, Pen, Scene, SceneObject, WireStock, machine_frame
from shokunin.skills.bend.bender import PILLAR_HEIGHT, Bender
from shokunin.skills.geometry.camera import Camera
from shokunin.skills.geometry.meshes import Mesh, shape_mesh
from shokunin.skills.motion.robot import ArmSpec, HandE, Robot, locate

pin = lazy.load("pinocchio")

GRIP_FORCE = 60.0  # N each finger presses with, by default (a scene's gripper: {force_n}): the Hand-E's is 20–130 N
GRIP_STIFFNESS = 2.0e4  # N/m: the fingers' position servo; at the force limit past 3 mm short of its target
GRIP_CLOSED = -0.005  # m: the closed target of each finger, beyond the centre, so it always presses at GRIP_FORCE
FINGER_ARMATURE = 1.0  # kg: the Hand-E's motor and screw reflected onto each finger: 2 ms steps stay stable
FINGER_SPEED = 0.15  # m/s: the Hand-E's closing speed, the fingers' damping at full force (a gentle impact)
FINGER_MASS = 0.05  # kg each
HAND_MASS = 0.9  # kg: the Hand-E's body (datasheet: 1 kg with fingers)
# The pads: rubber-like sliding friction, and torsional friction (condim 4) of a pad's contact patch
# so that a pen pressed hard enough turns in the fingers instead of the grip holding any torque. Measured
# at GRIP_FORCE: the grip holds 1.3–1.9 N·m about the pads' axis (a tip 63 mm off it holds a 20 N press and
# turns at 30 N): 0.6 N·m torsional (2 × 0.005 m × 60 N), the rest the two contacts MuJoCo puts on each
# pad across the finger's 20 mm width (the native in_hand_slip fault's grip torque is 0.6 N·m).
PAD_FRICTION = (1.0, 0.005, 0.0001)  # sliding, torsional (m), rolling (m)
PAD_CONDIM = 4

SERVO_STIFFNESS = 20.0  # 1/rad: a joint's servo gain, in effort limits per radian (full effort at 50 mrad)
ARMATURE = 2.0e-3  # s²: a joint's motor inertia, in effort limits per rad/s² (servo bandwidth √(kp/I) = 100 rad/s)
JOINT_DAMPING = 1.0e-3  # s: a joint's viscous friction, in effort limits per rad/s

PEN_MASS = 0.015  # kg: a marker
PART_MASS = 0.1  # kg: a scan cell's workpiece (a thin metal plate)
OBJECT_FRICTION = (0.5, 0.005, 0.0001)  # the table, the objects, the pens, a workpiece
# A thin plate collides as boxes of its thickness tiling its mid-surface, not as its convex hull: on the hull
# the pads closed on the bent plate's extremes (cfp:1 settled 3.9 mm, 11.6° off its grasp, crept 2.2 mm over
# the NBC scan, and 3 N across its far end turned it 14°); on its tiles they close on its faces (0.5 mm, 10°:
# its grasp's turn about the tool axis squared; 1.4 mm; 4.5 N leaves it, 5 N for 0.2 s drops it).
PLATE_TILE = 0.005  # m: a tile's span (cfp:1: 72 tiles, clap:1: 132)
TILE_GROUP = 3  # the tiles' geom group, which the renderer does not draw (it draws 0-2): the camera sees the mesh

# Every contact stiff: the shortest time constant 2 ms steps resolve, no rebound, and an impedance near 1,
# so that a light pen pressed by a heavy arm meets a hard table (a soft contact's force scales with the
# lighter body's mass: a 15 g pen pressed at 30 N would sink 40 mm into the default one) and a pen
# squeezed at GRIP_FORCE sinks 0.3 mm into each pad.
SOLREF = (0.004, 1.0)  # s, damping ratio
SOLIMP = (0.99, 0.999, 0.001, 0.5, 2.0)
# A pen's tip: its spring, as the native contact model's (ft.STIFFNESS), a contact 2.5 times softer in time
# (10 ms) than the rest. Pressed by the arm's servos on a 4 ms contact it chattered, on and off each few steps
# (the wrist read 0–9 N about a median of 1.96 N at a 3.0 N command); on this one the force mode holds 3.0 N
# (5–95 %: 2.4–3.8 N). Its friction on what it draws on the native model's (ft.FRICTION): it outranks the
# surface's (priority), the pads' being its equal.
TIP_SOLREF, TIP_SOLIMP = (0.01, 1.0), SOLIMP
TIP_FRICTION, TIP_PRIORITY = (0.3, 0.005, 0.0001), 1

# Who touches whom (contype & conaffinity): the arm's links not each other (the planners keep it
# clear of itself; adjacent links overlap at their joints), everything else everything.
ROBOT, STATIC, LOOSE = 1, 2, 4
COLLIDES = {ROBOT: STATIC | LOOSE, STATIC: ROBOT | LOOSE, LOOSE: ROBOT | STATIC | LOOSE}

# A bend cell's wire: kinematic, the native wire model's (shokunin.drivers.wire: its plasticity, springback and
# drag), drawn and touched as capsules of equal length along its arc (bending keeps the arc's length): a 2.5 mm
# chord across the 9.2 mm bend radius lies 0.09 mm inside the arc. They touch the pads alone (contact pairs),
# without friction: the fingers stop on the wire, and what holds it is the native world's grip.
WIRE_SEGMENT = 0.0025  # m
WIRE, BENDING_ROLLER = "wire", "bending_roller"  # bodies: the wire's (on the hand), the bending roller's (mocap)

# A `blocked` fault's block: a mocap box each, as the native world's (world.add_block: 20 mm deep, 40 mm wide,
# its height above the surface and as deep below), parked under the floor until the fault puts it ahead of the tip.
BLOCK, BLOCK_DEPTH, BLOCK_WIDTH = "fault_block", 0.02, 0.04  # body and geom name prefix; m
PARKED = (0.0, 0.0, -2.0)  # m: where a block waits, touching nothing

NOSLIP = 5  # iterations of the no-slip solver: without it a soft contact creeps under any load
HAND, FT_SITE, TCP_SITE = "hande", "ft", "tcp"
FINGERS = ("hande_finger_left", "hande_finger_right")  # bodies, joints and actuators alike
CAMERA = "camera"
NEAR, FAR = 0.02, 10.0  # m: the renderer's clipping planes


@dataclass(frozen=True)
class CellIds:
    """The ids of what the drivers read and drive in a compiled cell, the arm's in its joint order
    (Pinocchio's: the URDF's tree order, locked joints left out)."""

    arm_joints: tuple[str, ...]
    arm_qpos: np.ndarray  # qpos addresses of the arm's joints
    arm_dofs: np.ndarray  # qvel addresses
    arm_actuators: np.ndarray
    finger_qpos: np.ndarray  # left, right: each finger's distance from the centre (m)
    finger_actuators: np.ndarray
    pads: np.ndarray  # geoms: the left and the right finger's pad
    hand: int  # body: the Hand-E, its frame the flange's mount (z out of the arm)
    ft_site: int  # the F/T sensor's site, at the hand's origin
    force: int  # sensor address (3) of the site's force
    torque: int  # sensor address (3) of its torque
    tcp_site: int
    bodies: dict[str, int]  # the pens' and the workpiece's bodies, by name
    camera: int  # -1: the scene has none
    wire: int  # body of a bend cell's wire (-1: none), on the hand: its segments' poses are in the hand's frame
    wire_geoms: np.ndarray  # its segments, from the wire's start
    bending_roller: int  # mocap id of the bending roller's body (-1: no machine)
    blocks: np.ndarray  # mocap ids of the `blocked` faults' blocks, in the fault plan's order


def cell_model(
    scene: Scene, arm: ArmSpec | Robot | None = None, blocks: Sequence[float] = ()
) -> tuple[mujoco.MjModel, CellIds]:
    """The scene's cell compiled, and the ids its drivers need. ``arm``: the scene's by default;
    ``blocks``: the heights (m) of the fault plan's `blocked` faults' blocks, in its order."""
    spec, joints = cell_spec(scene, arm, blocks)
    model = spec.compile()
    model.vis.map.znear, model.vis.map.zfar = NEAR / model.stat.extent, FAR / model.stat.extent  # in its extents
    ids = _ids(model, scene, joints, len(blocks))
    model.geom_sameframe[ids.wire_geoms] = 0  # laid at run time: MuJoCo is to place them, not copy the hand's frame
    arm = arm.spec if isinstance(arm, Robot) else arm if arm is not None else scene.arm
    _damp(model, ids, np.array(arm.home) if arm.home else None)
    return model, ids


def _damp(model: mujoco.MjModel, ids: CellIds, home: np.ndarray | None) -> None:
    """Each joint's servo critically damped for the arm's inertia about it at ``home`` (the
    neutral configuration if None), the motor's included: settled, not ringing, after a step."""
    data = mujoco.MjData(model)
    if home is not None:
        data.qpos[ids.arm_qpos] = home
    mujoco.mj_forward(model, data)
    inertia = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, inertia)
    kp = model.actuator_gainprm[ids.arm_actuators, 0]
    model.actuator_biasprm[ids.arm_actuators, 2] = -2.0 * np.sqrt(kp * np.diag(inertia)[ids.arm_dofs])


def cell_spec(
    scene: Scene, arm: ArmSpec | Robot | None = None, blocks: Sequence[float] = ()
) -> tuple[mujoco.MjSpec, tuple[str, ...]]:
    """The scene's cell as an MjSpec, and the arm's joints in order (module docstring); a parked
    block of each height in ``blocks`` (m)."""
    arm = arm.spec if isinstance(arm, Robot) else arm if arm is not None else scene.arm
    xml, limits = arm_urdf(arm)
    spec = mujoco.MjSpec.from_string(xml)
    _options(spec)
    _stand(spec, arm.base.se3())
    joints = _servos(spec, limits)
    hand = _hand(spec, _flange_body(spec, arm), arm.mount.se3(), scene.gripper_opening, scene.gripper_force)
    for obj in scene.objects:
        _static(spec, obj)
    for pen in scene.pens:
        _pen(spec, pen)
    if scene.part is not None:
        _part(spec, scene.part)
    if scene.machine is not None:
        wire_radius = scene.wire.diameter / 2 if scene.wire is not None else Bender().wire_radius
        _rollers(spec, machine_frame(scene.machine), Bender(wire_radius))  # the die stands off by the wire's width
    if scene.wire is not None:
        _wire(spec, hand, scene.wire)
    for k, height in enumerate(blocks):
        _block(spec, k, height)
    if scene.camera is not None:
        tcp = pin.SE3(np.eye(3), np.array([0.0, 0.0, HandE().tcp_offset]))
        parent, pose = (hand, tcp * scene.camera.pose) if scene.camera_on_tcp else (spec.worldbody, scene.camera.pose)
        _camera(spec, parent, scene.camera, pose)
    return spec, joints


def arm_urdf(arm: ArmSpec) -> tuple[str, dict[str, tuple[float, float, float]]]:
    """The arm's URDF as MuJoCo's compiler takes it, and each moving joint's (effort, lower,
    upper) limits: no visuals nor ROS elements, meshes by absolute path, the locked joints fixed,
    the dropped links without geometry or mass (the Hand-E replaces them), every link a body."""
    path = locate(arm.urdf, None)
    if path is None:
        raise FileNotFoundError(f"{arm.name}: URDF not found: {arm.urdf}")
    root = ElementTree.parse(path).getroot()
    for parent in list(root.iter()):
        for child in list(parent):
            if child.tag in ("visual", "gazebo", "transmission"):
                parent.remove(child)
    for mesh in root.iter("mesh"):
        found = locate(mesh.get("filename", ""), path.parent)
        if found is None:
            raise FileNotFoundError(f"{path.name}: mesh not found: {mesh.get('filename')}")
        mesh.set("filename", str(found))
    limits = {}
    for joint in root.iter("joint"):
        if joint.get("name") in arm.locked_joints:
            joint.set("type", "fixed")  # at its neutral value, 0, as Pinocchio's reduced model
        if joint.get("type") in ("revolute", "prismatic", "continuous"):
            limit = joint.find("limit")
            bounds = limit.attrib if limit is not None else {}
            unlimited = joint.get("type") == "continuous" or "lower" not in bounds
            limits[joint.get("name")] = (
                float(bounds.get("effort", 100.0)),
                -np.inf if unlimited else float(bounds["lower"]),
                np.inf if unlimited else float(bounds.get("upper", 0.0)),
            )
    for link in root.iter("link"):
        if link.get("name") in arm.dropped_geometry:
            for child in [c for c in link if c.tag in ("collision", "inertial")]:
                link.remove(child)
    extension = ElementTree.SubElement(root, "mujoco")
    ElementTree.SubElement(extension, "compiler", fusestatic="false", discardvisual="false", strippath="false")
    return ElementTree.tostring(root, encoding="unicode"), limits


def _options(spec: mujoco.MjSpec) -> None:
    """One 2 ms step, implicit in the servos' damping; elliptic friction cones with a high
    impedance ratio, so that a grip holds without creeping."""
    spec.modelname = "shokunin-cell"
    spec.option.timestep = STEP_S
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.gravity = [0.0, 0.0, -9.81]
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = 10.0
    spec.option.noslip_iterations = NOSLIP


def _stand(spec: mujoco.MjSpec, base: pin.SE3) -> None:
    """The arm's links on the world stand at ``base``; all of them collide as the arm, the
    planners' job being to keep it clear of itself, and none sags (its controller's gravity
    compensation)."""
    for body in spec.worldbody.bodies:
        body.pos, body.quat = _pose(base * _se3(body.pos, body.quat))
    for body in spec.bodies:
        if body.name != "world":
            body.gravcomp = 1.0
    for body in spec.bodies:
        for k, geom in enumerate(body.geoms):
            geom.name = geom.name or f"{body.name}_{k}"  # as Pinocchio names a link's geometry
            _collides(geom, ROBOT)


def _servos(spec: mujoco.MjSpec, limits: dict[str, tuple[float, float, float]]) -> tuple[str, ...]:
    """A position servo on each moving joint, scaled by its effort limit (module constants): what
    the arm's controller is. Returns the joints in tree order."""
    names = []
    for joint in spec.joints:
        effort, lower, upper = limits[joint.name]
        joint.armature = ARMATURE * effort
        joint.damping = [JOINT_DAMPING * effort, 0.0, 0.0]  # linear (MuJoCo 4: polynomial coefficients)
        joint.frictionloss = 0.0  # the URDF's dry friction is the controller's to overcome, not the servo's error
        joint.limited = mujoco.mjtLimited.mjLIMITED_TRUE if np.isfinite(lower) else mujoco.mjtLimited.mjLIMITED_FALSE
        if np.isfinite(lower):
            joint.range = [lower, upper]
        actuator = spec.add_actuator(name=joint.name, target=joint.name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        kp = SERVO_STIFFNESS * effort
        actuator.set_to_position(kp=kp, kv=2.0 * np.sqrt(kp * joint.armature))  # the arm's inertia added: _damp
        actuator.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        actuator.forcerange = [-effort, effort]
        if np.isfinite(lower):
            actuator.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
            actuator.ctrlrange = [lower, upper]
        names.append(joint.name)
    return tuple(names)


def _flange_body(spec: mujoco.MjSpec, arm: ArmSpec) -> mujoco.MjsBody:
    """The body of the URDF frame the gripper mounts on: a link, or a fixed joint's child link."""
    body = spec.body(arm.flange)
    if body is None:
        root = ElementTree.parse(locate(arm.urdf, None)).getroot()
        child = next((j.find("child") for j in root.iter("joint") if j.get("name") == arm.flange), None)
        body = spec.body(child.get("link")) if child is not None else None
    if body is None:
        raise ValueError(f"{arm.name}: no link or joint {arm.flange!r} to mount the gripper on")
    return body


def _hand(
    spec: mujoco.MjSpec, flange: mujoco.MjsBody, mount: pin.SE3, opening: float, force: float = GRIP_FORCE
) -> mujoco.MjsBody:
    """The Hand-E at ``mount`` on the flange (:class:`~shokunin.skills.motion.robot.HandE`'s
    boxes): the F/T sensor's site at its origin, between the arm and it; two fingers on slide
    joints, coupled as the real one's are, each its distance from the centre, ``opening`` / 2 at
    the start, each pressing with ``force`` (N); the tcp's site between the fingertips."""
    gripper = HandE()
    bx, by, bz = gripper.body
    fx, fy, fz = gripper.finger
    hand = flange.add_body(name=HAND, gravcomp=1.0)
    hand.pos, hand.quat = _pose(mount)
    hand.add_site(name=FT_SITE, size=[0.01, 0.0, 0.0])
    hand.add_site(name=TCP_SITE, pos=[0.0, 0.0, gripper.tcp_offset], size=[0.005, 0.0, 0.0])
    _collides(
        hand.add_geom(
            name=HAND, type=mujoco.mjtGeom.mjGEOM_BOX, size=[bx / 2, by / 2, bz / 2], pos=[0, 0, bz / 2], mass=HAND_MASS
        ),
        ROBOT,
    )
    half = min(max(opening, 0.0), gripper.max_opening) / 2
    for name, side in zip(FINGERS, (1.0, -1.0)):
        finger = hand.add_body(name=name, pos=[0.0, side * half, bz + fz / 2], gravcomp=1.0)
        finger.add_joint(
            name=name,
            type=mujoco.mjtJoint.mjJNT_SLIDE,
            axis=[0.0, side, 0.0],
            ref=half,
            range=[0.0, gripper.max_opening / 2],
            limited=mujoco.mjtLimited.mjLIMITED_TRUE,
            armature=FINGER_ARMATURE,
            damping=[force / FINGER_SPEED, 0.0, 0.0],
        )
        pad = finger.add_geom(
            name=name,
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[fx / 2, fy / 2, fz / 2],
            pos=[0.0, side * fy / 2, 0.0],
            mass=FINGER_MASS,
            friction=list(PAD_FRICTION),
            condim=PAD_CONDIM,
            priority=1,  # its friction and condim, not the max of both
        )
        _collides(pad, ROBOT)
        actuator = spec.add_actuator(name=name, target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        actuator.set_to_position(kp=GRIP_STIFFNESS)  # damped by the joint: FINGER_SPEED
        actuator.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        actuator.forcerange = [-force, force]
        actuator.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        actuator.ctrlrange = [GRIP_CLOSED, gripper.max_opening / 2]
    spec.add_equality(
        type=mujoco.mjtEq.mjEQ_JOINT, name1=FINGERS[0], name2=FINGERS[1], objtype=mujoco.mjtObj.mjOBJ_JOINT
    )
    spec.add_sensor(
        name="ft_force", type=mujoco.mjtSensor.mjSENS_FORCE, objtype=mujoco.mjtObj.mjOBJ_SITE, objname=FT_SITE
    )
    spec.add_sensor(
        name="ft_torque", type=mujoco.mjtSensor.mjSENS_TORQUE, objtype=mujoco.mjtObj.mjOBJ_SITE, objname=FT_SITE
    )
    return hand


def _static(spec: mujoco.MjSpec, obj: SceneObject) -> None:
    """A scene object where the scene puts it, fixed to the world: a primitive where MuJoCo has
    one (the same centre and axes as :func:`~shokunin.skills.geometry.meshes.shape_mesh`'s),
    else the shape's mesh (MuJoCo collides with its convex hull, and draws the mesh)."""
    geom = spec.worldbody.add_geom(name=obj.name, friction=list(OBJECT_FRICTION))
    geom.pos, geom.quat = _pose(obj.pose)
    _shape(spec, geom, obj.name, obj.shape)
    _collides(geom, STATIC)


def _shape(spec: mujoco.MjSpec, geom: mujoco.MjsGeom, name: str, shape) -> None:
    size = shape.size
    if shape.kind == "box":
        geom.type, geom.size = mujoco.mjtGeom.mjGEOM_BOX, [size["x"] / 2, size["y"] / 2, size["z"] / 2]
    elif shape.kind == "cylinder":
        geom.type, geom.size = mujoco.mjtGeom.mjGEOM_CYLINDER, [size["radius"], size["length"] / 2, 0.0]
    elif shape.kind == "sphere":
        geom.type, geom.size = mujoco.mjtGeom.mjGEOM_SPHERE, [size["radius"], 0.0, 0.0]
    else:
        _mesh_geom(spec, geom, name, shape_mesh(shape))


def _mesh_geom(spec: mujoco.MjSpec, geom: mujoco.MjsGeom, name: str, mesh: Mesh) -> None:
    vertices, triangles = mesh
    spec.add_mesh(name=name, uservert=np.asarray(vertices, float).ravel(), userface=np.asarray(triangles).ravel())
    geom.type, geom.meshname = mujoco.mjtGeom.mjGEOM_MESH, name


def _pen(spec: mujoco.MjSpec, pen: Pen) -> None:
    """A pen, free where the scene lays it: its body a cylinder, its tip a cone (a mesh: its hull
    is the cone), PEN_MASS between them by volume; the body's frame is the pen's (tip at the
    origin, +z along the body)."""
    body = spec.worldbody.add_body(name=pen.name)
    body.pos, body.quat = _pose(pen.pose)
    body.add_freejoint(name=pen.name)
    shaft = pen.length - pen.tip_length
    tip_share = (pen.tip_length / 3) / (pen.tip_length / 3 + shaft)
    cylinder = body.add_geom(
        name=pen.name,
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[pen.radius, shaft / 2, 0.0],
        pos=[0.0, 0.0, pen.tip_length + shaft / 2],
        mass=PEN_MASS * (1 - tip_share),
        friction=list(OBJECT_FRICTION),
    )
    _collides(cylinder, LOOSE)
    if pen.tip_length > 0:
        angles = np.linspace(0.0, 2 * np.pi, 24, endpoint=False)
        rim = np.column_stack([pen.radius * np.cos(angles), pen.radius * np.sin(angles), np.full(24, pen.tip_length)])
        cone = f"{pen.name}_tip"
        spec.add_mesh(name=cone, uservert=np.vstack([[0.0, 0.0, 0.0], rim]).ravel())  # no faces: its hull
        tip = body.add_geom(
            name=cone,
            type=mujoco.mjtGeom.mjGEOM_MESH,
            meshname=cone,
            mass=PEN_MASS * tip_share,
            friction=list(OBJECT_FRICTION),
        )
        _collides(tip, LOOSE)
        tip.solref, tip.solimp = list(TIP_SOLREF), list(TIP_SOLIMP)
        tip.friction, tip.priority = list(TIP_FRICTION), TIP_PRIORITY


def _part(spec: mujoco.MjSpec, part: Part) -> None:
    """A scan cell's workpiece, its centre at ``at``: free when handed over (its pose in the hand
    is the driver's to set), a mocap body when placed (it stands still where it is put). MuJoCo
    draws its mesh; a thin plate collides as its tiles (:func:`_tiles`), a solid part as its
    mesh's convex hull."""
    from shokunin.skills.geometry.meshes import as_mesh
    from shokunin.skills.scan import plates

    plate = plates.part(part.part, part.scale)
    body = spec.worldbody.add_body(name=part.name, pos=list(part.at), mocap=not part.held)
    if part.held:
        body.add_freejoint(name=part.name)
    geom = body.add_geom(name=part.name, mass=PART_MASS, friction=list(OBJECT_FRICTION))
    _mesh_geom(spec, geom, part.name, as_mesh(plate.mesh))
    _collides(geom, LOOSE)
    if plate.midsurface is None:
        return
    geom.contype = geom.conaffinity = 0
    for k, (centre, rotation, size) in enumerate(_tiles(plate.midsurface, plate.thickness)):
        tile = body.add_geom(
            name=f"{part.name}_tile_{k}",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=list(size),
            mass=0.0,  # the mesh carries the plate's mass and inertia
            group=TILE_GROUP,
            friction=list(OBJECT_FRICTION),
        )
        tile.pos, tile.quat = _pose(pin.SE3(rotation, centre))
        _collides(tile, LOOSE)


def _tiles(midsurface, thickness: float) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """A thin plate's surface as boxes of its thickness, each over a patch of its mid-surface
    about PLATE_TILE across (its triangles clustered by their centres): centre, rotation (z along
    the patch's normal, x along its length) and half sizes. They overlap their neighbours a little
    and bridge a ring's hole where a patch spans one."""
    from scipy.cluster.vq import kmeans2

    vertices, triangles = np.asarray(midsurface.vertices), np.asarray(midsurface.triangles)
    normals = np.asarray(midsurface.vertex_normals)
    centres = vertices[triangles].mean(axis=1)
    count = max(1, round(midsurface.get_surface_area() / PLATE_TILE**2))
    _, label = kmeans2(centres, count, minit="++", seed=0)
    tiles = []
    for k in np.unique(label):
        corners = np.unique(triangles[label == k])
        points = vertices[corners]
        normal = normals[corners].sum(axis=0)
        normal /= np.linalg.norm(normal)
        flat = points - points.mean(axis=0)
        flat -= np.outer(flat @ normal, normal)
        along = np.linalg.svd(flat, full_matrices=False)[2][0]
        rotation = np.column_stack([along, np.cross(normal, along), normal])
        local = points @ rotation
        low, high = local.min(axis=0), local.max(axis=0)
        middle = (low + high) / 2
        middle[2] = local[:, 2].mean()
        size = np.array([(high[0] - low[0]) / 2, (high[1] - low[1]) / 2, thickness / 2])
        tiles.append((rotation @ middle, rotation, size))
    return tiles


def _rollers(spec: mujoco.MjSpec, machine: pin.SE3, machine_model: Bender) -> None:
    """The machine's rollers standing on its plate at ``machine`` (world_T_machine), as the native camera
    sees them (:func:`~shokunin.drivers.world.roller_meshes`): the centre roller and the die fixed, the
    bending roller on a mocap body the driver host turns with the drive, at its homed zero here."""
    for name, (centre, radius) in machine_model.rollers(0.0).items():
        pose = machine * pin.SE3(np.eye(3), np.array([*centre, PILLAR_HEIGHT / 2]))
        parent = spec.worldbody
        if name == "bending roller":
            parent = spec.worldbody.add_body(name=BENDING_ROLLER, mocap=True)
            parent.pos, parent.quat = _pose(pose)
            pose = pin.SE3.Identity()
        geom = parent.add_geom(
            name=name.replace(" ", "_"),
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=[radius, PILLAR_HEIGHT / 2, 0.0],
            friction=list(OBJECT_FRICTION),
        )
        geom.pos, geom.quat = _pose(pose)
        _collides(geom, STATIC)


def _wire(spec: mujoco.MjSpec, hand: mujoco.MjsBody, wire: WireStock) -> None:
    """The wire's segments on a massless body on the hand (moving with it, they touch its pads without a
    lag; laid where the wire lies each step): capsules of WIRE_SEGMENT at most, its radius, paired
    with the pads alone, frictionless."""
    body = hand.add_body(name=WIRE)
    count = int(np.ceil(wire.length / WIRE_SEGMENT - 1e-9))
    for k in range(count):
        geom = body.add_geom(
            name=f"{WIRE}_{k}",
            type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            size=[wire.diameter / 2, wire.length / count / 2, 0.0],
            mass=0.0,
            contype=0,
            conaffinity=0,
        )
        for pad in FINGERS:
            spec.add_pair(geomname1=pad, geomname2=geom.name, condim=1, solref=list(SOLREF), solimp=list(SOLIMP))


def _block(spec: mujoco.MjSpec, k: int, height: float) -> None:
    """The k-th `blocked` fault's block, ``height`` (m) above the surface it is put on, on a mocap
    body parked under the floor (its frame the box's centre: x its face's normal, z up)."""
    body = spec.worldbody.add_body(name=f"{BLOCK}{k}", pos=list(PARKED), mocap=True)
    geom = body.add_geom(
        name=f"{BLOCK}{k}",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[BLOCK_DEPTH / 2, BLOCK_WIDTH / 2, height],
        friction=list(OBJECT_FRICTION),
    )
    _collides(geom, STATIC)


def _camera(spec: mujoco.MjSpec, parent: mujoco.MjsBody, camera: Camera, pose: pin.SE3) -> None:
    """The scene's camera at ``pose`` in ``parent``: MuJoCo's camera looks along its -z, y up,
    the scene's along z, y down (a half turn about x between them); its intrinsics in pixels."""
    view = parent.add_camera(name=CAMERA)
    view.pos, view.quat = _pose(pose * pin.SE3(np.diag([1.0, -1.0, -1.0]), np.zeros(3)))
    view.resolution = [camera.width, camera.height]
    view.fovy = float(np.degrees(2 * np.arctan(camera.height / 2 / camera.fy)))
    if not (
        np.isclose(camera.fx, camera.fy)
        and np.isclose(camera.cx, camera.width / 2)
        and np.isclose(camera.cy, camera.height / 2)
    ):
        view.sensor_size = [camera.width, camera.height]  # in pixels as the rest (not yet checked against the ray cast)
        view.focal_pixel = [camera.fx, camera.fy]
        view.principal_pixel = [camera.cx - camera.width / 2, camera.cy - camera.height / 2]
    spec.visual.global_.offwidth = max(spec.visual.global_.offwidth, camera.width)
    spec.visual.global_.offheight = max(spec.visual.global_.offheight, camera.height)


def _collides(geom: mujoco.MjsGeom, kind: int) -> None:
    """Whom the geom touches (``kind``: ROBOT, STATIC or LOOSE), stiffly (SOLREF, SOLIMP)."""
    geom.contype, geom.conaffinity = kind, COLLIDES[kind]
    geom.solref, geom.solimp = list(SOLREF), list(SOLIMP)


def _ids(model: mujoco.MjModel, scene: Scene, joints: tuple[str, ...], blocks: int) -> CellIds:
    def ids(kind, names):
        return np.array([mujoco.mj_name2id(model, kind, name) for name in names], dtype=int)

    arm = ids(mujoco.mjtObj.mjOBJ_JOINT, joints)
    fingers = ids(mujoco.mjtObj.mjOBJ_JOINT, FINGERS)
    force, torque = ids(mujoco.mjtObj.mjOBJ_SENSOR, ("ft_force", "ft_torque"))
    loose = [pen.name for pen in scene.pens] + ([scene.part.name] if scene.part is not None else [])
    return CellIds(
        arm_joints=joints,
        arm_qpos=model.jnt_qposadr[arm],
        arm_dofs=model.jnt_dofadr[arm],
        arm_actuators=ids(mujoco.mjtObj.mjOBJ_ACTUATOR, joints),
        finger_qpos=model.jnt_qposadr[fingers],
        finger_actuators=ids(mujoco.mjtObj.mjOBJ_ACTUATOR, FINGERS),
        pads=ids(mujoco.mjtObj.mjOBJ_GEOM, FINGERS),
        hand=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, HAND),
        ft_site=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, FT_SITE),
        force=int(model.sensor_adr[force]),
        torque=int(model.sensor_adr[torque]),
        tcp_site=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, TCP_SITE),
        bodies={name: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name) for name in loose},
        camera=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, CAMERA),
        wire=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, WIRE),
        wire_geoms=np.flatnonzero(model.geom_bodyid == mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, WIRE)),
        bending_roller=int(model.body_mocapid[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, BENDING_ROLLER)])
        if scene.machine is not None
        else -1,
        blocks=model.body_mocapid[ids(mujoco.mjtObj.mjOBJ_BODY, [f"{BLOCK}{k}" for k in range(blocks)])],
    )


def _se3(pos, quat) -> pin.SE3:
    """MuJoCo's position and quaternion (w, x, y, z) as a pose."""
    w, x, y, z = quat
    return pin.SE3(pin.Quaternion(w, x, y, z).normalized().matrix(), np.array(pos, dtype=float))


def _pose(pose: pin.SE3) -> tuple[list[float], list[float]]:
    """A pose as MuJoCo's position and quaternion (w, x, y, z)."""
    q = pin.Quaternion(pose.rotation)
    return list(pose.translation), [q.w, q.x, q.y, q.z]
