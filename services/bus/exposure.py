"""Secure by default off loopback: may a router listen where it is asked to, with the security it has? (pure)"""

from __future__ import annotations

import ipaddress
import json

import zenoh

SECURE_PROTOCOLS = ("tls", "quic")


def host_of(endpoint: str) -> str:
    """'10.0.0.1' from 'tls/10.0.0.1:7447' (and '::1' from 'tcp/[::1]:7447'); any '#…' or '?…' tail dropped."""
    address = endpoint.split("/", 1)[-1].split("#", 1)[0].split("?", 1)[0]
    return address.rpartition(":")[0].strip("[]")


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False  # a name other than localhost may resolve anywhere


def exposure_refusal(listen: list[str], authenticated: bool, insecure: bool) -> str:
    """Why a router must not listen on `listen` ('' when it may): off loopback it needs TLS on every endpoint
    and authenticated clients, unless the operator said --insecure."""
    exposed = [e for e in listen if not is_loopback(host_of(e))]
    if not exposed or insecure:
        return ""
    plain = [e for e in exposed if e.split("/", 1)[0] not in SECURE_PROTOCOLS]
    missing = ([f"TLS ({', '.join(plain)} is not tls/…)"] if plain else []) + ([] if authenticated else ["authentication"])
    if not missing:
        return ""
    return (f"refusing to listen on {', '.join(exposed)} (not loopback) without {' and '.join(missing)}: anyone who "
            f"reaches it could move the robot. Use `dlo up --secure --connect tls/HOST:PORT` (or `dlo router "
            f"--bus-config credentials/router/zenoh.json5`), or --insecure on a network you trust.")


def shows_who_it_is(cfg: zenoh.Config) -> bool:
    """A client's side of it: this process gives the router a user and password, or a client certificate (a
    router that authenticates refuses a client that gives neither, so a bus this process reached without them
    lets anyone in)."""
    return (json.loads(cfg.get_json("transport/auth/usrpwd/user")) is not None
            or bool(json.loads(cfg.get_json("transport/link/tls/enable_mtls"))))


def arm_refusal(cfg: zenoh.Config, insecure: bool) -> str:
    """Why real arms must not be driven from this bus ('' when they may): not from one that lets anyone in,
    unless the operator said --insecure."""
    if insecure or shows_who_it_is(cfg):
        return ""
    return ("refusing to drive real arms from a bus that does not authenticate its clients: anyone who reaches it "
            "could move them. Start the stack with `dlo up --secure` (each service then has its role's "
            "credentials) or pass --bus-config with a role's zenoh.json5; or say --insecure on a network you trust.")


def authenticates(cfg: zenoh.Config) -> bool:
    """The router checks who connects: a user/password dictionary, or client certificates (mutual TLS)."""
    return (json.loads(cfg.get_json("transport/auth/usrpwd/dictionary_file")) is not None
            or bool(json.loads(cfg.get_json("transport/link/tls/enable_mtls"))))
