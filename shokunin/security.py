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
from typing import Annotated, Any, Literal

from pydantic import AfterValidator, ConfigDict, Field, ValidationInfo
from pydantic_core import ErrorDetails, PydanticCustomError

from shokunin.runtime.document import Item
from shokunin.runtime.errors import LoadError, Location, Problem
from shokunin.runtime.loader import display_path, read_yaml_file
from shokunin.schema import KEY_ERRORS, Schema, check, place, walk, worded

SECURE_PROTOCOLS = ("tls",)  # endpoints whose links the certificates protect
EVERY_DEVICE = "*"
GRANT = "a grant is a mapping {names: [...], may: command|watch|serve, devices: [...]}"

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


Text = Annotated[str, Field(strict=True, min_length=1)]
Name = Annotated[Text, Field(pattern="^[^/]*$")]  # no "/": a name is one level of a key
Names = worded(Annotated[tuple[Name, ...], Field(min_length=1)], "'{name}' is a non-empty list of names")


def in_folder(label: str) -> Any:
    """A file name, relative to the security file's folder (the validation's ``context``), of a
    file that exists, as its path."""

    def found(name: str, info: ValidationInfo) -> Path:
        path = info.context["folder"] / name
        if not path.is_file():
            raise PydanticCustomError("worded", f"{label.format(name=info.field_name)}: no file {display_path(path)}")
        return path

    return Annotated[worded(Text, f"{label} is a non-empty string"), AfterValidator(found)]


def read_password(name: str, info: ValidationInfo) -> str:
    """The password a ``password_file`` holds (never quoted in an error)."""
    try:
        password = (info.context["folder"] / name).read_text(encoding="utf-8").strip()
    except (OSError, UnicodeDecodeError) as exc:
        raise PydanticCustomError("worded", f"cannot read the password file: {type(exc).__name__}") from None
    if not password:
        raise PydanticCustomError("worded", "the password file is empty")
    return password


class Grant(Schema):
    """Peers ``names`` may ``may`` on ``devices`` (``("*",)``: all)."""

    model_config = ConfigDict(frozen=True)

    names: Names
    may: worded(Literal["command", "watch", "serve"], "'may' is one of command, watch, serve, got {got}")
    devices: Names = (EVERY_DEVICE,)


class Tls(Schema):
    """The PEM files of mutual TLS (other keys are zenoh's business, not read)."""

    model_config = ConfigDict(extra="ignore")

    ca: in_folder("tls.{name}")
    certificate: in_folder("tls.{name}")
    key: in_folder("tls.{name}")


class SecurityFile(Schema):
    """A bus security file; exactly one of ``password`` and ``password_file`` (:func:`load_security`)."""

    tls: worded(Tls, "needs 'tls': {ca, certificate, key} (PEM files)", whole=False) = Field(
        None, validate_default=True
    )
    user: worded(Text, "'{name}' is a non-empty string")
    password: worded(Text, "'{name}' is a non-empty string") = None
    password_file: Annotated[worded(Text, "'{name}' is a non-empty string"), AfterValidator(read_password)] = None
    users: in_folder("'{name}'") = None
    access: worded(
        tuple[worded(Grant, GRANT, whole=False), ...], "'access' is a list of grants {names, may, devices}", whole=False
    ) = ()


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
    """Read and check a bus security file against :class:`SecurityFile`; LoadError names each
    problem and its place. Never quotes a password."""
    path = Path(path)
    doc = read_yaml_file(path, "the bus security file")
    if not isinstance(doc.value, dict):
        raise LoadError([Problem(doc.loc, "", "a bus security file is a mapping (tls, user, password_file, ...)")])
    file, errors = check(SecurityFile, doc, {"folder": path.parent})
    problems = [Problem(*_problem(doc, error)) for error in errors]
    if sum(name in doc.value for name in ("password", "password_file")) != 1:
        problems.append(Problem(doc.loc, "", "needs one of 'password' and 'password_file'"))
    if problems:
        raise LoadError(problems)
    tls = file.tls
    password = file.password or file.password_file
    return BusSecurity(
        tls.ca, tls.certificate, tls.key, file.user, password, file.users, file.access, display_path(path)
    )


def _problem(doc: Item, error: ErrorDetails) -> tuple[Location, str, str]:
    """Where an error is and what it says: a field's words, or what no field owns."""
    loc, kind = error["loc"], error["type"]
    if loc[0] == "access" and len(loc) == 3 and kind in ("missing", *KEY_ERRORS):
        return walk(doc, loc[:2]).loc, "", GRANT
    if kind == "missing":
        return doc.loc, "", "needs " + (f"tls.{loc[1]}" if len(loc) == 2 else f"'{loc[0]}'")
    if kind in KEY_ERRORS:
        fields = ", ".join(SecurityFile.model_fields)
        return place(doc, error), "", f"unknown field {loc[0]!r} (expected one of: {fields})"
    return place(doc, error), "", error["msg"]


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
