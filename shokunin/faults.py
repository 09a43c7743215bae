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
simulated drive (``count``: its n-th set-point).
"""

from __future__ import annotations

import difflib
import math
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from shokunin.runtime.clock import Clock
from shokunin.runtime.document import Item
from shokunin.runtime.errors import LoadError, Problem
from shokunin.runtime.loader import read_yaml_file


@dataclass(frozen=True)
class Param:
    """A fault parameter: ``number`` (>= 0), ``angle`` (any sign), ``vector`` (3 numbers) or
    ``name``; ``default`` None means required."""

    type: str
    default: Any = None


def _number(default=None):
    return Param("number", default)


ZERO3 = (0.0, 0.0, 0.0)
OFFSET = {"translation": Param("vector", ZERO3), "rpy": Param("vector", ZERO3)}
KINDS: dict[str, dict[str, dict[str, Param]]] = {
    "arm": {"crash": {}, "stall": {"duration_s": _number(math.inf)}, "reject": {}},
    "bus": {"delay": {"seconds": _number(), "duration_s": _number(math.inf)}, "drop": {}},
    "scene": {
        "surface_offset": OFFSET,
        "machine_offset": OFFSET,
        "pen_offset": {**OFFSET, "pen": Param("name", "")},
        "plate_slip": {"angle_deg": Param("angle", 5.0)},
    },
    "ft": {
        "lost_surface": {"radius": _number(0.01)},
        "in_hand_slip": {"angle_deg": Param("angle", 8.0), "duration_s": _number(0.1), "torque_nm": _number(0.6)},
        "blocked": {"height": _number(0.005)},
        "noise": {"force_n": _number(2.0), "torque_nm": _number(0.05), "duration_s": _number(math.inf)},
    },
    "bender": {
        "stall": {"duration_s": _number(0.5)},
        "can_timeout": {"duration_s": _number(0.5)},
        "can_error_frame": {"duration_s": _number(0.1)},
        "heartbeat_lost": {},
    },
    "camera": {
        "occlusion": {"radius": _number(0.03), "target": Param("vector", ())},
        "noise": {"sigma_m": _number(0.002), "outliers": _number(0.02), "captures": _number(1)},
        "drop": {},
        "crash": {},
    },
}
TRIGGERS = {"after_s": "after_s", "count": "count", "capture": "count", "stroke": "stroke"}


@dataclass
class Fault:
    driver: str
    kind: str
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
    """Read and check a fault file; LoadError lists every problem, with its place."""
    doc = read_yaml_file(Path(path), "fault file")
    problems: list[Problem] = []
    faults: list[Fault] = []
    entries = doc.value.get("faults") if isinstance(doc.value, dict) else None
    if entries is None or not isinstance(entries.value, list):
        raise LoadError([Problem(doc.loc, "", "a fault file is a mapping with a list 'faults'")])
    for index, entry in enumerate(entries.value):
        fault = _fault(entry, f"faults[{index}]", problems)
        if fault is not None:
            faults.append(fault)
    if problems:
        raise LoadError(problems)
    return FaultPlan(faults)


def _fault(entry: Item, where: str, problems: list[Problem]) -> Fault | None:
    def problem(item: Item, message: str) -> None:
        problems.append(Problem(item.loc, where, message))

    if not isinstance(entry.value, dict):
        problem(entry, "a fault is a mapping {driver, kind, when, parameters}")
        return None
    fields = entry.value
    driver, kind = (fields.get(name) for name in ("driver", "kind"))
    if driver is None or kind is None:
        problem(entry, "a fault needs 'driver' and 'kind'")
        return None
    for item in (driver, kind):
        if not isinstance(item.value, str):
            problem(item, f"'driver' and 'kind' are names, got {item.plain()!r}")
            return None
    if driver.value not in KINDS:
        close = _closest(str(driver.value), list(KINDS))
        problem(driver, f"unknown driver {driver.value!r}" + (f" (expected {close})" if close else ""))
        return None
    kinds = KINDS[driver.value]
    if kind.value not in kinds:
        problem(kind, f"unknown kind {kind.value!r} for {driver.value} (expected one of: {', '.join(kinds)})")
        return None
    if driver.value == "scene" and kind.value == "pen_offset" and "when" in fields:
        problem(fields["when"], "pen_offset takes no 'when': a pen settles in the fingers when it is grasped")
        return None
    when = _trigger(driver.value, kind.value, fields.get("when"), entry, problem)
    params = {}
    for name, param in kinds[kind.value].items():
        item = fields.get(name)
        if item is None and param.default is None:
            problem(entry, f"{driver.value} {kind.value} needs '{name}'")
        elif item is None:
            params[name] = param.default
        else:
            params[name] = _parameter(param, name, item, problem)
    unknown = [name for name in fields if name not in ("driver", "kind", "when", *kinds[kind.value])]
    for name in unknown:
        problem(Item(None, entry.key_loc(name)), f"unknown option {name!r} for {driver.value} {kind.value}")
    if when is None or unknown or len(params) < len(kinds[kind.value]) or any(v is None for v in params.values()):
        return None
    trigger, at, point = when
    return Fault(driver.value, kind.value, trigger, at, params, str(entry.loc), point)


def _closest(name: str, options: list[str]) -> str | None:
    """The option most like ``name`` (a misspelling), preferring one of about its length."""

    def likeness(option: str) -> tuple[float, int]:
        return difflib.SequenceMatcher(None, name, option).ratio(), -abs(len(option) - len(name))

    best = max(options, key=likeness)
    return best if likeness(best)[0] >= 0.6 else None


def _trigger(driver: str, kind: str, when: Item | None, entry: Item, problem) -> tuple[str, float, int] | None:
    """``(trigger, at, point)`` of a fault's ``when``; None after reporting a problem."""
    slip = driver == "scene" and kind == "plate_slip"  # the workpiece turns in the hand at a capture
    if driver == "scene" and when is None and not slip:
        return "start", 0.0, 0
    if slip:
        names = ["capture"]
    elif driver == "scene":
        names = ["stroke"]
    else:
        names = [name for name in TRIGGERS if name != "capture" or driver == "camera"]
    value = when.value if when is not None else None
    if not isinstance(value, dict) or not value or not set(value) <= {*names, "point"}:
        problem(when or entry, f"'when' needs one of: {', '.join(names)} (with 'point', for a stroke)")
        return None
    given = [name for name in names if name in value]
    if len(given) != 1 or ("point" in value) != (given[0] == "stroke"):
        problem(when, f"'when' needs exactly one of: {', '.join(names)} ('point' goes with 'stroke')")
        return None
    name = given[0]
    whole = name in ("count", "capture", "stroke")
    checked = [(name, value[name])] + ([("point", value["point"])] if name == "stroke" else [])
    for field_name, item in checked:
        number = item.value
        least = 1 if field_name in ("count", "capture") else 0
        if (
            isinstance(number, bool)
            or not isinstance(number, (int, float))
            or (whole and not isinstance(number, int))
            or number < least
        ):
            expected = f"a whole number of at least {least}" if whole else "a number >= 0"
            problem(item, f"{field_name} must be {expected}, got {number!r}")
            return None
    return TRIGGERS[name], float(value[name].value), int(value["point"].value) if name == "stroke" else 0


def _parameter(param: Param, name: str, item: Item, problem) -> Any:
    """A checked parameter value; None after reporting a problem."""
    value = item.value
    if param.type == "name":
        if isinstance(value, str) and value:
            return value
        problem(item, f"'{name}' must be a name, got {item.plain()!r}")
        return None
    if param.type == "vector":
        numbers = value if isinstance(value, list) else []
        if len(numbers) == 3 and all(
            isinstance(v.value, (int, float)) and not isinstance(v.value, bool) and math.isfinite(v.value)
            for v in numbers
        ):
            return tuple(float(v.value) for v in numbers)
        problem(item, f"'{name}' must be a list of 3 numbers, got {item.plain()!r}")
        return None
    signed = param.type == "angle"
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float))
        or math.isnan(value)
        or (not signed and value < 0)
    ):
        problem(item, f"'{name}' must be a number{'' if signed else ' >= 0'}, got {value!r}")
        return None
    return float(value)
