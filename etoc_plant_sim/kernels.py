"""Which numerical kernels this process runs, and the tuner's pin on them.

numpy and OpenBLAS pick their kernels from the CPU at import. ``np.matvec`` and
``np.vecdot`` (the step's plant and control law) go to OpenBLAS, whose Haswell, SkylakeX and
Sandybridge kernels round differently, and numpy's AVX-512 exp / log differ from its AVX2
ones in the last bits. Event counts are chaotic in those bits, so the same ``etoc tune``
gave 91.3 on one machine and 99.2 on another (issue 27). Measured here (docs/tuning.md,
"Across CPUs"): one batch of the fast evaluator gives other counts under
``OPENBLAS_CORETYPE=Sandybridge`` or ``Prescott`` than under ``Haswell``.

:func:`pin_for_search` sets the kernels every x86-64 CPU with AVX2 and FMA can run (OpenBLAS
Haswell, numpy without its AVX-512 targets) before numpy is imported. Only the tuner pins:
the twin that lockstep runs are compared with must use the agents' own kernels.
Imports no numpy at module load (the pin has to come first).
"""

from __future__ import annotations

import os
import platform
import sys
from collections.abc import MutableMapping
from pathlib import Path
from typing import Any

__all__ = ["PINNED", "cpu_model", "describe", "pin_for_search"]

# numpy 2.4's names of its AVX-512 dispatch targets (an unknown name is ignored).
PINNED = {
    "OPENBLAS_CORETYPE": "Haswell",
    "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",
}
_NEEDS = {"avx2", "fma"}  # what the pinned kernels run on


def _cpuinfo() -> dict[str, str]:
    """The first processor's fields of /proc/cpuinfo ({} where there is none)."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return {}
    fields: dict[str, str] = {}
    for line in text.split("\n\n", 1)[0].splitlines():
        key, _, value = line.partition(":")
        fields[key.strip()] = value.strip()
    return fields


def cpu_model() -> str:
    return _cpuinfo().get("model name") or platform.processor() or platform.machine()


def pin_for_search(environ: MutableMapping[str, str] = os.environ) -> str:
    """Pin the kernels (unless the caller set them); returns what was done, in words."""
    if "numpy" in sys.modules:
        return "not pinned: numpy was already loaded"
    flags = set(_cpuinfo().get("flags", "").split())
    if platform.machine() not in ("x86_64", "AMD64") or not flags >= _NEEDS:
        return "not pinned: this CPU has no AVX2 and FMA"
    for name, value in PINNED.items():
        environ.setdefault(name, value)
    return "pinned: " + ", ".join(f"{k}={environ[k]}" for k in PINNED)


def describe() -> dict[str, Any]:
    """The CPU, numpy's SIMD targets in use and the BLAS kernel, for a result record."""
    import numpy as np

    out: dict[str, Any] = {"cpu_model": cpu_model()}
    try:
        from numpy._core import _multiarray_umath as umath  # numpy's own, as show_runtime()

        out["numpy_simd_baseline"] = list(umath.__cpu_baseline__)
        on = umath.__cpu_features__
        out["numpy_simd_dispatched"] = [f for f in umath.__cpu_dispatch__ if on.get(f)]
    except (ImportError, AttributeError):
        out["numpy_simd_baseline"] = out["numpy_simd_dispatched"] = None
    try:
        from threadpoolctl import threadpool_info

        blas = [i for i in threadpool_info() if i.get("user_api") == "blas"]
    except ImportError:
        blas = []
    out["blas"] = [
        {k: i.get(k) for k in ("internal_api", "version", "architecture", "num_threads")}
        for i in blas
    ]
    out["kernel_env"] = {k: os.environ.get(k) for k in PINNED}
    out["numpy"] = np.__version__
    return out
