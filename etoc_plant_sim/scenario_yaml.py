"""Reading a scenario file as YAML, strictly, without the scenario machinery.

Split from :mod:`etoc_plant_sim.scenario` so that ``launch.sh`` can learn the agent ids
(to group agents into processes) in a process that imports only PyYAML; the full
validation runs once, in the supervisor, which resolves the run's plan.
"""

from __future__ import annotations

import re
import reprlib
import stat
from pathlib import Path
from typing import Any

import yaml

from .errors import ScenarioError, scenario_error

__all__ = ["MAX_FILE_BYTES", "MAX_YAML_DEPTH", "agent_ids", "external_agent_ids", "read_yaml"]

MAX_FILE_BYTES = 1 << 20  # 1 MiB; a scenario of 1000 third-order agents is about 200 kB
MAX_YAML_DEPTH = 16  # the schema nests 5 deep (agents[k].A[r][c])


class _Shown:
    """A value as it appears in a message: ``repr`` shortened, never raising."""

    __slots__ = ("text",)

    def __init__(self, text: str) -> None:
        self.text = text

    def __repr__(self) -> str:
        return self.text


_REPR = reprlib.Repr()
_REPR.maxstring = _REPR.maxother = 60
_REPR.maxlong = 40


def _show(value: Any) -> _Shown:
    """``repr`` bounded in length (a 1 MiB list or a 10**5000 int stays one short line)."""
    if isinstance(value, _Shown):
        return value
    try:
        return _Shown(_REPR.repr(value))
    except (ValueError, RecursionError):  # ints beyond the str-conversion limit
        return _Shown(f"<{type(value).__name__}>")


def _error(src: str, field: str, expected: str, actual: Any) -> ScenarioError:
    return scenario_error(src, field, expected, _show(actual))


def _clip(text: str, limit: int = 80) -> str:
    return text if len(text) <= limit else text[: limit - 3] + "..."


class _Rejected(Exception):
    """Raised inside the YAML loader; ``load_scenario`` adds the file name."""

    def __init__(self, mark: yaml.Mark | None, expected: str, got: str) -> None:
        where = "" if mark is None else f"line {mark.line + 1}, column {mark.column + 1}"
        super().__init__(f"{where}: expected {expected}, got {got}")


class _StrictLoader(yaml.SafeLoader):
    """``SafeLoader`` without anchors/aliases (no billion laughs), duplicate keys, deep nests."""

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self._depth = 0

    def compose_node(self, parent: Any, index: Any) -> Any:
        event = self.peek_event()
        if isinstance(event, yaml.AliasEvent):
            raise _Rejected(
                event.start_mark,
                "no YAML anchors or aliases",
                f"alias *{_clip(str(event.anchor), 40)} (YAML aliases are not allowed)",
            )
        if getattr(event, "anchor", None) is not None:
            raise _Rejected(
                event.start_mark,
                "no YAML anchors or aliases",
                f"anchor &{_clip(str(event.anchor), 40)} (YAML aliases are not allowed)",
            )
        self._depth += 1
        try:
            if self._depth > MAX_YAML_DEPTH:
                raise _Rejected(
                    event.start_mark, f"nesting at most {MAX_YAML_DEPTH} deep", "deeper nesting"
                )
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict:
        seen: set = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            try:
                duplicate = key in seen
                seen.add(key)
            except TypeError:  # unhashable: SafeConstructor reports it
                continue
            if duplicate:
                raise _Rejected(
                    key_node.start_mark, "unique keys in a mapping", f"key {_show(key)!r} twice"
                )
        return super().construct_mapping(node, deep=deep)

    def construct_yaml_int(self, node: yaml.ScalarNode) -> int:
        try:
            return super().construct_yaml_int(node)
        except ValueError:  # beyond Python's 4300-digit str-to-int limit
            raise _Rejected(
                node.start_mark, "a number", f"an integer literal of {len(node.value)} characters"
            ) from None


_StrictLoader.add_constructor("tag:yaml.org,2002:int", _StrictLoader.construct_yaml_int)


def _read_yaml(p: Path) -> Any:
    """Stat, read (at most ``MAX_FILE_BYTES``), decode and parse; every failure names ``p``."""
    src = str(p)

    def unreadable(exc: OSError | ValueError) -> ScenarioError:
        if isinstance(exc, OSError):
            return _error(src, "<file>", "a readable file", exc.strerror or type(exc).__name__)
        return _error(src, "<file>", "a valid path", str(exc))  # e.g. an embedded NUL

    try:
        st = p.stat()
    except (OSError, ValueError) as exc:
        raise unreadable(exc) from None
    if stat.S_ISDIR(st.st_mode):
        raise _error(src, "<file>", "a regular file", _Shown("a directory"))
    if not stat.S_ISREG(st.st_mode):
        raise _error(src, "<file>", "a regular file", _Shown("a special file"))
    if st.st_size > MAX_FILE_BYTES:
        raise _error(
            src, "<file>", f"at most {MAX_FILE_BYTES} bytes", _Shown(f"{st.st_size} bytes")
        )
    try:
        with p.open("rb") as fh:
            raw = fh.read(MAX_FILE_BYTES + 1)
    except (OSError, ValueError) as exc:
        raise unreadable(exc) from None
    if len(raw) > MAX_FILE_BYTES:
        raise _error(src, "<file>", f"at most {MAX_FILE_BYTES} bytes", _Shown("more"))
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise _error(
            src,
            "<file>",
            "UTF-8 text",
            _Shown(f"byte 0x{raw[exc.start]:02x} at offset {exc.start}"),
        ) from None
    loader = None
    try:
        loader = _StrictLoader(text)  # the reader already rejects control characters
        return loader.get_single_data()
    except _Rejected as exc:
        raise ScenarioError(f"{src}: {exc}") from None
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = "" if mark is None else f"line {mark.line + 1}, column {mark.column + 1}: "
        what = exc.problem or exc.context or type(exc).__name__
        raise ScenarioError(f"{src}: not valid YAML: {where}{_clip(what, 120)}") from None
    except (yaml.YAMLError, ValueError, TypeError, OverflowError, RecursionError) as exc:
        # e.g. an int literal beyond Python's 4300-digit str conversion limit
        first = (str(exc).splitlines() or [type(exc).__name__])[0]
        raise ScenarioError(f"{src}: not valid YAML: {_clip(first, 120)}") from None
    finally:
        if loader is not None:
            loader.dispose()


read_yaml = _read_yaml


def agent_ids(path: str | Path) -> list[int]:
    """The ``agents[k].id`` of a scenario file, read strictly but not validated further."""
    src = str(path)
    data = _read_yaml(Path(path))
    agents = data.get("agents") if isinstance(data, dict) else None
    if not isinstance(agents, list) or not agents:
        raise _error(src, "agents", "a non-empty list of agents", agents)
    ids = []
    for k, agent in enumerate(agents):
        aid = agent.get("id") if isinstance(agent, dict) else None
        if type(aid) is not int or aid < 1:
            raise _error(src, f"agents[{k}].id", "a positive integer", aid)
        ids.append(aid)
    return ids


def external_agent_ids(path: str | Path) -> list[int]:
    """The ids of the agents whose ``plant.mode`` is ``external`` (read as ``agent_ids``;
    the supervisor validates the rest)."""
    data = _read_yaml(Path(path))
    found = []
    for agent, aid in zip(data.get("agents") or [], agent_ids(path), strict=False):
        plant = agent.get("plant") if isinstance(agent, dict) else None
        if isinstance(plant, dict) and plant.get("mode") == "external":
            found.append(aid)
    return found


EDGE_RE = re.compile(r"^\s*([0-9]{1,10})\s*->\s*([0-9]{1,10})\s*$")  # "j -> i"


def edge_pairs(path: str | Path) -> list[tuple[int, int]]:
    """The ``(j, i)`` of a scenario's ``graph.edges`` (read as ``agent_ids``; an edge that is
    neither ``"j -> i"`` nor ``[j, i, w]`` is left out: the supervisor refuses the file)."""
    data = _read_yaml(Path(path))
    graph = data.get("graph") if isinstance(data, dict) else None
    found = []
    for e in graph.get("edges") or [] if isinstance(graph, dict) else []:
        m = EDGE_RE.match(e) if isinstance(e, str) else None
        if m:
            found.append((int(m.group(1)), int(m.group(2))))
        elif isinstance(e, list) and len(e) == 3 and all(type(v) is int for v in e[:2]):
            found.append((e[0], e[1]))
    return found
