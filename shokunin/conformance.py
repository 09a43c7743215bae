"""``shokunin conformance``: a running set of drivers checked against the bus contract (docs/bus.md).

A lab's own hardware drivers, or ours (``shokunin drivers``), are what a tree sees only through
the bus, so the contract is checked there too, from a session of its own: the liveliness tokens,
each state's schema and rate, the read-only commands' replies, and that bad input moves nothing
and gets an error reply naming what was wrong. Only with ``motion`` does it move the arm: a small
move, a stop during a move, the lease between two clients and a lost client. Every wait is
bounded; every session it opens is closed.
"""

from __future__ import annotations

import json
import math
import re
import secrets
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TextIO

import numpy as np
import orjson
import zenoh
from pydantic import ValidationError

from shokunin.bus import (
    MAX_REQUEST_BYTES,
    BusError,
    client_key,
    decode,
    key,
    open_session,
    timed_out,
)
from shokunin.messages import DEVICES, ArmState, CaptureReply, Message, MoveReply, StopReply, TraceReply
from shokunin.security import BusSecurity

CONNECT_S = 5.0  # how long the endpoint may take to answer at all
REPLY_S = 2.0  # how long a command's reply may take (a capture: CAPTURE_S)
CAPTURE_S = 10.0
WINDOW_S = 1.0  # wall seconds of states counted for their rate
RATE_TOLERANCE = (0.5, 2.0)  # the measured rate's bounds, × the documented one
STILL_STATES = 3  # fresh states looked at after a bad input, to see that nothing moved
STILL = {"arm": ("q", 1e-4), "gripper": ("width", 1e-4), "bender": ("angle_deg", 0.1)}  # what stands, to within
STEP_S = 0.008  # a planned move's sampling period
NUDGE_RAD = 0.02  # the small move, on the last joint
STOP_BUDGET_S = 0.05  # from a stop's send to the state showing the arm standing
LOST_BUDGET_S = 1.0  # from a commanding client's loss to the arm standing


@dataclass
class Result:
    check: str
    device: str
    status: str  # pass, fail or skip
    seen: str


def passed(check: str, device: str, ok: bool, seen: str) -> Result:
    return Result(check, device, "pass" if ok else "fail", seen)


class Probe:
    """One session's view of the cell: every state as it arrives, and commands sent as a plain
    client (holding nothing) or as a client on the bus, with a lease of its own."""

    def __init__(self, session: zenoh.Session, cell: str):
        self.session, self.cell = session, cell
        self.id = str(session.info.zid())
        self._attachment = json.dumps({"client": self.id, "secret": secrets.token_hex(16)})
        self._changed = threading.Condition()
        self._latest: dict[str, tuple[dict[str, Any], float]] = {}  # device -> state, its arrival (monotonic)
        self._counts: dict[str, int] = {}
        self._log: dict[str, list[bytes]] | None = None  # while recording: every state's payload
        self._token = session.liveliness().declare_token(client_key(cell, self.id))
        self._subscriber = session.declare_subscriber(key(cell, "*", "state"), self._on_state)

    def _on_state(self, sample: zenoh.Sample) -> None:
        device = str(sample.key_expr).split("/")[2]
        data = sample.payload.to_bytes()
        try:
            message = decode(sample.payload, device)
        except BusError:
            message = None
        with self._changed:
            self._counts[device] = self._counts.get(device, 0) + 1
            if message is not None:
                self._latest[device] = (message, time.monotonic())
            if self._log is not None:
                self._log.setdefault(device, []).append(data)
            self._changed.notify_all()

    def alive(self) -> set[str]:
        replies = self.session.liveliness().get(key(self.cell, "*", "alive"), timeout=REPLY_S)
        return {str(reply.ok.key_expr).split("/")[2] for reply in replies if reply.ok is not None}

    def record(self, seconds: float) -> dict[str, list[bytes]]:
        """Every state's payload that arrives in the next ``seconds``, by device."""
        with self._changed:
            self._log = {}
        time.sleep(seconds)
        with self._changed:
            log, self._log = self._log, None
        return log

    def latest(self, device: str) -> dict[str, Any] | None:
        with self._changed:
            return self._latest.get(device, (None, 0.0))[0]

    def wait(self, device: str, until: Callable[[dict[str, Any]], bool], timeout_s: float) -> tuple[dict, float] | None:
        """The first state (and its arrival) for which ``until`` holds, or None after ``timeout_s``."""
        with self._changed:
            if self._changed.wait_for(lambda: device in self._latest and until(self._latest[device][0]), timeout_s):
                return self._latest[device]
        return None

    def fresh(self, device: str, count: int, timeout_s: float) -> dict[str, Any] | None:
        """The latest state once ``count`` more have arrived, or None."""
        with self._changed:
            target = self._counts.get(device, 0) + count
            if self._changed.wait_for(lambda: self._counts.get(device, 0) >= target, timeout_s):
                return self._latest.get(device, (None, 0.0))[0]
        return None

    def ask(
        self, device: str, command: str, payload: str | bytes = "{}", leased: bool = False, timeout_s: float = REPLY_S
    ) -> dict[str, Any] | None:
        """One query: its reply's fields (a binary reply's attachment, its payload under ``data``),
        ``{"unreadable": why}`` for a reply that is no JSON object, or None when none came."""
        return self.get(key(self.cell, device, command), payload, leased, timeout_s)

    def get(self, where: str, payload: str | bytes, leased: bool, timeout_s: float) -> dict[str, Any] | None:
        attachment = self._attachment if leased else None
        for reply in self.session.get(where, payload=payload, timeout=timeout_s, attachment=attachment):
            if reply.ok is None:
                return None if timed_out(reply) else {"unreadable": reply.err.payload.to_string()}
            try:
                if reply.ok.attachment is not None:
                    return {**decode(reply.ok.attachment, where), "data": reply.ok.payload.to_bytes()}
                return decode(reply.ok.payload, where)
            except BusError as exc:
                return {"unreadable": str(exc)}
        return None

    def close(self) -> None:
        self._subscriber.undeclare()
        self._token.undeclare()


# -- schemas ------------------------------------------------------------------------------------


def schema(device: str, name: str) -> type[Message] | None:
    """The declared reply (or, for ``state``, message) of a device's command (shokunin.messages)."""
    return next((reply for command, _, reply in DEVICES.get(device, []) if command == name), None)


def misfit(message: dict[str, Any] | None, model: type[Message], reply: bool = True) -> str | None:
    """What is wrong with ``message`` as ``model`` says it (strictly: a string is no number), or None."""
    if message is None:
        return "no reply"
    if reply and message.get("ok") is not True:
        return f"not ok: {_short(message)}"
    fields = {name: value for name, value in message.items() if name not in ("ok", "data", "clock")}
    missing = sorted(set(model.model_fields) - set(fields))
    if missing:
        return f"missing {', '.join(missing)}"
    try:
        model.model_validate(fields, strict=True)
    except ValidationError as exc:
        error = exc.errors()[0]
        return f"{'.'.join(map(str, error['loc']))}: {error['msg']} (got {error['input']!r})"
    return None


def _short(message: Any, most: int = 120) -> str:
    text = json.dumps({k: v for k, v in message.items() if k != "data"}) if isinstance(message, dict) else str(message)
    return text if len(text) <= most else text[: most - 1] + "…"


# -- the checks ---------------------------------------------------------------------------------


def check_alive(alive: set[str], devices: list[str], cell: str) -> list[Result]:
    if not devices:
        return [passed("alive", "*", False, f"no token at {key(cell, '*', 'alive')}")]
    return [
        passed("alive", d, d in alive, f"{key(cell, d, 'alive')} {'present' if d in alive else 'absent'}")
        for d in devices
    ]


def check_state_schema(device: str, log: list[bytes]) -> Result:
    """Each state of the window decodes (strict JSON), has its schema's fields and a clock."""
    model = schema(device, "state")
    if model is None:
        return Result("state schema", device, "skip", "no declared state")
    if not log:
        return passed("state schema", device, False, "no state arrived")
    for data in log:
        try:
            message = orjson.loads(data)  # strict: no NaN or Infinity
        except orjson.JSONDecodeError as exc:
            return passed("state schema", device, False, f"not JSON: {exc}")
        problem = misfit(message, model, reply=False) if isinstance(message, dict) else "not a JSON object"
        if problem is None and not re.fullmatch(r"max|x[0-9.e+-]+", str(message.get("clock"))):
            problem = f"clock {message.get('clock')!r}, not max or x<rate>"
        if problem is not None:
            return passed("state schema", device, False, problem)
    return passed("state schema", device, True, f"{len(log)} states, each as {model.__name__} says")


def _clock(data: bytes) -> str:
    """The clock a state says its driver keeps (``x1`` when it says none)."""
    try:
        return str(orjson.loads(data).get("clock", "x1"))
    except (orjson.JSONDecodeError, AttributeError):
        return "x1"


def check_state_rate(device: str, log: list[bytes], window_s: float) -> Result:
    """The rate the states arrive at, against the documented one × the clock's pace."""
    model = schema(device, "state")
    nominal = re.search(r"([0-9.]+) Hz", model.published) if model is not None else None
    if nominal is None:
        return Result("state rate", device, "skip", "no documented rate")
    if not log:
        return passed("state rate", device, False, "no state arrived")
    clock = _clock(log[-1])
    if clock == "max":
        return Result("state rate", device, "skip", "in lockstep: no rate of its own")
    pace = float(clock[1:]) if re.fullmatch(r"x[0-9.]+", clock) else 1.0
    expected = float(nominal.group(1)) * pace
    measured = len(log) / window_s
    low, high = RATE_TOLERANCE
    ok = low * expected <= measured <= high * expected
    return passed("state rate", device, ok, f"{measured:.0f} Hz; documented {nominal.group(1)} Hz × {pace:g} ({clock})")


def check_capture(probe: Probe) -> Result:
    """A capture (it moves nothing): a binary reply, its attachment as CaptureReply says, count × 12 bytes."""
    reply = probe.ask("camera", "capture", timeout_s=CAPTURE_S)
    problem = misfit(reply, CaptureReply)
    if problem is None and len(reply["data"]) != 12 * reply["count"]:
        problem = f"{len(reply['data'])} bytes of payload for {reply['count']} points"
    return passed(
        "reply capture", "camera", problem is None, problem or f"{reply['count']} points, {reply['encoding']}"
    )


def check_trace(probe: Probe) -> Result:
    """The F/T's trace (simulation only: a real sensor need not serve it)."""
    reply = probe.ask("ft", "trace", json.dumps({"clear": False}))
    if reply is None:
        return Result("reply trace", "ft", "skip", "not served (simulation only)")
    problem = misfit(reply, TraceReply)
    return passed("reply trace", "ft", problem is None, problem or f"{len(reply['points'])} points")


def check_release(probe: Probe, device: str) -> Result:
    """``release``, the lease's own command every device serves: harmless from a client holding nothing."""
    reply = probe.ask(device, "release", leased=True)
    ok = reply is not None and reply.get("ok") is True and isinstance(reply.get("released"), bool)
    return passed("reply release", device, ok, _short(reply) if reply is not None else "no reply")


@dataclass
class BadInput:
    """A request the contract says is refused, naming what was wrong (any of ``hints``), moving nothing."""

    name: str
    device: str
    command: str
    payload: Callable[[dict[str, Any]], str | bytes]  # from the device's latest state
    hints: tuple[str, ...]


def _move(times: list, positions: list) -> str:
    return json.dumps({"times": times, "positions": positions})


def _with(q: list[float], joint: int, value: Any) -> list:
    return [*q[:joint], value, *q[joint + 1 :]]


def _oversize(state: dict[str, Any]) -> bytes:
    move = _move([0, 1], [state["q"], state["q"]]).encode()
    return move[:-1] + b', "padding": "' + b"x" * (MAX_REQUEST_BYTES + 1 - len(move)) + b'"}'


def _first_joint(state: dict[str, Any], value: float, duration_s: float = 1.0) -> str:
    """A move of the arm's first joint from where it stands to ``value`` (json writes NaN as NaN)."""
    return _move([0, duration_s], [state["q"], _with(state["q"], 0, value)])


BAD_INPUTS = [
    BadInput("nan", "arm", "move", lambda s: _first_joint(s, math.nan), ("nan", "finite")),
    BadInput("infinity", "arm", "move", lambda s: _first_joint(s, math.inf), ("infinity", "finite")),
    BadInput("off-limit", "arm", "move", lambda s: _first_joint(s, s["q"][0] + 100.0, 600.0), ("joint", "limit")),
    BadInput("oversize", "arm", "move", _oversize, ("bytes", "size", "large")),
    BadInput("not JSON", "arm", "move", lambda s: b"{not json", ("json",)),
    BadInput("string number", "arm", "move", lambda s: _move(["0", "1"], [s["q"], s["q"]]), ("times",)),
    BadInput("missing field", "arm", "move", lambda s: json.dumps({"positions": [s["q"], s["q"]]}), ("times",)),
    BadInput("not JSON", "gripper", "close", lambda s: b"[not json", ("json",)),
    BadInput("nan", "bender", "bend", lambda s: '{"angle_deg": NaN}', ("nan", "finite")),
    BadInput("off-limit", "bender", "bend", lambda s: '{"angle_deg": 1000}', ("angle_deg",)),
    BadInput("string number", "bender", "bend", lambda s: '{"angle_deg": "10"}', ("angle_deg",)),
]


def still(probe: Probe, device: str, before: dict[str, Any]) -> str | None:
    """Why the device's state shows it moved since ``before`` (and it is stopped, to be safe), or None."""
    after = probe.fresh(device, STILL_STATES, REPLY_S)
    if after is None:
        return "no state after it"
    field, tolerance = STILL[device]
    moved = after.get("moving") is True or after.get("trajectory") != before.get("trajectory")
    try:
        change = float(np.max(np.abs(np.subtract(after[field], before[field]))))
    except (KeyError, TypeError, ValueError):
        return f"no {field} to compare"
    if not moved and change <= tolerance:
        return None
    probe.ask(device, "stop")
    return f"it moved: {field} changed by {change:.3g}, moving {after.get('moving')}; stop sent"


def check_bad_input(probe: Probe, case: BadInput) -> Result:
    check = f"bad input {case.name}"
    before = probe.latest(case.device)
    if before is None:
        return passed(check, case.device, False, "no state to compare with")
    try:
        payload = case.payload(before)
    except (KeyError, TypeError, IndexError):
        return passed(check, case.device, False, "its state lacks what the request is made from")
    reply = probe.ask(case.device, case.command, payload, timeout_s=REPLY_S + 3.0)
    where = f"{probe.cell}/{case.device}/{case.command}"
    error = str(reply.get("error", "")) if reply is not None else ""
    if reply is None:
        problem = "no reply"
    elif reply.get("ok") is not False:
        problem = f"accepted: {_short(reply)}"
    elif where not in error or not any(hint in error.lower() for hint in case.hints):
        problem = f"the error names not both {where} and {' or '.join(case.hints)}: {error!r}"
    else:
        problem = None
    moved = still(probe, case.device, before)  # looked at whatever the reply: a moving arm is stopped
    problem = "; ".join(p for p in (problem, moved) if p) or None
    return passed(check, case.device, problem is None, problem or _short(error))


def check_wildcard(probe: Probe, devices: list[str]) -> list[Result]:
    """``get shokunin/<cell>/**`` gets no reply and runs nothing."""
    before = {device: probe.latest(device) for device in devices if device in STILL}
    reply = probe.get(f"shokunin/{probe.cell}/**", "{}", leased=False, timeout_s=1.0)
    results = [passed("wildcard", "*", reply is None, "no reply" if reply is None else f"answered: {_short(reply)}")]
    for device, state in before.items():
        problem = "no state to compare with" if state is None else still(probe, device, state)
        results.append(passed("wildcard runs nothing", device, problem is None, problem or "did not move"))
    return results


# -- motion (only with --motion) ----------------------------------------------------------------


def plan(start: list[float], goal: list[float], duration_s: float) -> str:
    """A ``move`` request from ``start`` to ``goal``: a half-cosine in ``duration_s``, every STEP_S."""
    times = np.linspace(0.0, duration_s, max(2, round(duration_s / STEP_S)) + 1)
    share = (1.0 - np.cos(np.pi * times / duration_s)) / 2.0
    positions = np.asarray(start) + share[:, None] * (np.asarray(goal) - np.asarray(start))
    return _move(times.tolist(), positions.tolist())


def nudged(q: list[float], rad: float) -> list[float]:
    """``q`` with its last joint turned ``rad`` towards zero (likely the middle of its range)."""
    return _with(q, len(q) - 1, q[-1] - math.copysign(rad, q[-1]))


def go(probe: Probe, goal: list[float], duration_s: float) -> tuple[dict | None, str | None]:
    """Move the arm (with this client's lease) from where it stands to ``goal``: the reply and
    what went wrong, or None once it stands there."""
    reply = probe.ask("arm", "move", plan(probe.latest("arm")["q"], goal, duration_s), leased=True)
    problem = misfit(reply, MoveReply)
    if problem is not None:
        return reply, problem
    done = probe.wait("arm", lambda s: s.get("done") == reply["trajectory"] and not s["moving"], duration_s + 3.0)
    if done is None:
        return reply, f"not done within {duration_s + 3.0:g} s"
    off = float(np.max(np.abs(np.subtract(done[0]["q"], goal))))
    return reply, None if off < 1e-3 else f"stands {off * 1e3:.2f} mrad off the goal"


def check_move(probe: Probe) -> Result:
    q = probe.latest("arm")["q"]
    _, problem = go(probe, nudged(q, NUDGE_RAD), 0.5)
    return passed("move", "arm", problem is None, problem or f"{NUDGE_RAD} rad on joint {len(q) - 1} in 0.5 s, arrived")


def moving_away(probe: Probe, client: Probe, rad: float, duration_s: float) -> str | None:
    """Start a move of ``rad`` by ``client``; why it did not start, or None once the arm moves."""
    start = probe.latest("arm")["q"]
    reply = client.ask("arm", "move", plan(start, nudged(start, rad), duration_s), leased=True)
    problem = misfit(reply, MoveReply)
    if problem is not None:
        return problem
    if probe.wait("arm", lambda s: s["moving"] and abs(s["q"][-1] - start[-1]) > 1e-3, duration_s) is None:
        return "it never moved"
    return None


def check_stop(probe: Probe) -> Result:
    """A stop during a move: how long until the state shows the arm standing, and that it stays."""
    problem = moving_away(probe, probe, 0.05, 2.0)
    if problem is not None:
        return passed("stop latency", "arm", False, problem)
    sent = time.monotonic()
    reply = probe.ask("arm", "stop", leased=True)
    standing = probe.wait("arm", lambda s: not s["moving"], 1.0)
    problem = misfit(reply, StopReply)
    if standing is None:
        return passed("stop latency", "arm", False, "still moving 1 s after the stop")
    latency = standing[1] - sent
    problem = problem or still(probe, "arm", standing[0])
    ok = problem is None and latency < STOP_BUDGET_S
    return passed("stop latency", "arm", ok, problem or f"{latency * 1e3:.0f} ms (budget {STOP_BUDGET_S * 1e3:.0f})")


def check_lease(probe: Probe, connect: list[str], security: BusSecurity | None) -> Result:
    """A holds the arm; B's command is refused ``held``, B's stop served; once A releases, B may command."""
    q = probe.latest("arm")["q"]
    standstill = _move([0, 0.1], [q, q])
    held = probe.ask("arm", "move", standstill, leased=True)
    if held is None or held.get("ok") is not True:
        return passed("lease", "arm", False, f"A's standstill move: {_short(held) if held else 'no reply'}")
    with opened(connect, security, probe.cell) as other:
        refused = other.ask("arm", "move", standstill, leased=True)
        stop = other.ask("arm", "stop", leased=True)
        released = probe.ask("arm", "release", leased=True)
        served = other.ask("arm", "move", standstill, leased=True)
        other.ask("arm", "release", leased=True)
    steps = [
        ("B refused", refused is not None and refused.get("ok") is False and refused.get("held") is True, refused),
        ("B's stop served", stop is not None and stop.get("ok") is True, stop),
        ("A released", released is not None and released.get("released") is True, released),
        ("B served after", served is not None and served.get("ok") is True, served),
    ]
    failed = [f"{name}: {_short(reply) if reply else 'no reply'}" for name, ok, reply in steps if not ok]
    return passed("lease", "arm", not failed, "; ".join(failed) or ", ".join(name for name, _, _ in steps))


def check_lost_client(probe: Probe, connect: list[str], security: BusSecurity | None) -> Result:
    """A client starts a move and its session closes: the arm stops within LOST_BUDGET_S."""
    session = open_session(connect=connect, security=security)
    try:
        problem = moving_away(probe, Probe(session, probe.cell), 0.05, 2.0)
    finally:
        lost = time.monotonic()
        session.close()  # its token goes with it
    if problem is not None:
        return passed("lost client", "arm", False, problem)
    standing = probe.wait("arm", lambda s: not s["moving"], 3.0)
    if standing is None:
        return passed("lost client", "arm", False, "still moving 3 s after its client left")
    took = standing[1] - lost
    return passed("lost client", "arm", took < LOST_BUDGET_S, f"stopped {took * 1e3:.0f} ms after its client left")


class opened:
    """A Probe on a session of its own, both closed on leaving."""

    def __init__(self, connect: list[str], security: BusSecurity | None, cell: str):
        self.session = open_session(connect=connect, security=security)
        self.probe = Probe(self.session, cell)

    def __enter__(self) -> Probe:
        return self.probe

    def __exit__(self, *_: Any) -> None:
        self.probe.close()
        self.session.close()


# -- the run ------------------------------------------------------------------------------------


def check(
    connect: list[str],
    security: BusSecurity | None = None,
    cell: str = "sim",
    devices: list[str] | None = None,
    motion: bool = False,
) -> list[Result]:
    """Every check against the drivers at ``connect``; ``devices``: those asked (default: those
    alive). BusError when nothing answers there."""
    with opened(connect, security, cell) as probe:
        end = time.monotonic() + CONNECT_S
        while not list(probe.session.info.peers_zid()) and time.monotonic() < end:
            time.sleep(0.05)
        if not list(probe.session.info.peers_zid()):
            raise BusError(f"nothing answers at {', '.join(connect)} within {CONNECT_S:g} s")
        alive = probe.alive()
        devices = devices or sorted(alive)
        results = check_alive(alive, devices, cell)
        present = [device for device in devices if device in alive]
        for device in present:
            probe.wait(device, lambda s: True, REPLY_S)  # a first state, for what compares with it
        log = probe.record(WINDOW_S)
        for device in present:
            results += [
                check_state_schema(device, log.get(device, [])),
                check_state_rate(device, log.get(device, []), WINDOW_S),
            ]
        results += [check_release(probe, device) for device in present]
        if "camera" in present:
            results.append(check_capture(probe))
        if "ft" in present:
            results.append(check_trace(probe))
        results += [check_bad_input(probe, case) for case in BAD_INPUTS if case.device in present]
        results += check_wildcard(probe, present)
        if motion and "arm" in present:
            results += check_motion(probe, connect, security)
        return results


MOTION = ("move", "stop latency", "lease", "lost client")


def check_motion(probe: Probe, connect: list[str], security: BusSecurity | None) -> list[Result]:
    """The checks that move the arm, an arm whose state conforms only; it ends where it stood."""
    state = probe.latest("arm")
    problem = misfit(state, ArmState, reply=False) if state is not None else "no state"
    if problem is not None:
        return [Result(name, "arm", "skip", f"not moved: its state is not an ArmState ({problem})") for name in MOTION]
    results = [check_move(probe), check_stop(probe), check_lease(probe, connect, security)]
    results.append(check_lost_client(probe, connect, security))
    go(probe, state["q"], 1.0)  # back where it stood
    probe.ask("arm", "release", leased=True)
    return results


def table(results: list[Result]) -> str:
    rows = [("check", "device", "result", "seen")] + [(r.check, r.device, r.status, r.seen) for r in results]
    widths = [max(len(row[i]) for row in rows) for i in range(3)]
    return "\n".join("  ".join([*(cell.ljust(w) for cell, w in zip(row, widths)), row[3]]) for row in rows) + "\n"


def run(
    connect: list[str],
    security: BusSecurity | None = None,
    cell: str = "sim",
    devices: list[str] | None = None,
    motion: bool = False,
    out: TextIO | None = None,
) -> int:
    """Print the table of :func:`check`; 0 when every check passes, 1 when any fails."""
    results = check(connect, security, cell, devices, motion)
    failed = sum(r.status == "fail" for r in results)
    summary = f"{failed} of {len(results)} checks failed" if failed else f"all {len(results)} checks passed"
    print(table(results) + summary, file=out)
    return 1 if failed else 0
