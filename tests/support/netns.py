"""Network namespaces as stand-ins for separate hosts on one LAN, for deployment tests.

``hosts(["h0", "h1"])`` creates, for as long as the ``with`` block lasts, a namespace
``etoc-<pid>-br`` holding a Linux bridge and one namespace ``etoc-<pid>-<name>`` per host,
wired to the bridge by a veth pair: the host end is ``eth0`` with address 10.213.7.<10+k>/24,
the other end is enslaved to the bridge. Only these namespaces are touched; the root
namespace's interfaces and routes never are. Everything is deleted on the way out, also
when the block raises. Needs root (CAP_NET_ADMIN and CAP_SYS_ADMIN) and ``ip`` (iproute2).

DDS discovery is UDP multicast (239.255.0.1, TTL 1). Fast DDS sends it on every interface
itself (one socket per interface, IP_MULTICAST_IF), so it would find its peers even without
a multicast route, but an ordinary ``sendto(239.255.0.1)`` in a namespace with no default
route fails with ENETUNREACH; hence the route 224.0.0.0/4 via eth0 in each host. The bridge
does no IGMP snooping (there is no querier on this LAN), so it floods multicast to every port.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from collections.abc import Iterable, Iterator
from contextlib import contextmanager

SUBNET = "10.213.7"
BRIDGE = "br0"
DEVICE = "eth0"  # the veth end inside each host namespace


def prefix() -> str:
    """Names of the namespaces this process creates start with this."""
    return f"etoc-{os.getpid()}"


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, check=check, timeout=10)


def _delete(ns: str) -> None:
    _ip("netns", "delete", ns, check=False)


def unavailable_reason() -> str | None:
    """Why the namespaces cannot be built here, or None if they can (tries it on a probe)."""
    if shutil.which("ip") is None:
        return "no `ip` command (iproute2) on PATH"
    probe = f"{prefix()}-probe"
    _delete(probe)
    try:
        for step in (
            ("netns", "add", probe),
            ("-n", probe, "link", "add", BRIDGE, "type", "bridge"),
            ("-n", probe, "link", "add", "a0", "type", "veth", "peer", "name", "b0"),
            ("-n", probe, "link", "set", "b0", "master", BRIDGE),
        ):
            done = _ip(*step, check=False)
            if done.returncode != 0:
                return f"`ip {' '.join(step)}` is not permitted here: {done.stderr.strip()}"
        return None
    finally:
        _delete(probe)


def permitted() -> bool:
    """Whether this process may create network namespaces, veth pairs and bridges."""
    return unavailable_reason() is None


def address(names: list[str], name: str) -> str:
    """The IPv4 address ``hosts(names)`` gives host ``name``."""
    return f"{SUBNET}.{10 + names.index(name)}"


@contextmanager
def hosts(names: Iterable[str], multicast: bool = True) -> Iterator[dict[str, str]]:
    """Hosts ``names`` on one bridged LAN; yields {name: namespace name}, removes it all after.
    With ``multicast=False`` the bridge floods no multicast to any port (``bridge link set
    dev P mcast_flood off``; it does no snooping, so none is forwarded at all), as on the
    WiFi and cloud networks that block it: unicast still passes."""
    names = list(names)
    if len(set(names)) != len(names) or not names:
        raise ValueError(f"host names must be distinct and non-empty, got {names}")
    for name in names:
        if not name.isalnum() or len(name) > 12:
            raise ValueError(f"host name {name!r}: at most 12 letters or digits")
    bridge_ns = f"{prefix()}-br"
    namespaces = {name: f"{prefix()}-{name}" for name in names}
    created: list[str] = []
    try:
        for ns in [bridge_ns, *namespaces.values()]:
            _delete(ns)  # a leftover of an earlier process with the same pid
            _ip("netns", "add", ns)
            created.append(ns)
        _ip("-n", bridge_ns, "link", "add", BRIDGE, "type", "bridge", "mcast_snooping", "0")
        _ip("-n", bridge_ns, "link", "set", BRIDGE, "up")
        for name, ns in namespaces.items():
            port = f"p-{name}"
            _ip(
                "-n",
                ns,
                "link",
                "add",
                DEVICE,
                "type",
                "veth",
                "peer",
                "name",
                port,
                "netns",
                bridge_ns,
            )
            _ip("-n", bridge_ns, "link", "set", port, "master", BRIDGE)
            if not multicast:
                subprocess.run(
                    ["bridge", "-n", bridge_ns, "link", "set", "dev", port, "mcast_flood", "off"],
                    check=True, capture_output=True, timeout=10,
                )  # fmt: skip
            _ip("-n", bridge_ns, "link", "set", port, "up")
            _ip("-n", ns, "link", "set", "lo", "up")
            _ip("-n", ns, "addr", "add", f"{address(names, name)}/24", "dev", DEVICE)
            _ip("-n", ns, "link", "set", DEVICE, "multicast", "on", "up")
            _ip("-n", ns, "route", "add", "224.0.0.0/4", "dev", DEVICE)
        yield namespaces
    finally:
        # Deleting a namespace deletes the veth end in it, and with it the other end.
        for ns in reversed(created):
            _delete(ns)


def cut(ns: str) -> None:
    """Unplug host namespace ``ns`` from the LAN: its eth0 goes down (its lo stays up)."""
    _ip("-n", ns, "link", "set", DEVICE, "down")


def link_up(ns: str) -> bool:
    """Whether host namespace ``ns`` has its eth0 up."""
    shown = _ip("-n", ns, "-o", "link", "show", DEVICE).stdout
    return "UP" in shown.partition("<")[2].partition(">")[0].split(",")


def bridge_bytes(name: str) -> int:
    """Bytes the bridge port of host ``name`` has carried, both ways, while ``hosts`` lasts."""
    shown = _ip("-n", f"{prefix()}-br", "-s", "-j", "link", "show", f"p-{name}").stdout
    stats = json.loads(shown)[0]["stats64"]
    return stats["rx"]["bytes"] + stats["tx"]["bytes"]
