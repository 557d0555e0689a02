"""What every benchmark writes the same way: the machine it ran on, and its JSON file."""

from __future__ import annotations

import json
import os
import platform
from pathlib import Path

import numpy as np

from etoc_agent.atomic import write_atomic

__all__ = ["machine", "write_json"]


def machine() -> dict:
    return {
        "python": platform.python_version(),
        "numpy": np.__version__,
        "machine": platform.machine(),
        "cpu_count": os.cpu_count(),
    }


def write_json(doc: dict, out: Path, indent: int = 1) -> None:
    """Write ``doc`` to ``out`` through a temp file, so a failed run leaves the old one."""
    write_atomic(out, json.dumps(doc, indent=indent) + "\n")
    print(f"wrote {out}")
