"""Whitelisted cost parsing, symbolic derivatives, y*."""

import math

import numpy as np
import pytest

from etoc_plant_sim.cost import parse_cost, stacked_gradient, validate_cost_text, y_star
from etoc_plant_sim.errors import ScenarioError

PAPER_COSTS = [
    "(s-2)**2/2",
    "s**2*log(1+s**2)+(s+1)**2",
    "log(exp(-0.1*s)+exp(0.3*s))+s**2",
    "s**2/(25*sqrt(s**2+1))+(s-3)**2",
]


@pytest.mark.parametrize(
    ("text", "why"),
    [
        ("__import__('os').system('x')", "not allowed"),
        ("s.__class__", "Attribute not allowed"),
        ("[s]", "List not allowed"),
        ("lambda: 1", "Lambda not allowed"),
        ("open('f')", "call of 'open' not allowed"),
        ("x + 1", "unknown name 'x'"),
        ("s if s else 1", "IfExp not allowed"),
        ("'a'", "not a real number"),
        ("True", "not a real number"),
        ("log(s, 2)", "exactly one positional argument"),
        ("9**9**9", "exponent above"),
        ("s +", "syntax error"),
        ("s[0]", "Subscript not allowed"),
        ("exp(s).real", "Attribute not allowed"),
    ],
)
def test_whitelist_rejects(text, why):
    with pytest.raises(ScenarioError, match=why):
        validate_cost_text(text, "agents[0].cost")


def test_whitelist_never_calls(monkeypatch):
    import builtins

    def boom(*a, **k):
        raise AssertionError("evaluated")

    monkeypatch.setattr(builtins, "__import__", boom, raising=True)
    try:
        with pytest.raises(ScenarioError):
            validate_cost_text("__import__('os').system('echo hi')")
    finally:
        monkeypatch.undo()


def test_non_string_rejected():
    with pytest.raises(ScenarioError, match="expected a string"):
        validate_cost_text(3)


@pytest.mark.parametrize("text", [*PAPER_COSTS, "abs(s)**3 + s**2", "cosh(s) + atan(s) + tanh(s)"])
def test_derivatives_match_finite_differences(text):
    c = parse_cost(text)
    for s in (-2.3, -0.4, 0.7, 3.1):
        d = 1e-5
        assert c.grad(s) == pytest.approx((c.f(s + d) - c.f(s - d)) / (2 * d), rel=1e-6, abs=1e-7)
        assert c.hess(s) == pytest.approx(
            (c.grad(s + d) - c.grad(s - d)) / (2 * d), rel=1e-5, abs=1e-6
        )
    grid = np.array([-1.0, 0.5, 2.0])
    np.testing.assert_allclose(c.grad_np(grid), [c.grad(s) for s in grid], rtol=1e-14)
    np.testing.assert_allclose(c.hess_np(grid), [c.hess(s) for s in grid], rtol=1e-14)


def test_quadratic_detection():
    assert parse_cost("(s-2)**2/2").quadratic == (0.5, -2.0)
    assert parse_cost("3*s").quadratic == (0.0, 3.0)
    assert parse_cost("s**2*log(1+s**2)").quadratic is None
    c = parse_cost("2.5")
    assert c.hess(1.0) == 0.0 and c.hess_np(np.zeros(3)).shape == (3,)


@pytest.mark.parametrize(
    "texts", [PAPER_COSTS + PAPER_COSTS[1:2], ["(s-1)**2", "3*s", "0.7/2*(s+2)**2"]]
)
def test_stacked_gradient_is_each_cost_gradient(texts):
    costs = [parse_cost(t) for t in texts]
    g = stacked_gradient(costs)
    assert g.all_quadratic == all(c.quadratic is not None for c in costs)
    s = np.linspace(-3.0, 2.0, len(costs))
    expected = [c.grad(float(q)) for c, q in zip(costs, s, strict=True)]
    np.testing.assert_allclose(g(s), expected, rtol=1e-14, atol=1e-14)


def test_y_star_is_root_of_gradient_sum():
    costs = [parse_cost(t) for t in PAPER_COSTS]
    ys = y_star(costs)
    assert abs(math.fsum(c.grad(ys) for c in costs)) < 1e-12
    assert ys == pytest.approx(0.6920630678382466, abs=1e-12)


def test_y_star_expands_bracket():
    assert y_star([parse_cost("(s - 1000)**2"), parse_cost("(s - 3000)**2")]) == pytest.approx(2000)
