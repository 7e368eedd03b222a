"""The credentials of a secure stack: a CA, the router's TLS certificate, a random password per role, and one
complete Zenoh configuration per role (what `zenoh.Config.from_file` and every `--bus-config` take).

    DIR/ca/ca.crt, ca.key                  the stack's own certificate authority
    DIR/router/zenoh.json5                 the router: TLS listener, user/password dictionary, access control
    DIR/router/router.crt, router.key, passwords.txt
    DIR/<role>/zenoh.json5                 a client of the router: endpoint, the CA (inline), user and password

Made once (`ensure_credentials`) and kept: a second `dlo up --secure` reuses them, so an operator's copy of
their file stays valid. Private keys, passwords and the files holding them are mode 0600; nothing here logs
them.
"""

from __future__ import annotations

import base64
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
from services.bus.config import role_config_file as role_config

CERT_DAYS = 3650
"""Validity of the CA and the router certificate, days: the stack's own CA, replaced by deleting the folder."""


def _write(path: Path, data: bytes | str, private: bool) -> None:
    path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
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


def router_config(directory: Path, endpoint: str) -> dict:
    d = Path(directory).resolve() / "router"
    return {
        "mode": "router",
        "listen": {"endpoints": [endpoint]},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {
            "link": {"tls": {"listen_certificate": str(d / "router.crt"), "listen_private_key": str(d / "router.key")},
                     "tx": {"lease": 1000}},
            "auth": {"usrpwd": {"dictionary_file": str(d / "passwords.txt")}},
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
            "link": {"tls": {"root_ca_certificate_base64": base64.b64encode(ca_pem).decode()}, "tx": {"lease": 1000}},
            "auth": {"usrpwd": {"user": user, "password": password}},
        },
    }


def make_credentials(directory: Path, endpoint: str, hosts: list[str]) -> None:
    """Write a fresh CA, router certificate (valid for `hosts`, names or IP addresses), passwords and configs."""
    directory = Path(directory)
    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca = _certificate("dlo stack CA", ca_key, None, ca_key, True, [])
    router_key = ec.generate_private_key(ec.SECP256R1())
    router = _certificate("router", router_key, ca.subject, ca_key, False, hosts)
    _write(directory / "ca" / "ca.crt", _pem(ca), private=False)
    _write(directory / "ca" / "ca.key", _key_pem(ca_key), private=True)
    _write(directory / "router" / "router.crt", _pem(router) + _pem(ca), private=False)
    _write(directory / "router" / "router.key", _key_pem(router_key), private=True)
    passwords = {role: secrets.token_urlsafe(24) for role in ROLES}
    _write(directory / "router" / "passwords.txt", "".join(f"{r}:{p}\n" for r, p in passwords.items()), private=True)
    _write(role_config(directory, "router"), json.dumps(router_config(directory, endpoint), indent=2), private=True)
    for role, password in passwords.items():
        text = json.dumps(client_config(endpoint, _pem(ca), role, password), indent=2)
        _write(role_config(directory, role), text, private=True)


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
