"""The credentials of a secure stack: a CA, the router's TLS certificate, a random password per role, and one
complete Zenoh configuration per role (what `zenoh.Config.from_file` and every `--bus-config` take).

    DIR/router/zenoh.json5                 the router: TLS listener, user/password dictionary, access control
    DIR/router/router.crt, router.key, passwords.txt     (its paths are relative to its folder)
    DIR/<role>/zenoh.json5                 a client of the router: endpoint, the CA (inline), user and password
    DIR-ca/ca.crt, ca.key                  the stack's own certificate authority, beside DIR, not in it

Each folder is all that its process needs: `dlo up` shows each service its own folder only, the compose file mounts
it alone, and the CA key (needed only to issue a router certificate) is never in DIR. Made once
(`ensure_credentials`) and kept: a second `dlo up --secure` reuses them, so an operator's copy of their file stays
valid; `rotate` gives a role a new password, `revoke` removes it (the router reads its dictionary when it starts).
Private keys, passwords and the files holding them are mode 0600, folders 0700; nothing here logs them.
"""

from __future__ import annotations

import base64
import contextlib
import datetime as dt
import ipaddress
import json
import os
import secrets
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import NameOID

from services.bus.acl import ROLES, access_control
from services.bus.config import MAX_MESSAGE_BYTES, ca_dir_of, role_config_file as role_config

PASSWORDS = "passwords.txt"
CERT_DAYS = 3650
"""Validity of the CA and the router certificate, days: the stack's own CA, replaced by deleting the folder."""


def _write(path: Path, data: bytes | str, private: bool) -> None:
    path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
    os.chmod(path.parent, 0o700)
    if isinstance(data, str):
        data = data.encode()
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600 if private else 0o644)
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    os.chmod(path, 0o600 if private else 0o644)  # also when the file existed with a wider mode


def _key_pem(key: ec.EllipticCurvePrivateKey) -> bytes:
    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption())


def _certificate(subject: str, key, issuer_name: x509.Name | None, issuer_key, ca: bool,
                 hosts: list[str]) -> x509.Certificate:
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, subject)])
    now = dt.datetime.now(dt.timezone.utc)
    builder = (x509.CertificateBuilder().subject_name(name).issuer_name(issuer_name or name)
               .public_key(key.public_key()).serial_number(x509.random_serial_number())
               .not_valid_before(now - dt.timedelta(minutes=5)).not_valid_after(now + dt.timedelta(days=CERT_DAYS))
               .add_extension(x509.BasicConstraints(ca=ca, path_length=None), critical=True))
    if hosts:
        names = []
        for host in hosts:
            try:
                names.append(x509.IPAddress(ipaddress.ip_address(host)))
            except ValueError:
                names.append(x509.DNSName(host))
        builder = builder.add_extension(x509.SubjectAlternativeName(names), critical=False)
    return builder.sign(issuer_key, hashes.SHA256())


def _pem(cert: x509.Certificate) -> bytes:
    return cert.public_bytes(serialization.Encoding.PEM)


def router_config(endpoint: str) -> dict:
    """The router's configuration; its files are named relative to its own folder (BusConfig resolves them)."""
    return {
        "mode": "router",
        "listen": {"endpoints": [endpoint]},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {
            "link": {"tls": {"listen_certificate": "router.crt", "listen_private_key": "router.key"},
                     "tx": {"lease": 1000}, "rx": {"max_message_size": MAX_MESSAGE_BYTES}},
            "auth": {"usrpwd": {"dictionary_file": PASSWORDS}},
        },
        "access_control": access_control(),
    }


def client_config(endpoint: str, ca_pem: bytes, user: str, password: str) -> dict:
    """A complete client configuration; the CA is inline, so the file works wherever it is copied."""
    return {
        "mode": "client",
        "connect": {"endpoints": [endpoint], "timeout_ms": 3000},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {
            "link": {"tls": {"root_ca_certificate_base64": base64.b64encode(ca_pem).decode()}, "tx": {"lease": 1000},
                     "rx": {"max_message_size": MAX_MESSAGE_BYTES}},
            "auth": {"usrpwd": {"user": user, "password": password}},
        },
    }


def make_credentials(directory: Path, endpoint: str, hosts: list[str]) -> None:
    """Write a fresh CA (in DIR-ca), router certificate (valid for `hosts`, names or IP addresses), passwords and
    configs."""
    directory = Path(directory)
    ca_dir = ca_dir_of(directory)
    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca = _certificate("dlo stack CA", ca_key, None, ca_key, True, [])
    router_key = ec.generate_private_key(ec.SECP256R1())
    router = _certificate("router", router_key, ca.subject, ca_key, False, hosts)
    _write(ca_dir / "ca.crt", _pem(ca), private=False)
    _write(ca_dir / "ca.key", _key_pem(ca_key), private=True)
    _write(directory / "router" / "router.crt", _pem(router) + _pem(ca), private=False)
    _write(directory / "router" / "router.key", _key_pem(router_key), private=True)
    _write(role_config(directory, "router"), json.dumps(router_config(endpoint), indent=2), private=True)
    os.chmod(directory, 0o700)
    _write_passwords(directory, {})
    for role in ROLES:
        issue(directory, role)


def _passwords(directory: Path) -> dict[str, str]:
    path = Path(directory) / "router" / PASSWORDS
    lines = path.read_text().splitlines() if path.exists() else []
    return dict(line.split(":", 1) for line in lines if ":" in line)


def _write_passwords(directory: Path, passwords: dict[str, str]) -> None:
    _write(Path(directory) / "router" / PASSWORDS, "".join(f"{u}:{p}\n" for u, p in passwords.items()), private=True)


def issue(directory: Path, user: str) -> Path:
    """A new password for `user` (a role): its zenoh.json5 rewritten, the router's dictionary updated (the old
    password stops working when the router next starts); the file's path."""
    directory = Path(directory)
    router = json.loads(role_config(directory, "router").read_text())
    ca_pem = (ca_dir_of(directory) / "ca.crt").read_bytes()
    password = secrets.token_urlsafe(24)
    passwords = _passwords(directory)
    passwords[user] = password
    _write_passwords(directory, passwords)
    path = role_config(directory, user)
    _write(path, json.dumps(client_config(router["listen"]["endpoints"][0], ca_pem, user, password), indent=2),
           private=True)
    return path


def revoke(directory: Path, user: str) -> bool:
    """Remove `user` from the router's dictionary and delete its file (refused when the router next starts);
    False when there was no such user."""
    directory = Path(directory)
    passwords = _passwords(directory)
    if passwords.pop(user, None) is None:
        return False
    _write_passwords(directory, passwords)
    path = role_config(directory, user)
    path.unlink(missing_ok=True)
    with contextlib.suppress(OSError):
        path.parent.rmdir()
    return True


def ensure_credentials(directory: Path, endpoint: str, hosts: list[str]) -> bool:
    """Make the credentials unless the folder has them already (for this endpoint: ValueError when they were
    made for another one, whose certificate the clients would not accept); True when they were made now."""
    if not all(role_config(directory, r).exists() for r in (*ROLES, "router")):
        make_credentials(directory, endpoint, hosts)
        return True
    made_for = json.loads(role_config(directory, "router").read_text())["listen"]["endpoints"]
    if made_for != [endpoint]:
        raise ValueError(f"the credentials in {directory} were made for {', '.join(made_for)}, not {endpoint}: "
                         f"use that endpoint, another --run-dir, or delete the folder to make new ones")
    return False
