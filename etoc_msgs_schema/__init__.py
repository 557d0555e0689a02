"""The etoc interface, in one place: message definitions, type names and topic names.

The ``.msg`` files in ``msg/`` are the only copy of the message definitions: the
ROS interface package in ``ros_ws/src/etoc_msgs`` is built from them (its ``msg``
folder links here) and the MCAP schemas are made from them by :func:`definition`.
"""

from __future__ import annotations

import json
import os
import re
import sys
from functools import cache
from pathlib import Path

__all__ = [
    "CLOCK_TOPIC",
    "DIAGNOSTICS_TOPIC",
    "MSG_DIR",
    "PACKAGE",
    "PLAN_TOPIC",
    "REJECTED_TOPIC",
    "STATUS_TOPIC",
    "TICK_TOPIC",
    "TOPIC_PREFIX",
    "ack_topic",
    "agent_topic_id",
    "control_topic",
    "definition",
    "message_types",
    "state_topic",
    "telemetry_topic",
    "trajectory_topic",
    "type_hash",
]

PACKAGE = "etoc_msgs"
MSG_DIR = Path(__file__).resolve().parent / "msg"

TOPIC_PREFIX = "/etoc"
TICK_TOPIC = f"{TOPIC_PREFIX}/tick"
STATUS_TOPIC = f"{TOPIC_PREFIX}/status"
PLAN_TOPIC = f"{TOPIC_PREFIX}/plan"
# A channel of the bag only (never on DDS): what failed its check (Rejected.msg).
REJECTED_TOPIC = f"{TOPIC_PREFIX}/rejected"
CLOCK_TOPIC = "/clock"
# The supervisor's health, diagnostic_msgs/DiagnosticArray, where ROS tools look for it.
DIAGNOSTICS_TOPIC = "/diagnostics"

_AGENT_TOPIC = re.compile(rf"^{TOPIC_PREFIX}/agent_(\d+)/(state|control|telemetry|trajectory|ack)$")
_SEPARATOR = "=" * 80
_PRIMITIVES = frozenset(
    [
        "bool",
        "byte",
        "char",
        "float32",
        "float64",
        "int8",
        "uint8",
        "int16",
        "uint16",
        "int32",
        "uint32",
        "int64",
        "uint64",
        "string",
        "wstring",
    ]
)


def state_topic(agent_id: int) -> str:
    """Topic of agent ``agent_id``'s ``(z, v)`` broadcasts (communication events only)."""
    return f"{TOPIC_PREFIX}/agent_{agent_id}/state"


def control_topic(agent_id: int) -> str:
    """Topic of agent ``agent_id``'s input updates (control events only)."""
    return f"{TOPIC_PREFIX}/agent_{agent_id}/control"


def telemetry_topic(agent_id: int) -> str:
    """Topic of agent ``agent_id``'s READY, WAITING and FINAL reports to the supervisor."""
    return f"{TOPIC_PREFIX}/agent_{agent_id}/telemetry"


def ack_topic(agent_id: int) -> str:
    """Topic of agent ``agent_id``'s per-tick lockstep acknowledgements (id, tick, seq)."""
    return f"{TOPIC_PREFIX}/agent_{agent_id}/ack"


def trajectory_topic(agent_id: int) -> str:
    """Topic of agent ``agent_id``'s batched per-tick reports (the trajectory)."""
    return f"{TOPIC_PREFIX}/agent_{agent_id}/trajectory"


def agent_topic_id(topic: str) -> tuple[int, str] | None:
    """``(agent id, kind)`` of a per-agent topic, or ``None`` for any other name."""
    match = _AGENT_TOPIC.match(topic)
    return (int(match.group(1)), match.group(2)) if match else None


def message_types() -> list[str]:
    """Full ROS type names (``etoc_msgs/msg/X``) of every etoc message."""
    return [f"{PACKAGE}/msg/{p.stem}" for p in sorted(MSG_DIR.glob("*.msg"))]


def _share_dirs() -> list[Path]:
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes.append(sys.prefix)
    return [Path(p) / "share" for p in prefixes]


def _msg_text(package: str, name: str) -> str:
    if package == PACKAGE:
        return (MSG_DIR / f"{name}.msg").read_text()
    for share in _share_dirs():
        path = share / package / "msg" / f"{name}.msg"
        if path.is_file():
            return path.read_text()
    raise FileNotFoundError(f"no definition of {package}/msg/{name} under AMENT_PREFIX_PATH")


@cache
def type_hash(type_name: str) -> str:
    """The RIHS01 type hash of ``type_name`` from the built interface (``""`` if not built)."""
    package, name = type_name.split("/")[0], type_name.split("/")[-1]
    for share in _share_dirs():
        path = share / package / "msg" / f"{name}.json"
        if path.is_file():
            hashes = json.loads(path.read_text())["type_hashes"]
            return next(h["hash_string"] for h in hashes if h["type_name"].endswith(f"/{name}"))
    return ""


def _field_types(text: str, package: str) -> list[tuple[str, str]]:
    """Non-primitive field types of a .msg text, as ``(package, name)``."""
    found = []
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line or "=" in line.split()[0]:
            continue
        base = re.sub(r"\[.*\]$", "", line.split()[0])
        base = re.sub(r"<=\d+$", "", base)
        if base in _PRIMITIVES:
            continue
        pkg, _, name = base.rpartition("/")
        found.append((pkg or package, name))
    return found


@cache
def definition(type_name: str) -> str:
    """The ``ros2msg`` text of ``type_name`` with its dependencies, as rosbag2 writes it.

    ``type_name`` is ``pkg/msg/Name`` (or ``pkg/Name``). Each dependency follows the
    root text after a line of 80 ``=`` and a ``MSG: pkg/Name`` line, depth first,
    each one once.
    """
    package, name = type_name.split("/")[0], type_name.split("/")[-1]
    root = _msg_text(package, name)
    parts, seen = [root.rstrip("\n")], set()
    stack = list(reversed(_field_types(root, package)))
    while stack:
        dep = stack.pop()
        if dep in seen:
            continue
        seen.add(dep)
        text = _msg_text(*dep)
        parts.append(f"{_SEPARATOR}\nMSG: {dep[0]}/{dep[1]}\n{text.rstrip(chr(10))}")
        stack.extend(reversed(_field_types(text, dep[0])))
    return "\n".join(parts) + "\n"
