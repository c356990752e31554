"""The noise floor (fomas.floor): the engine's own noise response, its statistics against
Monte Carlo, and no simulated controller below it."""

import math
from dataclasses import replace

import numpy as np
import pytest

from fomas.floor import NoiseFloor, noise_floor, noise_kernel, pair_cdf
from fomas.scenario import load

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")  # Lemma 5's, on the file's law

TINY = [
    "network.followers=3", "network.leaders=2", "simulation.h=0.01", "simulation.t_end=1.5",
    'trigger={ kind = "periodic" }',
]  # fmt: skip


@pytest.mark.parametrize("history", ["direct", "soe"])
def test_the_kernel_is_the_engines_own_noise_response(history):
    """With the input held at zero, a noisy run minus the same run without noise is the
    sum of the kernel's responses to the run's own draws, to rounding."""
    from fomas.bound import _free_swarms
    from fomas.fractional.noise import BrownianIncrements
    from fomas.seeds import realization_seeds, stream
    from fomas.sim import simulate
    from fomas.sim.loop import Run

    sc = load("example2").with_overrides([*TINY, f'simulation.history="{history}"'])
    sim = sc.data["simulation"]
    h, T = float(sim["h"]), float(sim["t_end"])
    n_steps = round(T / h)
    sw = sc.swarm()
    quiet = _free_swarms(sw)[0]  # the run the bound takes its free response from
    noisy = replace(quiet, sigma=sw.sigma)
    seeds = realization_seeds(int(sim["seed"]), 1)
    solver = (sim["method"], sim["history"], sim["start"], float(sim["history_tol"]))
    kw = {
        "seeds": seeds, "method": sim["method"], "history": sim["history"],
        "start": sim["start"], "history_tol": float(sim["history_tol"]), "save_every": 1,
    }  # fmt: skip
    dx = simulate(noisy, T, h, **kw).x[:, 0] - simulate(quiet, T, h, **kw).x[:, 0]
    # the draws of the run's state vector, as its stepper takes them
    run = Run(noisy, h, n_steps, seeds, solver)
    xi = BrownianIncrements([stream(ss, 1) for ss in seeds], run.stepper.shape).take(n_steps)
    N, n = sw.N, sw.agents.n
    xi_v = xi[:, run.sl["v"]].reshape(n_steps, N, n)
    G = noise_kernel(np.asarray(sw.agents.A), np.asarray(sw.sigma), float(sw.q), h, n_steps,
                     solver, n_steps)  # fmt: skip
    want = np.zeros((n_steps + 1, N, n))
    for k in range(1, n_steps + 1):  # the draw of step d reaches step k through G[k - d - 1]
        want[k] = np.einsum("jab,jib->ia", G[k - 1 :: -1][:k], xi_v[:k])
    assert np.abs(dx).max() > 1e-3  # the noise moved the states
    np.testing.assert_allclose(dx, want, rtol=0, atol=1e-13)


def test_the_kernel_at_order_one_is_euler_maruyama():
    G = noise_kernel(np.zeros((2, 2)), [0.5, 0.0], 1.0, 0.01, 4)
    np.testing.assert_allclose(G[:, 0, 0], 0.05, rtol=1e-14)
    assert not G[:, 1].any()
    assert not G[:, :, 1].any()


def test_pair_cdf_against_closed_forms():
    from scipy.special import erf

    c = np.array([0.0, 0.3, 1.0, 2.5])
    one = erf(c / math.sqrt(2.0))
    np.testing.assert_allclose(pair_cdf(np.eye(2), c), one**2, atol=1e-12)
    np.testing.assert_allclose(pair_cdf([[1.0, 1.0], [1.0, 1.0]], c), one, atol=1e-12)
    np.testing.assert_allclose(pair_cdf([[1.0, -1.0], [-1.0, 1.0]], c), one, atol=1e-12)
    np.testing.assert_allclose(pair_cdf([[4.0, 0.0], [0.0, 0.0]], c), erf(c / (2 * math.sqrt(2))))


def _floor(cov, N=1, draws=25, spacing=30, last=600):
    return NoiseFloor(
        lag=np.full(N, draws + 1), draws=np.full(N, draws), cov=np.array([cov] * N), h=0.01,
        spacing=spacing, last=last,
    )  # fmt: skip


def test_the_floors_statistics_against_monte_carlo():
    """Each figure is a bound of the Gaussian's (never above the expectation, never below
    the probability), and a close one."""
    cov = np.array([[1.0, -0.3], [-0.3, 0.6]]) * 1e-4
    nf = _floor(cov, N=6)
    K = nf.times(3.0)
    assert K == 11  # steps 300, 330, ..., 600
    rng = np.random.default_rng(7)
    L = np.linalg.cholesky(cov)
    Y = np.abs(rng.standard_normal((40000, K, 6, 2)) @ L.T).max(axis=3)  # ||Z||_inf
    for got, mc in (
        (nf.per_time[0], Y[:, 0, 0].mean()),
        (nf.window(3.0)[0], Y[:, :, 0].max(axis=1).mean()),
        (nf.window_swarm(3.0), Y.max(axis=(1, 2)).mean()),
    ):
        se = 4.0 * mc / math.sqrt(Y.shape[0])
        assert got <= mc + se
        assert got >= 0.99 * mc
    for c in (0.008, 0.010):  # Chernoff: above the frequency, at each time
        freq = (Y.mean(axis=2) < c).mean()
        p1 = nf.swarm_below(c, 5.95)  # one time: step 600
        assert nf.times(5.95) == 1
        assert p1 >= freq
    band = 0.015
    freq = (Y[:, 0] <= band).all(axis=1).mean()
    assert nf.all_within(band, 5.95) >= freq
    assert nf.all_within(band, 3.0) == pytest.approx(nf.all_within(band, 5.95) ** K)


def test_no_floor_without_noise_or_delay_and_times_start_late_enough():
    assert noise_floor(load("example2").with_overrides([*TINY, "noise.sigma=0"])) is None
    assert noise_floor(load("example2").with_overrides([*TINY, "delay.tau=0"])) is None
    nf = noise_floor(load("example2").with_overrides(TINY))
    assert int(nf.lag[0]) == 25
    assert int(nf.draws[0]) == 24
    assert nf.spacing == 30
    # steps 60, 90, 120, 150: at least 24 draws after START (32) steps
    assert nf.last == 150
    assert nf.times(0.0) == 4
    assert nf.times(1.45) == 1
    assert nf.times(1.51) == 0


#: Followers that start on their target, which moves as they do: every error is noise.
ON_TARGET = [
    "network.followers=3", "network.leaders=2", "simulation.h=0.01", "simulation.t_end=4",
    "leaders.A=[[0.0, 1.0], [-2.5, -0.6]]", "leaders.x0={ uniform = [1.0, 1.0] }",
    "agents.x0={ uniform = [1.0, 1.0] }", "disturbance={ kind = 'none' }",
    "fault={ rho = { uniform = [1.0, 1.0] }, bias = { normal = [0.0, 0.0] } }",
]  # fmt: skip
LAWS = {
    "the file's law": [],
    "no input": ["controller={ law = 'plain', K = 0.0, C = [1.0, 0.0] }"],
    "sliding mode": [
        "controller={ law = 'smc', C = [[1.0, 1.0]], K = 2.5, eta = 0.1, adaptive = true }"
    ],
    "mpc": ["controller={ law = 'mpc' }", "trigger={ kind = 'periodic', period = 0.02 }"],
}


@pytest.mark.parametrize("law", list(LAWS))
def test_no_simulated_controller_is_below_the_floor(law):
    """48 realizations of each law, where the error is the noise's only: the mean over
    realizations of each follower's largest error on [2, 4] s, and of its error at every
    saved time, are above the floor (no input, the best of them here, is 1.7 times it)."""
    from fomas.scenario.run import run
    from fomas.seeds import realization_seeds

    sc = load("example2").with_overrides([*ON_TARGET, *LAWS[law]])
    nf = noise_floor(sc)
    ds, _ = run(sc, seeds=realization_seeds(2, 48))
    e = ds["e"].transpose("realization", "time", "follower", "state").values
    late = np.abs(e[:, ds["time"].values >= 2.0 - 1e-9]).max(axis=3)  # (r, t, i)
    assert (late.max(axis=1).mean(axis=0) > nf.window(2.0)).all()
    assert (late.mean(axis=(0, 1)) > nf.per_time).all()


def test_the_claims_take_the_floors_word():
    """Where every error is the noise's, an input path meets the abstract's 0.02 noise
    aside; the floor says that any controller meets it with probability at most 0.4 %
    (undecided, not reachable) and Table 2's band with 5e-15 (unreachable)."""
    from fomas.bound import bound_claims, reach

    sc = load("example2").with_overrides([*ON_TARGET, 'trigger={ kind = "periodic" }'])
    b = reach(sc, t0=1.0)
    assert b.swarm_mean_bound < 1e-6
    assert b.noise.times(1.0) == 11
    by = {c["source"]: c for c in bound_claims(b, within=1.0, settle_by=1.2)}
    assert by["abstract"]["reachable"] is None
    assert by["abstract"]["verdict"] == "undecided"
    assert "with probability at most 0.0035" in by["abstract"]["measured"]
    assert by["table 2"]["reachable"] is False
    assert by["table 2"]["verdict"] == "no controller's"
    doc = b.to_dict()
    assert doc["noise_floor"]["times_in_window"] == 11
    assert doc["noise_floor"]["followers"][0]["any_time"] == pytest.approx(0.0283, abs=1e-4)
    quiet = reach(sc.with_overrides(["noise.sigma=0"]), t0=1.0)
    assert quiet.noise is None
    assert quiet.to_dict()["noise_floor"] is None
    by = {c["source"]: c for c in bound_claims(quiet, within=1.0, settle_by=1.2)}
    assert by["abstract"]["reachable"] is True
    assert by["table 2"]["reachable"] is True


class _Nudged:
    """The run's own draws, one of them moved by ``delta`` (step ``d``, entry ``idx``)."""

    def __init__(self, inner, d, idx, delta):
        self.inner, self.d, self.idx, self.delta, self.pos = inner, d, idx, delta, 0

    def next(self):
        out = self.inner.next().copy()
        if self.pos == self.d:
            out[self.idx] += self.delta
        self.pos += 1
        return out

    def take(self, m):
        out = self.inner.take(m).copy()
        if self.pos <= self.d < self.pos + m:
            out[self.d - self.pos, self.idx] += self.delta
        self.pos += m
        return out


@pytest.mark.parametrize(
    "law",
    [
        [],
        ["controller={ law = 'mpc' }", "trigger={ kind = 'periodic', period = 0.02 }"],
        ["delay={ kind = 'sinusoid', mean = 0.3, amplitude = 0.05, omega = 2.0 }"],
    ],
    ids=["the file's law", "mpc", "a varying delay"],
)
def test_no_input_answers_a_draw_within_the_lag(law):
    """The floor's premise, in the engine: one plant draw moved, no follower's delivered
    input changes for ``lag`` steps after it, and the follower's state moves by the
    kernel's response until then."""
    import time

    from fomas.seeds import realization_seeds
    from fomas.sim.loop import Run

    sc = load("example2").with_overrides([*TINY, "saturation.limit=1000.0", *law])
    sim = sc.data["simulation"]
    h, n_steps = float(sim["h"]), round(float(sim["t_end"]) / float(sim["h"]))
    sw = sc.swarm()
    nf = noise_floor(sc)
    lag, d = int(nf.lag[0]), 60
    # 0.25 s, or a varying delay's smallest on the run's 1.5 s: 0.3 + 0.05 sin(2t) >= 0.3
    assert lag == (30 if "sinusoid" in str(law) else 25)
    solver = (sim["method"], sim["history"], sim["start"], float(sim["history_tol"]))
    runs = []
    for delta in (0.0, 1.0):
        run = Run(sw, h, n_steps, realization_seeds(int(sim["seed"]), 1), solver)
        idx = run.sl["v"].start + 1  # follower 0, its velocity
        run.stepper.noise = _Nudged(run.stepper.noise, d, idx, delta)
        runs.append(run.loop(1, None, time.perf_counter()))
    a, b = runs
    du = np.abs(b.u_sat - a.u_sat).max(axis=(1, 2, 3))
    assert du[: d + lag + 1].max() == 0.0
    assert du.max() > 0.0
    G = noise_kernel(np.asarray(sw.agents.A), np.asarray(sw.sigma), float(sw.q), h, lag,
                     solver, n_steps)  # fmt: skip
    dx = b.x[d + 1 : d + lag + 1, 0, 0] - a.x[d + 1 : d + lag + 1, 0, 0]
    np.testing.assert_allclose(dx, G[:, :, 1], rtol=0, atol=1e-12)


@pytest.mark.parametrize("method", ["pece", "trap"])
def test_the_kernel_does_not_depend_on_the_start_correction(method):
    A = np.array([[0.0, 1.0], [-2.5, -0.6]])
    G = [
        noise_kernel(A, 0.04, 0.85, 0.01, 30, (method, "auto", s, 1e-12))
        for s in ("none", "lubich")
    ]
    np.testing.assert_allclose(G[0], G[1], rtol=1e-13, atol=1e-17)


def _bivariate_box(cov, c):
    """``P(|X| <= c, |Y| <= c)`` exactly, from Owen's T function."""
    from scipy.special import ndtr, owens_t

    sa, sb = math.sqrt(cov[0][0]), math.sqrt(cov[1][1])
    r = cov[0][1] / (sa * sb)

    def phi2(h, k):  # P(X/sa <= h, Y/sb <= k)
        if h == 0.0 and k == 0.0:
            return 0.25 + math.asin(r) / (2 * math.pi)
        q = math.sqrt(1 - r * r)
        th = owens_t(h, (k - r * h) / (h * q)) if h != 0 else (0.25 if k - r * h > 0 else -0.25)
        tk = owens_t(k, (h - r * k) / (k * q)) if k != 0 else (0.25 if h - r * k > 0 else -0.25)
        beta = 0.5 if (h * k < 0 or (h * k == 0 and h + k < 0)) else 0.0
        return 0.5 * (ndtr(h) + ndtr(k)) - th - tk - beta

    h, k = c / sa, c / sb
    return phi2(h, k) - phi2(-h, k) - phi2(h, -k) + phi2(-h, -k)


@pytest.mark.parametrize(
    ("r", "ratio"), [(0.999, 10.0), (-0.9999, 2.0), (0.9999, 10.0), (0.3, 1.0), (-0.6, 0.2)]
)
def test_pair_cdf_against_the_exact_bivariate_law(r, ratio):
    cov = [[1.0, r * ratio], [r * ratio, ratio * ratio]]
    cs = np.array([0.05, 0.3, 1.0, 2.0, 4.0]) * max(1.0, ratio)
    got = pair_cdf(cov, cs)
    want = np.array([_bivariate_box(cov, c) for c in cs])
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-10)


def test_a_follower_without_noise_rules_nothing_out():
    """A silent follower: no floor of its own, and no claim ruled out by it."""
    sc = load("example2").with_overrides(
        [*TINY, "noise.sigma=[[0.04, 0.04], [0.0, 0.0], [0.04, 0.04]]"]
    )
    nf = noise_floor(sc)
    assert nf.per_time[1] == 0.0
    assert nf.per_time[0] > 0.02
    assert nf.swarm_below(10.0, 0.5) == 1.0  # any threshold above every floor: no word
    assert nf.all_within(10.0, 0.5) == 1.0
    assert 0.0 < nf.swarm_below(0.005, 0.5) < 1.0


def test_independent_blocks_multiply():
    """Three independent pairs of states (a 3-D double integrator's): the law is their
    product, as close to Monte Carlo as one pair's."""
    pair = np.array([[1.0, 0.4], [0.4, 0.5]]) * 1e-4
    cov = np.zeros((6, 6))
    for k in range(3):
        cov[2 * k : 2 * k + 2, 2 * k : 2 * k + 2] = pair * (1 + k)
    nf = _floor(cov)
    rng = np.random.default_rng(3)
    Y = np.abs(rng.standard_normal((200000, 6)) @ np.linalg.cholesky(cov).T).max(axis=1)
    se = 4.0 * Y.std() / math.sqrt(Y.size)
    assert Y.mean() - se <= nf.per_time[0] <= Y.mean() + se


def test_a_quiet_follower_beside_a_loud_one_keeps_its_own_floor():
    """Each follower's own statements use its own grid: a follower with 1000 times less
    noise than another gets the floor it would get alone."""
    loud, quiet = np.eye(2) * 1e-4, np.eye(2) * 1e-10
    both = NoiseFloor(
        lag=np.full(2, 26), draws=np.full(2, 25), cov=np.array([loud, quiet]), h=0.01,
        spacing=30, last=600,
    )  # fmt: skip
    alone = _floor(quiet)
    assert both.per_time[1] == pytest.approx(alone.per_time[0], rel=1e-12)
    assert both.window(3.0)[1] == pytest.approx(alone.window(3.0)[0], rel=1e-12)
    assert both.per_time[1] == pytest.approx(1.128e-5, rel=2e-3)  # E max(|Z1|, |Z2|)
    assert both.window_swarm(3.0) >= both.window(3.0)[0]
