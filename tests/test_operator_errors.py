"""Every operator tool, with no router, a malformed endpoint or a dead stack: one line that names the endpoint
and says what to do, and its documented exit status; never a traceback."""

from __future__ import annotations

import subprocess

import pytest

from conftest import dlo_process, free_port
from services.bus.operator import EXIT_NO_BUS, explain_open_error

TOOLS = [("status", "--once"), ("goal", "send", "--positions", "[[0.1, 0.0]]", "--targets", "[0]", "--timeout-s", "1"),
         ("goal", "wait", "--timeout-s", "1"), ("goal", "cancel"), ("robot", "clear", "--wait-s", "0.5"),
         ("robot", "home", "--timeout-s", "1"), ("robot", "reset", "--timeout-s", "1")]


def run(*args: str) -> tuple[int, str, str]:
    proc = dlo_process(*args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    out, err = proc.communicate(timeout=60)
    return proc.returncode, out, err


def test_the_explanations_name_the_endpoint_and_the_fix():
    no_router = explain_open_error(["tcp/127.0.0.1:1"], "Unable to connect to any of [...]. Timeout! at /x/y.rs:388.")
    assert "tcp/127.0.0.1:1" in no_router and "dlo up" in no_router and "--connect" in no_router
    bad = explain_open_error(["garbage"], 'Json5Err(Message { msg: "Endpoints must be of the form ...')
    assert bad.startswith("garbage is not an endpoint") and "tcp/HOST:PORT" in bad
    other = explain_open_error(["tcp/h:1"], "something new at /root/.cargo/a.rs:12.\nmore")
    assert other.startswith("cannot open the bus at tcp/h:1 (something new): ") and ".rs" not in other


@pytest.mark.parametrize("args", TOOLS, ids=lambda a: " ".join(a[:2]))
def test_no_router_or_a_bad_endpoint_is_one_line_and_exit_3(args):
    # no router costs the client's 3 s connect timeout: tried with two tools, the same code path for all
    endpoints = ["garbage"] + ([f"tcp/127.0.0.1:{free_port()}"] if args[0] in ("status", "robot") else [])
    for endpoint in endpoints:
        code, out, err = run(*args, "--connect", endpoint)
        assert code == EXIT_NO_BUS, err
        assert err.count("\n") == 1 and endpoint in err and "Traceback" not in err and out == ""


@pytest.mark.parametrize("args", [TOOLS[0], TOOLS[1], TOOLS[3]], ids=lambda a: " ".join(a[:2]))
def test_a_dead_stack_is_one_line_that_says_what_runs_not(router, args):
    code, out, err = run(*args, "--connect", router)
    assert code == 1, err
    assert err.count("\n") == 1 and router in err and "dlo controller" in err and "Traceback" not in err
