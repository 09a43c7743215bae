"""The bus: how trees reach drivers, over Eclipse Zenoh (docs/bus.md).

Every key is ``shokunin/<cell>/<device>/<topic>``. A driver holds a liveliness token at
``.../alive``, publishes its state at ``.../state`` and serves each command as a queryable at
``.../<command>``. Messages are JSON objects; a command's reply is ``{"ok": true, ...}`` or
``{"ok": false, "error": "..."}``, so a plain zenoh client, written without this module, can read
states and send commands (docs/bus.md lists the keys and messages).

On one machine, peers listen and connect on ``tcp/127.0.0.1:<port>`` with multicast scouting off,
so parallel runs never find each other by accident; :func:`free_endpoint` picks a free port.
"""

from __future__ import annotations

import json
import queue
import re
import secrets
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import orjson
import zenoh

from shokunin.faults import FaultKind
from shokunin.runtime.clock import Clock
from shokunin.runtime.errors import DeviceFault, ShokuninError
from shokunin.security import BusSecurity, check_endpoints

ROOT = "shokunin"
DEFAULT_CELL = "sim"


class BusError(ShokuninError):
    """A command that got no reply, an error reply, or a message that is not what it should be."""


class CommandError(ShokuninError):
    """Raised by a command handler to send an error reply (``{"ok": false, "error": ...}``);
    ``transient``: the same request may succeed if sent again (a dropped camera frame); ``lost``:
    the device is going away (a crash), which the client must not learn only from its liveliness,
    whose notice may come after the reply; ``held``: another client holds the device's lease."""

    def __init__(self, message: str, transient: bool = False, lost: bool = False, held: bool = False):
        super().__init__(message)
        self.transient, self.lost, self.held = transient, lost, held


IDEMPOTENT = frozenset({"state", "stop", "capture"})  # commands sent again when their reply is lost
MAX_REQUEST_BYTES = 4_000_000  # a larger request is refused unread: decoding it would hold up the driver
TRIES = 3  # sends of an idempotent command before its device counts as failed
UNLEASED = frozenset({"stop", "release"})  # commands anyone may send: a stop must never wait on a lease
ZENOH_ID = re.compile(r"[0-9a-f]{1,32}")  # how a session's id, and so a client's, is written
CLIENT_CHECK_S = 0.5  # how long a driver asks the bus whether a new client's liveliness token is there


def key(cell: str, device: str, topic: str) -> str:
    return f"{ROOT}/{cell}/{device}/{topic}"


def client_key(cell: str, client: str) -> str:
    """The liveliness token of a client session (``client``: its zenoh id)."""
    return f"{ROOT}/{cell}/clients/{client}"


def free_endpoint() -> str:
    """A loopback TCP endpoint on a port nobody uses now."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{probe.getsockname()[1]}"


def open_session(
    listen: list[str] | tuple[str, ...] = (),
    connect: list[str] | tuple[str, ...] = (),
    security: BusSecurity | None = None,
) -> zenoh.Session:
    """A zenoh peer on explicit endpoints only: no multicast or gossip scouting, no shared
    memory; with ``security``, mutual TLS, passwords and access control (:mod:`shokunin.security`).

    Shared memory is off because zenoh (1.x) never unmaps a peer's segments: the drivers kept
    each run's 16 MiB pool, and its FDs, until they exited (eclipse-zenoh/zenoh#2787)."""
    check_endpoints([*listen, *connect], security, "--listen/--connect")
    config = zenoh.Config()
    if security is not None:
        security.apply(config)
    config.insert_json5("mode", '"peer"')
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("scouting/gossip/enabled", "false")
    config.insert_json5("transport/shared_memory/enabled", "false")
    config.insert_json5("listen/endpoints", json.dumps(list(listen)))
    config.insert_json5("connect/endpoints", json.dumps(list(connect)))
    try:
        return zenoh.open(config)
    except zenoh.ZError as exc:  # an endpoint taken or malformed, a certificate that does not load
        where = f" (security file {security.source})" if security is not None else ""
        raise BusError(f"cannot open the bus session{where}: {exc}") from None


NON_FINITE = ("NaN", "Infinity", "-Infinity")  # what Python's json writes for floats that JSON has not


def decode(payload: Any, where: str) -> dict[str, Any]:
    """A JSON object from a zenoh payload (strict JSON: no NaN or Infinity); BusError naming
    ``where`` otherwise. orjson, a third of the standard module's time: a 1.6 MB move holds
    the interpreter, and so a stop behind it, 19 ms rather than 65."""
    data = payload.to_bytes() if payload is not None else b"{}"
    try:
        message = orjson.loads(data)
    except orjson.JSONDecodeError as exc:  # also for NaN, Infinity and text that is not UTF-8
        constant = next((c for c in NON_FINITE if data.startswith(c.encode(), exc.pos)), None)
        reason = f"{constant} is not a JSON number, at character {exc.pos}" if constant else str(exc)
        raise BusError(f"{where}: not JSON ({reason})") from None
    if not isinstance(message, dict):
        raise BusError(f"{where}: expected a JSON object, got {type(message).__name__}")
    return message


def _lease(query: zenoh.Query, where: str) -> tuple[str, str] | None:
    """Who sends ``query``: the client id and secret its session attaches, or None."""
    fields = decode(query.attachment, where) if query.attachment is not None else {}
    client, secret = fields.get("client"), fields.get("secret")
    return (client, secret) if isinstance(client, str) and isinstance(secret, str) and secret else None


@dataclass
class Binary:
    """A command's reply with bulk data: ``data`` is the payload (encoding
    ``application/octet-stream``), ``fields`` go, with ``"ok": true``, as JSON in the attachment."""

    data: bytes
    fields: dict[str, Any]


# the arm's force-mode limits, what its driver refuses a path beyond (shokunin.drivers.arm holds them too)
MAX_TOOL_SPEED = 0.25  # m/s along a force-mode path: ISO 10218's reduced speed (drawing runs at 0.02)
MAX_FORCE = 50.0  # N: the most contact force a force-mode path may hold
CLOUD_ENCODING = "float32-le xyz"  # a camera's cloud as a Binary payload: count x 3 little-endian float32


def points_from_reply(reply: dict[str, Any]) -> np.ndarray:
    """The cloud of a ``capture`` reply (as :meth:`BusClient.request` returns it), count × 3."""
    if reply.get("encoding") != CLOUD_ENCODING:
        raise ValueError(f"unknown cloud encoding {reply.get('encoding')!r}")
    points = np.frombuffer(reply["data"], dtype="<f4").reshape(-1, 3)
    if len(points) != reply["count"]:
        raise ValueError(f"the reply says {reply['count']} points but carries {len(points)}")
    return points.astype(np.float64)


Handler = Callable[[dict[str, Any]], "dict[str, Any] | Binary"]


class DriverEndpoint:
    """A driver's side of the bus: its queryables, its publishers and its liveliness token.

    ``commands`` maps each command to ``handler(request) -> reply fields``; a CommandError or a
    malformed request becomes an error reply, never a dead driver. The ``background`` commands
    (long checks: a large move) are answered in order on a worker thread of their own, so that
    they never hold up the others (a stop). The token is declared after the queryables, so a
    client that sees the driver alive can already reach its commands.

    The lease: the first client on the bus (its liveliness token at ``.../clients/<id>``) to
    command the device holds it until it sends ``release`` or its token goes; meanwhile another
    client's commands are refused, except those of :data:`UNLEASED` (anyone may stop a device).
    Who asks is the query's attachment, ``{"client": id, "secret": s}``, never its payload; the
    id is public (the tokens show it), so the lease is the id and the secret together, and a
    refusal names neither. A request without both, or from a client not on the bus, is served
    only while nobody holds the device, and holds nothing.
    """

    def __init__(
        self,
        session: zenoh.Session,
        device: str,
        commands: dict[str, Handler] | None = None,
        cell: str = DEFAULT_CELL,
        faults: Any = None,
        background: frozenset[str] = frozenset(),
        lockstep: bool = False,
        clock: Clock | None = None,
    ):
        self.session, self.device, self.cell = session, device, cell
        self.clock_mode = (clock or Clock()).mode  # every state says which clock its driver keeps
        # lockstep (a simulation in lockstep with an embedded run): every message is delivered, the
        # publisher waits rather than drop one, and a state goes out only at flush(), the latest
        # of each topic, when the run is about to wake (what it can see); else a slow subscriber
        # loses the oldest states
        self.lockstep = lockstep
        self._congestion = zenoh.CongestionControl.BLOCK if lockstep else zenoh.CongestionControl.DROP
        self._pending: dict[str, str] = {}  # in lockstep: the latest state of each topic, not sent yet
        self.sent: dict[str, int] = {}  # messages published, by topic
        self.faults = faults  # a FaultPlan whose bus faults (delay, drop) apply to these commands
        self.background = background
        self._publishers: dict[str, Any] = {}
        self._publish_lock = threading.Lock()
        self._watchers: list[Any] = []
        self._dropped: list[zenoh.Query] = []  # queries a bus drop fault left unanswered
        self._closed = False
        self._queue: queue.SimpleQueue[Callable[[], None] | None] = queue.SimpleQueue()
        self._worker = threading.Thread(target=self._serve_background, name=f"{device}-commands", daemon=True)
        if background:
            self._worker.start()
        self._lease_lock = threading.Lock()
        self.holder: str | None = None  # the client holding the lease
        self._secret: str | None = None  # and the secret its session attaches
        self._clients: set[str] = set()  # client sessions whose liveliness tokens are on the bus
        self._client_lost_callbacks: list[Callable[[str], None]] = []
        self._watchers.append(
            session.liveliness().declare_subscriber(client_key(cell, "*"), self._on_client, history=True)
        )
        commands = {**(commands or {}), "release": None}  # the lease's own (_serve)
        self._queryables = [
            session.declare_queryable(key(cell, device, name), self._answer(name, handler))
            for name, handler in commands.items()
        ]
        self._token = session.liveliness().declare_token(key(cell, device, "alive"))
        self.tap: Callable[[str, dict[str, Any]], None] | None = None  # told what goes both ways (a recording)

    def _answer(self, command: str, handler: Handler) -> Callable[[zenoh.Query], None]:
        where = f"{self.cell}/{self.device}/{command}"
        exact = key(self.cell, self.device, command)

        def on_query(query: zenoh.Query) -> None:
            if str(query.key_expr) != exact:
                return  # a wildcard query (discovery: shokunin/sim/**) actuates nothing and gets no reply
            if self.faults is not None and not self._bus_faults():
                with self._publish_lock:
                    self._dropped.append(query)  # kept unanswered until close: the caller times out
                return
            received = time.monotonic()
            if command in self.background:
                self._queue.put(lambda: serve(query, received))
            else:
                serve(query, received)

        def serve(query: zenoh.Query, received: float) -> None:
            try:
                self._serve(query, command, handler, where, received)
            finally:
                query.drop()  # the query ends: its reply goes now, also from the worker thread

        return on_query

    def _serve(self, query: zenoh.Query, command: str, handler: Handler, where: str, received: float) -> None:
        """Answer one query: the handler's reply, or an error reply saying what was wrong."""
        try:
            size = len(query.payload) if query.payload is not None else 0
            if size > MAX_REQUEST_BYTES:
                raise CommandError(f"a request of {size} bytes, over the limit of {MAX_REQUEST_BYTES}; nothing done")
            request = decode(query.payload, where)
            lease = _lease(query, where)
            request["client"] = lease[0] if lease else None  # who asks: its session, never the payload
            request["received_s"] = received  # when it arrived (monotonic clock): what came before a stop
            if self.tap is not None:
                self.tap(key(self.cell, self.device, command), request)
            if command not in UNLEASED:
                self._take_lease(lease)
            answer = self._release(lease) if command == "release" else handler(request)
            if isinstance(answer, Binary):
                attachment = json.dumps({"ok": True, **answer.fields})
                query.reply(
                    query.key_expr,
                    answer.data,
                    encoding=zenoh.Encoding.APPLICATION_OCTET_STREAM,
                    attachment=attachment,
                )
                if self.tap is not None:
                    fields = {**json.loads(attachment), "data_bytes": len(answer.data)}
                    self.tap(f"{key(self.cell, self.device, command)}/reply", fields)
                return
            reply = {"ok": True, **(answer or {})}
        except CommandError as exc:
            flags = {name: True for name in ("transient", "lost", "held") if getattr(exc, name)}
            reply = {"ok": False, "error": f"{where}: {exc}", **flags}
        except BusError as exc:  # decode() names the command already
            reply = {"ok": False, "error": str(exc)}
        except Exception as exc:  # noqa: BLE001 - a bug in a handler is reported to the caller
            reply = {"ok": False, "error": f"{where}: {type(exc).__name__}: {exc}"}
        try:
            text = json.dumps(reply, allow_nan=False)
        except ValueError:  # a reply never carries a non-finite number
            text = json.dumps({"ok": False, "error": f"{where}: the reply held a non-finite number"})
        query.reply(query.key_expr, text)
        if self.tap is not None:
            self.tap(f"{key(self.cell, self.device, command)}/reply", json.loads(text))

    def _serve_background(self) -> None:
        while (job := self._queue.get()) is not None:
            job()

    def _bus_faults(self) -> bool:
        """Apply the bus faults to a request; False when it is to be dropped."""
        plan = self.faults
        elapsed, count = plan.count_bus_request()
        fired = plan.fire("bus", elapsed, count)
        for fault in [
            *plan.fire("scene", elapsed, count, trigger="start"),
            *fired,
        ]:  # the scene's, at the first request
            self.publish("fault", {"driver": fault.driver, **fault.event()})
        delays = [f.params["seconds"] for f in plan.of("bus") if f.kind == FaultKind.DELAY and f.active(elapsed)]
        if delays:
            time.sleep(max(delays))
        return not any(f.kind == FaultKind.DROP for f in fired)

    def _take_lease(self, lease: tuple[str, str] | None) -> None:
        """Let a request of ``lease`` (client id, secret) through, taking the lease when it is free
        and the client is on the bus; CommandError when another holds it."""
        on_bus = lease is not None and self._on_bus(lease[0])
        with self._lease_lock:
            if self.holder is None and on_bus:
                self.holder, self._secret = lease
            held = self.holder is not None and (self.holder, self._secret) != lease
        if held:
            raise CommandError(f"refused: another client holds {self.device}; nothing done", held=True)

    def _on_bus(self, client: str) -> bool:
        """Whether the client's liveliness token is on the bus; a client first heard of is asked for."""
        with self._lease_lock:
            if client in self._clients:
                return True
        if not ZENOH_ID.fullmatch(client):
            return False  # not a zenoh id (a wildcard would match other clients' tokens): no lease
        replies = self.session.liveliness().get(client_key(self.cell, client), timeout=CLIENT_CHECK_S)
        return any(reply.ok is not None for reply in replies)

    def _on_client(self, sample: zenoh.Sample) -> None:
        client = str(sample.key_expr).rsplit("/", 1)[1]
        with self._lease_lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self._clients.add(client)
                return
            self._clients.discard(client)
            if self.holder == client:
                self.holder = self._secret = None  # a lease ends with its holder's session
            callbacks = list(self._client_lost_callbacks)
        for callback in callbacks:
            callback(client)

    def _release(self, lease: tuple[str, str] | None) -> dict[str, Any]:
        """``release``: the caller's lease ends (nothing happens if it holds none)."""
        with self._lease_lock:
            released = self.holder is not None and (self.holder, self._secret) == lease
            if released:
                self.holder = self._secret = None
        return {"released": released}

    def watch_clients(self, on_lost: Callable[[str], None]) -> None:
        """Call ``on_lost(client id)`` (on a zenoh thread) when a client session leaves the bus."""
        with self._lease_lock:
            self._client_lost_callbacks.append(on_lost)

    @property
    def withdrawn(self) -> bool:
        """Whether the liveliness token is gone (a crash, or closed)."""
        return self._token is None

    def withdraw(self) -> None:
        """Take the liveliness token away now (a crash): clients see the driver lost before any
        reply that follows. ``close`` still undeclares the rest."""
        with self._publish_lock:
            token, self._token = self._token, None
        if token is not None:
            token.undeclare()

    def publish(self, topic: str, message: dict[str, Any]) -> None:
        with self._publish_lock:
            if self._closed:
                return  # closed: a late handler has nobody to tell
            publisher = self._publisher(topic)
            if topic == "state":
                message = {**message, "clock": self.clock_mode}
            text = json.dumps(message, allow_nan=False)  # ValueError rather than NaN on the bus
            if self.lockstep and topic == "state":
                self._pending[topic] = text
                return
            self.sent[topic] = self.sent.get(topic, 0) + 1
        publisher.put(text)
        if self.tap is not None:
            self.tap(key(self.cell, self.device, topic), message)

    def flush(self) -> None:
        """Send the latest state held back in lockstep (the simulated clock calls it before the
        run wakes)."""
        with self._publish_lock:
            pending, self._pending = self._pending, {}
            if self._closed:
                return
            for topic in pending:
                self.sent[topic] = self.sent.get(topic, 0) + 1
            publishers = [(topic, self._publisher(topic), text) for topic, text in pending.items()]
        for topic, publisher, text in publishers:
            publisher.put(text)
            if self.tap is not None:
                self.tap(key(self.cell, self.device, topic), json.loads(text))

    def _publisher(self, topic: str) -> Any:
        """The topic's publisher, declared on first use (caller holds the publish lock)."""
        if topic not in self._publishers:
            self._publishers[topic] = self.session.declare_publisher(
                key(self.cell, self.device, topic), congestion_control=self._congestion
            )
        return self._publishers[topic]

    def heard(self, topics: tuple[str, ...] = ("state", "fault")) -> bool:
        """Whether a subscriber elsewhere matches each of ``topics`` (declaring their publishers)."""
        with self._publish_lock:
            publishers = [self._publisher(topic) for topic in topics]
        return all(publisher.matching_status.matching for publisher in publishers)

    def wait_heard(self, timeout_s: float, topics: tuple[str, ...] = ("state", "fault")) -> bool:
        """Wait until :meth:`heard`, told by the publishers' matching listeners (declared before
        the status is read, so no match is missed); False after ``timeout_s``. The callbacks only
        set an event: nothing holds a lock while zenoh runs them or is asked."""
        end = time.monotonic() + timeout_s
        with self._publish_lock:
            publishers = [self._publisher(topic) for topic in topics]
        matched = [threading.Event() for _ in publishers]

        def telling(event: threading.Event) -> Callable[[Any], None]:
            return lambda status: event.set() if status.matching else None

        listeners = [
            publisher.declare_matching_listener(telling(event))
            for publisher, event in zip(publishers, matched, strict=True)
        ]
        try:
            for publisher, event in zip(publishers, matched, strict=True):
                if publisher.matching_status.matching:
                    event.set()
            return all(event.wait(max(end - time.monotonic(), 0.0)) for event in matched)
        finally:
            for listener in listeners:
                listener.undeclare()

    def close(self) -> None:
        """Withdraw the driver: its liveliness token disappears for every client. Idempotent."""
        self.withdraw()
        with self._publish_lock:
            if self._closed:
                return
            self._closed = True
            entities = [*self._queryables, *self._publishers.values(), *self._watchers]
            dropped, self._dropped = self._dropped, []
            self._queryables.clear()
            self._publishers.clear()
            self._watchers.clear()
        for entity in entities:
            entity.undeclare()
        for query in dropped:
            query.drop()
        if self._worker.is_alive():
            self._queue.put(None)
            self._worker.join(5.0)


def timed_out(reply: zenoh.Reply) -> bool:
    """Whether an error reply is zenoh's own timeout, which the querier's session, or the peer
    routing the query to the queryable, sends when nobody answered in time (entity 0: a session,
    never a queryable)."""
    replier = reply.replier_id
    return reply.err.payload.to_string() == "Timeout" and (replier is None or replier.eid == 0)


@dataclass
class Latest:
    """The newest message on a topic and when it arrived (the client's clock, s)."""

    message: dict[str, Any]
    received: float


class BusClient:
    """A tree's side of the bus: commands with timeouts, latest states, liveliness of drivers.
    ``clock``: the run's (shokunin.runtime.clock), which stamps what arrives."""

    def __init__(self, session: zenoh.Session, cell: str = DEFAULT_CELL, clock: Clock | None = None):
        self.session, self.cell = session, cell
        self.clock = clock or Clock()
        self._lock = threading.Lock()
        self._arrived = threading.Condition(self._lock)  # notified as a message arrives or a liveliness changes
        self._latest: dict[tuple[str, str], Latest] = {}
        self.received: dict[tuple[str, str], int] = {}  # messages that arrived, by (device, topic)
        self._subscribers: dict[tuple[str, str], Any] = {
            ("*", "state"): session.declare_subscriber(key(cell, "*", "state"), self._on_state)
        }  # every device's state from the start: none is missed
        self._alive: set[str] = set()
        self._lost_callbacks: list[Callable[[str], None]] = []
        self._fault_callbacks: list[Callable[[str, dict[str, Any]], None]] = []
        self._liveliness = session.liveliness().declare_subscriber(
            key(cell, "*", "alive"), self._on_liveliness, history=True
        )
        self._faults = session.declare_subscriber(key(cell, "*", "fault"), self._on_fault)
        self.id = str(session.info.zid())
        self._token = session.liveliness().declare_token(
            client_key(cell, self.id)
        )  # drivers stop what it commanded when it goes
        self._attachment = json.dumps({"client": self.id, "secret": secrets.token_hex(16)})  # its lease's
        self._taps: list[Callable[[str, dict[str, Any]], None]] = []
        self._tap_subscriber = None

    def _on_fault(self, sample: zenoh.Sample) -> None:
        device = str(sample.key_expr).split("/")[2]
        try:
            message = decode(sample.payload, f"{self.cell}/{device}/fault")
            with self._lock:
                callbacks = list(self._fault_callbacks)
            for callback in callbacks:
                callback(device, message)
        except BusError:
            pass  # a malformed fault report is dropped
        finally:
            self._count((device, "fault"))  # counted once told, so that a lockstep run waits for it

    def on_fault(self, callback: Callable[[str, dict[str, Any]], None]) -> None:
        """Call ``callback(device, message)`` (on a zenoh thread) when a driver reports an injected fault."""
        with self._lock:
            self._fault_callbacks.append(callback)

    def _on_liveliness(self, sample: zenoh.Sample) -> None:
        device = str(sample.key_expr).split("/")[2]
        with self._lock:
            self._arrived.notify_all()  # told once the lock is let go, with _alive changed
            if sample.kind == zenoh.SampleKind.PUT:
                self._alive.add(device)
                return
            self._alive.discard(device)
            callbacks = list(self._lost_callbacks)
        for callback in callbacks:
            callback(device)

    def alive(self, device: str) -> bool:
        with self._lock:
            return device in self._alive

    def wait_alive(self, device: str, timeout_s: float) -> bool:
        with self._arrived:
            return self._arrived.wait_for(lambda: device in self._alive, timeout_s)

    def on_lost(self, callback: Callable[[str], None]) -> None:
        """Call ``callback(device)`` (on a zenoh thread) when a driver's liveliness disappears."""
        with self._lock:
            self._lost_callbacks.append(callback)

    def tap(self, callback: Callable[[str, dict[str, Any]], None]) -> None:
        """Call ``callback(key, message)`` with every message on the cell's bus from now on: a
        driver's publications as they arrive (on a zenoh thread), each command this client
        sends on its key and each reply on ``<key>/reply`` (a binary reply's payload under
        ``data``, bytes). For a recording (shokunin.recording); the callback must not keep them."""
        with self._lock:
            self._taps.append(callback)
            if self._tap_subscriber is None:
                self._tap_subscriber = self.session.declare_subscriber(f"shokunin/{self.cell}/**", self._on_any)

    def _on_any(self, sample: zenoh.Sample) -> None:
        where = str(sample.key_expr)
        try:
            message = decode(sample.payload, where)
        except BusError:
            message = {"undecodable_bytes": len(sample.payload.to_bytes())}
        self._tell(where, message)

    def _tell(self, where: str, message: dict[str, Any]) -> None:
        with self._lock:
            taps = list(self._taps)
        for callback in taps:
            callback(where, message)

    def request(
        self, device: str, command: str, message: dict[str, Any] | None = None, timeout_s: float = 1.0
    ) -> dict[str, Any]:
        """Send a command and wait for its reply. A binary reply's fields come with its payload
        under ``"data"`` (bytes).

        An idempotent command (:data:`IDEMPOTENT`) whose reply is lost, or that gets a transient
        error, is sent again, :data:`TRIES` times in all. DeviceFault when the device is not on
        the bus, another client holds its lease, or an idempotent command gets no reply at all;
        BusError for an error reply, a bad one, or no reply to a command that is not sent twice
        (a ``move``: the device's state tells what became of it)."""
        where = f"{self.cell}/{device}/{command}"
        tries = TRIES if command in IDEMPOTENT else 1
        for attempt in range(1, tries + 1):
            answer = self._ask(device, command, message, timeout_s, where)
            if answer is None:
                if not self.alive(device):
                    raise DeviceFault(device, f"{command}: no reply, and {device} is not on the bus")
                continue
            if answer.get("ok") is True:
                return answer
            if answer.get("lost") or answer.get("held") or not self.alive(device):  # a crash, or not ours
                raise DeviceFault(device, str(answer.get("error", f"{where}: lost")))
            if not (answer.get("transient") and attempt < tries):
                raise BusError(str(answer.get("error", f"{where}: error reply without a message")))  # names the command
        if tries > 1:
            raise DeviceFault(device, f"{command}: no reply to {tries} requests of {timeout_s:g} s")
        raise BusError(f"{where}: no reply within {timeout_s:g} s (not sent again: the device's state tells)")

    def _ask(
        self, device: str, command: str, message: dict[str, Any] | None, timeout_s: float, where: str
    ) -> dict[str, Any] | None:
        """One query: its decoded reply, or None when none came in time."""
        topic = key(self.cell, device, command)
        if self._taps:
            self._tell(topic, message or {})
        payload = json.dumps(message or {})
        replies = self.session.get(topic, payload=payload, timeout=timeout_s, attachment=self._attachment)
        answer = None
        for reply in replies:
            if reply.ok is None and timed_out(reply):
                break  # no reply: zenoh says the query timed out
            if reply.ok is None:  # a queryable's error reply (shokunin's drivers answer {"ok": false})
                answer = {"ok": False, "error": f"{where}: {reply.err.payload.to_string()}"}
            elif reply.ok.attachment is not None:  # a binary reply: its fields, and the payload as data
                answer = decode(reply.ok.attachment, where)
                answer["data"] = reply.ok.payload.to_bytes()
            else:
                answer = decode(reply.ok.payload, where)
            break
        if self._taps:
            self._tell(f"{topic}/reply", answer if answer is not None else {"no_reply": True})
        return answer

    def state(self, device: str, topic: str = "state") -> Latest | None:
        """The newest message published on ``.../<topic>`` (subscribing on first use, but to
        every state from the start), or None."""
        slot = (device, topic)
        with self._lock:
            if topic != "state" and slot not in self._subscribers:
                self._subscribers[slot] = self.session.declare_subscriber(
                    key(self.cell, device, topic), lambda s: self._store(slot, s)
                )
            return self._latest.get(slot)

    def _on_state(self, sample: zenoh.Sample) -> None:
        self._store((str(sample.key_expr).split("/")[2], "state"), sample)

    def _store(self, slot: tuple[str, str], sample: zenoh.Sample) -> None:
        try:
            message = decode(sample.payload, f"{self.cell}/{slot[0]}/{slot[1]}")
        except BusError:
            message = None  # a malformed state is dropped; the last good one stays
        with self._lock:
            if message is not None:
                self._latest[slot] = Latest(message, self.clock.now())
            self.received[slot] = self.received.get(slot, 0) + 1
            self._arrived.notify_all()

    def _count(self, slot: tuple[str, str]) -> None:
        with self._lock:
            self.received[slot] = self.received.get(slot, 0) + 1
            self._arrived.notify_all()

    def caught_up(self, sent: dict[tuple[str, str], int]) -> bool:
        """Whether as many messages arrived on each (device, topic) as ``sent`` says were published."""
        with self._lock:
            return all(self.received.get(slot, 0) >= count for slot, count in sent.items())

    def wait_delivered(self, sent: dict[tuple[str, str], int], gone: list[str], timeout_s: float) -> bool:
        """Wait until :meth:`caught_up` with ``sent`` and none of the devices ``gone`` is alive any
        more, told as each message and liveliness change arrives; False after ``timeout_s``."""

        def delivered() -> bool:
            caught_up = all(self.received.get(slot, 0) >= count for slot, count in sent.items())
            return caught_up and not any(device in self._alive for device in gone)

        with self._arrived:
            return self._arrived.wait_for(delivered, timeout_s)

    def close(self) -> None:
        with self._lock:
            subscribers = list(self._subscribers.values())
            self._subscribers.clear()
        for subscriber in subscribers:
            subscriber.undeclare()
        if self._tap_subscriber is not None:
            self._tap_subscriber.undeclare()
        self._liveliness.undeclare()
        self._faults.undeclare()
        self._token.undeclare()
