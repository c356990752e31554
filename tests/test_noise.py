"""Additive Brownian noise: moments against exact values, reproducibility."""

import numpy as np
import pytest

from fomas.errors import InputError
from fomas.fractional import linear_solution, solve, spawn_generators


def test_ou_variance_q1():
    """q = 1, dX = -a X dt + σ dW: Var X_t = σ²(1 - e^{-2at})/(2a) (Euler–Maruyama)."""
    a, sigma, R, h = 1.5, 0.4, 20000, 2e-3
    rng = np.random.default_rng(12)
    sol = solve(
        lambda t, y: -a * y,
        np.zeros((R, 1)),
        2.0,
        h,
        1.0,
        method="rect",
        sigma=sigma,
        rng=rng,
        save_every=100,
    )
    for k in range(1, sol.t.size):
        t = sol.t[k]
        exact = sigma**2 * (1 - np.exp(-2 * a * t)) / (2 * a)
        var = sol.y[k, :, 0].var()
        # Monte Carlo standard error of a variance: var * sqrt(2/R); plus O(h) bias
        assert abs(var - exact) <= 4 * exact * np.sqrt(2 / R) + 2 * a * h * exact


@pytest.mark.parametrize("method", ["pece", "rect", "gl"])
def test_linear_fractional_sde_mean_follows_mittag_leffler(method):
    """D^q X = A X + σ dW/dt: the mean solves D^q m = A m exactly (linear scheme)."""
    A = np.array([[0.0, 1.0], [-2.0, -0.5]])
    q, R = 0.8, 4000
    y0 = np.tile([1.0, 0.0], (R, 1))
    sol = solve(
        lambda t, y: y @ A.T,
        y0,
        5.0,
        5e-3,
        q,
        method=method,
        sigma=0.2,
        rng=np.random.default_rng(3),
        save_every=50,
    )
    mean = sol.y.mean(axis=1)
    stderr = sol.y.std(axis=1) / np.sqrt(R)
    det = solve(
        lambda t, y: A @ y, np.array([1.0, 0.0]), 5.0, 5e-3, q, method=method, save_every=50
    )
    exact = linear_solution(A, [1.0, 0.0], sol.t, q)
    assert np.all(np.abs(mean - det.y) <= 4.5 * stderr + 1e-12)
    disc = {"pece": 1e-4, "rect": 2e-2, "gl": 2e-2}[method]
    assert np.all(np.abs(mean - exact) <= 4.5 * stderr + disc)


def test_same_seed_same_bits():
    kw = {"t_end": 1.0, "h": 1e-3, "q": 0.75, "sigma": 0.3}
    f = lambda t, y: -y  # noqa: E731
    a = solve(f, np.ones((3, 2)), rng=np.random.default_rng(5), **kw)
    b = solve(f, np.ones((3, 2)), rng=np.random.default_rng(5), **kw)
    c = solve(f, np.ones((3, 2)), rng=np.random.default_rng(6), **kw)
    assert np.array_equal(a.y, b.y)
    assert not np.array_equal(a.y, c.y)


@pytest.mark.parametrize("method", ["pece", "rect", "gl"])
def test_batch_equals_single_runs_with_spawned_seeds(method):
    R = 5
    f = lambda t, y: -0.5 * y + np.sin(t)  # noqa: E731
    kw = {"t_end": 3.0, "h": 2e-3, "q": 0.8, "sigma": 0.25, "method": method}
    y0 = np.linspace(0, 1, R * 2).reshape(R, 2)
    batch = solve(f, y0, rng=spawn_generators(42, R), **kw)
    for r, g in enumerate(spawn_generators(42, R)):
        single = solve(f, y0[r], rng=g, **kw)
        assert np.array_equal(batch.y[:, r], single.y)


def test_noise_only_where_sigma_positive():
    sigma = np.array([0.0, 0.5])
    sol = solve(
        lambda t, y: -y,
        np.ones(2),
        1.0,
        1e-2,
        np.array([0.3, 0.9]),
        sigma=sigma,
        rng=np.random.default_rng(0),
    )
    assert np.allclose(sol.y[:, 0], solve(lambda t, y: -y, np.ones(1), 1.0, 1e-2, 0.3).y[:, 0])


def test_noise_refused_for_small_q():
    with pytest.raises(InputError, match=r"`sigma` > 0 needs q > 1/2"):
        solve(lambda t, y: -y, np.ones(2), 1.0, 1e-2, 0.5, sigma=0.1, rng=np.random.default_rng(0))


def test_noise_needs_rng():
    with pytest.raises(InputError, match="`rng`"):
        solve(lambda t, y: -y, np.ones(2), 1.0, 1e-2, 0.8, sigma=0.1)


def test_rng_count_must_match_batch():
    with pytest.raises(InputError, match="one per realization"):
        solve(
            lambda t, y: -y, np.ones((3, 2)), 1.0, 1e-2, 0.8, sigma=0.1, rng=spawn_generators(0, 2)
        )


def test_take_none_and_bad_counts():
    """``take(0)`` draws nothing (the next draws are unchanged); a bad count is refused."""
    from fomas.fractional.noise import BrownianIncrements

    a = BrownianIncrements(spawn_generators(4, 2), (2, 3))
    b = BrownianIncrements(spawn_generators(4, 2), (2, 3))
    assert a.take(0).shape == (0, 6)
    assert np.array_equal(a.take(5), b.take(5))
    for bad in (-1, 1.5, True):
        with pytest.raises(InputError, match="`m` must be an integer >= 0"):
            a.take(bad)


def test_mittag_leffler_near_zero_for_q_one():
    """``E_{1,beta}`` near 0 from the series (the closed form cancels; NaN at 0)."""
    from fomas.fractional import mittag_leffler

    z = np.array([0.0, 1e-300, 1e-8, -1e-5, 5e-3])
    exact = np.r_[1.0, 1.0, np.expm1(z[2:]) / z[2:]]  # E_{1,2}(z) = (e^z - 1) / z
    assert np.allclose(mittag_leffler(z, 1.0, beta=2.0), exact, rtol=1e-15, atol=0)
    assert float(mittag_leffler(0.0, 1.0, beta=3.0)) == 0.5  # 1 / Gamma(3)
