"""The implicit product trapezoid: order, accuracy, stiffness, Newton, compiled loop."""

import math

import numba
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from fomas.errors import DivergenceError, InputError, SolverError
from fomas.fractional import METHODS, Stepper, Trap, linear_solution, solve
from fomas.testing import OrderRecorder, assert_order, power_solution

A = np.array([[0.0, 1.0], [-2.0, -0.5]])
Y0 = np.array([1.0, 0.0])


@numba.njit
def f_lin(t, y):
    return A @ y


@numba.njit
def jac_lin(t, y):
    return A.copy()


@pytest.mark.parametrize("q", [0.3, 0.5, 0.7, 0.9, 1.0])
@pytest.mark.parametrize("history", ["direct", "soe"])
def test_order_two_on_smooth_forcing(q, history):
    """y = t^(2+q), smooth D^q y: the implicit trapezoid is order 2 (PECE: 1 + q)."""
    ms = power_solution(q, p=2.0 + q, nonlinear=False)
    rec = OrderRecorder()
    for n in (40, 80, 160, 320, 640):
        sol = solve(ms.f, ms.y0, 1.0, 1.0 / n, q, method="trap", history=history, window=8)
        rec.add(1.0 / n, np.abs(sol.y[:, 0] - ms.y(sol.t)).max())
    assert_order(rec, METHODS["trap"].declared_order(q))


@pytest.mark.parametrize("q", [0.3, 0.6])
def test_order_two_nonlinear_with_newton(q):
    """y = t^2 with F = c t^(2-q) - (y^3 - t^6): Newton on the given Jacobian.

    (F is only as smooth as t^(2-q): at q = 0.9 the order falls to about 1.6 here.)
    """
    ms = power_solution(q, p=2.0, nonlinear=True)
    rec = OrderRecorder()
    for n in (40, 80, 160, 320):
        sol = solve(ms.f, ms.y0, 1.0, 1.0 / n, q, method="trap", jac=lambda t, y: -3 * y**2)
        rec.add(1.0 / n, np.abs(sol.y[:, 0] - ms.y(sol.t)).max())
    assert_order(rec, 2.0)


def test_mittag_leffler_q09_n1e4():
    """Issue target: max error <= 5e-7 at q = 0.9, N = 1e4 (pycaputo Trapezoidal 4.4e-7)."""
    sol = solve(f_lin, Y0, 10.0, 1e-3, 0.9, method="trap", jac=jac_lin)
    err = np.abs(sol.y - linear_solution(A, Y0, sol.t, 0.9)).max()
    assert sol.stats["compiled_loop"]
    assert sol.stats["start"] == "lubich"  # the default for trap
    assert err <= 5e-7


def test_q05_start_corrected_order_and_error():
    """Issue target, q = 1/2 on D^q y = A y: max error <= 1e-5 at N = 1e4 and order >= 1.5
    in the max norm from N = 1e3 to 1e5 (plain rule and pycaputo's PECE: 2.8e-4, order ~1).
    """
    rec, plain = OrderRecorder(), OrderRecorder()
    for n in (1000, 10_000, 100_000):
        for r, start in ((rec, "lubich"), (plain, "none")):
            sol = solve(f_lin, Y0, 10.0, 10.0 / n, 0.5, method="trap", jac=jac_lin, start=start)
            r.add(10.0 / n, np.abs(sol.y - linear_solution(A, Y0, sol.t, 0.5)).max())
    assert_order(rec, 1.5, slack=0.0)
    assert plain.order < 1.2
    assert rec.error[1] <= 1e-5  # measured 3.1e-7


def test_first_step_substeps_matter():
    """Without the substepped first step, its O(h^(1+q)) error is the run's maximum."""
    one = solve(f_lin, Y0, 10.0, 1e-3, 0.5, method=Trap(start_substeps=1), jac=jac_lin)
    sub = solve(f_lin, Y0, 10.0, 1e-3, 0.5, method="trap", jac=jac_lin)
    ex = linear_solution(A, Y0, one.t, 0.5)
    e_one = np.abs(one.y - ex).max(axis=1)
    assert e_one.argmax() == 1
    assert np.abs(sub.y - ex).max() < e_one.max() / 10


def test_q1_is_the_trapezoidal_rule():
    """At q = 1 against solve_ivp (Lotka–Volterra): order 2."""

    def lotka(t, y):
        return np.array([y[0] * (1.0 - 0.5 * y[1]), -y[1] * (0.75 - 0.25 * y[0])])

    def jac(t, y):
        return np.array([[1.0 - 0.5 * y[1], -0.5 * y[0]], [0.25 * y[1], -(0.75 - 0.25 * y[0])]])

    y0 = np.array([1.0, 0.5])
    ref = solve_ivp(lotka, (0, 4), y0, rtol=1e-12, atol=1e-12, dense_output=True)
    rec = OrderRecorder()
    for n in (50, 100, 200, 400):
        sol = solve(lotka, y0, 4.0, 4.0 / n, 1.0, method="trap", jac=jac)
        rec.add(4.0 / n, np.abs(sol.y - ref.sol(sol.t).T).max())
    assert_order(rec, 2.0)


def _stiff_loop(K):
    """Example 2's agent with the high-gain feedback u = -K (e1 + e2)."""
    Aa = np.array([[0.0, 1.0], [-2.5, -0.6]])
    return Aa - np.array([[0.0], [1.0]]) @ (K * np.array([[1.0, 1.0]]))


def test_stiff_gain_explicit_blows_up_implicit_does_not():
    """K = 1000 at h = 1e-3, q = 0.85: PECE and rect diverge; trap follows the exact solution."""
    Acl = _stiff_loop(1000.0)
    kw = {"t_end": 5.0, "h": 1e-3, "q": 0.85}
    for method in ("pece", "rect"):
        with pytest.raises(DivergenceError, match="non-finite"), np.errstate(all="ignore"):
            solve(lambda t, y: Acl @ y, Y0, method=method, **kw)
    sol = solve(lambda t, y: Acl @ y, Y0, method="trap", jac=lambda t, y: Acl, **kw)
    exact = linear_solution(Acl, Y0, sol.t, 0.85)
    late = sol.t >= 0.1  # after the fast mode's transient of a few steps
    assert np.abs(sol.y).max() <= 1.1
    assert np.abs(sol.y[late] - exact[late]).max() <= 1e-3 * np.abs(exact).max()


def test_fixed_point_without_jacobian_fails_clearly_on_stiff_loop():
    Acl = _stiff_loop(1000.0)
    with pytest.raises(SolverError, match=r"did not converge in 50 fixed-point .*pass `jac`"):
        solve(lambda t, y: Acl @ y, Y0, 1.0, 1e-3, 0.85, method="trap")


def test_block_and_dense_jacobians_agree_on_a_batch():
    """Agents along a leading axis: block Jacobians (R, d, d) equal the dense (Rd, Rd) one."""
    rng = np.random.default_rng(3)
    y0 = rng.uniform(-1, 1, (4, 2))
    Acl = _stiff_loop(300.0)

    def f(t, y):
        return y @ Acl.T - 0.2 * y**3

    def jac_blocks(t, y):
        J = np.broadcast_to(Acl, (*y.shape, 2)).copy()
        J[:, 0, 0] -= 0.6 * y[:, 0] ** 2
        J[:, 1, 1] -= 0.6 * y[:, 1] ** 2
        return J

    def jac_dense(t, y):
        D = np.zeros((8, 8))
        Jb = jac_blocks(t, y)
        for k in range(4):
            D[2 * k : 2 * k + 2, 2 * k : 2 * k + 2] = Jb[k]
        return D

    a = solve(f, y0, 2.0, 1e-3, 0.8, method="trap", jac=jac_blocks)
    b = solve(f, y0, 2.0, 1e-3, 0.8, method="trap", jac=jac_dense)
    assert np.abs(a.y - b.y).max() <= 1e-12
    single = solve(f, y0[2:3], 2.0, 1e-3, 0.8, method="trap", jac=jac_blocks)
    assert np.abs(a.y[:, 2] - single.y[:, 0]).max() <= 1e-12


@pytest.mark.parametrize("start", ["none", "lubich"])
def test_compiled_loop_equals_python_loop(start):
    """Numba f and jac run the whole loop compiled, with the Python path's bits (with noise)."""

    @numba.njit
    def f_nb(t, y):
        out = np.empty_like(y)
        out[0] = y[1]
        out[1] = -2.0 * y[0] - 0.5 * y[1] - y[1] * y[1] * y[1] + math.sin(t)
        return out

    @numba.njit
    def jac_nb(t, y):
        return np.array([[0.0, 1.0], [-2.0, -0.5 - 3.0 * y[1] * y[1]]])

    kw = {"t_end": 3.0, "h": 1e-3, "q": 0.8, "method": "trap", "sigma": 0.05, "start": start}
    a = solve(f_nb, Y0, jac=jac_nb, rng=np.random.default_rng(7), **kw)
    b = solve(f_nb.py_func, Y0, jac=jac_nb.py_func, rng=np.random.default_rng(7), **kw)
    assert a.stats["compiled_loop"]
    assert not b.stats["compiled_loop"]
    assert np.array_equal(a.y, b.y)
    # every evaluation is counted, the Newton iterations' too (and one at the last state)
    assert a.stats["n_rhs"] == b.stats["n_rhs"] + 1 > 2 * 3000


def test_stepper_with_jacobian_in_a_closed_loop():
    st = Stepper("trap", q=0.9, h=1e-2, n_steps=50).init(Y0)
    for _ in range(50):
        u = -0.5 * st.y[0]
        st.step(lambda t, y, u=u: A @ y + np.array([0.0, u]), jac=lambda t, y: A)
    assert np.isfinite(st.y).all()
    assert st.n == 50


def test_bad_options_and_jacobian_shape():
    with pytest.raises(InputError, match="`max_iter` must be an integer >= 1"):
        Trap(max_iter=0)
    with pytest.raises(InputError, match="`tol` must be"):
        Trap(tol=-1.0)
    with pytest.raises(SolverError, match=r"`jac` returned shape \(3,\)"):
        solve(lambda t, y: A @ y, Y0, 1.0, 0.1, 0.9, method="trap", jac=lambda t, y: np.ones(3))
    tight = solve(lambda t, y: A @ y, Y0, 1.0, 0.1, 0.9, method=Trap(tol=1e-14), jac=jac_lin)
    assert tight.stats["method"] == "trap"


def _jac_blocks(t, y):
    J = np.broadcast_to(A, (*y.shape[:-1], 2, 2)).copy()
    J[..., 1, 1] -= 0.3 * y[..., 1] ** 2
    return J


@pytest.mark.parametrize("jac", [None, _jac_blocks, "list", "constant"])
@pytest.mark.parametrize("start", ["none", "lubich"])
@pytest.mark.parametrize("sigma", [0.0, 0.1])
def test_python_loop_equals_stepping(jac, start, sigma):
    """``solve``'s own trap loop for a Python ``f`` gives the bits and the count of
    evaluations of ``Stepper.step``: fixed-point and Newton (a Jacobian per iteration,
    as a list through the checks, or a constant array), with the start correction (and
    its first-step substeps) and noise, on a 2-D state."""
    y0 = np.array([[1.0, 0.0], [0.5, -0.5]])
    if jac == "list":
        jac = lambda t, y: _jac_blocks(t, y).tolist()  # noqa: E731
    elif jac == "constant":
        jac = np.broadcast_to(A, (2, 2, 2)).copy()

    def f(t, y):
        return y @ A.T + np.sin(t) - 0.1 * y**3

    kw = {"q": 0.7, "h": 1e-2, "n_steps": 150, "sigma": sigma, "start": start}
    st = Stepper("trap", **kw).init(y0, rng=np.random.default_rng(3))
    ys = [st.y.copy()] + [st.step(f, jac=jac).copy() for _ in range(150)]
    kw.pop("n_steps")
    sol = solve(
        f, y0, 1.5, method="trap", jac=jac, rng=np.random.default_rng(3), save_every=7, **kw
    )
    assert np.array_equal(sol.y, np.array(ys)[[*range(0, 151, 7), 150]])
    assert sol.stats["n_rhs"] == st.n_rhs


def test_python_loop_failures_keep_saved_rows_and_say_why():
    def f(t, y):
        return -y if t < 0.55 else y * np.inf

    with pytest.raises(DivergenceError, match=r"at step 6 \(t = 0.6\)") as info:
        solve(f, np.ones(2), 1.0, 0.1, 0.5, method="trap", start="none", save_every=2)
    sol = info.value.solution
    assert list(sol.t) == pytest.approx([0.0, 0.2, 0.4])
    ref = solve(lambda t, y: -y, np.ones(2), 0.4, 0.1, 0.5, method="trap", start="none",
                save_every=2)  # fmt: skip
    assert np.array_equal(sol.y, ref.y)
    with pytest.raises(SolverError, match="did not converge in 2 fixed-point"):
        solve(lambda t, y: -50.0 * y, np.ones(2), 1.0, 0.1, 0.9, method=Trap(max_iter=2))
    c = 0.1**0.9 / math.gamma(2.9)  # the newest node's weight: I - c J = 0
    with pytest.raises(SolverError, match="singular Newton matrix"):
        solve(lambda t, y: y / c, np.ones(1), 1.0, 0.1, 0.9, method="trap", start="none",
              jac=lambda t, y: np.full((1, 1), 1.0 / c))  # fmt: skip
