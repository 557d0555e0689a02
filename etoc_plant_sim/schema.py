"""The scenario format as one JSON Schema (draft 2020-12), for editors and ``etoc schema``.

Structure only: types, required and unknown keys, signs and ranges of single numbers, the
edge syntax and the mode names. What needs more than one field at a time stays the strict
reader's (``scenario.py``): matrix sizes against the order of A, convexity and
differentiability of the costs, strong connectivity and weight balance of the graph,
transmission zeros, ``duration >= h``. So every file the reader accepts validates, and a
file that validates may still be refused by the reader, with a one-line reason.
"""

from __future__ import annotations

from typing import Any

from .cost import MAX_COST_LENGTH
from .external import PLANT_MODES, RESIDUAL_BOUND, SENSOR_TIMEOUT_S
from .scenario import (
    _AGENT_KEYS,
    _PARAM_OPTIONAL,
    _PARAM_REQUIRED,
    _PLANT_KEYS,
    _TOP_KEYS,
    MODES,
)

__all__ = ["SCENARIO_SCHEMA"]

_NUMBER = {"type": "number"}
_VECTOR = {
    "description": "n numbers; also a bare number (n = 1), a column [[b1], ..] or a row [[c1, ..]]",
    "anyOf": [
        _NUMBER,
        {
            "type": "array",
            "minItems": 1,
            "items": {"anyOf": [_NUMBER, {"type": "array", "minItems": 1, "items": _NUMBER}]},
        },
    ],
}
_MATRIX = {
    "description": "n x n as a list of rows; a bare number for n = 1",
    "anyOf": [
        _NUMBER,
        {
            "type": "array",
            "minItems": 1,
            "items": {"type": "array", "minItems": 1, "items": _NUMBER},
        },
    ],
}
_INTERVAL = {"type": "array", "minItems": 2, "maxItems": 2, "items": _NUMBER}
_AGENT_ID = {"type": "integer", "minimum": 1, "maximum": 2**32 - 1}

_PARAM_DOC = {
    "alpha": ("generator gain alpha (1/s)", {"exclusiveMinimum": 0}),
    "beta": ("coupling gain beta", {"exclusiveMinimum": 0}),
    "c0": ("control threshold floor c0 (units of u)", {"minimum": 0}),
    "c1": ("control threshold c1 of c0 + c1 exp(-gamma t)", {"minimum": 0}),
    "gamma": ("control threshold decay gamma (1/s)", {"minimum": 0}),
    "c0_comm": ("communication threshold floor c~0", {"minimum": 0}),
    "c1_comm": ("communication threshold c~1", {"minimum": 0}),
    "gamma_comm": ("communication threshold decay gamma~ (1/s)", {"minimum": 0}),
    "h": ("event-check period (s)", {"exclusiveMinimum": 0}),
    "duration": ("simulated time (s), >= h, at most 1e9 ticks", {"exclusiveMinimum": 0}),
}

_PARAMS: dict[str, Any] = {
    "type": "object",
    "additionalProperties": False,
    "required": list(_PARAM_REQUIRED),
    "properties": {
        **{
            k: {"type": "number", "description": doc, **bound}
            for k, (doc, bound) in _PARAM_DOC.items()
        },
        "modes": {
            "type": "object",
            "additionalProperties": False,
            "required": ["communication", "control"],
            "properties": {
                "communication": {"enum": list(MODES)},
                "control": {"enum": list(MODES)},
            },
        },
        "eta": {
            "description": "the eta of Lemma 1 / Theorem 1 (audit only)",
            "anyOf": [{"type": "number", "exclusiveMinimum": 0}, {"type": "null"}],
        },
        "audit_interval": {
            "description": "[lo, hi], lo < hi: where Assumption 1 and convexity are checked",
            "anyOf": [_INTERVAL, {"type": "null"}],
        },
    },
}
assert set(_PARAMS["properties"]) == set(_PARAM_REQUIRED) | set(_PARAM_OPTIONAL)

_TOPIC = {"type": "string", "pattern": r"^/[A-Za-z][A-Za-z0-9_]*(/[A-Za-z][A-Za-z0-9_]*)*$"}
_PLANT: dict[str, Any] = {
    "type": "object",
    "additionalProperties": False,
    "required": ["mode"],
    "description": "where the plant is (docs/scenario-format.md#external-plants); "
    "default internal: the agent integrates it",
    "properties": {
        "mode": {"enum": list(PLANT_MODES)},
        "state_topic": {
            **_TOPIC,
            "description": "sensor_msgs/JointState with the measured state; header.stamp = "
            "the measurement's time (Unix, synchronised clocks across hosts); "
            "default /etoc/agent_<i>/plant/joint_states (etoc's own convention)",
        },
        "command_topic": {
            **_TOPIC,
            "description": "std_msgs/Float64MultiArray, data = [u], on control events only; "
            "default /etoc/agent_<i>/plant/commands",
        },
        "joints": {
            "type": "array",
            "minItems": 1,
            "uniqueItems": True,
            "items": {"type": "string", "minLength": 1},
            "description": "n joint names, x[k] = position of joints[k] (state units); or, "
            "for n = 2, one joint with x = (position, velocity); default [agent_<i>] for "
            "n = 2, else [agent_<i>/x0, ...]",
        },
        "publisher": {
            "type": "string",
            "pattern": r"^[A-Za-z][A-Za-z0-9_]*$",
            "description": "the node that publishes state_topic (the graph check names any "
            "other); default etoc_plant_<i>, the stand-in",
        },
        "sensor_timeout": {
            "type": "number",
            "exclusiveMinimum": 0,
            "description": f"wall seconds without a sample that end the run (default "
            f"{SENSOR_TIMEOUT_S})",
        },
        "residual_bound": {
            "type": "number",
            "exclusiveMinimum": 0,
            "description": f"|x - model prediction| (infinity norm, state units) beyond which "
            f"a sample is counted and the run not clean (default {RESIDUAL_BOUND})",
        },
    },
}
assert set(_PLANT["properties"]) == _PLANT_KEYS

_AGENT: dict[str, Any] = {
    "type": "object",
    "additionalProperties": False,
    "required": ["id", "A", "B", "C", "cost"],
    "properties": {
        "id": _AGENT_ID,
        "A": _MATRIX,
        "B": _VECTOR,
        "C": _VECTOR,
        "cost": {
            "type": "string",
            "minLength": 1,
            "maxLength": MAX_COST_LENGTH,
            "description": "f(s): numbers, s, + - * / **, log exp sqrt abs sin cos tanh cosh "
            "sinh atan; convex and twice differentiable (docs/scenario-format.md)",
        },
        "K1": {"anyOf": [_VECTOR, {"type": "null"}], "description": "default: LQR, Q = I, R = 1"},
        "x0": {"anyOf": [_VECTOR, {"type": "null"}], "description": "default: drawn"},
        "z0": {"anyOf": [_NUMBER, {"type": "null"}], "description": "default: drawn"},
        "v0": {"anyOf": [_NUMBER, {"type": "null"}], "description": "default: drawn"},
        "plant": {"anyOf": [_PLANT, {"type": "null"}]},
    },
}
assert set(_AGENT["properties"]) == _AGENT_KEYS

SCENARIO_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "$id": "https://etoc.invalid/scenario.schema.json",
    "title": "etoc scenario",
    "description": "Agents, costs, graph and parameters of one etoc run (docs/scenario-format.md)",
    "type": "object",
    "additionalProperties": False,
    "required": ["agents", "graph", "params"],
    "properties": {
        "name": {"type": "string"},
        "description": {"type": "string"},
        "agents": {"type": "array", "minItems": 1, "items": _AGENT},
        "graph": {
            "type": "object",
            "additionalProperties": False,
            "required": ["edges"],
            "properties": {
                "edges": {
                    "type": "array",
                    "minItems": 1,
                    "description": "'j -> i' (weight 1) or [j, i, a_ij]: agent i receives j",
                    "items": {
                        "anyOf": [
                            {
                                "type": "string",
                                "pattern": r"^\s*[0-9]{1,10}\s*->\s*[0-9]{1,10}\s*$",
                            },
                            {
                                "type": "array",
                                "minItems": 3,
                                "maxItems": 3,
                                "prefixItems": [
                                    _AGENT_ID,
                                    _AGENT_ID,
                                    {"type": "number", "exclusiveMinimum": 0},
                                ],
                            },
                        ]
                    },
                }
            },
        },
        "params": _PARAMS,
        "initial": {
            "anyOf": [
                {
                    "type": "object",
                    "additionalProperties": False,
                    "properties": {
                        "seed": {"type": "integer", "minimum": 0},
                        "range": _INTERVAL,
                    },
                },
                {"type": "null"},
            ],
            "description": "default {seed: 0, range: [-5, 5]}: missing x0, z0, v0 are drawn",
        },
    },
}
assert set(SCENARIO_SCHEMA["properties"]) == _TOP_KEYS
