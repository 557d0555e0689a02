"""Cost functions given as math strings in ``s``: whitelisted parse, symbolic f', f''.

A cost string is data. It is parsed with :mod:`ast` and every node is checked against a
whitelist *before* anything is built; the sympy expression is then constructed from the
checked tree by hand, so no string is ever passed to ``eval``/``sympify``.
"""

from __future__ import annotations

import ast
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import scipy.optimize
import sympy

from .errors import ScenarioError

__all__ = [
    "ALLOWED_FUNCTIONS",
    "Cost",
    "StackedGradient",
    "parse_cost",
    "stacked_gradient",
    "validate_cost_text",
    "y_star",
]

S = sympy.Symbol("s", real=True)

ALLOWED_FUNCTIONS: dict[str, Callable[[sympy.Expr], sympy.Expr]] = {
    "log": sympy.log,
    "exp": sympy.exp,
    "sqrt": sympy.sqrt,
    "abs": sympy.Abs,
    "sin": sympy.sin,
    "cos": sympy.cos,
    "tanh": sympy.tanh,
    "cosh": sympy.cosh,
    "sinh": sympy.sinh,
    "atan": sympy.atan,
}
_BINOPS: dict[type, Callable[[sympy.Expr, sympy.Expr], sympy.Expr]] = {
    ast.Add: lambda a, b: a + b,
    ast.Sub: lambda a, b: a - b,
    ast.Mult: lambda a, b: a * b,
    ast.Div: lambda a, b: a / b,
    ast.Pow: lambda a, b: a**b,
}
MAX_COST_LENGTH = 2000
MAX_EXPONENT = 64  # keeps 9**9**9-style strings from exhausting memory in sympy
MAX_RATIONAL_BITS = 4096  # exact constants beyond this ((9**64)**64)**64 ... are rejected
_QUADRATIC_MAX_POWER = 8  # expanding (s + 1)**262144 to look for a quadratic would hang
# What sympy itself raises on extreme input, e.g. OverflowError from exp(exp(1e308)); at
# this boundary any of them means "not a usable cost", never a crash.
_SYMPY_FAILURES = (
    ArithmeticError,
    ValueError,
    TypeError,
    AttributeError,
    KeyError,
    IndexError,
    NotImplementedError,
    RecursionError,
)


def _sign(x: float) -> float:
    return math.copysign(1.0, x) if x != 0.0 else 0.0


# What a checked cost and its derivatives may be built of (sign, Heaviside, DiracDelta come
# from differentiating abs). Anything else (I, zoo, nan, oo, AccumBounds from atan(log(0)),
# ...) is rejected before lambdify, which cannot print it.
_SAFE_NODES = (
    sympy.Symbol,
    sympy.NumberSymbol,
    sympy.Add,
    sympy.Mul,
    sympy.Pow,
    sympy.log,
    sympy.exp,
    sympy.Abs,
    sympy.sin,
    sympy.cos,
    sympy.tanh,
    sympy.cosh,
    sympy.sinh,
    sympy.atan,
    sympy.sign,
    sympy.Heaviside,
    sympy.DiracDelta,
)


def _real_finite_constant(c: sympy.Expr) -> bool:
    """Whether a constant subexpression is a real finite number (numerically if undecided)."""
    if c.is_real is False or c.is_finite is False:
        return False
    if c.is_real and c.is_finite:
        return True
    try:
        v = complex(c.evalf(15))
    except _SYMPY_FAILURES:
        return False
    return v.imag == 0 and math.isfinite(v.real)


def _not_real_finite(expr: sympy.Expr) -> sympy.Basic | None:
    """The first part of ``expr`` that is not a real finite number or a whitelisted node."""
    for node in sympy.preorder_traversal(expr):
        if node.is_number and not _real_finite_constant(node):
            return node  # e.g. (-1)**(-pi/4): lambdify would make it complex
        if node.is_Number:
            if node.is_real is not True or node.is_finite is not True:
                return node
        elif not isinstance(node, _SAFE_NODES):
            return node
    return None


_MATH_EXTRAS = {"sign": _sign, "DiracDelta": lambda x: 0.0, "Heaviside": lambda x: float(x > 0)}
_NUMPY_EXTRAS = {"DiracDelta": lambda x: np.zeros_like(x), "Heaviside": lambda x: 1.0 * (x > 0)}


def _reject(field: str, text: str, why: str) -> ScenarioError:
    return ScenarioError(
        f"{field}: expected a cost in s using numbers, + - * / **, and "
        f"{', '.join(sorted(ALLOWED_FUNCTIONS))}; got {text!r} ({why})"
    )


def _finite_float(c: sympy.Expr) -> bool:
    """Whether a constant converts to a finite float (false for 1e400, I, zoo, ...)."""
    try:
        return math.isfinite(float(c))
    except _SYMPY_FAILURES:
        return False


def _to_sympy(node: ast.AST, field: str, text: str) -> sympy.Expr:
    """Translate one whitelisted node; anything not listed here is rejected."""
    if isinstance(node, ast.Expression):
        return _to_sympy(node.body, field, text)
    if isinstance(node, ast.Constant):
        if isinstance(node.value, bool) or not isinstance(node.value, int | float):
            raise _reject(field, text, f"literal {node.value!r} is not a real number")
        if isinstance(node.value, float):
            if not math.isfinite(node.value):
                raise _reject(field, text, f"literal {node.value!r} is not finite")
            return sympy.Float(repr(node.value))
        return sympy.Integer(node.value)
    if isinstance(node, ast.Name):
        if node.id != "s":
            raise _reject(field, text, f"unknown name {node.id!r}")
        return S
    if isinstance(node, ast.BinOp) and type(node.op) in _BINOPS:
        left = _to_sympy(node.left, field, text)
        right = _to_sympy(node.right, field, text)
        if isinstance(node.op, ast.Pow) and right.is_number:
            if right.is_real is not True or right.is_finite is not True:
                raise _reject(field, text, f"exponent {right} is not a real finite number")
            if abs(float(right)) > MAX_EXPONENT:
                raise _reject(field, text, f"numeric exponent above {MAX_EXPONENT}")
        out = _BINOPS[type(node.op)](left, right)
        if out.is_Rational and max(abs(out.p), out.q).bit_length() > MAX_RATIONAL_BITS:
            raise _reject(field, text, f"exact constant of more than {MAX_RATIONAL_BITS} bits")
        return out
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub | ast.UAdd):
        operand = _to_sympy(node.operand, field, text)
        return -operand if isinstance(node.op, ast.USub) else operand
    if isinstance(node, ast.Call):
        if not isinstance(node.func, ast.Name) or node.func.id not in ALLOWED_FUNCTIONS:
            what = node.func.id if isinstance(node.func, ast.Name) else type(node.func).__name__
            raise _reject(field, text, f"call of {what!r} not allowed")
        if node.keywords or len(node.args) != 1:
            raise _reject(field, text, f"{node.func.id} takes exactly one positional argument")
        arg = _to_sympy(node.args[0], field, text)
        if arg.is_number and not _finite_float(arg):
            # sympy would evaluate e.g. sin(exp(1e6)) with pi to 434,000 digits
            raise _reject(field, text, f"argument of {node.func.id} is not a finite real float")
        return ALLOWED_FUNCTIONS[node.func.id](arg)
    raise _reject(field, text, f"{type(node).__name__} not allowed")


def validate_cost_text(text: object, field: str = "cost") -> sympy.Expr:
    """Check a cost string against the whitelist and return its sympy expression.

    Raises ``ScenarioError`` before anything is evaluated if the string holds any name
    other than ``s``, attributes, subscripts, lambdas, comprehensions or other calls.
    """
    if not isinstance(text, str):
        raise ScenarioError(f"{field}: expected a string in s, got {type(text).__name__}")
    if len(text) > MAX_COST_LENGTH:
        raise _reject(field, text[:40] + "...", f"longer than {MAX_COST_LENGTH} characters")
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError as exc:
        raise _reject(field, text, f"syntax error: {exc.msg}") from None
    except (RecursionError, MemoryError, ValueError):  # parser stack, NUL bytes
        raise _reject(field, text, "cannot be parsed (nested too deeply?)") from None
    try:
        expr = _to_sympy(tree, field, text)
    except ScenarioError:
        raise
    except _SYMPY_FAILURES as exc:  # RecursionError: deep nesting, or sympy on huge numbers
        raise _reject(field, text, f"sympy cannot build it: {type(exc).__name__}") from None
    if expr.free_symbols - {S}:
        raise _reject(field, text, "unexpected symbols")
    bad = _not_real_finite(expr)
    if bad is not None:
        raise _reject(field, text, f"not a real finite expression: {str(bad)[:60]}")
    return expr


@dataclass(frozen=True, eq=False)
class Cost:
    """A cost ``f(s)`` with derived gradient and Hessian, as math and numpy callables.

    ``quadratic`` is ``(q2, q1)`` when ``f = q2 s^2 + q1 s + q0`` (so ``f' = 2 q2 s + q1``),
    which lets the vectorised twin treat whole groups of agents with array arithmetic.
    """

    text: str
    expr: sympy.Expr
    grad_expr: sympy.Expr
    hess_expr: sympy.Expr
    f: Callable[[float], float]
    grad: Callable[[float], float]
    hess: Callable[[float], float]
    f_np: Callable[[np.ndarray], np.ndarray]
    grad_np: Callable[[np.ndarray], np.ndarray]
    hess_np: Callable[[np.ndarray], np.ndarray]
    quadratic: tuple[float, float] | None


def _lambdify_math(expr: sympy.Expr) -> Callable[[float], float]:
    fn = sympy.lambdify(S, expr, modules=[_MATH_EXTRAS, "math"])

    def scalar(s: float) -> float:
        return float(fn(s))

    return scalar


def _lambdify_np(expr: sympy.Expr) -> Callable[[np.ndarray], np.ndarray]:
    fn = sympy.lambdify(S, expr, modules=[_NUMPY_EXTRAS, "numpy"])

    def vector(s: np.ndarray) -> np.ndarray:
        s = np.asarray(s, dtype=float)
        out = np.asarray(fn(s))
        if np.iscomplexobj(out):  # not real there: nan, not a silently dropped imaginary part
            out = np.where(out.imag == 0, out.real, np.nan)
        return np.broadcast_to(np.asarray(out, dtype=float), s.shape).copy()

    return vector


def _quadratic_coeffs(expr: sympy.Expr) -> tuple[float, float] | None:
    powers = [abs(p.exp) for p in expr.atoms(sympy.Pow) if p.exp.is_Number]
    if any(e > _QUADRATIC_MAX_POWER for e in powers):
        return None
    try:
        poly = sympy.Poly(sympy.expand(expr), S)
    except (sympy.PolynomialError, *_SYMPY_FAILURES):
        return None
    if poly.degree() > 2:
        return None
    coeffs = [*poly.all_coeffs()[::-1], 0, 0, 0]
    try:
        return float(coeffs[2]), float(coeffs[1])
    except TypeError:
        return None


def parse_cost(text: str, field: str = "cost") -> Cost:
    """Validate, differentiate symbolically and compile one cost string."""
    expr = validate_cost_text(text, field)
    try:
        grad = sympy.diff(expr, S)
        hess = sympy.diff(grad, S)
    except _SYMPY_FAILURES as exc:
        raise _reject(field, text, f"sympy cannot differentiate it: {type(exc).__name__}") from None
    for name, e in (("f'", grad), ("f''", hess)):
        bad = _not_real_finite(e)
        if bad is not None:
            raise _reject(field, text, f"{name} is not real and finite: {str(bad)[:60]}")
    try:
        funcs = [make(e) for make in (_lambdify_math, _lambdify_np) for e in (expr, grad, hess)]
    except (*_SYMPY_FAILURES, SyntaxError) as exc:
        raise _reject(field, text, f"cannot be compiled ({type(exc).__name__})") from None
    return Cost(
        text=text,
        expr=expr,
        grad_expr=grad,
        hess_expr=hess,
        f=funcs[0],
        grad=funcs[1],
        hess=funcs[2],
        f_np=funcs[3],
        grad_np=funcs[4],
        hess_np=funcs[5],
        quadratic=_quadratic_coeffs(expr),
    )


@dataclass(frozen=True, eq=False)
class StackedGradient:
    """``s -> [f_i'(s_i)]`` for many costs at once, as array arithmetic.

    Quadratic costs by their coefficients (``f_i' = slope_i s + offset_i`` on the rows
    ``quad_rows``), the others by their numpy gradient, one call per distinct cost text.
    """

    n: int
    quad_rows: np.ndarray
    slope: np.ndarray
    offset: np.ndarray
    groups: tuple[tuple[np.ndarray, Callable[[np.ndarray], np.ndarray]], ...]

    @property
    def all_quadratic(self) -> bool:
        """Whether every cost is quadratic (then the gradient is affine in ``s``)."""
        return self.quad_rows.size == self.n

    def __call__(self, s: np.ndarray) -> np.ndarray:
        if self.all_quadratic:
            return self.slope * s + self.offset
        g = np.empty(self.n)
        if self.quad_rows.size:
            g[self.quad_rows] = self.slope * s[self.quad_rows] + self.offset
        for rows, grad in self.groups:
            g[rows] = grad(s[rows])
        return g


def stacked_gradient(costs: Sequence[Cost]) -> StackedGradient:
    """The gradients of ``costs`` (row i: ``costs[i]``) as one vectorised function."""
    quad = [k for k, c in enumerate(costs) if c.quadratic is not None]
    by_text: dict[str, list[int]] = {}
    for k, c in enumerate(costs):
        if c.quadratic is None:
            by_text.setdefault(c.text, []).append(k)
    return StackedGradient(
        n=len(costs),
        quad_rows=np.array(quad, dtype=int),
        slope=np.array([2.0 * costs[k].quadratic[0] for k in quad]),
        offset=np.array([costs[k].quadratic[1] for k in quad]),
        groups=tuple((np.array(ks), costs[ks[0]].grad_np) for ks in by_text.values()),
    )


def y_star(costs: Sequence[Cost], start: float = 0.0, xtol: float = 1e-14) -> float:
    """Minimiser of ``sum f_i``: root of ``sum f_i'`` by bracketed Brent, expanding the bracket.

    Independent of the generator, so it can serve as the oracle for convergence.
    """

    def g(s: float) -> float:
        return math.fsum(c.grad(s) for c in costs)

    lo, hi, width = start - 1.0, start + 1.0, 1.0
    glo, ghi = g(lo), g(hi)
    while glo * ghi > 0.0:
        width *= 2.0
        if width > 1e12:
            raise ScenarioError(
                "costs: expected sum of f_i' to change sign (strongly convex sum); "
                f"no sign change within +-{width / 2:.3g} of {start}"
            )
        lo, hi = start - width, start + width
        glo, ghi = g(lo), g(hi)
    if glo == 0.0:
        return lo
    if ghi == 0.0:
        return hi
    return float(scipy.optimize.brentq(g, lo, hi, xtol=xtol, rtol=4 * np.finfo(float).eps))
