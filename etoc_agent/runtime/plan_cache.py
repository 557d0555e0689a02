"""Resolved plans kept on disk, so that a supervisor started on the same scenario again
need not import sympy, scipy and networkx to resolve it again.

Resolving a scenario (its costs' derivatives, ``y*``, the gains, each plant's
discretisation) costs the supervisor more CPU than the rest of a short run: it imports
sympy, scipy.optimize and networkx for it. The plan it makes is plain JSON
(``RunPlan.to_json``), and the same inputs give the same plan. So it is kept under a key
that covers every input: the scenario file's path and bytes, the run's overrides, and the source
of the package that resolves it (``etoc_plant_sim``; a change to the resolver is a new
key). A plan that does not read back is resolved again; a cache that cannot be written
costs only the time. ``ETOC_PLAN_CACHE`` names the folder ("" or "off": no cache).
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Callable
from pathlib import Path

import etoc_plant_sim
from etoc_agent.atomic import write_atomic
from etoc_plant_sim.errors import EtocError
from etoc_plant_sim.plan import FORMAT, RunPlan

__all__ = ["cache_folder", "cached_plan", "plan_key"]

_source_digest: str | None = None


def _resolver_digest() -> str:
    """The digest of the core's source files, once per process (3 ms)."""
    global _source_digest
    if _source_digest is None:
        digest = hashlib.sha256()
        for path in sorted(Path(etoc_plant_sim.__file__).parent.glob("*.py")):
            digest.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
        _source_digest = digest.hexdigest()
    return _source_digest


def cache_folder() -> Path | None:
    """``$ETOC_PLAN_CACHE``, else ``$XDG_CACHE_HOME/etoc/plans`` (``~/.cache``); None: off."""
    given = os.environ.get("ETOC_PLAN_CACHE")
    if given is not None:
        return None if given in ("", "off") else Path(given)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "etoc" / "plans"


def plan_key(scenario_file: str, overrides: tuple[object, ...]) -> str:
    """A key covering everything the plan is made from, the file's path too: the plan
    names its scenario by the path it was read from."""
    text = f"{FORMAT}\0{scenario_file}\0{overrides!r}\0{_resolver_digest()}\0"
    digest = hashlib.sha256(text.encode())
    digest.update(Path(scenario_file).read_bytes())
    return digest.hexdigest()


def cached_plan(
    scenario_file: str, overrides: tuple[object, ...], resolve: Callable[[], RunPlan]
) -> tuple[RunPlan, str]:
    """The plan of ``scenario_file`` with ``overrides``: from the cache, or ``resolve()``
    and kept. Also says where it came from, for the supervisor's log."""
    folder = cache_folder()
    if folder is None:
        return resolve(), "resolved (no plan cache)"
    try:
        path = folder / f"{plan_key(scenario_file, overrides)}.json"
    except OSError as exc:  # the scenario is unreadable: resolving it says so
        raise EtocError(f"{scenario_file}: {exc.strerror}") from None
    try:
        return RunPlan.from_json(path.read_text(), str(path)), f"from the plan cache ({path})"
    except (OSError, EtocError):  # none yet, or damaged: resolve it again
        pass
    plan = resolve()
    try:
        folder.mkdir(parents=True, exist_ok=True)
        write_atomic(path, plan.to_json())
    except OSError as exc:
        return plan, f"resolved; not kept in the plan cache ({exc.strerror}: {folder})"
    return plan, f"resolved and kept in the plan cache ({path})"
