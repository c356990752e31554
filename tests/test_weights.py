"""Weights against a 50-digit evaluation, SOE kernels against the exact kernels."""

import mpmath as mp
import numpy as np
import pytest

from fomas.fractional.soe import gl_soe, power_law_soe
from fomas.fractional.weights import gl_weights, rect_weights, trap_first_weights, trap_weights

KS = [1, 2, 3, 4, 5, 7, 10, 31, 32, 33, 100, 1000, 10**4, 10**5, 10**6, 10**7 - 1]


def _exact(kind, q, k):
    q = mp.mpf(q)
    p = q + 1
    k = mp.mpf(k)
    if kind == "rect":
        return (k + 1) ** q - k**q
    if kind == "trap":
        return (k + 1) ** p - 2 * k**p + (k - 1) ** p
    if kind == "first":
        return k**p - (k - q) * (k + 1) ** q
    return (-1) ** int(k) * mp.binomial(q, k)


@pytest.mark.parametrize("q", [0.1, 0.5, 0.9])
@pytest.mark.parametrize(
    ("kind", "fn"),
    [
        ("rect", rect_weights),
        ("trap", trap_weights),
        ("first", trap_first_weights),
        ("gl", gl_weights),
    ],
)
def test_weights_match_high_precision(kind, fn, q):
    mp.mp.dps = 50
    w = fn(q, KS[-1] + 1)
    worst = max(abs((w[k] - _exact(kind, q, k)) / _exact(kind, q, k)) for k in KS)
    assert worst <= 1e-13, f"{kind} weights at q={q}: relative error {float(worst):.2e}"


def test_literal_second_difference_loses_digits():
    """Documents why the stable forms exist: the textbook formula is off by >1e-7 at 1e6."""
    q, k = 0.5, 10**6
    literal = (k + 1.0) ** (q + 1) - 2 * k ** (q + 1.0) + (k - 1.0) ** (q + 1)
    mp.mp.dps = 50
    exact = float(_exact("trap", q, k))
    assert abs(literal - exact) / exact > 1e-7
    assert abs(trap_weights(q, k + 1)[k] - exact) / exact < 1e-14


@pytest.mark.parametrize("q", [0.1, 0.3, 0.5, 0.7, 0.9, 0.99])
@pytest.mark.parametrize(("tmin", "tmax"), [(3.2e-2, 10.0), (3.2e-5, 10.0), (3.2e-6, 1e3)])
def test_power_law_soe_accuracy(q, tmin, tmax):
    from math import gamma

    k = power_law_soe(q, tmin, tmax, tol=1e-12)
    tau = np.geomspace(tmin, tmax, 5001)
    exact = tau ** (q - 1) / gamma(q)
    assert np.max(np.abs(k(tau) / exact - 1)) <= 1e-12
    assert k.n_modes < 200


@pytest.mark.parametrize("q", [0.2, 0.5, 0.9])
def test_gl_soe_accuracy(q):
    k = gl_soe(q, 33, 10**5, tol=1e-12)
    j = np.unique(np.geomspace(33, 10**5, 3000).astype(int))
    w = gl_weights(q, 10**5 + 1)[j]
    assert np.max(np.abs(k(j.astype(float)) / w - 1)) <= 1e-12


def test_soe_tolerance_refused_below_reach():
    from fomas.errors import InputError

    with pytest.raises(InputError, match="tol"):
        power_law_soe(0.5, 1e-6, 1e6, tol=1e-17)


def test_a_stored_kernel_is_the_fitted_one(tmp_path, monkeypatch):
    """A kernel is stored beside the compiled ones once fitted; the next process loads
    the very same arrays. A damaged file is fitted again (and replaced); where the cache
    cannot be written, the kernel is only fitted."""
    from fomas.fractional import soe

    monkeypatch.setenv("FOMAS_CACHE_DIR", str(tmp_path))

    def fresh(fn, *args):
        fn.cache_clear()  # as in a new process
        return fn(*args)

    for fn, args in ((power_law_soe, (0.85, 0.032, 20.0, 1e-12)), (gl_soe, (0.7, 33, 20001))):
        fitted = fresh(fn, *args)
        stored = list((tmp_path / "soe").glob(f"{'power' if fn is power_law_soe else 'gl'}-*.npz"))
        assert len(stored) == 1
        loaded = fresh(fn, *args)
        assert loaded is not fitted
        for a, b in ((loaded.rates, fitted.rates), (loaded.weights, fitted.weights)):
            assert a.dtype == b.dtype
            assert a.tobytes() == b.tobytes()
            assert not a.flags.writeable
        assert (loaded.tau_min, loaded.tau_max, loaded.tol, loaded.max_rel_error) == (
            fitted.tau_min, fitted.tau_max, fitted.tol, fitted.max_rel_error,
        )  # fmt: skip
        for damage in (b"not an npz file", b"PK\x03\x04" + b"a cut archive" * 3):
            stored[0].write_bytes(damage)
            again = fresh(fn, *args)
            assert again.rates.tobytes() == fitted.rates.tobytes()
            assert fresh(fn, *args).weights.tobytes() == fitted.weights.tobytes()  # replaced

    def unwritable(*args, **kwargs):
        raise PermissionError("read-only")

    monkeypatch.setattr(soe.tempfile, "mkstemp", unwritable)
    k = fresh(power_law_soe, 0.6, 0.01, 5.0, 1e-10)  # fitted, not stored, no error
    assert k.max_rel_error <= 1e-10
    assert not list((tmp_path / "soe").glob(f"power-{(0.6).hex()}-*"))
    power_law_soe.cache_clear()
    gl_soe.cache_clear()
