"""Scenes: the robot cell as a YAML file — robot, objects, pens, camera, named regions.

A scene file says what the cell holds and where; planners build their collision world from it,
and the simulated drivers their *true* world (which the ``scene`` faults make differ from what
the planners are given). Lengths are metres unless the file says ``units: mm``; angles in
``rpy`` are degrees (roll, pitch, yaw about fixed x, y, z). The robot's base is the world origin.
Problems are reported like a tree file's: every one, with file, line and column.

```yaml
scene: cylinder
units: mm
robot: {arm: ur3, gripper_opening: 50}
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

import difflib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from shokunin import lazy
from shokunin.runtime.document import Item, read_yaml
from shokunin.runtime.errors import LoadError, Location, Problem
from shokunin.runtime.loader import PACKAGE_DIR, display_path
from shokunin.skills.geometry.camera import Camera  # the scene's camera: pose world_T_camera, z ahead, x right, y down

pin = lazy.load("pinocchio")

SCENES = PACKAGE_DIR / "scenes"
UNITS = {"m": 1.0, "mm": 0.001}
ROLES = ("obstacle", "surface", "machine")
WIRE_MATERIALS = ("steel", "aluminium")
SHAPES = ("box", "cylinder", "sphere", "sphere_cap", "mesh")
ARMS = ("ur3", "xarm7", "panda")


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
    arm: str = "ur3"
    gripper_opening: float = 0.05
    objects: list[SceneObject] = field(default_factory=list)
    pens: list[Pen] = field(default_factory=list)
    camera: Camera | None = None
    regions: dict[str, SceneObject] = field(default_factory=dict)
    part: Part | None = None
    camera_on_tcp: bool = False  # the camera rides on the hand: its pose is tcp_T_camera
    wire: WireStock | None = None  # a bend cell's wire, in the hand at the start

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
    loaded = _SceneReader(path).read(read_yaml(text, display_path(path)))
    if arm is not None:
        loaded.arm = arm
    if part:
        if loaded.part is None:
            raise LoadError.single("tree parameter 'plate'", f"scene {loaded.id!r} has no workpiece to replace")
        loaded.part = replace(loaded.part, part=part, scale=1.0)
    return loaded


class _SceneReader:
    def __init__(self, path: Path):
        self.path = path
        self.problems: list[Problem] = []
        self.scale = 1.0

    def problem(self, item: Item, where: str, message: str) -> None:
        self.problems.append(Problem(item.loc, where, message))

    def fields(
        self, item: Item, where: str, allowed: tuple[str, ...], required: tuple[str, ...] = ()
    ) -> dict[str, Item] | None:
        if not isinstance(item.value, dict):
            self.problem(item, where, f"expected a mapping with {', '.join(allowed)}")
            return None
        for name in item.value:
            if name not in allowed:
                close = difflib.get_close_matches(str(name), allowed, n=1)
                hint = f" (expected {close[0]})" if close else f" (expected one of: {', '.join(allowed)})"
                self.problem(Item(None, item.key_loc(name)), where, f"unknown key {name!r}{hint}")
        for name in required:
            if name not in item.value:
                self.problem(item, where, f"missing {name!r}")
        return {k: v for k, v in item.value.items() if k in allowed}

    def number(self, item: Item, where: str, length: bool = True, positive: bool = False) -> float | None:
        value = item.value
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
            self.problem(item, where, f"expected a number, got {value!r}")
            return None
        if positive and value <= 0:
            self.problem(item, where, f"must be positive, got {value!r}")
            return None
        return float(value) * (self.scale if length else 1.0)

    def vector(
        self, item: Item, where: str, size: int, length: bool = True, positive: bool = False
    ) -> np.ndarray | None:
        if not isinstance(item.value, list) or len(item.value) != size:
            self.problem(item, where, f"expected a list of {size} numbers, got {item.plain()!r}")
            return None
        values = [self.number(v, where, length, positive) for v in item.value]
        return None if any(v is None for v in values) else np.array(values)

    def pose(self, item: Item | None, where: str) -> pin.SE3:
        if item is None:
            return pin.SE3.Identity()
        found = self.fields(item, where, ("xyz", "rpy")) or {}
        xyz = self.vector(found["xyz"], f"{where}.xyz", 3) if "xyz" in found else np.zeros(3)
        rpy = self.vector(found["rpy"], f"{where}.rpy", 3, length=False) if "rpy" in found else np.zeros(3)
        if xyz is None or rpy is None:
            return pin.SE3.Identity()
        return pin.SE3(pin.rpy.rpyToMatrix(*np.radians(rpy)), xyz)

    def shape(self, found: dict[str, Item], where: str, item: Item) -> Shape | None:
        kinds = [k for k in SHAPES if k in found]
        if len(kinds) != 1:
            self.problem(item, where, f"needs exactly one shape: {', '.join(SHAPES)}")
            return None
        kind, spec = kinds[0], found[kinds[0]]
        at = f"{where}.{kind}"
        if kind == "box":
            size = self.vector(spec, at, 3, positive=True)
            return None if size is None else Shape("box", dict(zip("xyz", size)))
        if kind == "mesh":
            mesh = self.fields(spec, at, ("file", "scale"), ("file",))
            if mesh is None or "file" not in mesh:
                return None
            folder = self.path.parent.resolve()
            file = (folder / str(mesh["file"].value)).resolve()
            if not file.is_relative_to(folder):  # like a tree's subtree files: nothing outside is read
                self.problem(mesh["file"], at, f"mesh file {mesh['file'].value} is outside the scene's folder {folder}")
                return None
            if not file.is_file():
                self.problem(mesh["file"], at, f"mesh file not found: {mesh['file'].value}")
                return None
            scale = self.number(mesh["scale"], f"{at}.scale", length=False, positive=True) if "scale" in mesh else 1.0
            if scale is None:
                return None
            if (wrong := mesh_problem(file, scale)) is not None:
                self.problem(mesh["file"], at, f"{mesh['file'].value}: {wrong}")
                return None
            return Shape("mesh", {"file": file, "scale": scale})
        keys = {"cylinder": ("radius", "length"), "sphere": ("radius",), "sphere_cap": ("radius", "height")}[kind]
        sizes = self.fields(spec, at, keys, keys)
        if sizes is None or any(k not in sizes for k in keys):
            return None
        values = {k: self.number(sizes[k], f"{at}.{k}", positive=True) for k in keys}
        if any(v is None for v in values.values()):
            return None
        if kind == "sphere_cap" and values["height"] > 2 * values["radius"]:
            self.problem(spec, at, "a cap's height cannot exceed its sphere's diameter")
            return None
        return Shape(kind, values)

    def placed(
        self, item: Item, where: str, extra: tuple[str, ...] = ()
    ) -> tuple[dict[str, Item], Shape | None, pin.SE3] | None:
        found = self.fields(item, where, ("name", "pose", *SHAPES, *extra))
        if found is None:
            return None
        return found, self.shape(found, where, item), self.pose(found.get("pose"), f"{where}.pose")

    def read(self, doc: Item) -> Scene:
        top = (
            self.fields(
                doc,
                "",
                ("scene", "units", "robot", "objects", "pens", "camera", "regions", "held", "placed", "wire"),
                ("scene",),
            )
            or {}
        )
        if "units" in top:
            if top["units"].value in UNITS:
                self.scale = UNITS[top["units"].value]
            else:
                self.problem(top["units"], "units", f"expected m or mm, got {top['units'].value!r}")
        scene_id = top["scene"].value if "scene" in top and isinstance(top["scene"].value, str) else self.path.stem
        scene = Scene(scene_id, self.path)
        if "robot" in top:
            robot = self.fields(top["robot"], "robot", ("arm", "gripper_opening")) or {}
            if "arm" in robot:
                if robot["arm"].value in ARMS:
                    scene.arm = robot["arm"].value
                else:
                    self.problem(
                        robot["arm"],
                        "robot.arm",
                        f"unknown arm {robot['arm'].value!r} (expected one of: {', '.join(ARMS)})",
                    )
            if "gripper_opening" in robot:
                opening = self.number(robot["gripper_opening"], "robot.gripper_opening")
                if opening is not None and not 0 <= opening <= 0.05:
                    self.problem(
                        robot["gripper_opening"], "robot.gripper_opening", "must be between 0 and the Hand-E's 50 mm"
                    )
                elif opening is not None:
                    scene.gripper_opening = opening
        names: set[str] = set()
        for index, item in enumerate(self.items(top.get("objects"), "objects")):
            placed = self.placed(item, f"objects[{index}]", ("role",))
            if placed is None:
                continue
            found, shape, pose = placed
            name = self.name(found, item, f"objects[{index}]", names)
            role = found["role"].value if "role" in found else "obstacle"
            if role not in ROLES:
                self.problem(
                    found["role"], f"objects[{index}].role", f"expected one of {', '.join(ROLES)}, got {role!r}"
                )
            if role == "machine" and shape is not None and shape.kind != "box":
                self.problem(
                    item, f"objects[{index}]", f"a machine's body is a box (its top is the plate), got a {shape.kind}"
                )
            elif shape is not None and name is not None:
                scene.objects.append(SceneObject(name, shape, pose, role))
        for index, item in enumerate(self.items(top.get("pens"), "pens")):
            where = f"pens[{index}]"
            found = self.fields(
                item, where, ("name", "length", "radius", "tip_length", "pose"), ("name", "length", "radius")
            )
            if found is None:
                continue
            name = self.name(found, item, where, names)
            sizes = {
                k: self.number(found[k], f"{where}.{k}", positive=True) for k in ("length", "radius") if k in found
            }
            tip = (
                self.number(found["tip_length"], f"{where}.tip_length", positive=True) if "tip_length" in found else 0.0
            )
            if tip is not None and "length" in sizes and sizes["length"] is not None and tip >= sizes["length"]:
                self.problem(found["tip_length"], f"{where}.tip_length", "must be shorter than the pen")
                tip = None
            if name is not None and len(sizes) == 2 and None not in sizes.values() and tip is not None:
                scene.pens.append(
                    Pen(name, sizes["length"], sizes["radius"], tip, self.pose(found.get("pose"), f"{where}.pose"))
                )
        if "camera" in top:
            scene.camera = self.camera(top["camera"])
        if "held" in top and "placed" in top:
            self.problem(top["placed"], "placed", "a scene's workpiece is either held or placed, not both")
        for key in ("held", "placed"):
            if key in top:
                scene.part = self.part(top[key], key, names)
        if "wire" in top:
            scene.wire = self.wire(top["wire"], names)
            if scene.wire is not None and scene.machine is None:
                self.problem(
                    top["wire"], "wire", "a wire is bent in a machine: the scene has no object of role machine"
                )
        if "camera" in top and isinstance(top["camera"].value, dict) and "mount" in top["camera"].value:
            mount = top["camera"].value["mount"]
            if mount.value == "tcp":
                scene.camera_on_tcp = True
            else:
                self.problem(mount, "camera.mount", f"a camera is fixed (no mount) or on the tcp, got {mount.value!r}")
        if "regions" in top:
            if not isinstance(top["regions"].value, dict):
                self.problem(top["regions"], "regions", "expected a mapping of region names to shapes and poses")
            else:
                for name, item in top["regions"].value.items():
                    placed = self.placed(item, f"regions.{name}")
                    if placed is not None and placed[1] is not None:
                        scene.regions[str(name)] = SceneObject(str(name), placed[1], placed[2], "region")
        if self.problems:
            raise LoadError(self.problems)
        return scene

    def items(self, item: Item | None, where: str) -> list[Item]:
        if item is None:
            return []
        if not isinstance(item.value, list):
            self.problem(item, where, "expected a list")
            return []
        return item.value

    def name(self, found: dict[str, Item], item: Item, where: str, names: set[str]) -> str | None:
        if "name" not in found or not isinstance(found["name"].value, str) or not found["name"].value:
            self.problem(item, where, "needs a 'name' (a string)")
            return None
        name = found["name"].value
        if name in names:
            self.problem(found["name"], where, f"a second object named {name!r}")
            return None
        names.add(name)
        return name

    def part(self, item: Item, key: str, names: set[str]) -> Part | None:
        found = self.fields(item, key, ("name", "part", "scale", "material", "at"), ("name", "part", "at"))
        if found is None or "part" not in found or "at" not in found:
            return None
        name = self.name(found, item, key, names)
        part = None
        scale = self.number(found["scale"], f"{key}.scale", length=False, positive=True) if "scale" in found else 1.0
        try:
            if scale is not None:  # the part's size is checked at its scale
                part = check_part(str(found["part"].value), "", self.path.parent, scale)
        except LoadError as exc:
            self.problem(found["part"], f"{key}.part", exc.problems[0].message)
        material = found["material"].value if "material" in found else ""
        from shokunin.skills.geometry.scanner import MATERIALS

        if material and material not in MATERIALS:
            self.problem(
                found["material"], f"{key}.material", f"unknown material {material!r} ({', '.join(MATERIALS)})"
            )
            return None
        at = self.fields(found["at"], f"{key}.at", ("xyz",), ("xyz",))
        xyz = self.vector(at["xyz"], f"{key}.at.xyz", 3) if at and "xyz" in at else None
        if name is None or part is None or scale is None or xyz is None:
            return None
        return Part(name, part, scale, material, xyz, held=key == "held")

    def wire(self, item: Item, names: set[str]) -> WireStock | None:
        keys = ("name", "material", "diameter", "length", "pose")
        found = self.fields(item, "wire", keys, keys)
        if found is None or any(k not in found for k in keys):
            return None
        name = self.name(found, item, "wire", names)
        material = found["material"].value
        if material not in WIRE_MATERIALS:
            self.problem(
                found["material"], "wire.material", f"expected one of {', '.join(WIRE_MATERIALS)}, got {material!r}"
            )
            material = None
        sizes = {k: self.number(found[k], f"wire.{k}", positive=True) for k in ("diameter", "length")}
        pose = self.pose(found["pose"], "wire.pose")
        if None in sizes.values() or name is None or material is None:
            return None
        return WireStock(name, material, sizes["diameter"], sizes["length"], pose)

    def camera(self, item: Item) -> Camera | None:
        keys = ("width", "height", "fx", "fy", "cx", "cy")
        found = self.fields(item, "camera", (*keys, "pose", "mount"), keys)
        if found is None or any(k not in found for k in keys):
            return None
        values = {k: self.number(found[k], f"camera.{k}", length=False, positive=k != "cx" and k != "cy") for k in keys}
        for k in ("width", "height"):
            if values[k] is not None and not float(values[k]).is_integer():
                self.problem(found[k], f"camera.{k}", f"must be a whole number of pixels, got {found[k].value!r}")
                values[k] = None
        if any(v is None for v in values.values()):
            return None
        return Camera(
            int(values["width"]),
            int(values["height"]),
            values["fx"],
            values["fy"],
            values["cx"],
            values["cy"],
            self.pose(found.get("pose"), "camera.pose"),
        )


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


def sphere_cap_mesh(radius: float, height: float, rings: int = 16, segments: int = 48) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and triangles of a closed spherical cap: its base disk at z = 0, its top at z = height."""
    centre_z = height - radius
    base_angle = np.arccos(np.clip(-centre_z / radius, -1.0, 1.0))  # polar angle of the base rim
    vertices = [[0.0, 0.0, height]]
    for ring in range(1, rings + 1):
        polar = base_angle * ring / rings
        for k in range(segments):
            azimuth = 2 * np.pi * k / segments
            vertices.append(
                [
                    radius * np.sin(polar) * np.cos(azimuth),
                    radius * np.sin(polar) * np.sin(azimuth),
                    centre_z + radius * np.cos(polar),
                ]
            )
    vertices.append([0.0, 0.0, 0.0])  # base centre
    triangles = [[0, 1 + k, 1 + (k + 1) % segments] for k in range(segments)]
    for ring in range(rings - 1):
        a, b = 1 + ring * segments, 1 + (ring + 1) * segments
        for k in range(segments):
            k1 = (k + 1) % segments
            triangles += [[a + k, b + k, b + k1], [a + k, b + k1, a + k1]]
    rim, base = 1 + (rings - 1) * segments, len(vertices) - 1
    triangles += [[base, rim + (k + 1) % segments, rim + k] for k in range(segments)]
    return np.array(vertices), np.array(triangles)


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
