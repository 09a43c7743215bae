"""A cell's keys: a CA, a certificate and password for each peer, and their bus security files
(``shokunin certs FOLDER``; docs/bus.md#security). Made with ``cryptography`` (``pip install
shokunin[secure]``); a site with a CA of its own writes the same files from it instead."""

from __future__ import annotations

import datetime
import ipaddress
import os
import secrets
from pathlib import Path

VALID_DAYS = 365
PEERS = ("drivers", "runner", "viewer")  # the usual cell: who serves, who commands, who looks on
LISTENER = "drivers"  # the peer that others connect to: it alone asks for passwords (users.txt)
GRANTS = {  # what each usual peer's security file lets the others do
    "drivers": "access:\n  - {names: [runner], may: command}\n  - {names: [viewer], may: watch}\n",
    "runner": "access:\n  - {names: [drivers], may: serve}\n",
    "viewer": "access:\n  - {names: [drivers], may: serve}\n",
}


def make_cell_keys(
    folder: str | Path, peers: tuple[str, ...] = PEERS, hosts: tuple[str, ...] = ("localhost", "127.0.0.1")
) -> Path:
    """Write ``ca.pem``, and for each peer ``<peer>.pem``, ``<peer>.key`` (owner-only),
    ``<peer>.password`` and ``<peer>.yaml``, its security file; ``users.txt``, which the
    drivers' file names, holds every peer's password. ``hosts``: the names and addresses that
    peers listen on (TLS checks them)."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import NameOID

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    now = datetime.datetime.now(datetime.timezone.utc)

    def certificate(name: str, key, issuer_name, issuer_key, extensions):
        builder = (
            x509.CertificateBuilder()
            .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)]))
            .issuer_name(issuer_name or x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)]))
            .public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - datetime.timedelta(minutes=5))
            .not_valid_after(now + datetime.timedelta(days=VALID_DAYS))
        )
        for extension in extensions:
            builder = builder.add_extension(extension, critical=isinstance(extension, x509.BasicConstraints))
        return builder.sign(issuer_key, hashes.SHA256())

    def secret(path: Path, data: bytes) -> None:
        path.write_bytes(data)
        os.chmod(path, 0o600)

    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca = certificate(
        f"{folder.name or 'cell'} CA", ca_key, None, ca_key, [x509.BasicConstraints(ca=True, path_length=0)]
    )
    (folder / "ca.pem").write_bytes(ca.public_bytes(serialization.Encoding.PEM))
    names = [_general_name(x509, host) for host in hosts]
    users = []
    for peer in peers:
        key = ec.generate_private_key(ec.SECP256R1())
        cert = certificate(
            peer,
            key,
            ca.subject,
            ca_key,
            [x509.BasicConstraints(ca=False, path_length=None), x509.SubjectAlternativeName(names)],
        )
        (folder / f"{peer}.pem").write_bytes(cert.public_bytes(serialization.Encoding.PEM))
        pem = key.private_bytes(
            serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
        )
        secret(folder / f"{peer}.key", pem)
        password = secrets.token_urlsafe(18)
        secret(folder / f"{peer}.password", f"{password}\n".encode())
        users.append(f"{peer}:{password}\n")
        (folder / f"{peer}.yaml").write_text(
            f"tls: {{ca: ca.pem, certificate: {peer}.pem, key: {peer}.key}}\n"
            f"user: {peer}\npassword_file: {peer}.password\n"
            + ("users: users.txt\n" if peer == LISTENER else "")
            + GRANTS.get(peer, ""),
            encoding="utf-8",
        )
    secret(folder / "users.txt", "".join(users).encode())
    return folder


def _general_name(x509, host: str):
    try:
        return x509.IPAddress(ipaddress.ip_address(host))
    except ValueError:
        return x509.DNSName(host)
