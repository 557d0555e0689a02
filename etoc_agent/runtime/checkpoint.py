"""An agent's checkpoint: what a respawned agent resumes from (realtime); no ROS here.

The protocol asks for one with every realtime batch (at least once per simulated second)
and the node writes it with :func:`write` to the path ``launch.sh`` gives it in the run's
folder. It holds the plant, generator and trigger state (``AgentStep``), the event
counters, and each in-link's counters with the latest broadcast taken in, so that the
link accounting stays whole across the restart.

Written atomically (temp file and rename, ``etoc_agent.atomic``), not fsynced: it guards
against the agent process dying, which leaves the page cache to the kernel, so the
rename alone is enough; a power loss takes the host and the run with it, and the
checkpoint of a lost host is no help to anyone else. An fsync per agent per second would
cost each agent a disk flush on a disk the recorder fsyncs twice a second.

Off the tick path (:class:`CheckpointWriter`, one thread per agent process): py-spy on a
realtime N = 128 run (16 agents per process) found 11.7 % of an agent process's samples
in the checkpoint's write and rename, which on this ext4 disk wait behind the recorder's
fsyncs; a tick that waits for the disk is a late tick. The thread writes the newest
checkpoint of each agent; one still queued when the process is killed is lost, and the
previous one (at most a batch older) is what the respawned agent resumes from.
"""

from __future__ import annotations

import json
import math
import os
import threading
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "FORMAT",
    "WRITE_PERIOD_S",
    "CheckpointWriter",
    "capture",
    "checkpoint_path",
    "read",
    "restore",
    "write",
]

FORMAT = "etoc.checkpoint/1"
# The writer thread wakes this often and writes what was queued (the newest per agent),
# not once per checkpoint: 16 agents per process queued 16 a second, each a notify on the
# tick path and a wake of the thread. At rtf 1 a resumed agent is then at most this much
# older than its last batch, on top of the batch period (BATCH_SIM_S).
WRITE_PERIOD_S = 0.25


def checkpoint_path(directory: str | Path, agent_id: int) -> Path:
    return Path(directory) / f"agent_{agent_id}.json"


def capture(protocol: Any) -> dict[str, Any]:
    """The agent's state after its latest tick (``protocol``: an ``AgentProtocol``)."""
    s = protocol.step
    links = {}
    for j, link in protocol.inbox.links.items():
        latest = protocol.inbox.newest(j)
        links[str(j)] = {
            "received": link.received,
            "gaps": link.gaps,
            "invalid": link.invalid,
            "injected": link.injected,
            "last_seq": link.last_seq,
            "incarnation": link.incarnation,
            "latest": None if latest is None else list(latest),
        }
    return {
        "format": FORMAT,
        "agent_id": protocol.id,
        "incarnation": protocol.incarnation,
        "n_ticks": protocol.n_ticks,
        "h": protocol.h,
        "tick": s.tick,
        "x": [float(v) for v in s.x],
        "z": s.z,
        "v": s.v,
        "u": s.u,
        "zt": s._zt,
        "vt": s._vt,
        "seq": s.seq,
        "dt": s._dt,
        "comm_events": protocol.comm_events,
        "control_events": protocol.control_events,
        "links": links,
    }


def write(path: str | Path, data: dict[str, Any]) -> None:
    """Replace ``path`` by a rename: one writer thread per process and one file per agent,
    so a fixed temp name beside it does (mkstemp, chmod and umask per write were most of a
    16-agent process's checkpoint cost, py-spy)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        tmp.write_text(json.dumps(data), encoding="utf-8")
    except FileNotFoundError:  # the folder is made with the first checkpoint
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_text(json.dumps(data), encoding="utf-8")
    os.replace(tmp, path)


class CheckpointWriter:
    """Writes checkpoints on a thread of its own, every ``period`` seconds; ``submit`` only
    queues (the newest per path wins), ``close`` writes what is queued and stops."""

    def __init__(self, period: float = WRITE_PERIOD_S) -> None:
        self._period = period
        self._pending: dict[Path, dict[str, Any]] = {}
        self._wake = threading.Condition()
        self._closed = False
        self.written = 0  # checkpoints written so far (``wait_written``)
        self._errors: list[str] = []  # writes that failed, until taken
        self._thread = threading.Thread(target=self._run, name="checkpoints", daemon=True)
        self._thread.start()

    def submit(self, path: str | Path, data: dict[str, Any]) -> None:
        with self._wake:  # no notify: the thread comes round within its period
            self._pending[Path(path)] = data

    def take_errors(self) -> list[str]:
        """The writes that failed since the last call (a full or vanished disk)."""
        with self._wake:
            errors, self._errors = self._errors, []
        return errors

    def wait_written(self, count: int, timeout: float) -> bool:
        """Until ``count`` checkpoints have been written, or ``timeout`` seconds."""
        with self._wake:
            return self._wake.wait_for(lambda: self.written >= count, timeout=timeout)

    def close(self) -> None:
        with self._wake:
            self._closed = True
            self._wake.notify()
        self._thread.join()

    def _run(self) -> None:
        while True:
            with self._wake:
                self._wake.wait_for(lambda: self._closed, timeout=self._period)
                batch, self._pending = self._pending, {}
                closing = self._closed
            for path, data in batch.items():
                try:
                    write(path, data)
                except OSError as exc:  # a full or vanished disk: say so, keep ticking
                    with self._wake:
                        self._errors.append(f"checkpoint {path}: {exc}")
            if batch:
                with self._wake:
                    self.written += len(batch)
                    self._wake.notify_all()
            if closing and not batch:
                return


def read(path: str | Path, agent_id: int, n_ticks: int, h: float) -> tuple[dict | None, str]:
    """The checkpoint at ``path`` if it is this agent's, of this run's shape; else None
    with the reason (no file, unreadable, another agent's or run's)."""
    try:
        data = json.loads(Path(path).read_text())
    except FileNotFoundError:
        return None, f"no checkpoint at {path}"
    except (OSError, ValueError) as exc:
        return None, f"{path}: unreadable checkpoint ({exc})"
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        return None, f"{path}: format: expected {FORMAT}"
    if data.get("agent_id") != agent_id:
        return None, f"{path}: agent_id: {data.get('agent_id')}, not {agent_id}"
    if data.get("n_ticks") != n_ticks or not math.isclose(float(data.get("h", 0)), h):
        return None, f"{path}: n_ticks/h: not this run's"
    values = [data.get(k) for k in ("z", "v", "u", "zt", "vt", "dt")] + list(data.get("x", []))
    if not all(isinstance(v, int | float) and math.isfinite(v) for v in values):
        return None, f"{path}: state: not finite numbers"
    return data, f"checkpoint {path} at tick {data['tick']}"


def restore(protocol: Any, data: dict[str, Any]) -> None:
    """Put ``data`` (from :func:`read`) back into ``protocol`` (an ``AgentProtocol``)."""
    s = protocol.step
    s.tick = int(data["tick"])
    s.x = np.array(data["x"], dtype=float)
    s.z, s.v, s.u = float(data["z"]), float(data["v"]), float(data["u"])
    s._zt, s._vt = float(data["zt"]), float(data["vt"])
    s.seq = int(data["seq"])
    s._dt = float(data["dt"])
    protocol.comm_events = int(data["comm_events"])
    protocol.control_events = int(data["control_events"])
    for key, got in data["links"].items():
        j = int(key)
        if j not in protocol.inbox.links:
            continue
        link = protocol.inbox.links[j]
        link.received, link.gaps = int(got["received"]), int(got["gaps"])
        link.invalid, link.injected = int(got["invalid"]), int(got["injected"])
        link.last_seq, link.incarnation = int(got["last_seq"]), int(got["incarnation"])
        if got["latest"] is not None:
            tick, z, v = got["latest"]
            protocol.inbox.put(j, link.last_seq, int(tick), float(z), float(v))
