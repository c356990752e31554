"""Stepper contract, compiled loop against the numpy reference, bad input."""

import numba
import numpy as np
import pytest

from fomas.errors import DivergenceError, InputError, SolverError
from fomas.fractional import Stepper, solve

A = np.array([[0.0, 1.0], [-2.0, -0.5]])


@numba.njit
def f_numba(t, y):
    out = np.empty_like(y)
    out[0] = y[1]
    out[1] = -2.0 * y[0] - 0.5 * y[1] + np.sin(t)
    return out


def f_py(t, y):
    return np.array([y[1], -2.0 * y[0] - 0.5 * y[1] + np.sin(t)])


@pytest.mark.parametrize("method", ["pece", "rect", "gl"])
@pytest.mark.parametrize("history", ["direct", "soe"])
def test_compiled_history_matches_numpy_reference(method, history):
    """The compiled kernels (direct and soe) against the readable numpy O(N^2) sums."""
    kw = {"t_end": 4.0, "h": 4e-3, "q": 0.65, "method": method}
    ref = solve(f_py, np.array([1.0, 0.0]), backend="numpy", history="direct", **kw)
    fast = solve(f_py, np.array([1.0, 0.0]), history=history, **kw)
    assert np.abs(ref.y - fast.y).max() <= (1e-13 if history == "direct" else 1e-11)


@pytest.mark.parametrize(
    ("method", "start"), [("pece", "none"), ("rect", "none"), ("gl", "none"), ("pece", "lubich"),
                          ("rect", "lubich")]
)  # fmt: skip
@pytest.mark.parametrize("history", ["direct", "soe"])
def test_compiled_loop_equals_python_loop(method, start, history):
    """A numba f runs the whole loop compiled, with the same bits as the Python path.

    Both paths call the method's own kernels (``fomas.fractional.methods``); the start
    correction runs compiled too. The compiled loop also evaluates ``f`` at the last
    state, so it counts one evaluation more.
    """
    kw = {"t_end": 2.0, "h": 2e-3, "q": 0.6, "method": method, "sigma": 0.1, "start": start}
    kw |= {"history": history, "window": 16}
    a = solve(f_numba, np.array([1.0, 0.0]), rng=np.random.default_rng(1), **kw)
    b = solve(f_py, np.array([1.0, 0.0]), rng=np.random.default_rng(1), **kw)
    assert a.stats["compiled_loop"]
    assert not b.stats["compiled_loop"]
    assert a.stats["start"] == b.stats["start"] == start
    assert np.array_equal(a.y, b.y)
    assert a.stats["n_rhs"] == b.stats["n_rhs"] + 1


def test_stepper_closed_loop_equals_solve():
    """Holding an input between steps, the stepper reproduces solve on the same law."""
    h, n = 1e-2, 300
    st = Stepper("pece", q=0.8, h=h, n_steps=n).init(np.array([1.0, 0.0]))
    ys = [st.y.copy()]
    for _ in range(n):
        u = -1.5 * st.y[1]  # a state feedback sampled at t_n, held over the step

        def rhs(t, y, u=u):
            return A @ y + np.array([0.0, u])

        ys.append(st.step(rhs).copy())
    assert st.n == n
    assert st.t == pytest.approx(n * h)
    # the held input makes this a different system from continuous feedback, but as
    # h -> 0 both agree: compare with continuous feedback at O(h)
    cont = solve(
        lambda t, y: (A + np.array([[0, 0], [0, -1.5]])) @ y, np.array([1.0, 0.0]), n * h, h, 0.8
    )
    assert np.abs(np.array(ys) - cont.y).max() < 5 * h


def test_step_with_precomputed_fn():
    a = Stepper("rect", q=0.7, h=0.01, n_steps=10).init(np.ones(3))
    b = Stepper("rect", q=0.7, h=0.01, n_steps=10).init(np.ones(3))
    for _ in range(10):
        a.step(lambda t, y: -y)
        b.step(lambda t, y: -y, fn=-b.y)
    assert np.array_equal(a.y, b.y)


def test_stepper_refuses_extra_steps_and_uninitialized():
    st = Stepper("rect", q=0.7, h=0.1, n_steps=2)
    with pytest.raises(SolverError, match="init"):
        st.step(lambda t, y: -y)
    st.init(np.ones(1))
    st.step(lambda t, y: -y)
    st.step(lambda t, y: -y)
    with pytest.raises(SolverError, match="n_steps"):
        st.step(lambda t, y: -y)


def test_batch_axes_are_vectorized():
    y0 = np.random.default_rng(0).normal(size=(4, 3, 2))
    sol = solve(lambda t, y: y @ A.T, y0, 2.0, 1e-2, 0.9)
    assert sol.y.shape == (201, 4, 3, 2)
    one = solve(lambda t, y: A @ y, y0[2, 1], 2.0, 1e-2, 0.9)
    assert np.allclose(sol.y[:, 2, 1], one.y, atol=1e-14, rtol=0)


def test_grid_and_save_every():
    sol = solve(lambda t, y: -y, np.ones(1), 1.0, 0.3, 0.5)
    assert sol.t[-1] == pytest.approx(1.0)
    assert sol.stats["n_steps"] == 4
    assert sol.stats["h"] == pytest.approx(0.25)
    sub = solve(lambda t, y: -y, np.ones(1), 1.0, 0.01, 0.5, save_every=30)
    full = solve(lambda t, y: -y, np.ones(1), 1.0, 0.01, 0.5)
    assert list(sub.t) == pytest.approx([0.0, 0.3, 0.6, 0.9, 1.0])
    assert np.array_equal(sub.y, full.y[[0, 30, 60, 90, 100]])


def test_history_memory_constant_with_soe():
    sizes = [
        solve(lambda t, y: -y, np.ones(2), 10.0, h, 0.9, history="soe").stats["history_nbytes"]
        for h in (1e-2, 1e-3)
    ]
    direct = solve(lambda t, y: -y, np.ones(2), 10.0, 1e-3, 0.9, history="direct")
    assert max(sizes) < 4096
    assert direct.stats["history_nbytes"] >= 10_001 * 2 * 8


# -- bad input ------------------------------------------------------------------------
def _f(t, y):
    return -y


@pytest.mark.parametrize("q", [0.0, -0.5, 1.3, np.nan, [0.5, 1.2]])
def test_bad_q(q):
    with pytest.raises(InputError, match=r"`q` must be"):
        solve(_f, np.ones(2), 1.0, 0.1, q)


@pytest.mark.parametrize(
    ("kw", "name"),
    [({"h": 0.0}, "h"), ({"h": -1.0}, "h"), ({"t_end": 0.0}, "t_end"), ({"t_end": -2.0}, "t_end")],
)
def test_bad_h_and_t_end(kw, name):
    args = {"t_end": 1.0, "h": 0.1} | kw
    with pytest.raises(InputError, match=rf"`{name}` must be a finite number > 0"):
        solve(_f, np.ones(2), args["t_end"], args["h"], 0.5)


def test_bad_y0():
    with pytest.raises(InputError, match=r"`y0` must be finite.*index \(1,\)"):
        solve(_f, np.array([1.0, np.inf]), 1.0, 0.1, 0.5)


def test_f_wrong_shape_names_step_and_time():
    with pytest.raises(SolverError, match=r"shape \(3,\) at step 0 \(t = 0\).*\(2,\)"):
        solve(lambda t, y: np.ones(3), np.ones(2), 1.0, 0.1, 0.5)


def test_f_nonfinite_names_step_and_time():
    def f(t, y):
        return np.array([np.nan if t > 0.25 else 0.0, 0.0])

    with pytest.raises(DivergenceError, match=r"non-finite value \(nan\) at step 3 \(t = 0.3\)"):
        solve(f, np.ones(2), 1.0, 0.1, 0.5, method="rect")


def test_f_nonfinite_compiled():
    @numba.njit
    def f(t, y):
        return y * 1e300 * 1e300 if t > 0.5 else -y

    with pytest.raises(DivergenceError, match=r"at step 6 \(t = 0.6\)"):
        solve(f, np.ones(2), 1.0, 0.1, 0.5, method="rect")


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"method": "rk4"}, r"`method` must be one of 'pece', 'rect', 'gl', 'trap', got 'rk4'"),
        ({"history": "fft"}, r"`history` must be one of"),
        ({"backend": "numpy", "history": "soe"}, r"numpy backend is the direct reference"),
        ({"sigma": -1.0}, r"`sigma` must be >= 0"),
        ({"window": 1}, r"`window` must be an integer >= 2"),
        ({"tol": 0.5}, r"`tol` must be in"),
        ({"save_every": 0}, r"`save_every` must be an integer >= 1"),
    ],
)
def test_bad_options(kw, match):
    with pytest.raises(InputError, match=match):
        solve(_f, np.ones(2), 1.0, 0.1, 0.7, **kw)


def test_f_not_callable():
    with pytest.raises(InputError, match="`f` must be callable"):
        solve(3.0, np.ones(2), 1.0, 0.1, 0.7)


def test_a_method_is_one_file():
    """A method written outside fomas against ``fomas.fractional.methods.Method``.

    Here the explicit rectangle rule once more, in a dozen lines: its history, its step in
    Python and its compiled step share one kernel, and it runs through ``solve`` on both
    paths with the bits of the built-in ``"rect"``.
    """
    from typing import NamedTuple

    from fomas.fractional._drivers import LOOP_JIT, finish
    from fomas.fractional._kernels import SingleState, push_single
    from fomas.fractional.history import SingleHistory
    from fomas.fractional.methods import Method

    @numba.njit
    def value(y0, f, g, noisy, S, y):  # the arithmetic both paths share
        for i in range(y.size):
            y[i] = y0[i] + S[i]

    class Work(NamedTuple):
        H: SingleState
        S: np.ndarray

    @numba.njit(**LOOP_JIT)
    def euler_run(f, jac, L, W, n0, n1, y, fn, g, k_out):
        H, S = W.H, W.S
        for n in range(n0, n1):
            push_single(fn, n, H, S)
            value(L.y0, fn, g, False, S, y)
            st, k_out = finish(f, L, n, y, fn, k_out)
            if st:
                return st, n + 1, k_out
        return 0, n1, k_out

    class Euler(Method):
        name, order, rhs_per_step = "euler", "1", 1
        run = euler_run

        def make_history(self, groups, h, n_steps, strategy, window, tol, backend):
            return SingleHistory("rect", groups, h, n_steps, strategy=strategy, window=window)

        def step(self, st, rhs, f, n, jac):
            S = st.hist.push(f)
            y = np.empty_like(S)
            value(st.y0, f, f, False, S, y)
            return y

        def work(self, st, jac):
            return Work(st.hist.state, np.empty(st.yflat.size))

    kw = {"t_end": 2.0, "h": 1e-2, "q": 0.7, "history": "soe", "window": 16}
    ref = solve(f_py, np.array([1.0, 0.0]), method="rect", **kw)
    for f in (f_py, f_numba):
        sol = solve(f, np.array([1.0, 0.0]), method=Euler(), **kw)
        assert sol.stats["method"] == "euler"
        assert sol.stats["compiled_loop"] == (f is f_numba)
        assert np.array_equal(sol.y, ref.y)


_FRESH = """
import numba, numpy as np
from fomas.fractional import solve
from fomas.fractional.methods import pece

@numba.njit
def f(t, y):
    out = np.empty_like(y)
    out[0] = y[1]
    out[1] = -2.0 * y[0] - 0.5 * y[1]
    return out

sol = solve(f, np.array([1.0, 0.0]), 1.0, 1e-3, 0.9)
assert sol.stats["compiled_loop"]
print(sum(pece.run.stats.cache_hits.values()), sum(pece.run.stats.cache_misses.values()))
"""


def test_the_compiled_loop_is_cached_across_processes(tmp_path):
    """A numba ``f`` reaches the method's compiled loop as a first-class function, so
    the loop is compiled once and loaded from disk by every later process: a new process
    compiles only its own ``f``."""
    import subprocess
    import sys

    script = tmp_path / "fresh.py"
    script.write_text(_FRESH)
    runs = [
        subprocess.run([sys.executable, str(script)], capture_output=True, text=True, check=True)
        for _ in range(2)
    ]
    hits, misses = map(int, runs[1].stdout.split())
    assert (hits, misses) == (1, 0)


@pytest.mark.parametrize("sigma", [0.0, 0.1])
def test_pece_python_loop_equals_stepping(sigma):
    """``solve``'s own PECE loop for a Python ``f`` gives the bits of ``Stepper.step``.

    The loop takes what ``f`` returns as it is only when it is a C-contiguous float
    array of the state's shape: a transposed view, a list and an integer array go
    through the checks and conversion, with the same result.
    """
    y0 = np.array([[1.0, 0.0], [0.5, -0.5]])
    kinds = iter(range(10**6))

    def f(t, y):
        out = y @ A.T + np.sin(t)
        k = next(kinds) % 4
        if k == 1:
            return np.asfortranarray(out.T).T  # not C-contiguous, same values
        if k == 2:
            return out.tolist()
        return out

    kw = {"q": 0.7, "h": 1e-2, "n_steps": 150, "sigma": sigma}
    st = Stepper("pece", **kw).init(y0, rng=np.random.default_rng(3))
    ys = [st.y.copy()] + [st.step(f).copy() for _ in range(150)]
    kinds = iter(range(10**6))
    sol = solve(f, y0, 1.5, 1e-2, 0.7, sigma=sigma, rng=np.random.default_rng(3), save_every=7)
    assert np.array_equal(sol.y, np.array(ys)[[*range(0, 151, 7), 150]])
    assert sol.stats["n_rhs"] == 300


def test_pece_python_loop_divergence_keeps_saved_rows():
    def f(t, y):
        return -y if t < 0.55 else y * np.inf

    with pytest.raises(DivergenceError, match=r"at step 6 \(t = 0.6\)") as info:
        solve(f, np.ones(2), 1.0, 0.1, 0.5, save_every=2)
    sol = info.value.solution
    assert list(sol.t) == pytest.approx([0.0, 0.2, 0.4])
    ref = solve(lambda t, y: -y, np.ones(2), 0.4, 0.1, 0.5, save_every=2)
    assert np.array_equal(sol.y, ref.y)


def test_pece_python_loop_enters_its_kernels_typed_once(monkeypatch):
    """As in a fresh process (the entries not yet bound), the loop binds its compiled
    entries once before the steps: none of them is typed again at a step."""
    from fomas._jit import Bound
    from fomas.fractional.methods import pece

    for entry in (pece._PREDICT, pece._CORRECT):
        monkeypatch.setattr(entry, "call", entry._first)
    typed = []
    first = Bound._first

    def counting(self, *args):
        typed.append(self.fn)
        return first(self, *args)

    monkeypatch.setattr(Bound, "_first", counting)
    sol = solve(f_py, np.array([1.0, 0.0]), 0.5, 1e-2, 0.7)
    assert sol.stats["n_rhs"] == 100
    assert typed == []


@pytest.mark.parametrize(
    ("method", "start"), [("rect", "none"), ("rect", "lubich"), ("gl", "none")]
)
@pytest.mark.parametrize("sigma", [0.0, 0.1])
def test_rect_and_gl_python_loops_equal_stepping(method, start, sigma):
    """``solve``'s own rectangle and Grünwald–Letnikov loops for a Python ``f`` give the
    bits and the count of evaluations of ``Stepper.step``, with the start correction
    and noise, on a 2-D state and through the checks (a list)."""
    y0 = np.array([[1.0, 0.0], [0.5, -0.5]])
    kinds = iter(range(10**6))

    def f(t, y):
        out = y @ A.T + np.sin(t)
        return out.tolist() if next(kinds) % 3 == 1 else out

    kw = {"q": 0.7, "h": 1e-2, "n_steps": 150, "sigma": sigma, "start": start}
    st = Stepper(method, **kw).init(y0, rng=np.random.default_rng(3))
    ys = [st.y.copy()] + [st.step(f).copy() for _ in range(150)]
    kinds = iter(range(10**6))
    kw.pop("n_steps")
    sol = solve(f, y0, 1.5, method=method, rng=np.random.default_rng(3), save_every=7, **kw)
    assert np.array_equal(sol.y, np.array(ys)[[*range(0, 151, 7), 150]])
    assert sol.stats["n_rhs"] == st.n_rhs == 150


@pytest.mark.parametrize("method", ["rect", "gl"])
def test_rect_and_gl_python_loops_keep_saved_rows_at_a_divergence(method):
    def f(t, y):
        return -y if t < 0.55 else y * np.inf

    with pytest.raises(DivergenceError, match=r"at step 6 \(t = 0.6\)") as info:
        solve(f, np.ones(2), 1.0, 0.1, 0.5, method=method, save_every=2)
    sol = info.value.solution  # explicit: the state at t = 0.6 was reached, and kept
    assert list(sol.t) == pytest.approx([0.0, 0.2, 0.4, 0.6])
    ref = solve(lambda t, y: -y, np.ones(2), 0.6, 0.1, 0.5, method=method, save_every=2)
    assert np.array_equal(sol.y, ref.y)
