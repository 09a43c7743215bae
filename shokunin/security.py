"""Bus security from one file, for ``shokunin drivers`` and ``shokunin run --connect``
(docs/bus.md#security).

It is zenoh's own security, configured here: mutual TLS (every peer shows a certificate that the
cell's CA signed, and checks the other's), user/password authentication, and access control
(default deny: a peer may do only what a grant names). A file reads::

    tls: {ca: ca.pem, certificate: drivers.pem, key: drivers.key}
    user: drivers
    password_file: drivers.password   # or password: ...
    users: users.txt                  # the passwords this peer accepts, "user:password" a line
    access:                           # who may do what; any other peer nothing
      - {names: [runner], may: command, devices: [arm, gripper]}
      - {names: [viewer], may: watch}

Relative paths are from the file's folder. A grant's ``names`` are certificate common names, and
also user names where the peer asks for passwords (``users``): a peer matches when both are one
of them. ``command``: send the named devices' commands (all devices when ``devices`` is left
out) and see every state; ``watch``: subscribe only; ``serve``: anything (a drivers process, as
a runner's file names it).
"""

from __future__ import annotations

import ipaddress
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from shokunin.runtime.document import Item
from shokunin.runtime.errors import LoadError, Problem
from shokunin.runtime.loader import display_path, read_yaml_file

ROLES = ("command", "watch", "serve")
FIELDS = ("tls", "user", "password", "password_file", "users", "access")
SECURE_PROTOCOLS = ("tls",)  # endpoints whose links the certificates protect
EVERY_DEVICE = "*"

# What a peer of each role may send to this one (ingress) and be sent (egress), as zenoh's
# access-control messages. Nobody but a drivers process declares queryables or puts states, and a
# client's own liveliness token may only be at .../clients/<id>, so none can pose as a device.
_WATCH_IN = ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"]
_WATCH_OUT = ["put", "delete", "liveliness_token", "declare_subscriber", "declare_liveliness_subscriber", "reply"]
_EVERYTHING = [
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "declare_queryable",
    "reply",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
]


@dataclass(frozen=True)
class Grant:
    """Peers ``names`` may ``may`` (one of ROLES) on ``devices`` (``("*",)``: all)."""

    names: tuple[str, ...]
    may: str
    devices: tuple[str, ...] = (EVERY_DEVICE,)


@dataclass(frozen=True)
class BusSecurity:
    """A peer's certificate, key and password, the CA it trusts, and whom it lets do what."""

    ca: Path
    certificate: Path
    key: Path
    user: str
    password: str
    users: Path | None = None
    access: tuple[Grant, ...] = ()
    source: str = ""

    def apply(self, config: Any) -> None:
        """Set this security on a ``zenoh.Config``."""
        tls = {
            "root_ca_certificate": str(self.ca),
            "enable_mtls": True,
            **{f"{side}_certificate": str(self.certificate) for side in ("listen", "connect")},
            **{f"{side}_private_key": str(self.key) for side in ("listen", "connect")},
        }
        config.insert_json5("transport/link/tls", json.dumps(tls))
        auth: dict[str, str] = {"user": self.user, "password": self.password}
        if self.users is not None:
            auth["dictionary_file"] = str(self.users)
        config.insert_json5("transport/auth/usrpwd", json.dumps(auth))
        if self.access:
            config.insert_json5("access_control", json.dumps(self.access_control()))

    def access_control(self) -> dict[str, Any]:
        """Zenoh's ``access_control`` section for the grants: default deny, a rule set and a
        subject for each grant."""
        rules, subjects, policies = [], [], []
        for index, grant in enumerate(self.access):
            subject = {"id": f"grant{index}", "cert_common_names": list(grant.names)}
            if self.users is not None:
                subject["usernames"] = list(grant.names)
            own = [{**rule, "id": f"grant{index}-{n}"} for n, rule in enumerate(_rules(grant))]
            rules += own
            subjects.append(subject)
            policies.append({"rules": [rule["id"] for rule in own], "subjects": [subject["id"]]})
        return {
            "enabled": True,
            "default_permission": "deny",
            "rules": rules,
            "subjects": subjects,
            "policies": policies,
        }


def _rules(grant: Grant) -> list[dict[str, Any]]:
    def rule(messages: list[str], flow: str, key_exprs: list[str]) -> dict[str, Any]:
        return {"messages": messages, "flows": [flow], "permission": "allow", "key_exprs": key_exprs}

    everything = ["shokunin/**"]
    if grant.may == "serve":
        return [rule(_EVERYTHING, "ingress", everything), rule(_EVERYTHING, "egress", everything)]
    watch = [rule(_WATCH_IN, "ingress", everything), rule(_WATCH_OUT, "egress", everything)]
    if grant.may == "watch":
        return watch
    commands = [f"shokunin/*/{device}/*" for device in grant.devices]
    clients = ["shokunin/*/clients/*"]  # its liveliness token, which a driver may ask for: its lease ends with it
    return [
        *watch,
        rule(["query"], "ingress", commands),
        rule(["declare_queryable"], "egress", commands),
        *[rule(["liveliness_token", "reply"], "ingress", clients), rule(["liveliness_query"], "egress", clients)],
    ]


def load_security(path: str | Path) -> BusSecurity:
    """Read and check a bus security file; LoadError names each problem and its place. Never
    quotes a password."""
    path = Path(path)
    doc = read_yaml_file(path, "the bus security file")
    problems: list[Problem] = []

    def problem(item: Item, message: str) -> None:
        problems.append(Problem(item.loc, "", message))

    if not isinstance(doc.value, dict):
        raise LoadError([Problem(doc.loc, "", "a bus security file is a mapping (tls, user, password_file, ...)")])
    fields = doc.value
    for name in fields:
        if name not in FIELDS:
            problems.append(
                Problem(doc.key_loc(name), "", f"unknown field {name!r} (expected one of: {', '.join(FIELDS)})")
            )
    folder = path.parent

    def text(item: Item | None, what: str) -> str | None:
        if item is None:
            problem(doc, f"needs {what}")
            return None
        if not isinstance(item.value, str) or not item.value:
            problem(item, f"{what} is a non-empty string")
            return None
        return item.value

    def file(item: Item | None, what: str) -> Path | None:
        name = text(item, what)
        if name is None:
            return None
        found = folder / name
        if not found.is_file():
            problem(item, f"{what}: no file {display_path(found)}")
            return None
        return found

    tls = fields.get("tls")
    ca = certificate = key = None
    if tls is None or not isinstance(tls.value, dict):
        problem(tls or doc, "needs 'tls': {ca, certificate, key} (PEM files)")
    else:
        ca, certificate, key = (file(tls.value.get(name), f"tls.{name}") for name in ("ca", "certificate", "key"))
    user = text(fields.get("user"), "'user'")
    password = _password(fields, folder, doc, problem)
    users = file(fields["users"], "'users'") if "users" in fields else None
    access = _access(fields.get("access"), problem)
    if problems:
        raise LoadError(problems)
    return BusSecurity(ca, certificate, key, user, password, users, access, display_path(path))


def _password(fields: dict[str, Item], folder: Path, doc: Item, problem) -> str | None:
    given = [name for name in ("password", "password_file") if name in fields]
    if len(given) != 1:
        problem(doc, "needs one of 'password' and 'password_file'")
        return None
    item = fields[given[0]]
    if not isinstance(item.value, str) or not item.value:
        problem(item, f"'{given[0]}' is a non-empty string")
        return None
    if given[0] == "password":
        return item.value
    try:
        password = (folder / item.value).read_text(encoding="utf-8").strip()
    except (OSError, UnicodeDecodeError) as exc:
        problem(item, f"cannot read the password file: {type(exc).__name__}")
        return None
    if not password:
        problem(item, "the password file is empty")
        return None
    return password


def _access(item: Item | None, problem) -> tuple[Grant, ...]:
    if item is None:
        return ()
    if not isinstance(item.value, list):
        problem(item, "'access' is a list of grants {names, may, devices}")
        return ()
    grants = []
    for entry in item.value:
        fields = entry.value if isinstance(entry.value, dict) else None
        if fields is None or set(fields) - {"names", "may", "devices"} or not {"names", "may"} <= set(fields):
            problem(entry, "a grant is a mapping {names: [...], may: command|watch|serve, devices: [...]}")
            continue
        names = _names(fields["names"], "names", problem)
        devices = _names(fields["devices"], "devices", problem) if "devices" in fields else (EVERY_DEVICE,)
        may = fields["may"]
        if may.value not in ROLES:
            problem(may, f"'may' is one of {', '.join(ROLES)}, got {may.plain()!r}")
            continue
        if names and devices:
            grants.append(Grant(names, may.value, devices))
    return tuple(grants)


def _names(item: Item, what: str, problem) -> tuple[str, ...]:
    values = item.value if isinstance(item.value, list) else None
    if not values or not all(isinstance(v.value, str) and v.value and "/" not in v.value for v in values):
        problem(item, f"'{what}' is a non-empty list of names")
        return ()
    return tuple(v.value for v in values)


def is_loopback(endpoint: str) -> bool:
    """Whether a zenoh endpoint (``tcp/127.0.0.1:7447``) is reachable from this machine only."""
    address = endpoint.split("/", 1)[-1].split("#", 1)[0]
    host = address.rsplit(":", 1)[0].strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False  # a host name or an interface: anyone may reach it


def check_endpoints(endpoints: list[str], security: BusSecurity | None, where: str) -> None:
    """With security, every endpoint is one its TLS protects: a plain tcp/ listener beside it
    would let peers in unchecked."""
    if security is None:
        return
    for endpoint in endpoints:
        if endpoint.split("/", 1)[0] not in SECURE_PROTOCOLS:
            raise LoadError.single(
                where, f"{endpoint}: with a bus security file, endpoints are tls/HOST:PORT (TLS protects only those)"
            )
