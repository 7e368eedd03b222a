"""`dlo up --secure`: credentials made once, every service a client over TLS with its own role, and no key or
password ever printed, logged, recorded or written outside the credentials folder."""

from __future__ import annotations

import json
import os
import subprocess

import pytest
import yaml

from conftest import free_port
from conftest import dlo as shared_dlo
from services.bus.acl import ROLES
from services.bus.config import ca_dir_of
from services.launcher.compose import DEFAULT_COMPOSE, interpolate, load_plan
from services.launcher.stack import security_variables


def dlo(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    """The shared `dlo`, but with none of this process's DLO_* variables (DLO_CONNECT, DLO_CREDENTIALS, DLO_INSECURE,
    ... that the shell running the tests may set): only the arguments given here configure the stack. Kept as a
    wrapper for that (and test_secure_roles imports it)."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("DLO_")}
    return shared_dlo(*args, timeout=timeout, env=env, inherit_env=False)


def secrets_of(credentials) -> list[bytes]:
    passwords = [json.loads((credentials / r / "zenoh.json5").read_text())["transport"]["auth"]["usrpwd"]["password"]
                 for r in ROLES]
    keys = [f.read_text().split("-----")[2].strip().splitlines()[0]
            for f in (ca_dir_of(credentials) / "ca.key", credentials / "router" / "router.key")]
    return [s.encode() for s in passwords + keys]


@pytest.mark.stack
def test_a_secure_stack_comes_up_with_clients_only_and_keeps_its_secrets(tmp_path):
    endpoint = f"tls/127.0.0.1:{free_port()}"
    run_dir, rec = tmp_path / "run", tmp_path / "rec"
    common = ("--connect", endpoint, "--run-dir", str(run_dir))
    up = dlo("up", "--secure", "--task", "2d", "--clock", "sim", "--record-dir", str(rec), *common)
    try:
        assert up.returncode == 0, up.stdout + up.stderr
        credentials = run_dir / "credentials"
        assert "operator/zenoh.json5" in up.stdout
        logs = {p.stem: p.read_text() for p in (run_dir / "logs").glob("*.log")}
        assert set(logs) == {"router", "recorder", "robot_io", "estimator", "controller"}
        for name, text in logs.items():
            mode = "router" if name == "router" else "client"
            assert f"({mode}, {endpoint})" in text, (name, text[-2000:])
            if "isolation: unavailable" not in text:  # a kernel without unprivileged user namespaces
                assert f"only {credentials / name} is visible here" in text, (name, text[-2000:])
        again = dlo("up", "--secure", "--task", "2d", *common)
        assert again.returncode == 1 and "already up" in again.stderr  # and the credentials stay as they were
    finally:
        down = dlo("down", *common)
    assert down.returncode == 0, down.stdout + down.stderr
    secrets = secrets_of(credentials)
    kept = (credentials, ca_dir_of(credentials))
    outside = [p for p in tmp_path.rglob("*") if p.is_file() and not any(k in p.parents for k in kept)]
    recorded = sorted(p.name for p in rec.glob("*"))
    why = f"recordings {recorded}; {down.stdout}; " + "".join(
        line for line in (run_dir / "supervisor.log").read_text().splitlines(keepends=True) if "recorder" in line)
    assert any(p.suffix in (".mcap", ".part") for p in outside), why  # a recording is among what is searched
    assert (run_dir / "state.json") in outside
    for path in outside:
        data = path.read_bytes()
        assert not any(s in data for s in secrets), f"a secret in {path}"
    for text in (up.stdout, up.stderr, down.stdout):
        assert not any(s.decode() in text for s in secrets)


def test_secure_needs_a_tls_endpoint_and_keeps_to_the_one_its_credentials_are_for(tmp_path):
    plain = dlo("up", "--secure", "--connect", f"tcp/127.0.0.1:{free_port()}", "--run-dir", str(tmp_path))
    assert plain.returncode == 2 and "--connect tls/HOST:PORT" in plain.stderr
    made = dlo("credentials", "make", "--dir", str(tmp_path / "credentials"), "--connect", "tls/127.0.0.1:9")
    assert made.returncode == 0 and "made" in made.stdout
    other = dlo("up", "--secure", "--connect", f"tls/127.0.0.1:{free_port()}", "--run-dir", str(tmp_path))
    assert other.returncode == 2 and "were made for tls/127.0.0.1:9" in other.stderr


def test_mtls_credentials_are_made_rotated_and_asked_for_consistently(tmp_path):
    alone = dlo("up", "--mtls", "--connect", f"tls/127.0.0.1:{free_port()}", "--run-dir", str(tmp_path / "a"))
    assert alone.returncode == 2 and "--mtls is a kind of --secure stack" in alone.stderr
    folder, endpoint = tmp_path / "credentials", "tls/127.0.0.1:9"
    assert dlo("credentials", "make", "--dir", str(folder), "--connect", endpoint, "--mtls").returncode == 0

    def tls(role, where=folder):
        return json.loads((where / role / "zenoh.json5").read_text())["transport"]["link"]["tls"]

    first = tls("vision")["connect_certificate_base64"]
    assert tls("vision")["enable_mtls"] and first != tls("controller")["connect_certificate_base64"]
    assert dlo("credentials", "rotate", "--dir", str(folder), "vision").returncode == 0
    assert tls("vision")["connect_certificate_base64"] not in ("", first)  # a new certificate with the password
    plain = tmp_path / "plain"
    assert dlo("credentials", "make", "--dir", str(plain), "--connect", endpoint).returncode == 0
    assert "enable_mtls" not in tls("vision", plain) and "connect_certificate_base64" not in tls("vision", plain)
    again = dlo("credentials", "make", "--dir", str(plain), "--connect", endpoint, "--mtls")
    assert again.returncode == 1 and "made without client certificates" in again.stderr


def test_the_compose_file_gives_each_service_its_role_and_passes_the_stack_settings(tmp_path):
    env = {"DLO_CREDENTIALS": "/srv/creds", "DLO_INSECURE": "1", "DLO_LISTEN": "tls/10.0.0.5:7447"}
    plans = {p.name: p for p in load_plan(DEFAULT_COMPOSE, {**env, "COMPOSE_PROFILES": "vision"})}
    assert {name: p.environment["DLO_ROLE"] for name, p in plans.items()} == {
        "router": "router", "recorder": "recorder", "robot_io": "robot_io", "vision": "vision",
        "estimator": "estimator", "controller": "controller"}
    services = yaml.safe_load(DEFAULT_COMPOSE.read_text())["services"]
    for name, p in plans.items():  # each container: its own role's folder alone, and the path to it
        own = f"/run/dlo/credentials/{name}"
        assert p.environment["DLO_CREDENTIALS"] == own
        mounts = [interpolate(v, env) for v in services[name].get("volumes", [])]
        assert [m for m in mounts if "creds" in m] == [f"/srv/creds/{name}:{own}:ro"], (name, mounts)
    plain = load_plan(DEFAULT_COMPOSE, {})
    assert all(p.environment["DLO_CREDENTIALS"] == "" for p in plain)
    assert plans["router"].environment["DLO_INSECURE"] == "1"
    assert security_variables("tcp/10.0.0.5:7447", tmp_path, secure=False, insecure=True) == {"insecure": "1"}
    assert security_variables("tcp/127.0.0.1:7447", tmp_path, secure=False, insecure=False) == {}
