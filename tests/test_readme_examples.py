"""The README's examples, run as written against the default stack (`dlo up --task 2d`, real time).

The commands come out of the README itself: the researcher's shell block, the operator's Python snippet
and shell commands, and the robot requests. The stack runs on a free port of 127.0.0.1 (DLO_CONNECT, which
every command reads; the Python snippet's endpoint is the one string the test replaces) and in a
temporary run directory.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import DLO_COMMAND, ROOT
from services.processes import free_port

README = (ROOT / "README.md").read_text()


def block(after_heading: str, lang: str) -> str:
    """The first ```lang code block after the heading."""
    rest = README[README.index(after_heading):]
    return re.search(rf"```{lang}\n(.*?)```", rest, re.S).group(1)


def commands(text: str) -> list[list[str]]:
    """The `dlo ...` lines of a shell block, comments stripped."""
    return [shlex.split(line.split("#")[0])[1:] for line in text.splitlines() if line.startswith("dlo ")]


@pytest.fixture
def stack_env(tmp_path):
    port = free_port()
    env = {**os.environ, "DLO_CONNECT": f"tcp/127.0.0.1:{port}", "PYTHONUNBUFFERED": "1"}
    yield env, port
    subprocess.run([*DLO_COMMAND, "down"], cwd=tmp_path, env=env, capture_output=True, timeout=60)


def run(args: list[str], cwd: Path, env: dict, timeout_s: float = 120, stdin: str | None = None):
    return subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout_s, input=stdin)


@pytest.mark.stack
def test_the_readme_examples_work_as_written_on_the_default_stack(stack_env, tmp_path):
    env, port = stack_env
    env["XDG_STATE_HOME"] = str(tmp_path / "state")  # the default run directory, kept out of the home
    researcher = commands(block("### As a researcher", "sh"))
    assert researcher[0][:1] == ["up"] and researcher[-1] == ["down"]
    for args in researcher[:-1]:
        if args == ["status"]:  # live until Ctrl-C: one update is enough here
            args = ["status", "--once"]
        out = run([*DLO_COMMAND, *args], tmp_path, env, timeout_s=180)
        assert out.returncode == 0, (args, out.stdout, out.stderr)
        if args[:2] == ["goal", "wait"]:
            assert "succeeded" in out.stdout, out.stdout

    snippet = block("### As a remote operator", "python").replace("tcp/127.0.0.1:7447", env["DLO_CONNECT"])
    assert snippet.count(env["DLO_CONNECT"]) == 1
    proc = subprocess.Popen([sys.executable, "-c", snippet], cwd=tmp_path, env=env, text=True,
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    first = proc.stdout.readline()  # the answer, printed by the subscriber; then Enter, as a person would
    stdout, stderr = proc.communicate("\n", timeout=30)
    answer = json.loads(first[first.index("{"):])  # after the prompt of input()
    assert proc.returncode == 0 and answer["goal_id"] == "g1" and answer["accepted"], (first, stdout, stderr)

    shell = re.search(r"From the shell: `dlo (goal send --positions [^`]*)`", README).group(1)
    out = run([*DLO_COMMAND, *shlex.split(shell)], tmp_path, env)
    assert out.returncode == 0 and "accepted" in out.stdout, (out.stdout, out.stderr)
    out = run([*DLO_COMMAND, "goal", "wait"], tmp_path, env, timeout_s=90)
    assert out.returncode == 0 and "succeeded" in out.stdout, (out.stdout, out.stderr)

    for args in (["robot", "home"], ["robot", "reset"], ["goal", "cancel"]):
        assert f"`dlo {' '.join(args)}`" in README
        out = run([*DLO_COMMAND, *args], tmp_path, env)
        assert out.returncode == 0, (args, out.stdout, out.stderr)
    out = run([*DLO_COMMAND, "down"], tmp_path, env)
    assert out.returncode == 0, out.stderr
