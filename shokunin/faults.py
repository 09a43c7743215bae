"""Fault files (docs/faults.md): what goes wrong, in which driver, and when.

```yaml
faults:
  - {driver: arm, kind: reject, when: {count: 2}}                  # the 2nd move is refused
  - {driver: arm, kind: stall, when: {after_s: 1.0}, duration_s: 0.5}
  - {driver: ft, kind: lost_surface, when: {stroke: 0, point: 30}}  # a gap where point 30 is drawn
  - {driver: scene, kind: surface_offset, translation: [0, -0.004, 0]}
  - {driver: camera, kind: occlusion, when: {capture: 2}}
  - {driver: bus, kind: drop, when: {count: 3}}                    # the 3rd request gets no reply
```

``when`` is one of: ``after_s`` (simulated seconds since the drivers started), ``count`` (the
n-th command the driver serves, 1-based: moves for the arm, force-mode paths for the F/T sensor,
captures for the camera — ``capture`` says the same for it — and any request for ``bus``), or
``stroke`` with ``point`` (the workflow position: the arm in force mode is following that point
of that stroke). ``scene`` faults without ``when`` are how the true world differs from the
planners' from the start, and are journaled when the cell serves its first request; with a
``stroke`` trigger an object moves then, after the camera saw it — what a calibration or model
error looks like to a drawing planned from what was seen. ``plate_slip`` (a scan cell's held
workpiece turns ``angle_deg`` in the fingers) needs ``when: {capture: n}``: just before that capture. Lengths are
metres, angles degrees. A fault fires once, and each firing is published on
``shokunin/<cell>/<device>/fault`` so the run journals it. The ``bender`` kinds fire in the
simulated drive (``count``: its n-th set-point); ``wire_unseated`` turns the held wire
``angle_deg`` in the fingers then, as a wire climbing out of the die's groove would.

The file's schema is :class:`FaultFile`: a model per driver and kind, whose fields are the kind's
parameters with their types, ranges and defaults, and whose ``when`` the triggers it allows.
"""

from __future__ import annotations

import math
import re
import threading
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, Field, model_validator
from pydantic_core import ErrorDetails, PydanticCustomError

from shokunin.runtime.clock import Clock
from shokunin.runtime.errors import LoadError, Problem
from shokunin.runtime.loader import read_yaml_file
from shokunin.runtime.problems import closest
from shokunin.schema import KEY_ERRORS, Schema, check, place, refused, tagged, worded

Number = worded(Annotated[float, Field(strict=True, ge=0)], "'{name}' must be a number >= 0, got {got}")
# any sign; NaN is refused, as it compares false to -inf
Angle = worded(Annotated[float, Field(strict=True, ge=-math.inf)], "'{name}' must be a number, got {got}")
Finite = Annotated[float, Field(strict=True, allow_inf_nan=False)]
Vector = worded(tuple[Finite, Finite, Finite], "'{name}' must be a list of 3 numbers, got {got}")
Name = worded(Annotated[str, Field(strict=True, min_length=1)], "'{name}' must be a name, got {got}")
Count = worded(Annotated[int, Field(strict=True, ge=1)], "{name} must be a whole number of at least 1, got {got}")
Index = worded(Annotated[int, Field(strict=True, ge=0)], "{name} must be a whole number of at least 0, got {got}")
Seconds = worded(Annotated[float, Field(strict=True, ge=0)], "{name} must be a number >= 0, got {got}")
ZERO3 = (0.0, 0.0, 0.0)
TRIGGERS = {"after_s": "after_s", "count": "count", "capture": "count", "stroke": "stroke"}


class FaultKind(StrEnum):
    """A fault entry's ``kind``: the drivers compare members, the journal writes the string."""

    CRASH = "crash"
    STALL = "stall"
    REJECT = "reject"
    DELAY = "delay"
    DROP = "drop"
    SURFACE_OFFSET = "surface_offset"
    MACHINE_OFFSET = "machine_offset"
    PEN_OFFSET = "pen_offset"
    PLATE_SLIP = "plate_slip"
    LOST_SURFACE = "lost_surface"
    IN_HAND_SLIP = "in_hand_slip"
    BLOCKED = "blocked"
    NOISE = "noise"
    CAN_TIMEOUT = "can_timeout"
    CAN_ERROR_FRAME = "can_error_frame"
    HEARTBEAT_LOST = "heartbeat_lost"
    OCCLUSION = "occlusion"
    WIRE_UNSEATED = "wire_unseated"


class When(Schema):
    """When a fault fires: exactly one of the trigger fields, ``point`` with ``stroke`` (the
    workflow position). Each kind's ``when`` allows the triggers its driver can count."""

    @model_validator(mode="before")
    @classmethod
    def one_trigger(cls, value: Any) -> Any:
        names = ", ".join(name for name in cls.model_fields if name != "point")
        if not isinstance(value, dict) or not value or not set(value) <= {*cls.model_fields, "point"}:
            raise PydanticCustomError("worded", f"'when' needs one of: {names} (with 'point', for a stroke)")
        given = [name for name in value if name != "point"]
        if len(given) != 1 or ("point" in value) != (given[0] == "stroke"):
            raise PydanticCustomError("worded", f"'when' needs exactly one of: {names} ('point' goes with 'stroke')")
        return value

    def trigger(self) -> tuple[str, float, int]:
        """``(trigger, at, point)``: capture counts as count."""
        (name,) = self.model_fields_set - {"point"}
        return TRIGGERS[name], float(getattr(self, name)), getattr(self, "point", 0)


class AnyTrigger(When):
    after_s: Seconds = None
    count: Count = None
    stroke: Index = None
    point: Index = 0


class CameraTrigger(When):
    after_s: Seconds = None
    count: Count = None
    capture: Count = None
    stroke: Index = None
    point: Index = 0


class StrokeTrigger(When):
    stroke: Index = None
    point: Index = 0


class CaptureTrigger(When):
    capture: Count = None


class FaultSchema(Schema):
    """One fault entry: a driver, a kind, its ``when`` and its parameters (the other fields)."""

    when: AnyTrigger = Field(None, validate_default=True)

    def fault(self, where: str) -> Fault:
        trigger, at, point = self.when.trigger() if self.when is not None else ("start", 0.0, 0)
        params = {name: value for name, value in self if name not in ("driver", "kind", "when")}
        return Fault(self.driver, self.kind, trigger, at, params, where, point)


class ArmFault(FaultSchema):
    driver: Literal["arm"]


class ArmCrash(ArmFault):
    kind: Literal[FaultKind.CRASH]


class ArmStall(ArmFault):
    kind: Literal[FaultKind.STALL]
    duration_s: Number = math.inf


class ArmReject(ArmFault):
    kind: Literal[FaultKind.REJECT]


class BusFault(FaultSchema):
    driver: Literal["bus"]


class BusDelay(BusFault):
    kind: Literal[FaultKind.DELAY]
    seconds: Number
    duration_s: Number = math.inf


class BusDrop(BusFault):
    kind: Literal[FaultKind.DROP]


class SceneFault(FaultSchema):
    """How the true world differs from the planners': from the start, or when a stroke is reached."""

    driver: Literal["scene"]
    when: StrokeTrigger = None


class SurfaceOffset(SceneFault):
    kind: Literal[FaultKind.SURFACE_OFFSET]
    translation: Vector = ZERO3
    rpy: Vector = ZERO3


class MachineOffset(SurfaceOffset):
    kind: Literal[FaultKind.MACHINE_OFFSET]


class PenOffset(SurfaceOffset):
    kind: Literal[FaultKind.PEN_OFFSET]
    pen: Name = ""
    when: refused("pen_offset takes no 'when': a pen settles in the fingers when it is grasped") = None


class PlateSlip(SceneFault):
    kind: Literal[FaultKind.PLATE_SLIP]
    angle_deg: Angle = 5.0
    when: CaptureTrigger = Field(None, validate_default=True)  # just before that capture


class FtFault(FaultSchema):
    driver: Literal["ft"]


class LostSurface(FtFault):
    kind: Literal[FaultKind.LOST_SURFACE]
    radius: Number = 0.01


class InHandSlip(FtFault):
    kind: Literal[FaultKind.IN_HAND_SLIP]
    angle_deg: Angle = 8.0
    duration_s: Number = 0.1
    torque_nm: Number = 0.6


class Blocked(FtFault):
    kind: Literal[FaultKind.BLOCKED]
    height: Number = 0.005


class FtNoise(FtFault):
    kind: Literal[FaultKind.NOISE]
    force_n: Number = 2.0
    torque_nm: Number = 0.05
    duration_s: Number = math.inf


class BenderFault(FaultSchema):
    """Fired in the simulated drive (``count``: its n-th set-point)."""

    driver: Literal["bender"]


class BenderStall(BenderFault):
    kind: Literal[FaultKind.STALL]
    duration_s: Number = 0.5


class CanTimeout(BenderFault):
    kind: Literal[FaultKind.CAN_TIMEOUT]
    duration_s: Number = 0.5


class CanErrorFrame(BenderFault):
    kind: Literal[FaultKind.CAN_ERROR_FRAME]
    duration_s: Number = 0.1


class HeartbeatLost(BenderFault):
    kind: Literal[FaultKind.HEARTBEAT_LOST]


class WireUnseated(BenderFault):
    """As the roller comes on, the held wire climbs out of the die's groove and turns in the fingers."""

    kind: Literal[FaultKind.WIRE_UNSEATED]
    angle_deg: Angle = 6.0


class CameraFault(FaultSchema):
    driver: Literal["camera"]
    when: CameraTrigger = Field(None, validate_default=True)


class Occlusion(CameraFault):
    kind: Literal[FaultKind.OCCLUSION]
    radius: Number = 0.03
    target: Vector = ()  # none: where the part is


class CameraNoise(CameraFault):
    kind: Literal[FaultKind.NOISE]
    sigma_m: Number = 0.002
    outliers: Number = 0.02
    captures: Number = 1


class CameraDrop(CameraFault):
    kind: Literal[FaultKind.DROP]


class CameraCrash(CameraFault):
    kind: Literal[FaultKind.CRASH]


FaultEntry = tagged(
    "driver",
    tagged("kind", ArmCrash, ArmStall, ArmReject),
    tagged("kind", BusDelay, BusDrop),
    tagged("kind", SurfaceOffset, MachineOffset, PenOffset, PlateSlip),
    tagged("kind", LostSurface, InHandSlip, Blocked, FtNoise),
    tagged("kind", BenderStall, CanTimeout, CanErrorFrame, HeartbeatLost, WireUnseated),
    tagged("kind", Occlusion, CameraNoise, CameraDrop, CameraCrash),
)


class FaultFile(BaseModel):
    faults: list[FaultEntry]


@dataclass
class Fault:
    driver: str
    kind: FaultKind
    trigger: str  # after_s, count, stroke or start (scene)
    at: float  # seconds, count or stroke index
    params: dict[str, Any]
    where: str  # file:line:col of its entry, for the journal
    point: int = 0  # with a stroke trigger: the point of the stroke
    fired_at: float | None = field(default=None, compare=False)  # simulated time it fired

    def due(self, elapsed_s: float, count: int, position: tuple[int, int] | None = None) -> bool:
        """Whether the fault fires now (once): at ``elapsed_s`` after the start, at command
        ``count``, on reaching its stroke's point (``position``), or, for the scene, at the first request."""
        if self.fired_at is not None:
            return False
        if self.trigger == "after_s":
            return elapsed_s >= self.at
        if self.trigger == "stroke":
            return position is not None and position[0] == self.at and position[1] >= self.point
        return count >= (1 if self.trigger == "start" else self.at)

    def active(self, elapsed_s: float) -> bool:
        """Whether a fault with a duration is in force at ``elapsed_s``."""
        return self.fired_at is not None and elapsed_s < self.fired_at + self.params.get("duration_s", 0.0)

    def event(self) -> dict[str, Any]:
        """The fault as a journal event's fields (strict JSON: an endless ``duration_s`` is null)."""
        trigger = {"stroke": int(self.at), "point": self.point} if self.trigger == "stroke" else {self.trigger: self.at}
        params = {
            name: list(value) if isinstance(value, tuple) else None if value == math.inf else value
            for name, value in self.params.items()
        }
        fired = {"at_s": round(self.fired_at, 6)} if self.fired_at is not None else {}
        return {"kind": self.kind, "trigger": trigger, **params, "where": self.where, **fired}


class FaultPlan:
    """The faults of one run, by driver; shared by the drivers, thread-safe."""

    def __init__(self, faults: list[Fault] | None = None):
        self.faults = faults or []
        self.lock = threading.Lock()
        self.clock = Clock()  # the drivers' (their simulation's), on which bus faults' after_s counts
        self.started = self.clock.now()
        self.bus_requests = 0  # requests served by any driver, for the bus faults' count
        self.position: tuple[int, int] | None = None  # (stroke, point) the arm follows in force mode, if it does

    def start(self, clock: Clock) -> None:
        """Count bus faults' ``after_s`` on ``clock``, from now (the drivers' start)."""
        self.clock, self.started = clock, clock.now()

    def count_bus_request(self) -> tuple[float, int]:
        """Count one request to any driver; returns the seconds since the drivers started and
        the request's number, which the bus faults trigger on."""
        with self.lock:
            self.bus_requests += 1
            return self.clock.now() - self.started, self.bus_requests

    def of(self, driver: str) -> list[Fault]:
        return [fault for fault in self.faults if fault.driver == driver]

    def fire(self, driver: str, elapsed_s: float, count: int, trigger: str | None = None) -> list[Fault]:
        """The faults of ``driver`` (with ``trigger``, only those triggered so) due now; each is
        marked fired and returned only once."""
        with self.lock:
            due = [
                fault
                for fault in self.of(driver)
                if trigger in (None, fault.trigger) and fault.due(elapsed_s, count, self.position)
            ]
            for fault in due:
                fault.fired_at = elapsed_s
        return due


def load_faults(path: str | Path) -> FaultPlan:
    """Read and check a fault file against :class:`FaultFile`; LoadError lists every problem, with its place."""
    doc = read_yaml_file(Path(path), "fault file")
    file, errors = check(FaultFile, doc)
    if file is not None:
        entries = doc.value["faults"].value
        return FaultPlan([entry.fault(str(item.loc)) for entry, item in zip(file.faults, entries)])
    if any(len(error["loc"]) < 2 for error in errors):
        raise LoadError([Problem(doc.loc, "", "a fault file is a mapping with a list 'faults'")])
    entries = doc.value["faults"].value
    raise LoadError(
        [
            Problem(place(doc, error), f"faults[{error['loc'][1]}]", _message(error, entries[error["loc"][1]].plain()))
            for error in errors
        ]
    )


def _message(error: ErrorDetails, entry: Any) -> str:
    """A fault entry's error in the file's words: a field's own (its type's), or what no field owns."""
    kind, loc = error["type"], error["loc"]
    fault = f"{entry.get('driver')} {entry.get('kind')}" if isinstance(entry, dict) else ""
    if kind == "union_tag_not_found":
        return "a fault needs 'driver' and 'kind'"
    if kind == "union_tag_invalid":
        name = error["ctx"]["discriminator"].strip("'")
        # the quoted names: pydantic lists the tags as 'arm', 'bus' or <FaultKind.CRASH: 'crash'>, ...
        tag, expected = entry[name], re.findall(r"'([^']*)'", error["ctx"]["expected_tags"])
        if not isinstance(tag, str):
            return f"'driver' and 'kind' are names, got {tag!r}"
        if name == "driver":
            close = closest(tag, expected)
            return f"unknown driver {tag!r}" + (f" (expected {close})" if close else "")
        return f"unknown kind {tag!r} for {entry['driver']} (expected one of: {', '.join(expected)})"
    if kind == "missing":
        return f"{fault} needs '{loc[-1]}'"
    if kind in KEY_ERRORS:
        return f"unknown option {loc[-1]!r} for {fault}"
    if len(loc) == 2:
        return "a fault is a mapping {driver, kind, when, parameters}"
    return error["msg"]
