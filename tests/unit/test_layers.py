"""The package layers, read from the source: which subpackage may import which.

``cli`` and ``ros`` sit on ``runtime``, ``records`` and the core; ``runtime`` and
``records`` sit on the core and :mod:`etoc_agent.atomic` only; nothing imports ``cli``;
only ``ros`` imports rclpy. Function-level imports count too.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

from tests.support.deploy import ROOT

CORE = {"etoc_plant_sim", "etoc_msgs_schema"}
ALLOWED = {
    "etoc_plant_sim": CORE,
    "etoc_msgs_schema": {"etoc_msgs_schema"},
    "etoc_agent.atomic": set(),
    "etoc_agent.runtime": CORE | {"etoc_agent.runtime", "etoc_agent.atomic"},
    "etoc_agent.records": CORE | {"etoc_agent.records", "etoc_agent.atomic"},
    "etoc_agent.ros": CORE | {"etoc_agent." + p for p in ("ros", "runtime", "records", "atomic")},
    "etoc_agent.cli": CORE | {"etoc_agent." + p for p in ("cli", "runtime", "records", "atomic")},
}
OURS = ("etoc_plant_sim", "etoc_msgs_schema", "etoc_agent")
ROS = (
    "rclpy",
    "rosidl_runtime_py",
    "rmw",
    "etoc_msgs",
    "builtin_interfaces",
    "std_msgs",
    "diagnostic_msgs",
)


def _layer(module: str) -> str:
    parts = module.split(".")
    return ".".join(parts[:2]) if parts[0] == "etoc_agent" else parts[0]


def _modules() -> dict[str, Path]:
    found = {}
    for pkg in OURS:
        for path in (ROOT / pkg).rglob("*.py"):
            rel = path.relative_to(ROOT).with_suffix("")
            name = ".".join(rel.parts[:-1] if rel.name == "__init__" else rel.parts)
            found[name] = path
    return found


def _imports(name: str, path: Path) -> set[str]:
    """Every module ``name`` imports, relative imports resolved."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            out.add(base)
    return out


def _violations() -> list[str]:
    bad = []
    for name, path in sorted(_modules().items()):
        if name == "etoc_agent":
            continue
        layer = _layer(name)
        for imported in sorted(_imports(name, path)):
            if imported.split(".")[0] in ROS and layer != "etoc_agent.ros":
                bad.append(f"{name} imports {imported} (only etoc_agent.ros may)")
            if imported.startswith(OURS) and imported != "etoc_agent":
                target = _layer(imported)
                if target != layer and target not in ALLOWED[layer]:
                    bad.append(f"{name} imports {imported} ({layer} may not import {target})")
    return bad


def test_every_module_belongs_to_a_layer():
    assert {_layer(m) for m in _modules()} - {"etoc_agent"} == set(ALLOWED)


def test_imports_follow_the_layers():
    assert _violations() == []


def test_the_checker_catches_a_wrong_direction(monkeypatch):
    """A runtime module that imports the ROS layer is reported (the check can fail)."""
    real = _imports

    def with_a_bad_arrow(name: str, path: Path) -> set[str]:
        extra = {"etoc_agent.ros.qos", "rclpy"} if name == "etoc_agent.runtime.protocol" else set()
        return real(name, path) | extra

    monkeypatch.setattr(sys.modules[__name__], "_imports", with_a_bad_arrow)
    found = _violations()
    assert any("runtime.protocol imports etoc_agent.ros.qos" in v for v in found)
    assert any("runtime.protocol imports rclpy" in v for v in found)


@pytest.mark.slow
def test_a_non_editable_install_imports_every_subpackage(tmp_path):
    """The wheel carries every subpackage (pyproject finds them; none is left out)."""
    wheel_dir = tmp_path / "wheel"
    built = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            str(wheel_dir),
            str(ROOT),
        ],
        capture_output=True,
        text=True,
    )
    assert built.returncode == 0, built.stderr[-2000:]
    (wheel,) = wheel_dir.glob("etoc-*.whl")
    target = tmp_path / "site"
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "--no-deps",
            "-q",
            "--target",
            str(target),
            str(wheel),
        ],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    packages = sorted({m for m, p in _modules().items() if p.name == "__init__.py"})
    code = (
        "import importlib, sys; [importlib.import_module(m) for m in sys.argv[1:]]; "
        "import etoc_agent; print(etoc_agent.__file__)"
    )
    env = {"PYTHONPATH": str(target), "PATH": "/usr/bin:/bin"}
    ran = subprocess.run(
        [sys.executable, "-c", code, *packages],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env={**__import__("os").environ, **env},
    )
    assert ran.returncode == 0, ran.stderr[-2000:]
    assert ran.stdout.strip().startswith(str(target)), ran.stdout
