"""The tuner's kernel pin (etoc_plant_sim/kernels.py) and the kernel record of every bench."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from etoc_plant_sim.kernels import PINNED, _cpuinfo, describe, pin_for_search
from tests.support.deploy import ROOT

FAST = ROOT / "tests" / "data" / "fast_consensus.yaml"
HAS_AVX2 = {"avx2", "fma"} <= set(_cpuinfo().get("flags", "").split())
PROBE = (
    "import sys; from etoc_plant_sim.kernels import pin_for_search, describe; "
    "said = pin_for_search(); import json; print(json.dumps([said, describe()]))"
)


def _fresh_env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in PINNED}
    return dict(env, PYTHONPATH=str(ROOT), **extra)


def _probe(env: dict[str, str]) -> tuple[str, dict]:
    out = subprocess.run(
        [sys.executable, "-c", PROBE], env=env, capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 0, out.stderr
    said, kernels = json.loads(out.stdout)
    return said, kernels


def test_the_pin_sets_the_kernels_before_numpy_loads():
    said, kernels = _probe(_fresh_env())
    if not HAS_AVX2:  # the pin only asks for kernels the CPU has
        assert said.startswith("not pinned") and kernels["kernel_env"]["OPENBLAS_CORETYPE"] is None
        return
    assert said.startswith("pinned: OPENBLAS_CORETYPE=Haswell")
    assert [b["architecture"] for b in kernels["blas"]] == ["Haswell"]
    assert not {"X86_V4", "AVX512_ICL", "AVX512_SPR"} & set(kernels["numpy_simd_dispatched"])


def test_a_kernel_the_user_chose_is_kept():
    said, kernels = _probe(_fresh_env(OPENBLAS_CORETYPE="Sandybridge"))
    if HAS_AVX2:
        assert "OPENBLAS_CORETYPE=Sandybridge" in said
    assert [b["architecture"] for b in kernels["blas"]] == ["Sandybridge"]


def test_too_late_once_numpy_is_loaded():
    import numpy  # noqa: F401  (this process has it already; said so, nothing set)

    env: dict[str, str] = {}
    assert pin_for_search(env) == "not pinned: numpy was already loaded" and env == {}


def test_describe_names_the_cpu_simd_and_blas():
    got = describe()
    assert got["cpu_model"] and got["numpy_simd_baseline"]
    assert got["blas"] and got["blas"][0]["internal_api"] == "openblas"


@pytest.mark.slow  # left out of the fast subset (README: Tests)
def test_tune_records_its_kernels(tmp_path: Path):
    cmd = [sys.executable, "-m", "etoc_agent.cli.main", "tune", str(FAST), "--tol", "0.1"]
    cmd += ["--horizon", "6", "--budget", "6", "--json"]
    out = subprocess.run(cmd, env=_fresh_env(), capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    kernels = json.loads(out.stdout)["kernels"]
    assert kernels["pin"].startswith("pinned" if HAS_AVX2 else "not pinned")
    assert kernels["cpu_model"] == describe()["cpu_model"]


def test_every_bench_record_carries_the_kernels():
    sys.path.insert(0, str(ROOT / "bench"))
    try:
        from results_io import machine
    finally:
        sys.path.remove(str(ROOT / "bench"))
    got = machine()
    for key in ("cpu_model", "numpy_simd_baseline", "numpy_simd_dispatched", "blas"):
        assert got[key], key
