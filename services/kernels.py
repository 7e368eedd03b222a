"""One choice of math kernels on every x86-64 processor, so a result re-runs to the last digit on another one.

OpenBLAS (inside numpy), numpy's own SIMD loops and MKL and oneDNN (inside torch) pick their kernels when they
load, by the processor: AVX-512 on one machine, AVX2 on another. The kernels round differently in the last bits,
and a closed loop carries that into every later digit (results/README.md: re-running a result exactly). Each is
pinned here to its AVX2 kernels, which every x86-64 processor of the last decade runs, before numpy or torch load:
`import services` (the `dlo` command, the services it starts, their workers and the tests) sets them. A variable
already set is left as it is (and recorded in every summary's made_with, as these are).
"""

from __future__ import annotations

import os
import platform

AVX2_KERNELS = {
    "OPENBLAS_CORETYPE": "Haswell",                          # OpenBLAS's AVX2 kernels (its Zen ones are these)
    "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",  # numpy's loops: no AVX-512 dispatch
    "MKL_CBWR": "AVX2",                                      # MKL's conditional numerical reproducibility branch
    "ONEDNN_MAX_CPU_ISA": "AVX2",
    "ATEN_CPU_CAPABILITY": "avx2",                           # torch's own vectorised kernels
}
"""The environment variables that choose the kernels, and the AVX2 choice of each."""


def has_avx2() -> bool:
    """False only where /proc/cpuinfo says the processor has no AVX2 (elsewhere it cannot tell: True)."""
    try:
        with open("/proc/cpuinfo") as f:
            flags = next((line for line in f if line.startswith("flags")), None)
    except OSError:
        return True
    return flags is None or " avx2" in flags


def pin_kernels(environ=os.environ, machine: str | None = None) -> dict[str, str]:
    """Set each unset variable of AVX2_KERNELS (on x86-64 with AVX2 only: other processors have other kernels);
    the ones set."""
    if (machine or platform.machine()).lower() not in ("x86_64", "amd64") or not has_avx2():
        return {}
    added = {k: v for k, v in AVX2_KERNELS.items() if k not in environ}
    environ.update(added)
    return added
