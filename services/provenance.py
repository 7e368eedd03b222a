"""What a result was made with: the git commit of the code, the version of every installed package and the
processor's instruction sets the math libraries choose their kernels by.

Every results summary (dlo eval, dlo sweep, dlo offline-eval) records it (`made_with`), so a run that
re-runs differently can be told apart from one made with other code or other packages (`make setup`
installs the versions of requirements.lock). The kernels matter too: OpenBLAS (numpy), MKL (torch) and
numpy's own loops pick them at run time from the processor (AVX-512 or not) or from the environment
variables below, and a kernel rounds differently in the last bits, which a closed loop carries into every
later digit (results/README.md: re-running a result exactly).
"""

from __future__ import annotations

import os
import platform
import subprocess
from importlib import metadata
from pathlib import Path

from services.kernels import AVX2_KERNELS

ROOT = Path(__file__).resolve().parents[1]


def _git(*args: str) -> str | None:
    try:
        done = subprocess.run(["git", "-C", str(ROOT), *args], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return done.stdout.strip() if done.returncode == 0 else None


def git_commit() -> dict:
    """{"commit": HEAD's hash or None outside a checkout, "dirty": whether tracked code (results/ aside) differs}."""
    commit = _git("rev-parse", "HEAD")
    changed = _git("status", "--porcelain", "--untracked-files=no", "--", ".", ":(exclude)results") if commit else None
    return {"commit": commit, "dirty": bool(changed) if changed is not None else None}


def package_versions() -> dict[str, str]:
    """Every installed distribution's version, by lower-case name."""
    return dict(sorted((d.metadata["Name"].lower(), d.version) for d in metadata.distributions() if d.metadata["Name"]))


KERNEL_VARIABLES = (*AVX2_KERNELS, "MKL_ENABLE_INSTRUCTIONS")
"""Environment variables that change which kernels numpy's OpenBLAS, torch's MKL and numpy's loops run (the
first ones are pinned: services/kernels.py)."""


def cpu_record() -> dict:
    """The processor's model, the instruction sets numpy dispatches to, and the kernel variables that are set."""
    from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__

    model = next((line.split(":", 1)[1].strip() for line in _read("/proc/cpuinfo").splitlines()
                  if line.startswith("model name")), platform.processor())
    return {"model": model, "numpy_dispatch": [f for f in __cpu_dispatch__ if __cpu_features__.get(f)],
            "kernel_variables": {k: os.environ[k] for k in KERNEL_VARIABLES if k in os.environ}}


def _read(path: str) -> str:
    try:
        return Path(path).read_text()
    except OSError:
        return ""


def made_with() -> dict:
    """The record a summary carries: git commit, Python, machine, processor, package versions."""
    return {"git": git_commit(), "python": platform.python_version(), "machine": platform.machine(),
            "cpu": cpu_record(), "packages": package_versions()}
