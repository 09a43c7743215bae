"""Fault files (SPEC §6): what goes wrong, in which driver, and when.

```yaml
faults:
  - {driver: arm, kind: reject, when: {count: 2}}                  # the 2nd move is refused
  - {driver: arm, kind: stall, when: {after_s: 1.0}, duration_s: 0.5}
  - {driver: arm, kind: crash, when: {after_s: 3.0}}
  - {driver: bus, kind: delay, when: {count: 1}, seconds: 0.05, duration_s: 2.0}
  - {driver: bus, kind: drop, when: {count: 3}}                    # the 3rd request gets no reply
```

``when`` is ``after_s`` (simulated seconds since the driver started) or ``count`` (the n-th
command the driver serves, 1-based; for ``bus``, the n-th request of any driver). A fault fires
once, and each firing is published on ``shokunin/<cell>/<device>/fault`` so the run journals it.
Kinds of drivers that are not simulated yet (ft, camera, bender, scene) are refused at load, like
unknown ones, rather than silently never firing.
"""

from __future__ import annotations

import difflib
import math
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .document import Item, read_yaml
from .errors import LoadError, Location, Problem
from .loader import display_path

# kind -> its parameters and their defaults (None: required)
KINDS: dict[str, dict[str, dict[str, float | None]]] = {
    "arm": {"crash": {}, "stall": {"duration_s": math.inf}, "reject": {}},
    "bus": {"delay": {"seconds": None, "duration_s": math.inf}, "drop": {}},
}
NOT_SIMULATED_YET = {
    "scene": ("surface_offset", "pen_offset", "machine_offset"),
    "ft": ("lost_surface", "in_hand_slip", "blocked", "noise"),
    "camera": ("occlusion", "noise", "drop"),
    "bender": ("can_timeout", "can_error_frame", "stall"),
}
TRIGGERS = ("after_s", "count")


@dataclass
class Fault:
    driver: str
    kind: str
    trigger: str  # after_s or count
    at: float
    params: dict[str, float]
    where: str  # file:line:col of its entry, for the journal
    fired_at: float | None = field(default=None, compare=False)  # simulated time it fired

    def due(self, elapsed_s: float, count: int) -> bool:
        """Whether the fault fires now (once): at ``elapsed_s`` after the start, or at command ``count``."""
        if self.fired_at is not None:
            return False
        return elapsed_s >= self.at if self.trigger == "after_s" else count >= self.at

    def active(self, elapsed_s: float) -> bool:
        """Whether a fault with a duration is in force at ``elapsed_s``."""
        return self.fired_at is not None and elapsed_s < self.fired_at + self.params.get("duration_s", 0.0)

    def event(self) -> dict[str, Any]:
        """The fault as a journal event's fields."""
        return {"kind": self.kind, "trigger": {self.trigger: self.at}, **self.params, "where": self.where}


class FaultPlan:
    """The faults of one run, by driver; shared by the drivers, thread-safe."""

    def __init__(self, faults: list[Fault] | None = None):
        self.faults = faults or []
        self.lock = threading.Lock()
        self.started = time.monotonic()  # bus faults' after_s counts from here
        self.bus_requests = 0  # requests served by any driver, for the bus faults' count

    def count_bus_request(self) -> tuple[float, int]:
        """Count one request to any driver; returns the seconds since the drivers started and
        the request's number, which the bus faults trigger on."""
        with self.lock:
            self.bus_requests += 1
            return time.monotonic() - self.started, self.bus_requests

    def of(self, driver: str) -> list[Fault]:
        return [fault for fault in self.faults if fault.driver == driver]

    def fire(self, driver: str, elapsed_s: float, count: int) -> list[Fault]:
        """The faults of ``driver`` due now; each is marked fired and returned only once."""
        with self.lock:
            due = [fault for fault in self.of(driver) if fault.due(elapsed_s, count)]
            for fault in due:
                fault.fired_at = elapsed_s
        return due


def load_faults(path: str | Path) -> FaultPlan:
    """Read and check a fault file; LoadError lists every problem, with its place."""
    path = Path(path)
    display = display_path(path)
    try:
        doc = read_yaml(path.read_text(encoding="utf-8"), display)
    except (OSError, UnicodeDecodeError) as exc:
        raise LoadError([Problem(Location(display), "", f"cannot read fault file: {exc}")]) from None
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
    if driver.value in NOT_SIMULATED_YET:
        known = kind.value in NOT_SIMULATED_YET[driver.value]
        problem(driver, f"driver '{driver.value}' is not simulated yet" + ("" if known else f" (and has no kind {kind.value!r})"))
        return None
    if driver.value not in KINDS:
        close = difflib.get_close_matches(str(driver.value), list(KINDS), n=1) or difflib.get_close_matches(
            str(driver.value), list(NOT_SIMULATED_YET), n=1
        )
        problem(driver, f"unknown driver {driver.value!r}" + (f" (expected {close[0]})" if close else ""))
        return None
    kinds = KINDS[driver.value]
    if kind.value not in kinds:
        problem(kind, f"unknown kind {kind.value!r} for {driver.value} (expected one of: {', '.join(kinds)})")
        return None
    ok = True
    when = fields.get("when")
    trigger, at = None, None
    if when is None or not isinstance(when.value, dict) or len(when.value) != 1 or next(iter(when.value)) not in TRIGGERS:
        problem(when or entry, f"'when' needs exactly one of: {', '.join(TRIGGERS)}")
        ok = False
    else:
        (trigger, value), = when.value.items()
        at = value.value
        whole = trigger != "count" or isinstance(at, int)
        if isinstance(at, bool) or not isinstance(at, (int, float)) or not whole or at < (1 if trigger == "count" else 0):
            expected = "a whole number of at least 1" if trigger == "count" else "a number >= 0"
            problem(value, f"{trigger} must be {expected}, got {at!r}")
            ok = False
    params: dict[str, float] = {}
    for name, default in kinds[kind.value].items():
        item = fields.get(name)
        if item is None:
            if default is None:
                problem(entry, f"{driver.value} {kind.value} needs '{name}'")
                ok = False
            else:
                params[name] = default
        elif isinstance(item.value, bool) or not isinstance(item.value, (int, float)) or item.value < 0:
            problem(item, f"'{name}' must be a number >= 0, got {item.value!r}")
            ok = False
        else:
            params[name] = float(item.value)
    for name, item in fields.items():
        if name not in ("driver", "kind", "when", *kinds[kind.value]):
            problem(Item(None, entry.key_loc(name)), f"unknown option {name!r} for {driver.value} {kind.value}")
            ok = False
    return Fault(driver.value, kind.value, trigger, float(at), params, str(entry.loc)) if ok else None
