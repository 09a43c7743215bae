"""The bus's messages: a declared model for each request, reply and state of the drivers.

They are the protocol a client written without shokunin relies on (docs/bus.md, whose tables
:func:`markdown` renders from them). A driver reads a request through its model (:func:`read`):
a number is a JSON number, never a string (``"1"``), a boolean (Python's bool is an int) or
null; a whole number (``stroke``) one without a fraction; a flag ``true`` or ``false``. A request
that is not so is refused naming its first wrong field, before anything is done; fields the
model lacks are not read (the driver's own ``client`` and ``received_s`` among them). A field's
``description`` is how the table writes its value (``[s, ...]``, ``m/s``); a model's docstring
what the table says of it.
"""

from __future__ import annotations

import inspect
from typing import Annotated, Any, ClassVar, TypeVar

import numpy as np
from pydantic import AfterValidator, BaseModel, Field, ValidationError, ValidationInfo, WrapValidator
from pydantic_core import PydanticCustomError

from shokunin.bus import CommandError
from shokunin.schema import worded

Model = TypeVar("Model", bound=BaseModel)
_FINITE = Annotated[float, Field(strict=True, allow_inf_nan=False)]

Number = worded(_FINITE, "'{name}' must be a finite number, got {got}; nothing done")
Whole = Annotated[
    worded(Annotated[_FINITE, Field(multiple_of=1)], "'{name}' must be a whole number, got {got}; nothing done"),
    AfterValidator(int),
]
Flag = worded(Annotated[bool, Field(strict=True)], "'{name}' must be true or false, got {got}; nothing done")


def numbers(ndim: int) -> Any:
    """``ndim`` levels of lists of JSON numbers, equally long at each level, as a float array
    (its shape is the driver's to check). Pydantic stops at the first row with an item that is
    no number (``fail_fast``): a 4 MB move of strings is refused at once, not after 300,000
    errors (1.3 s)."""
    kind: Any = _FINITE
    for _ in range(ndim - 1):
        kind = list[kind]
    kind = Annotated[list[kind], Field(fail_fast=True)]  # on the rows only: on each row it doubles the time
    lists = f"a list{' of lists' * (ndim - 1)} of numbers"

    def array(value: Any, handler: Any, info: ValidationInfo) -> np.ndarray:
        words = {"name": info.field_name}
        try:
            nested = handler(value)
        except ValidationError as exc:
            error = exc.errors()[0]
            if len(error["loc"]) < ndim:
                raise PydanticCustomError("worded", f"'{{name}}' must be {lists}; nothing done", words) from None
            words["got"] = repr(error["input"])
            raise PydanticCustomError(
                "worded", "'{name}' holds {got}, which is not a number; nothing done", words
            ) from None
        try:
            return np.asarray(nested, dtype=float)
        except ValueError:  # rows of different lengths
            raise PydanticCustomError("worded", "'{name}' must have rows of one length; nothing done", words) from None

    return Annotated[kind, WrapValidator(array)]


def read(model: type[Model], request: dict[str, Any]) -> Model:
    """``request`` as ``model``; CommandError naming its first wrong field (nothing is done)."""
    try:
        return model.model_validate(request)
    except ValidationError as exc:
        error = exc.errors()[0]
        if error["type"] == "missing":
            raise CommandError(f"'{error['loc'][0]}' is missing; nothing done") from None
        raise CommandError(error["msg"]) from None


class Message(BaseModel):
    """A JSON object on the bus."""

    @classmethod
    def fields(cls) -> str:
        """The message as the tables write it: each field and how its value is written."""
        return "{" + ", ".join(f'"{name}": {field.description}' for name, field in cls.model_fields.items()) + "}"

    @classmethod
    def cell(cls) -> str:
        """Its table cell: the fields, and what the model's docstring says of them (``{fields}``
        marks where they go when not first)."""
        fields = f"`{cls.fields()}`"
        said = " ".join(inspect.cleandoc(cls.__doc__ or "").split())
        if "{fields}" in said:
            return said.replace("{fields}", fields)
        return f"{fields}: {said}" if said else fields


class Request(Message):
    """A command's request."""


class Reply(Message):
    """A command's reply: its result fields, after ``"ok": true``."""

    @classmethod
    def fields(cls) -> str:
        return super().fields().replace("{", '{"ok": true, ', 1) if cls.model_fields else '{"ok": true}'


class State(Message):
    """A driver's state; ``published``: how often (the table's request cell)."""

    published: ClassVar[str]


class Empty(Request):
    pass  # a request of no fields (its cell: ``{}``)


# -- arm ----------------------------------------------------------------------------------------


class Move(Request):
    """starts at 0, increasing; the first row within 1 mrad of the arm's configuration"""

    times: numbers(1) = Field(description="[s, ...]")
    positions: numbers(2) = Field(description="[[rad × nq], ...]")


class MoveReply(Reply):
    """an error and no motion unless every number is finite, there are 2 to 50,000 rows, `T` is at
    most 600 s, every point is within the joint limits, every step within the velocity limits and
    no joint accelerates over 15 rad/s² between steps"""

    trajectory: int = Field(description="id")
    duration_s: float = Field(description="T")


class Follow(Request):
    """force mode, starting at the tool's pose (`compliant: false`: the path followed as planned, no
    force loop); with `orientations` the tool turns from each point's to the next's along the way
    (geodesic interpolation), else it holds `orientation`; `axis` (default `[0, 0, 1]`) is the
    direction from the tool to the pen tip in the tcp frame, along which the force is held (a
    side-held pen's axis); `stroke` and `first_point` (optional: the n-th path is stroke n − 1 from
    point 0) say which points of the workflow's strokes the path is, for faults triggered by
    position"""

    positions: numbers(2) = Field(description="[[m × 3], ...]")
    orientation: numbers(2) = Field(description="[[3 × 3]]")
    speed: Number = Field(description="m/s")
    force: Number = Field(description="N")
    stroke: Whole = Field(None, description="n")  # None: the arm's count of paths
    first_point: Whole = Field(0, description="k")
    axis: numbers(1) = Field(np.array([0.0, 0.0, 1.0]), description="[3]")
    orientations: numbers(3) = Field(None, description="[[3 × 3] per point]")
    compliant: Flag = Field(True, description="bool")


class FollowReply(MoveReply):
    """the tcp follows the points at `speed` while, along the tool axis, a compliance loop at 500 Hz
    of simulated time (admittance 0.02 m/(N·s), at most ±20 mm off the path) holds the contact
    force measured by the F/T model at `force`; refused (nothing moves) unless `speed` is at most
    0.25 m/s, `force` at most 50 N, the path takes at most 600 s at `speed`, every number finite and
    every orientation a rotation; a step that would turn a joint faster than its limit is slowed to
    it, and one 3 × faster or more (a jump to another IK branch) stops the arm, with `error` saying
    why"""


class StopReply(Reply):
    """the arm holds there (a force-mode motion too); a `move` or `follow` that arrived before the
    stop and is still being checked is refused — a stop always wins, and it never waits behind one
    (moves are checked on a thread of their own)"""

    q: list[float] = Field(description="[...]")


class Comply(Request):
    axis: numbers(1) = Field(description="[x, y, z]")
    stiffness_n_m: Number = Field(description="k")


class ComplyReply(Reply):
    """the arm holds where it stands, yielding along the unit `axis` (world) to what pulls the tool,
    at `k` N/m (50 to 20,000), and stays where the pull left it once it stops (admittance: the bend
    tree's compliant hold); refused while the arm moves, and a `move` or `follow` is refused while
    it complies"""

    complying: bool = Field(description="true")


class StiffenReply(Reply):
    """the compliant hold ends; the arm holds where it stands"""

    complying: bool = Field(description="false")


class ArmState(State):
    published = "published at 250 Hz of simulated time"

    t: float = Field(description="s")
    q: list[float] = Field(description="[...]")
    moving: bool = Field(description="bool")
    trajectory: int = Field(description="id")
    done: int = Field(description="id of the last finished trajectory")
    error: str = Field(description='why a force-mode motion stopped early, or ""')
    path_point: int = Field(description="the last point of the force-mode path passed, or -1")


# -- gripper ------------------------------------------------------------------------------------


class OpenReply(Reply):
    """fully open; a held pen is let go where it is"""

    width: float = Field(description="m")


class CloseReply(Reply):
    """stops on the pen really between the fingers (held from then on at its true in-hand pose), or
    closes fully on nothing"""

    width: float = Field(description="m")
    holding: str | None = Field(description="name or null")


class GripperState(State):
    published = "published at 50 Hz"

    width: float = Field(description="m")
    holding: str | None = Field(description="name or null")
    true_in_hand: dict[str, list[float]] | None = Field(description='{"xyz": [m], "rpy": [deg]} or null')


# -- ft -----------------------------------------------------------------------------------------


class FtState(State):
    published = "published at 500 Hz of simulated time"

    t: float = Field(description="s")
    force: list[float] = Field(description="[N]")
    torque: list[float] = Field(description="[N·m]")
    frame: str = Field(description='"flange"')
    contact: bool = Field(description="bool")


class Trace(Request):
    """simulation only; `false` by default"""

    clear: Flag = Field(False, description="bool")


class TraceReply(Reply):
    """the true pen tip's contact points on the surface, every 0.5 mm, since the last clear — the
    ground truth a drawing is scored against"""

    points: list[list[float]] = Field(description="[[m × 3], ...]")


# -- camera -------------------------------------------------------------------------------------


class CaptureReply(Reply):
    """a binary reply: payload `count` × 3 little-endian float32 (x, y, z in m, camera frame: z along
    the optical axis, x right, y down); attachment {fields}"""

    count: int = Field(description="n")
    encoding: str = Field(description='"float32-le xyz"')
    frame: str = Field(description='"camera"')
    width: int = Field(description="px")
    height: int = Field(description="px")
    t: float = Field(description="s")
    capture: int = Field(description="n")


class CameraState(State):
    published = "published at 5 Hz"

    captures: int = Field(description="n")


# -- bender -------------------------------------------------------------------------------------


class HomeReply(Reply):
    """the drive enabled (CiA 402) and homed on the photo-interrupter"""

    motion: int = Field(description="id")


class Bend(Request):
    """`v` is 30 when left out"""

    angle_deg: Number = Field(description="a")
    speed_deg_s: Number = Field(30.0, description="v")


class BendReply(Reply):
    """the roller turned to `a` rounded to the machine's 2° step (`a1`); refused (nothing moves)
    unless both are finite, `a` within ±150° and `v` in [1, 90], and the bender homed"""

    motion: int = Field(description="id")
    from_deg: float = Field(description="a0")
    angle_deg: float = Field(description="a1")


class RetractReply(HomeReply):
    """the roller back to where the last bend began, off the wire (`release` is the lease's: [the
    lease](#the-lease))"""


class BenderStopReply(Reply):
    """quick stop (the drive brakes on its ramp, then disables); the motion running fails"""

    angle_deg: float = Field(description="a")


class ResetReply(HomeReply):
    """a fault reset, then homing"""


class BenderState(State):
    published = "published at 50 Hz of simulated time"

    t: float = Field(description="s")
    drive: str = Field(description="CiA 402 state")
    statusword: int = Field(description="n")
    angle_deg: float = Field(description="a")
    torque_permille: int = Field(description="the drive's torque now, ‰ of its rated")
    peak_torque_permille: int = Field(description="the most of it during the motion running or last")
    homed: bool = Field(description="bool")
    moving: bool = Field(description="bool")
    motion: int = Field(description="id running or last")
    done: int = Field(description="id finished last")
    failed: int = Field(description="id failed last")
    error: str | None = Field(description="why, or null")
    fault: str | None = Field(description='the drive\'s error code (e.g. "8611h") or null')
    answering: bool = Field(description="whether the drive answers its SDOs")
    can: str = Field(description="the controller's error-active or error-passive")


# What each device serves, in the tables' order: (key, request, reply); a state has no request.
DEVICES: dict[str, list[tuple[str, type[Request] | None, type[Message]]]] = {
    "arm": [
        ("move", Move, MoveReply),
        ("follow", Follow, FollowReply),
        ("stop", Empty, StopReply),
        ("comply", Comply, ComplyReply),
        ("stiffen", Empty, StiffenReply),
        ("state", None, ArmState),
    ],
    "gripper": [("open", Empty, OpenReply), ("close", Empty, CloseReply), ("state", None, GripperState)],
    "ft": [("state", None, FtState), ("trace", Trace, TraceReply)],
    "camera": [("capture", Empty, CaptureReply), ("state", None, CameraState)],
    "bender": [
        ("home", Empty, HomeReply),
        ("bend", Bend, BendReply),
        ("retract", Empty, RetractReply),
        ("stop", Empty, BenderStopReply),
        ("reset", Empty, ResetReply),
        ("state", None, BenderState),
    ],
}


def markdown(device: str) -> str:
    """The table of a device's messages in docs/bus.md."""
    rows = ["| key | request | reply / message |", "| --- | --- | --- |"]
    for key, request, reply in DEVICES[device]:
        asked = request.cell() if request is not None else reply.published
        rows.append(f"| `{key}` | {asked} | {reply.cell()} |")
    return "\n".join(rows) + "\n"
