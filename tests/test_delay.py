import numpy as np
import pytest

from fomas.errors import InputError, SolverError
from fomas.fractional import ConstantDelay, DelayBuffer, VaryingDelay


def _filled(h=0.01, n=100, shape=(3,)):
    buf = DelayBuffer.for_delay(shape, tau_max=0.3, h=h)
    for k in range(n):
        buf.push(k * h, np.full(shape, float(k)))
    return buf


def test_constant_delay_picks_latest_old_enough_sample():
    buf = _filled()
    t = 99 * 0.01
    assert np.all(buf.get(t, 0.0) == 99)
    assert np.all(buf.get(t, 0.2) == 79)
    assert np.all(buf.get(t, 0.205) == 78)  # stamp <= t - tau: zero-order hold


def test_per_element_delay_is_vectorized():
    buf = _filled()
    out = buf.get(0.99, np.array([0.0, 0.1, 0.3]))
    assert list(out) == [99, 89, 69]


def test_initial_value_before_first_old_enough_sample():
    buf = DelayBuffer.for_delay((2,), tau_max=0.5, h=0.1, initial=[7.0, 8.0])
    buf.push(0.0, np.zeros(2))
    buf.push(0.1, np.ones(2))
    assert list(buf.get(0.1, 0.5)) == [7.0, 8.0]
    assert list(buf.get(0.1, np.array([0.5, 0.05]))) == [7.0, 0.0]


def test_time_varying_delay():
    d = VaryingDelay.sinusoid(0.1, 0.05, 1.0)
    h = 0.01
    buf = DelayBuffer.for_delay((2,), tau_max=d.tau_max, h=h)
    for k in range(300):
        t = k * h
        buf.push(t, np.full(2, float(k)))
        expect = max(np.floor((t - float(d(t))) / h + 1e-7), -1)
        got = buf.get(t, d(t))
        assert np.all(got == (expect if expect >= 0 else 0.0))


def test_buffer_too_short_is_an_error():
    buf = DelayBuffer((1,), capacity=3)
    for k in range(10):
        buf.push(k * 0.1, np.array([k]))
    with pytest.raises(SolverError, match="too short"):
        buf.get(0.9, 0.5)


def test_negative_delay_refused():
    with pytest.raises(InputError, match="`tau` must be >= 0"):
        ConstantDelay(-0.1)
    with pytest.raises(InputError, match="`tau` must be >= 0"):
        _filled().get(0.5, -0.1)
    with pytest.raises(InputError, match="`tau_max` must be >= 0"):
        DelayBuffer.for_delay((1,), tau_max=-1.0, h=0.1)


def test_assumption_3_checked():
    with pytest.raises(InputError, match="theta"):
        VaryingDelay(lambda t: 0.1, tau_max=0.1, theta=1.0)
    bad = VaryingDelay(lambda t: 0.2 + 0.1 * np.sin(20 * t), tau_max=0.3, theta=0.5)
    with pytest.raises(InputError, match="Assumption 3"):
        bad.check(t_end=5.0, h=1e-3)
    over = VaryingDelay(lambda t: 0.05 * t, tau_max=0.2, theta=0.5)
    with pytest.raises(InputError, match="tau_max"):
        over.check(t_end=10.0, h=1e-2)
    with pytest.raises(InputError, match="amplitude"):
        VaryingDelay.sinusoid(0.1, 0.2, 1.0)
