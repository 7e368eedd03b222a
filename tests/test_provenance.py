"""What a result was made with: the lock `make setup` installs, and the record every summary carries."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from importlib import metadata

from services.kernels import AVX2_KERNELS, pin_kernels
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


def test_the_kernels_are_pinned_to_avx2_unless_a_variable_says_otherwise():
    env = {"MKL_CBWR": "COMPATIBLE"}
    added = pin_kernels(env, machine="x86_64")
    assert env["MKL_CBWR"] == "COMPATIBLE" and "MKL_CBWR" not in added       # a choice made is kept
    assert added == {k: v for k, v in AVX2_KERNELS.items() if k != "MKL_CBWR"} and env["OPENBLAS_CORETYPE"] == "Haswell"
    assert pin_kernels({}, machine="aarch64") == {}                         # Haswell is no ARM core


def test_a_process_that_imports_services_runs_the_avx2_kernels_and_records_them():
    code = ("import services, json, torch\n"
            "from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__\n"
            "from services.provenance import cpu_record\n"
            "print(json.dumps([[f for f in __cpu_dispatch__ if __cpu_features__.get(f)], "
            "torch.backends.cpu.get_cpu_capability(), cpu_record()['kernel_variables']]))")
    env = {k: v for k, v in os.environ.items() if k not in AVX2_KERNELS}
    dispatch, torch_kernels, recorded = json.loads(subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env,
                                                                  capture_output=True, text=True, check=True).stdout)
    assert "X86_V4" not in dispatch and torch_kernels == "AVX2"
    assert recorded == AVX2_KERNELS
