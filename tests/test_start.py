"""Starting (Lubich) correction weights for the t^q behaviour at t = 0."""

import math

import numpy as np
import pytest

from fomas.errors import InputError
from fomas.fractional import linear_solution, solve
from fomas.testing import OrderRecorder, assert_order


@pytest.mark.parametrize("q", [0.3, 0.5, 0.7])
@pytest.mark.parametrize("history", ["direct", "soe"])
def test_corrected_pece_is_exact_for_t_to_the_q(q, history):
    """f(t) = t^q is integrated exactly once the start is corrected."""
    exact = lambda t: math.gamma(q + 1) / math.gamma(2 * q + 1) * t ** (2 * q)  # noqa: E731
    f = lambda t, y: np.array([t**q])  # noqa: E731
    plain = solve(f, np.zeros(1), 2.0, 0.01, q, start="none", history=history)
    corr = solve(f, np.zeros(1), 2.0, 0.01, q, start="lubich", history=history, window=8)
    assert np.abs(plain.y[:, 0] - exact(plain.t)).max() > 1e-4
    assert np.abs(corr.y[:, 0] - exact(corr.t)).max() < 1e-12
    assert corr.stats["start"] == "lubich"


def test_corrected_pece_max_norm_order_q05(linear_problem):
    """q = 1/2: the plain scheme's max-norm order is about 1 (error at t = h); corrected 1.5."""
    A, y0 = linear_problem
    plain, corr = OrderRecorder(), OrderRecorder()
    for n in (1000, 10_000, 100_000):
        for rec, start in ((plain, "none"), (corr, "lubich")):
            sol = solve(lambda t, y: A @ y, y0, 10.0, 10.0 / n, 0.5, start=start)
            rec.add(10.0 / n, np.abs(sol.y - linear_solution(A, y0, sol.t, 0.5)).max())
    assert plain.order < 1.2
    assert_order(corr, 1.5, slack=0.0)
    assert corr.error[1] < plain.error[1] / 10  # N = 1e4: 2.6e-5 against 2.8e-4


def test_rect_start_correction_exact_after_first_step():
    """The explicit rule knows only node 0 at step 1, so it is exact from step 2 on."""
    q = 0.4
    exact = lambda t: math.gamma(q + 1) / math.gamma(2 * q + 1) * t ** (2 * q)  # noqa: E731
    sol = solve(
        lambda t, y: np.array([t**q]), np.zeros(1), 1.0, 0.01, q, method="rect", start="lubich"
    )
    err = np.abs(sol.y[:, 0] - exact(sol.t))
    assert err[1] > 1e-3
    assert err[2:].max() < 1e-12


def test_lubich_refused_for_gl():
    with pytest.raises(InputError, match="`start` = 'lubich' is available for methods"):
        solve(lambda t, y: -y, np.ones(1), 1.0, 0.1, 0.5, method="gl", start="lubich")
