"""Scenes: the robot cell as a YAML file — robot, objects, pens, camera, named regions.

A scene file says what the cell holds and where; planners build their collision world from it,
and the simulated drivers their *true* world (which the ``scene`` faults make differ from what
the planners are given). Lengths are metres unless the file says ``units: mm``; angles in
``rpy`` are degrees (roll, pitch, yaw about fixed x, y, z). The robot's base is the world origin
unless its ``base`` says otherwise; an arm of your own is named by its URDF and SRDF
(:class:`RobotSchema`). Problems are reported like a tree file's: every one, with file, line and column. The file's
schema is :class:`SceneFile`.

```yaml
scene: cylinder
units: mm
robot: {arm: ur3, gripper: {opening: 50}}
objects:
  - {name: table, box: [1200, 1200, 20], pose: {xyz: [0, 0, -10]}}
  - {name: surface, cylinder: {radius: 50, length: 50}, pose: {xyz: [360, 0, 25]}, role: surface}
pens:
  - {name: black, length: 140, radius: 5, tip_length: 15, pose: {xyz: [200, -250, 9], rpy: [-90, 0, 0]}}
camera: {width: 1032, height: 772, fx: 1100, fy: 1100, cx: 516, cy: 386, pose: {xyz: [360, 0, 600], rpy: [180, 0, 0]}}
regions:
  pen_tray: {box: [160, 200, 50], pose: {xyz: [200, -250, 25]}}
```

A scan cell names its workpiece instead: ``held: {name: plate, part: cfp:0, material:
shiny_metal, at: {xyz: [450, 0, 350]}}`` is in the gripper at the start, held by one end, its
centre at ``at`` (handed over: the NBC cell); ``placed:`` with the same keys stands still, its
centre at ``at`` (the NBV cell, whose camera rides on the hand: ``camera: {..., mount: tcp}``, its
``pose`` then tcp_T_camera). ``part`` is a synthetic test plate (``cfp:K``, ``clap:K``) or a mesh
file (``.stl``, ``.ply``, ``.obj``, with ``scale``); ``material`` how it looks to the camera
(:data:`~shokunin.skills.geometry.scanner.MATERIALS`; matte if none).

A bend cell has a machine (an object of role ``machine``, a box: its top face is the machine's
plate, :func:`machine_frame`) and a wire, ``wire: {name: wire, material: steel, diameter: 2.9,
length: 350, pose: {xyz: [150, -250, 41.45], rpy: [0, 0, -90]}}``: straight, lying where an operator left it for the
robot, its frame at ``pose`` (its start at the origin, along +y); its ``material`` (``steel`` or
``aluminium``) fixes how it springs back (:mod:`shokunin.drivers.wire`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Annotated, Any, Literal
from xml.etree import ElementTree

import numpy as np
from pydantic import AfterValidator, Field, PrivateAttr, ValidationInfo, field_validator, model_validator
from pydantic_core import ErrorDetails, PydanticCustomError

from shokunin import lazy
from shokunin.runtime.document import Item, read_yaml
from shokunin.runtime.errors import LoadError, Location, Problem
from shokunin.runtime.loader import PACKAGE_DIR, display_path
from shokunin.runtime.problems import suggest
from shokunin.schema import KEY_ERRORS, Schema, check, error_at, fields_of, place, walk, worded
from shokunin.skills.geometry.camera import Camera  # the scene's camera: pose world_T_camera, z ahead, x right, y down
from shokunin.skills.geometry.meshes import sphere_cap_mesh  # a cap's mesh (its collision geometry); tests read it here
from shokunin.skills.motion.robot import ARMS as ARM_SPECS
from shokunin.skills.motion.robot import ArmSpec, Placement, locate

pin = lazy.load("pinocchio")

SCENES = PACKAGE_DIR / "scenes"
UNITS = {"m": 1.0, "mm": 0.001}
ROLES = ("obstacle", "surface", "machine")
WIRE_MATERIALS = ("steel", "aluminium")
ENGINES = ("native", "mujoco")  # the simulated cell's physics: shokunin's own models, or MuJoCo (docs/engines.md)
SHAPES = ("box", "cylinder", "sphere", "sphere_cap", "mesh")
ARMS = tuple(ARM_SPECS)
OWN_ARM = ("srdf", "tcp", "locked_joints", "dropped_geometry")  # what only an arm of your own takes


@dataclass(frozen=True)
class Shape:
    kind: str  # box, cylinder, sphere, sphere_cap or mesh
    size: dict[
        str, Any
    ]  # m: box {x, y, z}; cylinder {radius, length}; sphere {radius}; sphere_cap {radius, height}; mesh {file, scale}


@dataclass(frozen=True)
class SceneObject:
    name: str
    shape: Shape
    pose: pin.SE3  # world pose of the shape's centre (a cap's base centre, a mesh's origin)
    role: str = "obstacle"


@dataclass(frozen=True)
class Pen:
    """A pen: a cylinder with a conical tip; its frame has the origin at the tip, +z along the body."""

    name: str
    length: float
    radius: float
    tip_length: float
    pose: pin.SE3


PART_KINDS = ("cfp", "clap")  # the synthetic test plates a ``part`` may name (shokunin.skills.scan.plates)
PART_FILES = (".stl", ".ply", ".obj")
PART_SIZE = (0.01, 0.4)  # m: a part's largest extent: a key region is 10 mm; the camera sees 0.28 × 0.38 m at 0.4 m


@dataclass(frozen=True)
class Part:
    """A scan cell's workpiece: handed to the robot (in the gripper at the start) or placed in
    the cell (standing still, the camera on the hand)."""

    name: str
    part: str  # "cfp:K", "clap:K" or a mesh file's absolute path
    scale: float = 1.0  # a mesh file's units to metres
    material: str = ""  # shokunin.skills.geometry.scanner.MATERIALS; "": matte
    at: np.ndarray = field(default_factory=lambda: np.zeros(3))  # m: where its centre is at the start
    held: bool = True  # in the gripper (NBC), or placed (NBV)

    @property
    def solid(self) -> bool:
        """A mesh file's part is a solid whose every face counts; a test plate is its mid-surface."""
        return self.part.partition(":")[0] not in PART_KINDS


def check_part(part: str, where: str, base: Path | None = None, scale: float = 1.0) -> str:
    """A ``part`` as a Part keeps it (a mesh file as an absolute path); LoadError naming
    ``where`` it was given when it is neither a test plate nor a mesh file that exists, parses
    and, in units of ``scale`` m, fits the scan cells (:func:`check_part_size`)."""
    kind, _, index = part.partition(":")
    if kind in PART_KINDS:
        if not index.isdigit():
            raise LoadError.single(where, f"a test plate is {kind}:K with K a whole number ≥ 0, got {part!r}")
        return f"{kind}:{int(index)}"
    path = Path(part) if base is None or Path(part).is_absolute() else base / part
    if path.suffix.lower() not in PART_FILES:
        raise LoadError.single(where, f"a part is cfp:K, clap:K or a mesh file ({', '.join(PART_FILES)}), got {part!r}")
    if not path.is_file():
        raise LoadError.single(where, f"no such mesh file: {part}")
    check_part_size(path, where, scale)
    return str(path.resolve())


def check_part_size(path: Path, where: str, scale: float) -> None:
    """LoadError unless the mesh file has triangles and its largest extent, times ``scale``, is
    within PART_SIZE: a part in millimetres taken for metres (180 mm read as 180 m) would
    otherwise fail at the handover, naming no units."""
    if (wrong := mesh_problem(path, scale, PART_SIZE, "a scan cell takes a part")) is not None:
        raise LoadError.single(where, f"{path.name}: {wrong}")


@dataclass(frozen=True)
class WireStock:
    """A bend cell's wire, straight at the start, lying at ``pose`` (its start, along its y)."""

    name: str
    material: str  # WIRE_MATERIALS: how it springs back
    diameter: float  # m
    length: float  # m
    pose: pin.SE3


@dataclass
class Scene:
    id: str
    file: Path
    arm: ArmSpec = ARM_SPECS["ur3"]  # the arm on the cell's base (shokunin.skills.motion.robot)
    gripper_opening: float = 0.05
    gripper_force: float = 60.0  # N: the grip's force (MuJoCo's fingers; the native gripper holds kinematically)
    objects: list[SceneObject] = field(default_factory=list)
    pens: list[Pen] = field(default_factory=list)
    camera: Camera | None = None
    regions: dict[str, SceneObject] = field(default_factory=dict)
    part: Part | None = None
    camera_on_tcp: bool = False  # the camera rides on the hand: its pose is tcp_T_camera
    wire: WireStock | None = None  # a bend cell's wire, in the hand at the start
    engine: str = "native"  # whose physics the simulated drivers step: one of ENGINES

    def camera_at(self, tcp: pin.SE3) -> Camera:
        """The camera where it is with the hand at ``tcp`` (world_T_camera)."""
        return self.camera.at(tcp * self.camera.pose) if self.camera_on_tcp else self.camera

    @property
    def machine(self) -> SceneObject | None:
        """The bending machine (role ``machine``): the cell serves its drive and driver."""
        return next((o for o in self.objects if o.role == "machine"), None)

    @property
    def surface(self) -> SceneObject | None:
        """The object to draw on (role ``surface``), as trees read it: ``{scene.surface}``."""
        return next((o for o in self.objects if o.role == "surface"), None)

    def pen(self, name: str) -> Pen:
        for pen in self.pens:
            if pen.name == name:
                return pen
        raise KeyError(f"scene {self.id!r} has no pen {name!r} (pens: {', '.join(p.name for p in self.pens)})")


def machine_frame(body: SceneObject) -> pin.SE3:
    """The bending machine's frame (:mod:`shokunin.skills.bend.bender`: the centre roller's axis
    on the top plate) on its body, a box standing at ``body.pose``: its top face's centre."""
    return body.pose * pin.SE3(np.eye(3), np.array([0.0, 0.0, body.shape.size["z"] / 2]))


DEFAULT_SCENE = "cylinder"  # the drawing cell of the thesis's cylinder


def resolve_scene(scene: str | Path) -> Path:
    """A scene argument — a path, or the name of a shipped scene — as a file path."""
    path = Path(scene)
    if path.is_file():
        return path.resolve()
    shipped = SCENES / f"{scene}.yaml"
    if shipped.is_file():
        return shipped
    known = ", ".join(sorted(p.stem for p in SCENES.glob("*.yaml")))
    raise LoadError([Problem(Location(str(scene)), "", f"no such scene file, nor a shipped scene (shipped: {known})")])


def check_arm(arm: str, where: str) -> None:
    """LoadError, naming ``where`` it was given, unless ``arm`` is one of ``ARMS``."""
    if arm not in ARMS:
        raise LoadError.single(where, f"unknown arm {arm!r} (expected one of: {', '.join(ARMS)})")


def load_scene(scene: str | Path, arm: str | None = None, part: str | None = None) -> Scene:
    """Read and check a scene file; LoadError lists every problem. ``arm`` puts another of
    ``ARMS`` on the cell's base than the scene names (a tree's ``robot`` parameter), ``part``
    another workpiece in its hand (a tree's ``plate`` parameter; a relative path from here)."""
    if arm is not None:
        check_arm(arm, "robot")
    if part:
        part = check_part(part, "tree parameter 'plate'", Path.cwd())
    path = resolve_scene(scene)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise LoadError([Problem(Location(display_path(path)), "", f"cannot read scene: {exc}")]) from None
    doc = read_yaml(text, display_path(path))
    units = doc.value.get("units") if isinstance(doc.value, dict) else None
    scale = UNITS.get(units.value, 1.0) if units is not None and isinstance(units.value, str) else 1.0
    file, errors = check(SceneFile, doc, {"scale": scale, "folder": path.parent.resolve()})
    problems = [_problem(doc, error) for error in errors] + _second_names(doc)
    if problems:
        raise LoadError(problems)
    loaded = file.build(path)
    if arm is not None:
        loaded.arm = replace(ARM_SPECS[arm], base=loaded.arm.base)
    if part:
        if loaded.part is None:
            raise LoadError.single("tree parameter 'plate'", f"scene {loaded.id!r} has no workpiece to replace")
        loaded.part = replace(loaded.part, part=part, scale=1.0)
    return loaded


def _metres(value: float, info: ValidationInfo) -> float:
    return value * info.context["scale"]


def _within_the_hand(opening: float) -> float:
    if not 0 <= opening <= 0.05:
        raise PydanticCustomError("worded", "must be between 0 and the Hand-E's 50 mm")
    return opening


def _hand_e_force(force: float) -> float:
    if not 20 <= force <= 130:
        raise PydanticCustomError("worded", "must be within the Hand-E's grip force, 20–130 N")
    return force


def _known_material(material: Any) -> Any:
    """How a part looks to the camera: one of the scanner's materials, or "" (matte)."""
    from shokunin.skills.geometry.scanner import MATERIALS

    if material and (not isinstance(material, str) or material not in MATERIALS):
        raise PydanticCustomError("worded", f"unknown material {material!r} ({', '.join(MATERIALS)})")
    return material


Number = worded(Annotated[float, Field(strict=True, allow_inf_nan=False)], "expected a number, got {got}")
Positive = worded(Annotated[Number, Field(gt=0)], "must be positive, got {got}")
Length = Annotated[Number, AfterValidator(_metres)]  # in the file's units, read as metres
Size = Annotated[Positive, AfterValidator(_metres)]


def vector(number: Any) -> Any:
    """3 numbers; one that is none is reported where it is written."""
    three = Annotated[list[number], Field(min_length=3, max_length=3)]
    return worded(three, "expected a list of 3 numbers, got {got}", whole=False)


def listed(entry: Any) -> Any:
    """A list of ``entry`` (objects, pens), each checked on its own."""
    return worded(list[entry], "expected a list", whole=False)


NAMELESS = "needs a 'name' (a string)"
Name = worded(Annotated[str, Field(strict=True, min_length=1)], NAMELESS)


class Pose(Schema):
    xyz: vector(Length) = (0.0, 0.0, 0.0)
    rpy: vector(Number) = (0.0, 0.0, 0.0)  # degrees: roll, pitch, yaw about fixed x, y, z

    def se3(self) -> pin.SE3:
        return self.placement().se3()

    def placement(self) -> Placement:
        return Placement(tuple(self.xyz), tuple(float(angle) for angle in np.radians(self.rpy)))


class Cylinder(Schema):
    radius: Size
    length: Size


class Sphere(Schema):
    radius: Size


class SphereCap(Schema):
    radius: Size
    height: Size

    @model_validator(mode="after")
    def fits_its_sphere(self) -> SphereCap:
        if self.height > 2 * self.radius:
            raise PydanticCustomError("worded", "a cap's height cannot exceed its sphere's diameter")
        return self


class Mesh(Schema):
    file: Any
    scale: Positive = 1.0  # the file's units to metres

    @model_validator(mode="after")
    def readable(self, info: ValidationInfo) -> Mesh:
        """Only a mesh file in the scene's folder (like a tree's subtree files: nothing outside is
        read) that holds a mesh of a cell's size at its scale."""
        folder = info.context["folder"]
        file = (folder / str(self.file)).resolve()
        if not file.is_relative_to(folder):
            wrong = f"mesh file {self.file} is outside the scene's folder {folder}"
        elif not file.is_file():
            wrong = f"mesh file not found: {self.file}"
        elif (problem := mesh_problem(file, self.scale)) is not None:
            wrong = f"{self.file}: {problem}"
        else:
            self.file = file
            return self
        raise PydanticCustomError("worded", wrong, {"at": ("file",)})


class Placed(Schema):
    """A shape at a pose: exactly one of the shapes (a region; an object has a name and a role)."""

    name: Any = None
    pose: Pose = Pose()
    box: vector(Size) = None
    cylinder: Cylinder = None
    sphere: Sphere = None
    sphere_cap: SphereCap = None
    mesh: Mesh = None

    @model_validator(mode="before")
    @classmethod
    def one_shape(cls, value: Any) -> Any:
        if isinstance(value, dict) and sum(kind in value for kind in SHAPES) != 1:
            raise PydanticCustomError("worded", f"needs exactly one shape: {', '.join(SHAPES)}")
        return value

    def shape(self) -> Shape:
        kind = next(kind for kind in SHAPES if getattr(self, kind) is not None)
        size = getattr(self, kind)
        return Shape(kind, dict(zip("xyz", size)) if kind == "box" else dict(size))

    def as_object(self, name: str, role: str) -> SceneObject:
        return SceneObject(name, self.shape(), self.pose.se3(), role)


class ObjectSchema(Placed):
    name: Name
    role: worded(Literal[ROLES], f"expected one of {', '.join(ROLES)}, got {{got}}") = "obstacle"

    @model_validator(mode="after")
    def machine_is_a_box(self) -> ObjectSchema:
        if self.role == "machine" and self.box is None:
            kind = self.shape().kind
            raise PydanticCustomError("worded", f"a machine's body is a box (its top is the plate), got a {kind}")
        return self


class PenSchema(Schema):
    name: Name
    length: Size
    radius: Size
    tip_length: Size = 0.0
    pose: Pose = Pose()

    @field_validator("tip_length")
    @classmethod
    def shorter_than_the_pen(cls, tip: float, info: ValidationInfo) -> float:
        if tip >= info.data.get("length", np.inf):
            raise PydanticCustomError("worded", "must be shorter than the pen")
        return tip


class TcpSchema(Pose):
    """Where the gripper mounts: a URDF frame, and its pose there (z out of the arm)."""

    frame: worded(Annotated[str, Field(strict=True, min_length=1)], "expected a frame's name, got {got}")


class GripperSchema(Schema):
    opening: Annotated[Length, AfterValidator(_within_the_hand)] = 0.05
    force_n: Annotated[Number, AfterValidator(_hand_e_force)] = 60.0  # MuJoCo only: the native grip is kinematic


Names = worded(list[Annotated[str, Field(strict=True)]], "expected a list of names, got {got}")


class RobotSchema(Schema):
    """The arm, with a Hand-E: one of ``ARMS`` by name, or one of your own by its URDF and SRDF
    (paths from the scene's folder, or ``package://``); a built-in arm takes ``base`` and ``home``
    too. Checked as :func:`arm_problem` says."""

    arm: worded(Literal[ARMS], f"unknown arm {{got}} (expected one of: {', '.join(ARMS)})") = None
    urdf: worded(Annotated[str, Field(strict=True)], "expected a file's path, got {got}") = None
    srdf: worded(Annotated[str, Field(strict=True)], "expected a file's path, got {got}") = None
    tcp: worded(Annotated[str, Field(strict=True)], "expected a frame's name, got {got}") | TcpSchema = None
    base: Pose = Pose()
    home: worded(list[Number], "expected a list of joint positions (rad), got {got}") = None
    locked_joints: Names = ()
    dropped_geometry: Names = ()
    gripper: GripperSchema = GripperSchema()
    _spec: ArmSpec = PrivateAttr(default=ARM_SPECS["ur3"])  # the arm, once checked

    @model_validator(mode="after")
    def an_arm_that_loads(self, info: ValidationInfo) -> RobotSchema:
        """``spec``: the arm as an ArmSpec, its files found and checked, else the error at the
        key that is wrong."""
        folder = info.context["folder"]
        if self.urdf is None:
            if own := [key for key in OWN_ARM if getattr(self, key) not in (None, ())]:
                raise error_at(own[0], f"{own[0]!r} is for an arm of your own: name its urdf (or no {own[0]})")
            spec = ARM_SPECS[self.arm or "ur3"]
        elif self.arm is not None:
            raise error_at("arm", "a robot is a built-in arm or a urdf of your own, not both")
        else:
            if self.tcp is None:
                raise error_at("urdf", "an arm of your own needs its tcp: the URDF frame the gripper mounts on")
            paths = {key: getattr(self, key) for key in ("urdf", "srdf") if getattr(self, key) is not None}
            found = {key: locate(path, folder) for key, path in paths.items()}
            if missing := [key for key, path in found.items() if path is None]:
                raise error_at(missing[0], f"{missing[0].upper()} not found: {paths[missing[0]]}")
            tcp = TcpSchema(frame=self.tcp) if isinstance(self.tcp, str) else self.tcp
            spec = ArmSpec(
                Path(found["urdf"]).stem,
                str(found["urdf"]),
                str(found.get("srdf", "")),
                tcp.frame,
                tcp.placement(),
                locked_joints=tuple(self.locked_joints),
                dropped_geometry=tuple(self.dropped_geometry),
            )
        self._spec = replace(
            spec,
            base=self.base.placement(),
            home=tuple(self.home) if self.home is not None else spec.home,
        )
        if (wrong := arm_problem(self._spec)) is not None:
            raise error_at(*wrong)
        return self


class CameraSchema(Schema):
    width: worded(Annotated[Positive, Field(multiple_of=1)], "must be a whole number of pixels, got {got}")
    height: worded(Annotated[Positive, Field(multiple_of=1)], "must be a whole number of pixels, got {got}")
    fx: Positive
    fy: Positive
    cx: Number
    cy: Number
    pose: Pose = Pose()
    mount: worded(Literal["tcp"], "a camera is fixed (no mount) or on the tcp, got {got}") = None

    def camera(self) -> Camera:
        return Camera(int(self.width), int(self.height), self.fx, self.fy, self.cx, self.cy, self.pose.se3())


class At(Schema):
    xyz: vector(Length)


class PartSchema(Schema):
    name: Name
    part: Any
    scale: Positive = 1.0  # a mesh file's units to metres
    material: Annotated[Any, AfterValidator(_known_material)] = ""  # "": matte
    at: At

    @model_validator(mode="after")
    def part_fits(self, info: ValidationInfo) -> PartSchema:
        """A test plate, or a mesh file that fits the scan cells at its scale (:func:`check_part`)."""
        try:
            self.part = check_part(str(self.part), "", info.context["folder"], self.scale)
        except LoadError as exc:
            raise error_at("part", exc.problems[0].message) from None
        return self


class WireSchema(Schema):
    name: Name
    material: worded(Literal[WIRE_MATERIALS], f"expected one of {', '.join(WIRE_MATERIALS)}, got {{got}}")
    diameter: Size
    length: Size
    pose: Pose


class SceneFile(Schema):
    """A scene file. Lengths are in its ``units``, read as metres (the validation's ``scale``)."""

    scene: Any
    units: worded(Literal["m", "mm"], "expected m or mm, got {got}") = "m"
    robot: RobotSchema = RobotSchema.model_construct()  # none named: the ur3 (checked: a built-in loads)
    objects: listed(ObjectSchema) = ()
    pens: listed(PenSchema) = ()
    camera: CameraSchema = None
    regions: worded(dict[Any, Placed], "expected a mapping of region names to shapes and poses", whole=False) = {}
    held: PartSchema = None
    placed: PartSchema = None
    wire: WireSchema = None
    engine: worded(Literal[ENGINES], f"expected one of {', '.join(ENGINES)}, got {{got}}") = "native"

    @model_validator(mode="after")
    def one_workpiece_and_a_machine_for_a_wire(self) -> SceneFile:
        if self.held is not None and self.placed is not None:
            raise error_at("placed", "a scene's workpiece is either held or placed, not both")
        if self.wire is not None and not any(o.role == "machine" for o in self.objects):
            raise error_at("wire", "a wire is bent in a machine: the scene has no object of role machine")
        return self

    def build(self, path: Path) -> Scene:
        part = self.held or self.placed
        wire = self.wire
        return Scene(
            self.scene if isinstance(self.scene, str) else path.stem,
            path,
            self.robot._spec,
            self.robot.gripper.opening,
            self.robot.gripper.force_n,
            [o.as_object(o.name, o.role) for o in self.objects],
            [Pen(p.name, p.length, p.radius, p.tip_length, p.pose.se3()) for p in self.pens],
            self.camera.camera() if self.camera is not None else None,
            {str(name): region.as_object(str(name), "region") for name, region in self.regions.items()},
            part
            and Part(part.name, part.part, part.scale, part.material, np.array(part.at.xyz), held=part is self.held),
            self.camera is not None and self.camera.mount == "tcp",
            wire and WireStock(wire.name, wire.material, wire.diameter, wire.length, wire.pose.se3()),
            self.engine,
        )


def _problem(doc: Item, error: ErrorDetails) -> Problem:
    """A scene error in the file's words, at its place, with the path of what it is about."""
    loc, kind = tuple(error["loc"]), error["type"]
    if loc[-1:] == ("name",) and (kind == "missing" or error["msg"] == NAMELESS):  # said at what it names
        return Problem(walk(doc, loc[:-1]).loc, _where(loc[:-1]), NAMELESS)
    if kind == "missing":
        return Problem(walk(doc, loc[:-1]).loc, _where(loc[:-1]), f"missing {loc[-1]!r}")
    if kind in KEY_ERRORS:
        allowed = fields_of(SceneFile, loc[:-1])
        return Problem(place(doc, error), _where(loc[:-1]), f"unknown key {loc[-1]!r}{suggest(str(loc[-1]), allowed)}")
    if kind in ("model_type", "model_attributes_type"):
        allowed = ", ".join(fields_of(SceneFile, loc))
        return Problem(place(doc, error), _where(loc), f"expected a mapping with {allowed}")
    return Problem(place(doc, error), _where(loc), error["msg"])


def _where(loc: tuple[Any, ...]) -> str:
    """An error's path, ``objects[2].mesh``: a number's index in its vector is left out (its
    place says which), an entry's of ``objects`` or ``pens`` not."""
    where = ""
    for index, step in enumerate(loc):
        if not isinstance(step, int):
            where += f".{step}" if where else str(step)
        elif index == 1:
            where += f"[{step}]"
    return where


def _second_names(doc: Item) -> list[Problem]:
    """Names given twice: objects, pens, the workpiece and the wire share one namespace, a rule
    across entries that is checked as written, so that it is reported with every other problem."""
    top = doc.value if isinstance(doc.value, dict) else {}
    named = []
    for key in ("objects", "pens"):
        if key in top and isinstance(top[key].value, list):
            named += [(f"{key}[{index}]", entry) for index, entry in enumerate(top[key].value)]
    named += [(key, top[key]) for key in ("held", "placed", "wire") if key in top]
    seen: set[str] = set()
    problems = []
    for where, entry in named:
        name = entry.value.get("name") if isinstance(entry.value, dict) else None
        if name is None or not isinstance(name.value, str) or not name.value:
            continue
        if name.value in seen:
            problems.append(Problem(name.loc, where, f"a second object named {name.value!r}"))
        seen.add(name.value)
    return problems


def arm_problem(spec: ArmSpec) -> tuple[str, str] | None:
    """What is wrong with an arm, as (the spec's field, what), or None: each file there and
    readable, each mesh its URDF names found (Pinocchio would stop at the first, saying less),
    the flange a frame of it, the home one position per joint within the limits."""
    urdf, srdf = locate(spec.urdf, None), locate(spec.srdf, None) if spec.srdf else None
    if urdf is None:
        return "urdf", f"URDF not found: {spec.urdf}"
    try:
        meshes = [m.get("filename", "") for m in ElementTree.parse(urdf).getroot().iter("mesh")]
        model = pin.buildModelFromUrdf(str(urdf))
    except (ElementTree.ParseError, ValueError) as exc:
        return "urdf", f"{urdf.name} is not a URDF that can be read: {exc}"
    if missing := [m for m in meshes if locate(m, urdf.parent) is None]:
        return "urdf", f"{urdf.name} names {len(missing)} mesh file(s) not found: {', '.join(missing[:3])}"
    if srdf is None:
        return "srdf", f"SRDF not found: {spec.srdf}" if spec.srdf else "no SRDF given (the pairs that never collide)"
    try:
        ElementTree.parse(srdf)
    except ElementTree.ParseError as exc:
        return "srdf", f"{srdf.name} is not XML that can be read: {exc}"
    frames = [frame.name for frame in model.frames]
    if spec.flange not in frames:
        return "tcp", f"no frame {spec.flange!r} in {urdf.name}{suggest(spec.flange, frames)}"
    joints = list(model.names)
    if unknown := [name for name in spec.locked_joints if name not in joints]:
        return "locked_joints", f"no joint {unknown[0]!r} in {urdf.name}{suggest(unknown[0], joints)}"
    locked = [model.getJointId(name) for name in spec.locked_joints]
    model = pin.buildReducedModel(model, locked, pin.neutral(model))
    home = np.array(spec.home) if spec.home else pin.neutral(model)
    if len(home) != model.nq:
        return "home", f"{len(home)} joint positions for the arm's {model.nq} joints"
    outside = [i for i, q in enumerate(home) if not model.lowerPositionLimit[i] <= q <= model.upperPositionLimit[i]]
    if outside:
        i = outside[0]
        low, high = model.lowerPositionLimit[i], model.upperPositionLimit[i]
        where = "the neutral configuration" if not spec.home else "home"
        return "home", f"{where} puts {model.names[i + 1]} at {home[i]:.4g} rad, outside its {low:.4g}…{high:.4g}"
    return None


MESH_FILES = (".stl", ".ply", ".obj", ".off")  # what Open3D reads as triangle meshes
MAX_MESH_EXTENT = 5.0  # m: an object larger than this stands in no cell: its file's units are not metres


def mesh_problem(
    path: Path, scale: float, size: tuple[float, float] = (0.0, MAX_MESH_EXTENT), holds: str = "a cell holds an object"
) -> str | None:
    """What is wrong with a mesh file a scene or a tree names, or None: not a mesh by its name,
    nothing read from it (said without quoting it: it may be any file), or a largest extent, at
    ``scale``, outside ``size`` (m; a file in millimetres read as metres), with the scale that
    would fit it."""
    import open3d as o3d

    from shokunin.skills.geometry.meshes import read_mesh

    if path.suffix.lower() not in MESH_FILES:
        return f"not a mesh file ({', '.join(MESH_FILES)})"
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):  # its own words on a bad file
        vertices, triangles = read_mesh(path)
    if len(triangles) == 0:
        return "no triangles could be read from it (not a mesh, or empty)"
    if not np.all(np.isfinite(vertices)):
        return "it has vertices that are not finite"
    extent = (vertices.max(axis=0) - vertices.min(axis=0)) * scale
    low, high = size
    if low < extent.max() <= high:
        return None
    fits = [s for s in (1.0, 0.001, 0.01, 0.0254) if low < extent.max() / scale * s <= high]
    return (
        f"it is {' × '.join(f'{e:.4g}' for e in extent)} m at scale {scale:g}; {holds} {low:g}–{high:g} m across: "
        f"give its units with scale{f' {fits[0]:g}' if fits else ''} (0.001 for millimetres)"
    )


def collision_shape(shape: Shape):
    """The coal geometry of a scene shape."""
    from shokunin.skills.motion import collision

    if shape.kind == "box":
        return collision.box([shape.size["x"], shape.size["y"], shape.size["z"]])
    if shape.kind == "cylinder":
        return collision.cylinder(shape.size["radius"], shape.size["length"])
    if shape.kind == "sphere":
        return collision.sphere(shape.size["radius"])
    if shape.kind == "sphere_cap":
        return collision.mesh(*sphere_cap_mesh(shape.size["radius"], shape.size["height"]))
    return collision.mesh_file(shape.size["file"], shape.size["scale"])


def collision_world(scene: Scene, robot=None):
    """A planner's collision world of the scene: every object and every pen (a cylinder of its
    full length, the tip included) as fixed scene geometry."""
    from shokunin.skills.motion.collision import CollisionWorld, cylinder
    from shokunin.skills.motion.robot import Robot

    world = CollisionWorld(robot if robot is not None else Robot(scene.arm, opening=scene.gripper_opening))
    for obj in scene.objects:
        world.add(obj.name, collision_shape(obj.shape), obj.pose)
    for pen in scene.pens:
        world.add(
            pen.name,
            cylinder(pen.radius, pen.length),
            pen.pose * pin.SE3(np.eye(3), np.array([0.0, 0.0, pen.length / 2])),
        )
    return world
