"""Fuzz the scenario loader: any input gives a ``Scenario`` or an ``EtocError``, nothing else.

Inputs are a valid scenario mutated (keys dropped or added, values replaced by random
types: strings, None, huge ints, nested lists, NaN, inf, negative numbers, cost strings),
its YAML text mutated, random bytes, and random cost expressions. Runs are derandomised;
set ``ETOC_FUZZ_EXAMPLES=2000`` to explore further with fresh random inputs.
"""

from __future__ import annotations

import copy
import math
import os
import re
import warnings

import pytest
import yaml
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from etoc_plant_sim.errors import EtocError
from etoc_plant_sim.scenario import Scenario, load_scenario, scenario_from_dict
from tests.support.scenario_data import SMALL_PARAMS

_EXPLORE = int(os.environ.get("ETOC_FUZZ_EXAMPLES", "0"))


def _settings(n: int) -> settings:
    return settings(
        max_examples=_EXPLORE or n,
        deadline=None,
        derandomize=not _EXPLORE,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
    )


BASE = {
    "name": "fuzz",
    "agents": [
        {"id": 1, "A": [[-1]], "B": [1], "C": [1], "cost": "(s - 1)**2", "x0": [0.5]},
        {
            "id": 2,
            "A": [[0, 1], [0, 0]],
            "B": [0, 1],
            "C": [1, 0],
            "cost": "s**2 * log(1 + s**2) + (s + 1)**2",
            "K1": [-1, -2],
            "z0": 1.0,
        },
    ],
    "graph": {"edges": ["1 -> 2", [2, 1, 1.0]]},
    "params": {
        **SMALL_PARAMS,
        "modes": {"communication": "event", "control": "periodic"},
        "eta": 0.5,
    },
    "initial": {"seed": 3, "range": [-2, 2]},
}
KEYS = sorted(
    {"name", "description", "agents", "graph", "params", "initial", "edges", "seed", "range"}
    | {"id", "A", "B", "C", "cost", "K1", "x0", "z0", "v0", "audit_interval", "eta", "h"}
    | {"duration", "modes", "communication", "control", "alpha", "parms"}
)
STRINGS = [
    "event",
    "periodic",
    "1 -> 2",
    "2 -> 1",
    "1 -> 1",
    "99999999999 -> 1",
    "s**2",
    "-s**2",
    "abs(s)",
    "log(s)",
    "sqrt(s)",
    "1/0",
    "s**(1/0)",
    "exp(s**2)",
    "s**2 + sqrt(-1)",
    "__import__('os').system('true')",
    "(s + 1)**64",
    "",
    "\x00",
]
NUMBERS = st.one_of(
    st.integers(-3, 3),
    st.integers(min_value=-(10**400), max_value=10**400),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([math.nan, math.inf, -math.inf, -1.0, 0.0, 1e308, 5e-324, -1e-300]),
)
LEAVES = st.one_of(
    st.none(), st.booleans(), NUMBERS, st.text(max_size=12), st.sampled_from(STRINGS)
)
VALUES = st.recursive(
    LEAVES,
    lambda inner: (
        st.lists(inner, max_size=4)
        | st.dictionaries(st.sampled_from(KEYS) | st.text(max_size=6), inner, max_size=3)
    ),
    max_leaves=10,
)


def _paths(obj, prefix=()):
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield (*prefix, k)
            yield from _paths(v, (*prefix, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield (*prefix, i)
            yield from _paths(v, (*prefix, i))


def _at(obj, path):
    for k in path:
        obj = obj[k]
    return obj


@st.composite
def mutated(draw) -> dict:
    """BASE after 1-4 edits: drop, replace (by anything or a number), insert, copy."""
    d = copy.deepcopy(BASE)
    for _ in range(draw(st.integers(1, 4))):
        paths = list(_paths(d))
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        parent, key = _at(d, path[:-1]), path[-1]
        op = draw(st.sampled_from(["drop", "replace", "number", "number", "insert", "copy"]))
        if op == "drop":
            del parent[key]
        elif op == "replace":
            parent[key] = draw(VALUES)
        elif op == "number":  # keeps the structure, so later stages (gains, costs) are reached
            parent[key] = draw(NUMBERS)
        elif op == "insert" and isinstance(parent, dict):
            parent[draw(st.sampled_from(KEYS))] = draw(VALUES)
        elif op == "insert":
            parent.insert(key, draw(VALUES))
        elif isinstance(parent, list):
            parent.append(copy.deepcopy(parent[key]))
        else:
            other = draw(st.sampled_from(paths))
            parent[key] = copy.deepcopy(_at(d, other))
    return d


def _check(load, *args) -> None:
    """``load(*args)`` returns a Scenario or raises an EtocError naming the source.

    No RuntimeWarning may escape either: it would be a second line on stderr.
    """
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RuntimeWarning)
        try:
            sc = load(*args)
        except EtocError as exc:
            msg = str(exc)
            assert msg.startswith(f"{args[-1]}: "), msg
            assert len(msg) < 5000
            field = msg[len(f"{args[-1]}: ") :].split(":")[0]
            event(f"{type(exc).__name__} at {re.sub(r'[0-9]+', 'N', field)[:40]}")
        else:
            event("a Scenario")
            assert isinstance(sc, Scenario)
            assert math.isfinite(sc.y_star) and sc.params.n_ticks >= 1
    assert not [w for w in caught if issubclass(w.category, RuntimeWarning)], caught


def test_base_is_valid():
    assert scenario_from_dict(copy.deepcopy(BASE), "fuzz.yaml").name == "fuzz"


@_settings(250)
@given(st.one_of(mutated(), mutated(), mutated(), VALUES))
def test_scenario_from_dict_mutations(data):
    _check(scenario_from_dict, data, "fuzz.yaml")


def _dump(data) -> str:
    try:
        return yaml.safe_dump(data, allow_unicode=True)
    except (yaml.YAMLError, ValueError):
        return "{}"


@st.composite
def yaml_texts(draw) -> str:
    """A mutated scenario as YAML, then edited as text: cut, spliced, or random."""
    text = _dump(draw(mutated()))
    for _ in range(draw(st.integers(0, 3))):
        k = draw(st.integers(0, len(text)))
        j = draw(st.integers(k, min(len(text), k + 20)))
        text = (
            text[:k]
            + draw(
                st.sampled_from(["", "\t", "&a ", "*a", "[", ": ", "- ", "\n"])
                | st.text(max_size=5)
            )
            + text[j:]
        )
    return text


@_settings(120)
@given(st.one_of(yaml_texts(), st.text(max_size=200)))
def test_load_scenario_yaml_text(tmp_path_factory, text):
    p = tmp_path_factory.mktemp("fuzz") / "fuzz.yaml"
    p.write_text(text, encoding="utf-8", errors="surrogatepass")
    _check(load_scenario, p)


@_settings(80)
@given(st.binary(max_size=300))
def test_load_scenario_bytes(tmp_path_factory, raw):
    p = tmp_path_factory.mktemp("fuzz") / "fuzz.yaml"
    p.write_bytes(raw)
    _check(load_scenario, p)


ATOMS = st.one_of(
    st.just("s"),
    st.integers(-5, 70).map(str),
    st.sampled_from(["0", "0.5", "1e308", "1e-320", "(-1)", "(s - 2)"]),
)
FUNCS = ["log", "exp", "sqrt", "abs", "sin", "cos", "tanh", "cosh", "sinh", "atan"]
COSTS = st.recursive(
    ATOMS,
    lambda inner: st.one_of(
        st.tuples(inner, st.sampled_from(["+", "-", "*", "/", "**"]), inner).map(
            lambda t: f"({t[0]} {t[1]} {t[2]})"
        ),
        st.tuples(st.sampled_from(FUNCS), inner).map(lambda t: f"{t[0]}({t[1]})"),
        inner.map(lambda e: f"-{e}"),
    ),
    max_leaves=8,
)


@pytest.mark.slow  # left out of the fast subset (README: Tests)
@_settings(120)
@given(COSTS, st.booleans())
def test_random_cost_expressions(cost, plus_quadratic):
    d = copy.deepcopy(BASE)
    d["agents"][0]["cost"] = f"{cost} + s**2" if plus_quadratic else cost
    _check(scenario_from_dict, d, "fuzz.yaml")
