"""Convergence orders, exact Mittag-Leffler solutions, q = 1 against solve_ivp."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from fomas.fractional import METHODS, linear_solution, solve
from fomas.testing import OrderRecorder, assert_order, power_solution

QS = [0.3, 0.5, 0.7, 0.9, 1.0]


@pytest.mark.parametrize("q", QS)
@pytest.mark.parametrize("method", ["pece", "rect", "gl"])
@pytest.mark.parametrize("history", ["direct", "soe"])
def test_convergence_order_manufactured(method, q, history):
    """Smooth D^q y (y = t^(2+q)): every method reaches its declared order."""
    ms = power_solution(q, p=2.0 + q, nonlinear=False)
    rec = OrderRecorder()
    for n in (40, 80, 160, 320, 640):
        sol = solve(ms.f, ms.y0, 1.0, 1.0 / n, q, method=method, history=history, window=8)
        rec.add(1.0 / n, np.abs(sol.y[:, 0] - ms.y(sol.t)).max())
    assert_order(rec, METHODS[method].declared_order(q))


@pytest.mark.parametrize("q", QS)
def test_convergence_order_t_squared_nonlinear(q):
    """The classic y = t^2 with a nonlinear right-hand side."""
    ms = power_solution(q, p=2.0, nonlinear=True)
    for method in ("pece", "rect"):
        rec = OrderRecorder()
        for n in (40, 80, 160, 320):
            sol = solve(ms.f, ms.y0, 1.0, 1.0 / n, q, method=method)
            rec.add(1.0 / n, np.abs(sol.y[:, 0] - ms.y(sol.t)).max())
        assert_order(rec, METHODS[method].declared_order(q))


def test_mittag_leffler_q09_pece(linear_problem):
    """Issue target: max error <= 2e-6 at N = 1e4 (pycaputo's PECE: 1.6e-6)."""
    A, y0 = linear_problem
    sol = solve(lambda t, y: A @ y, y0, 10.0, 1e-3, 0.9, method="pece")
    err = np.abs(sol.y - linear_solution(A, y0, sol.t, 0.9)).max()
    assert err <= 2e-6
    assert sol.stats["history"] == "soe"


@pytest.mark.parametrize("method", ["pece", "rect", "gl"])
def test_mittag_leffler_soe_equals_direct(linear_problem, method):
    A, y0 = linear_problem
    kw = {"t_end": 10.0, "h": 2e-3, "q": 0.7, "method": method}
    a = solve(lambda t, y: A @ y, y0, history="direct", **kw)
    b = solve(lambda t, y: A @ y, y0, history="soe", **kw)
    assert np.abs(a.y - b.y).max() <= 1e-11


def _lotka(t, y):
    return np.array([y[0] * (1.0 - 0.5 * y[1]), -y[1] * (0.75 - 0.25 * y[0])])


@pytest.mark.parametrize(("method", "order"), [("pece", 2.0), ("rect", 1.0), ("gl", 1.0)])
def test_q1_agrees_with_solve_ivp(method, order):
    y0 = np.array([1.0, 0.5])
    ref = solve_ivp(_lotka, (0, 5), y0, method="DOP853", rtol=1e-13, atol=1e-13, dense_output=True)
    rec = OrderRecorder()
    for n in (200, 400, 800, 1600):
        sol = solve(_lotka, y0, 5.0, 5.0 / n, 1.0, method=method)
        err = np.abs(sol.y - ref.sol(sol.t).T).max()
        rec.add(5.0 / n, err)
    assert_order(rec, order, slack=0.1)
    if method == "pece":
        # the DFF predictor at q = 1 is y0 + h Σ f_j (not Heun's y_n + h f_n): same
        # order, about 1.7x Heun's error constant on this problem
        assert rec.error[-1] < 2e-4


def _duffing(t, y):
    # nonlinear damped oscillator with forcing
    return np.stack([y[..., 1], -y[..., 0] - 0.3 * y[..., 1] - y[..., 0] ** 3 + np.cos(t)], -1)


@pytest.mark.parametrize("q", [0.6, 0.85])
@pytest.mark.parametrize("method", ["pece", "rect", "gl"])
def test_fast_history_matches_direct_nonlinear(method, q):
    """Fast history agrees with the direct sum to its stated tolerance (relative)."""
    y0 = np.array([[0.5, 0.0], [1.0, -0.5]])
    tol = 1e-10
    kw = {"t_end": 20.0, "h": 5e-3, "q": q, "method": method}
    a = solve(_duffing, y0, history="direct", **kw)
    b = solve(_duffing, y0, history="soe", tol=tol, **kw)
    scale = np.abs(a.y).max()
    assert np.abs(a.y - b.y).max() <= 10 * tol * scale
    assert b.stats["soe_max_rel_error"] <= tol


def test_per_component_orders(linear_problem):
    """A block with order q and a block with order 1 in one state."""
    q = np.array([0.8, 1.0])

    def f(t, y):
        return np.array([-y[0], -2.0 * y[1]])

    sol = solve(f, np.array([1.0, 1.0]), 2.0, 1e-3, q, history="soe")
    ex0 = linear_solution([[-1.0]], [1.0], sol.t, 0.8)[:, 0]
    assert np.abs(sol.y[:, 0] - ex0).max() < 1e-5
    assert np.abs(sol.y[:, 1] - np.exp(-2.0 * sol.t)).max() < 1e-5
    direct = solve(f, np.array([1.0, 1.0]), 2.0, 1e-3, q, history="direct")
    assert np.abs(sol.y - direct.y).max() < 1e-12
