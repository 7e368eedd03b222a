"""What a result was made with: the lock `make setup` installs, and the record every summary carries."""

from __future__ import annotations

import json
import subprocess
from importlib import metadata

from services.provenance import made_with
from services.experiment.report import write_outputs
from tests.conftest import ROOT


def lock_pins() -> dict[str, str]:
    pins = {}
    for line in (ROOT / "requirements.lock").read_text().splitlines():
        if line and not line.startswith("#"):
            name, _, version = line.partition("==")
            pins[name.lower()] = version
    return pins


def test_the_lock_pins_exact_versions_and_keeps_torch_the_cpu_build():
    pins = lock_pins()
    assert pins["torch"] == "2.13.0"
    assert all(v and not v.endswith("+cpu") for v in pins.values())  # every pin installable from PyPI


def test_the_environment_holds_the_locks_versions():
    """`make setup` installs the lock: a package pyproject.toml added without `make lock` shows up here."""
    pins = lock_pins()
    installed = {d.metadata["Name"].lower(): d.version.split("+")[0] for d in metadata.distributions()}
    installed.pop("dlo")
    for tool in ("pip", "setuptools", "wheel"):  # the venv's own, not the project's
        installed.pop(tool, None)
    assert {k: v for k, v in installed.items() if pins.get(k) != v} == {}


def test_a_summary_records_the_commit_the_packages_and_the_processor(tmp_path):
    case = {"index": 0, "success": True, "final_error_m": 0.01, "task_time_s": 1.0, "errors_m": [0.1, 0.01],
            "period_s": 0.1}
    write_outputs(tmp_path, [case], {"task": "2d", "method": "ours", "successes": 1, "cases": 1,
                                     "avg_task_error_cm": 1.0, "avg_task_time_s": 1.0, "offline_samples": 0})
    record = json.loads((tmp_path / "summary.json").read_text())["made_with"]
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True)
    if head.returncode == 0:
        assert record["git"]["commit"] == head.stdout.strip()
    assert record["packages"]["numpy"] == metadata.version("numpy")
    assert record["packages"]["torch"].startswith("2.13.0")
    assert record["cpu"]["numpy_dispatch"] == made_with()["cpu"]["numpy_dispatch"]
