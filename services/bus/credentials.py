"""The credentials of a secure stack: a CA, the router's TLS certificate, a random password per role, and one
complete Zenoh configuration per role (what `zenoh.Config.from_file` and every `--bus-config` take).

    DIR/router/zenoh.json5                 the router: TLS listener, user/password dictionary, access control
    DIR/router/router.crt, router.key, passwords.txt     (its paths are relative to its folder)
    DIR/router/operators.json              the operators added by name, and the rigs each may act on
    DIR/<role>/zenoh.json5                 a client of the router: endpoint, the CA (inline), user and password
                                           (--mtls: and its own client certificate and key, inline, CN = the user)
    DIR-ca/ca.crt, ca.key                  the stack's own certificate authority, beside DIR, not in it

Each folder is all that its process needs: `dlo up` shows each service its own folder only, the compose file mounts
it alone, and the CA key (needed only to issue a router certificate) is never in DIR. Made once
(`ensure_credentials`) and kept: a second `dlo up --secure` reuses them, so an operator's copy of their file stays
valid; `add_operator` gives an operator credentials of their own, limited to some rigs if need be, `issue` gives
a user a new password, `revoke` removes one (a running `dlo router` starts again with the change).
Private keys, passwords and the files holding them are mode 0600, folders 0700; nothing here logs them.
"""

from __future__ import annotations

import base64
import contextlib
import datetime as dt
import ipaddress
import json
import os
import re
import secrets
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import NameOID

from schemas.keys import SERVICES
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


MTLS_CA = "clients-ca.crt"
"""In the router's folder with --mtls: the CA that client certificates must be signed by."""


def router_config(endpoint: str, operators: dict[str, list[str]] | None = None, mtls: bool = False) -> dict:
    """The router's configuration (`operators`: users by name, the rigs each may act on; `mtls`: every client
    must also show a certificate of the stack's CA); its files are named relative to its own folder (BusConfig
    resolves them)."""
    tls = {"listen_certificate": "router.crt", "listen_private_key": "router.key"}
    if mtls:
        tls.update(enable_mtls=True, root_ca_certificate=MTLS_CA)
    return {
        "mode": "router",
        "listen": {"endpoints": [endpoint]},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {
            "link": {"tls": tls, "tx": {"lease": 1000}, "rx": {"max_message_size": MAX_MESSAGE_BYTES}},
            "auth": {"usrpwd": {"dictionary_file": PASSWORDS}},
        },
        "access_control": access_control(operators=operators, mtls=mtls),
    }


def client_config(endpoint: str, ca_pem: bytes, user: str, password: str,
                  client_pem: tuple[bytes, bytes] | None = None) -> dict:
    """A complete client configuration; the CA (and `client_pem`, the client's certificate and key for mutual
    TLS) inline, so the file works wherever it is copied."""
    tls = {"root_ca_certificate_base64": base64.b64encode(ca_pem).decode()}
    if client_pem is not None:
        tls.update(enable_mtls=True, connect_certificate_base64=base64.b64encode(client_pem[0]).decode(),
                   connect_private_key_base64=base64.b64encode(client_pem[1]).decode())
    return {
        "mode": "client",
        "connect": {"endpoints": [endpoint], "timeout_ms": 3000},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {
            "link": {"tls": tls, "tx": {"lease": 1000}, "rx": {"max_message_size": MAX_MESSAGE_BYTES}},
            "auth": {"usrpwd": {"user": user, "password": password}},
        },
    }


def make_credentials(directory: Path, endpoint: str, hosts: list[str], mtls: bool = False) -> None:
    """Write a fresh CA (in DIR-ca), router certificate (valid for `hosts`, names or IP addresses), passwords and
    configs (`mtls`: and a client certificate per user, which the router then requires)."""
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
    if mtls:
        _write(directory / "router" / MTLS_CA, _pem(ca), private=False)
    _write(role_config(directory, "router"), json.dumps(router_config(endpoint, mtls=mtls), indent=2), private=True)
    os.chmod(directory, 0o700)
    _write_passwords(directory, {})
    for role in ROLES:
        issue(directory, role)


OPERATORS = "operators.json"
OPERATOR_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_.\-]{0,63}$")
RIG_NAME = re.compile(r"^[A-Za-z0-9_\-]+$")


def operators_of(directory: Path) -> dict[str, list[str]]:
    """The operators added by name: name -> the rigs they may act on (["*"]: all)."""
    path = Path(directory) / "router" / OPERATORS
    return json.loads(path.read_text()) if path.exists() else {}


def _write_router(directory: Path, operators: dict[str, list[str]]) -> None:
    """The router's operators and configuration, rewritten where they changed (a running router starts again
    with them: services/bus/router.py)."""
    endpoint = json.loads(role_config(directory, "router").read_text())["listen"]["endpoints"][0]
    config = router_config(endpoint, operators, mtls=needs_client_certificates(directory))
    for path, text in ((Path(directory) / "router" / OPERATORS, json.dumps(operators, indent=2)),
                       (role_config(directory, "router"), json.dumps(config, indent=2))):
        if not path.exists() or path.read_text() != text:
            _write(path, text, private=True)


def add_operator(directory: Path, name: str, rigs: list[str]) -> Path:
    """An operator of their own, `name`, who may act on `rigs` (["*"]: every rig): a password, a zenoh.json5 in
    DIR/<name>/ and the router's rights for them; ValueError for a bad or taken name. The file's path."""
    if not OPERATOR_NAME.match(name) or name in (*ROLES, "router"):
        raise ValueError(f"{name!r} is not a name for an operator: letters, digits, _ . -, not a role's name")
    if not rigs or not all(r == "*" or RIG_NAME.match(r) for r in rigs):
        raise ValueError(f"rigs are names of letters, digits, _ and -, or *: not {rigs}")
    operators = operators_of(directory)
    operators[name] = sorted(set(rigs))
    path = issue(directory, name)
    _write_router(directory, operators)
    return path


def _passwords(directory: Path) -> dict[str, str]:
    path = Path(directory) / "router" / PASSWORDS
    lines = path.read_text().splitlines() if path.exists() else []
    return dict(line.split(":", 1) for line in lines if ":" in line)


def _write_passwords(directory: Path, passwords: dict[str, str]) -> None:
    _write(Path(directory) / "router" / PASSWORDS, "".join(f"{u}:{p}\n" for u, p in passwords.items()), private=True)


def needs_client_certificates(directory: Path) -> bool:
    """Whether the router of these credentials requires mutual TLS (they were made with --mtls)."""
    tls = json.loads(role_config(directory, "router").read_text())["transport"]["link"]["tls"]
    return bool(tls.get("enable_mtls"))


def client_certificate(directory: Path, user: str) -> tuple[bytes, bytes]:
    """A certificate (CN = `user`) and key for mutual TLS, signed by the stack's CA: its key is read from DIR-ca,
    so only `dlo credentials` and `dlo up`, which keep it, can issue one."""
    ca_dir = ca_dir_of(Path(directory))
    ca = x509.load_pem_x509_certificate((ca_dir / "ca.crt").read_bytes())
    ca_key = serialization.load_pem_private_key((ca_dir / "ca.key").read_bytes(), password=None)
    key = ec.generate_private_key(ec.SECP256R1())
    return _pem(_certificate(user, key, ca.subject, ca_key, False, [])), _key_pem(key)


def issue(directory: Path, user: str) -> Path:
    """A new password for `user` (a role, or an operator by name), and a new client certificate where the router
    requires one: its zenoh.json5 rewritten, the router's dictionary updated (a running `dlo router` starts again
    with it: the old password is refused); the path."""
    directory = Path(directory)
    router = json.loads(role_config(directory, "router").read_text())
    chain = (directory / "router" / "router.crt").read_bytes()
    ca_pem = chain[chain.rindex(b"-----BEGIN CERTIFICATE-----"):]  # the router's certificate, then the CA's
    client_pem = client_certificate(directory, user) if needs_client_certificates(directory) else None
    password = secrets.token_urlsafe(24)
    passwords = _passwords(directory)
    passwords[user] = password
    _write_passwords(directory, passwords)
    path = role_config(directory, user)
    config = client_config(router["listen"]["endpoints"][0], ca_pem, user, password, client_pem)
    _write(path, json.dumps(config, indent=2), private=True)
    return path


def revoke(directory: Path, user: str) -> bool:
    """Remove `user` from the router's dictionary (and its rights) and delete its file (a running `dlo router`
    starts again without it: refused at once); False when there was no such user."""
    directory = Path(directory)
    passwords = _passwords(directory)
    if passwords.pop(user, None) is None:
        return False
    _write_passwords(directory, passwords)
    operators = operators_of(directory)
    if operators.pop(user, None) is not None:
        _write_router(directory, operators)
    path = role_config(directory, user)
    path.unlink(missing_ok=True)
    with contextlib.suppress(OSError):
        path.parent.rmdir()
    return True


def ensure_credentials(directory: Path, endpoint: str, hosts: list[str], mtls: bool = False) -> bool:
    """Make the credentials unless the folder has them already (for this endpoint: ValueError when they were
    made for another one, whose certificate the clients would not accept); True when they were made now. A
    service's or the supervisor's missing file is issued again (a revoked operator or viewer stays revoked), and
    the router's rights are those of this version."""
    if not role_config(directory, "router").exists():
        make_credentials(directory, endpoint, hosts, mtls)
        return True
    made_for = json.loads(role_config(directory, "router").read_text())["listen"]["endpoints"]
    if made_for != [endpoint]:
        raise ValueError(f"the credentials in {directory} were made for {', '.join(made_for)}, not {endpoint}: "
                         f"use that endpoint, another --run-dir, or delete the folder to make new ones")
    if mtls and not needs_client_certificates(directory):
        raise ValueError(f"the credentials in {directory} were made without client certificates (--mtls): "
                         f"delete the folder to make new ones, or leave --mtls out")
    for role in (*SERVICES, "supervisor"):
        if not role_config(directory, role).exists():
            issue(directory, role)
    _write_router(directory, operators_of(directory))  # the rights of this version's table of keys
    return False
