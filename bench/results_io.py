"""What every benchmark writes the same way: the machine it ran on, and its JSON file."""

from __future__ import annotations

import json
import os
import platform
import time
from pathlib import Path

import numpy as np

from etoc_agent.atomic import write_atomic
from etoc_plant_sim.kernels import describe

__all__ = ["log_tails", "machine", "use_own_domain", "write_json"]


def machine() -> dict:
    """The run's machine, with the kernels numpy and OpenBLAS chose on it: event counts
    depend on their last bits (etoc_plant_sim/kernels.py)."""
    kernels = describe()
    return {
        "python": platform.python_version(),
        "numpy": np.__version__,
        "machine": platform.machine(),
        "cpu_count": os.cpu_count(),
        "cpu_model": kernels["cpu_model"],
        "numpy_simd_baseline": kernels["numpy_simd_baseline"],
        "numpy_simd_dispatched": kernels["numpy_simd_dispatched"],
        "blas": kernels["blas"],
        "kernel_env": kernels["kernel_env"],
        "measured_at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "python_probe_us": python_probe_us(),
    }


def python_probe_us() -> float:
    """How fast this host runs plain Python now: the least of 5 timings of
    ``sum(range(100))``, in us. Hosts of one kind differ by up to 2x and one host swings
    by as much within a day (2026-12-25: 1.39-2.28 us, where the same code ran 3x faster
    before), so a figure is read beside its run's probe."""
    import timeit

    return min(timeit.repeat("sum(range(100))", number=20_000, repeat=5)) / 20_000 * 1e6


def use_own_domain(first: int) -> None:
    """A ROS_DOMAIN_ID for this benchmark (unless one is set): ``first`` .. ``first + 19``,
    inside 1..101, where DDS's ports stay out of Linux's ephemeral range (ROS 2 docs,
    "About Domain ID")."""
    assert 1 <= first <= 82
    os.environ.setdefault("ROS_DOMAIN_ID", str(first + os.getpid() % 20))


def write_json(doc: dict, out: Path, indent: int = 1) -> None:
    """Write ``doc`` to ``out`` through a temp file, so a failed run leaves the old one."""
    write_atomic(out, json.dumps(doc, indent=indent) + "\n")
    print(f"wrote {out}")


def log_tails(out: Path, lines: int = 12, most: int = 8) -> str:
    """The last ``lines`` of each process's log of a failed run: the run's folder goes with
    its temporary one, and a CI smoke that failed on discovery (2026-12-25, "never
    discovered") left nothing to say why; a deployment smoke did again the same day."""
    logs = sorted((out / "logs").glob("*.log"))[:most]
    return "".join(
        f"\n--- {log.name}:\n" + "\n".join(log.read_text(errors="replace").splitlines()[-lines:])
        for log in logs
    )
