"""A service of a secure stack sees its own credentials only: the other roles' files and the CA are not there, by
any path a process of the same user could try (tried by a probe run the way the supervisor runs a service)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from conftest import ROOT
from services.bus.acl import ROLES
from services.bus.config import ca_dir_of, role_config_file
from services.bus.credentials import make_credentials

PROBE = r"""
import ctypes, json, os, sys
creds, ca, outer_pid = sys.argv[1], sys.argv[2], sys.argv[3]
tried = {}
for path in sys.argv[4:]:
    try:
        with open(path) as f:
            tried[path] = "read" if f.read() else "empty"
    except OSError as e:
        tried[path] = type(e).__name__
libc = ctypes.CDLL(None, use_errno=True)
print(json.dumps({"tried": tried, "listed": sorted(os.listdir(creds)), "ca": sorted(os.listdir(ca)),
                  "pids": sorted(p for p in os.listdir("/proc") if p.isdigit()),
                  "umount": libc.umount2(creds.encode(), 2), "dumpable": libc.prctl(3, 0, 0, 0, 0)}))
"""


def isolated(credentials, role: str, *paths) -> tuple[str, dict | None]:
    """The probe, run as `python -m` like every service (so in the isolated process itself)."""
    ca = ca_dir_of(credentials)
    probe = credentials.parent / "probe"
    probe.mkdir()
    (probe / "dlo_probe.py").write_text(PROBE)
    command = [sys.executable, "-m", "services.launcher.isolation", "--hide", str(credentials), "--hide", str(ca),
               "--keep", str(credentials / role), "--", sys.executable, "-m", "dlo_probe", str(credentials), str(ca),
               str(os.getpid()), *map(str, paths)]
    done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=60,
                          env={**os.environ, "PYTHONPATH": str(probe)})
    assert done.returncode == 0, done.stdout + done.stderr
    first, *rest = done.stdout.splitlines()
    return first, json.loads(rest[0]) if rest else None


def test_a_service_cannot_open_another_roles_file_or_the_ca(tmp_path):
    credentials = tmp_path / "credentials"
    make_credentials(credentials, "tls/127.0.0.1:7447", ["127.0.0.1"])
    ca_key = ca_dir_of(credentials) / "ca.key"
    others = [role_config_file(credentials, r) for r in (*ROLES, "router") if r != "vision"]
    through_proc = f"/proc/{os.getpid()}/root{role_config_file(credentials, 'controller')}"
    said, seen = isolated(credentials, "vision", role_config_file(credentials, "vision"), ca_key, through_proc,
                          *others)
    if said.startswith("isolation: unavailable"):
        pytest.skip(said)
    assert f"only {credentials / 'vision'} is visible" in said
    assert seen["tried"].pop(str(role_config_file(credentials, "vision"))) == "read"  # its own
    assert set(seen["tried"].values()) == {"FileNotFoundError"}, seen["tried"]  # not there, the CA neither
    assert seen["listed"] == ["vision"] and seen["ca"] == []
    assert seen["pids"] == ["1"]  # no other process's /proc/<pid>/root to go through
    assert seen["umount"] != 0  # the mounts are locked, even for a root inside
    assert seen["dumpable"] == 0  # no process of the user reads its memory or its /proc files
