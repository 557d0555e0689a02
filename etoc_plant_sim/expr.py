"""A scalar expression in ``s``, evaluated from its checked syntax tree: no eval, no exec.

The resolved plan carries each agent's gradient as the Python text that ``sympy.lambdify``
prints for it (``2*s**3/(s**2 + 1) + 2*s*log(s**2 + 1) + 2*s + 2``). An agent process
turns that text into nested closures here, node by node over a whitelist, so it never
imports sympy, and it performs the same floating-point operations in the same order as
the lambdified function the twin calls: the results are bit for bit the same (checked
when the plan is made, :func:`etoc_plant_sim.plan.plan_from_scenario`).
"""

from __future__ import annotations

import ast
import math
import operator
from collections.abc import Callable

from .errors import ScenarioError

__all__ = ["FUNCTIONS", "compile_expression"]

MAX_LENGTH = 100_000


def _sign(x: float) -> float:
    return math.copysign(1.0, x) if x != 0.0 else 0.0


# Names the lambdify printer may emit, resolved as its namespace does
# (cost.py's extras first, then ``math``, then builtins).
FUNCTIONS: dict[str, Callable[..., float]] = {
    "sign": _sign,
    "DiracDelta": lambda x: 0.0,
    "Heaviside": lambda x: float(x > 0),
    "abs": abs,
    **{
        name: getattr(math, name)
        for name in [
            "log",
            "exp",
            "sqrt",
            "sin",
            "cos",
            "tan",
            "tanh",
            "cosh",
            "sinh",
            "atan",
            "asin",
            "acos",
            "atan2",
            "copysign",
            "fabs",
            "pow",
        ]
    },
}
_CONSTANTS = {"pi": math.pi, "e": math.e, "E": math.e}
_BINARY = {
    ast.Add: operator.add,
    ast.Sub: operator.sub,
    ast.Mult: operator.mul,
    ast.Div: operator.truediv,
    ast.Pow: operator.pow,
    ast.Mod: operator.mod,
}
_UNARY = {ast.USub: operator.neg, ast.UAdd: operator.pos}
_COMPARE = {
    ast.Eq: operator.eq,
    ast.NotEq: operator.ne,
    ast.Lt: operator.lt,
    ast.LtE: operator.le,
    ast.Gt: operator.gt,
    ast.GtE: operator.ge,
}

Fn = Callable[[float], object]


def _leaf(node: ast.AST, variable: str) -> tuple[str, float] | None:
    """("s", 0) for the variable, ("c", value) for a number, else None."""
    if isinstance(node, ast.Name) and node.id == variable:
        return ("s", 0.0)
    if isinstance(node, ast.Constant) and type(node.value) in (int, float):
        return ("c", node.value)
    return None


def _binary(op, left: Fn, right: Fn, lleaf, rleaf) -> Fn:
    """``op(left(s), right(s))`` with a number or the variable taken in place: a
    gradient's leaves are most of its nodes, and a call per leaf was half its cost (the
    same operation on the same floats, so the same bits)."""
    if rleaf is not None and rleaf[0] == "c":
        c = rleaf[1]
        if lleaf is not None and lleaf[0] == "s":
            return lambda s: op(s, c)
        return lambda s: op(left(s), c)
    if lleaf is not None and lleaf[0] == "c":
        c = lleaf[1]
        if rleaf is not None and rleaf[0] == "s":
            return lambda s: op(c, s)
        return lambda s: op(c, right(s))
    if lleaf is not None and rleaf is not None:  # s op s
        return lambda s: op(s, s)
    if lleaf is not None:
        return lambda s: op(s, right(s))
    if rleaf is not None:
        return lambda s: op(left(s), s)
    return lambda s: op(left(s), right(s))


def _build(node: ast.AST, variable: str, text: str) -> Fn:
    if isinstance(node, ast.Constant) and type(node.value) in (int, float):
        value = node.value
        return lambda s: value
    if isinstance(node, ast.Name):
        if node.id == variable:
            return lambda s: s
        if node.id in _CONSTANTS:
            value = _CONSTANTS[node.id]
            return lambda s: value
    if (
        isinstance(node, ast.Attribute)
        and isinstance(node.value, ast.Name)
        and node.value.id == "math"
        and node.attr in _CONSTANTS
    ):
        value = _CONSTANTS[node.attr]
        return lambda s: value
    if isinstance(node, ast.BinOp) and type(node.op) in _BINARY:
        op = _BINARY[type(node.op)]
        left, right = (_build(n, variable, text) for n in (node.left, node.right))
        return _binary(op, left, right, _leaf(node.left, variable), _leaf(node.right, variable))
    if isinstance(node, ast.UnaryOp) and type(node.op) in _UNARY:
        op, arg = _UNARY[type(node.op)], _build(node.operand, variable, text)
        return lambda s: op(arg(s))
    if isinstance(node, ast.IfExp):
        test, body, orelse = (
            _build(n, variable, text) for n in (node.test, node.body, node.orelse)
        )
        return lambda s: body(s) if test(s) else orelse(s)
    if isinstance(node, ast.Compare) and len(node.ops) == 1 and type(node.ops[0]) in _COMPARE:
        op = _COMPARE[type(node.ops[0])]
        left, right = (_build(n, variable, text) for n in (node.left, node.comparators[0]))
        return lambda s: op(left(s), right(s))
    if isinstance(node, ast.Call) and not node.keywords:
        func = node.func
        name = func.id if isinstance(func, ast.Name) else None
        if isinstance(func, ast.Attribute) and isinstance(func.value, ast.Name):
            name = func.attr if func.value.id == "math" else None
        if name in FUNCTIONS:
            fn, args = FUNCTIONS[name], [_build(a, variable, text) for a in node.args]
            if len(args) == 1:
                (arg,) = args
                return lambda s: fn(arg(s))
            return lambda s: fn(*(a(s) for a in args))
    raise ScenarioError(
        f"expression {text[:60]!r}: {ast.dump(node)[:60]} is not allowed in a plan expression"
    )


def compile_expression(text: str, variable: str = "s") -> Callable[[float], float]:
    """``text`` as a function of one float; ``ScenarioError`` for anything off the whitelist."""
    if not isinstance(text, str) or len(text) > MAX_LENGTH:
        raise ScenarioError(f"expression: expected a string of at most {MAX_LENGTH} characters")
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except (SyntaxError, ValueError, RecursionError) as exc:
        raise ScenarioError(f"expression {text[:60]!r}: not an expression ({exc})") from None
    try:
        body = _build(tree.body, variable, text)
    except RecursionError:
        raise ScenarioError(f"expression {text[:60]!r}: nested too deeply") from None

    def evaluate(s: float) -> float:
        return float(body(s))

    return evaluate
