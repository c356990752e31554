"""The memory-aware receding-horizon law (controller.law = "mpc")."""

import numpy as np
import pytest

from fomas.control.mpc import mpc_predict
from fomas.scenario import load
from fomas.scenario.run import run
from fomas.seeds import realization_seeds
from fomas.sim.loop import Run

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")

BASE = [
    'controller={ law = "mpc" }', "noise.sigma=0", 'disturbance={ kind = "none" }',
    "simulation.t_end=3", "simulation.save_every=1",
]  # fmt: skip


def _run(sets):
    sc = load("example2").with_overrides([*BASE, *sets])
    sw, sim = sc.swarm(), sc.data["simulation"]
    h = float(sim["h"])
    n_steps = round(float(sim["t_end"]) / h)
    solver = (sim["method"], sim["history"], sim["start"], float(sim["history_tol"]))
    r = Run(sw, h, n_steps, realization_seeds(int(sim["seed"]), 1), solver)
    return r, r.loop(1, None, 0.0), n_steps


@pytest.mark.parametrize("tau", [0.0, 0.25])
def test_the_prediction_is_the_simulated_response(tau):
    # with the plant's own rho and bias (a constant input B b on the states), the law's
    # superposition of its command changes is the engine's trajectory to rounding
    r, res, n_steps = _run([f"delay.tau={tau}", "fault.rho=0.85", "fault.bias=0.1"])
    p = r.pk.law._replace(FA=r.pk.law.FA * 0.0)  # the state alone, no target model
    B = r.sw.agents.B[:, 0]
    x = res.x[:, 0]
    worst, moved = 0.0, 0.0
    for i in range(r.N):
        assert p.nj[0, i] >= 1  # the law set its command, at its own events
        for k in (0, 700, 1500, 2200):
            out = np.zeros(p.P * r.n)
            delta = 0.1 * B
            mpc_predict(p, 0, i, k, x[k, i].copy(), np.zeros(r.n), np.array([0.85]), delta, out)
            ks = k + p.ends
            ok = ks <= n_steps
            pred = out.reshape(p.P, r.n)[ok]
            worst = max(worst, np.abs(pred - x[ks[ok], i]).max())
            moved = max(moved, np.abs(x[ks[ok], i] - x[k, i]).max())
    assert p.nj[0].sum() > 3 * r.N  # and changed it many times
    assert moved > 0.1  # the horizon sees real motion
    assert worst <= 1e-10


def test_the_harmonic_model_predicts_a_sinusoid_exactly_and_the_fit_finds_it():
    # omega > 0: the lumped input is a constant plus a sinusoid of that frequency on each
    # state; with its true coefficients the prediction is the engine's trajectory, and
    # the law's own fit (it is given none of them) finds rho, the bias and the amplitude
    amp = 0.08
    r, res, n_steps = _run([
        'controller={ law = "mpc", omega = 0.3 }', "delay.tau=0", "fault.rho=0.85",
        "fault.bias=0.1", f'disturbance={{ kind = "sinusoid", amplitude = {amp}, '
        'omega = 0.3, channel = "state" }', "simulation.t_end=6",
    ])  # fmt: skip
    p = r.pk.law._replace(FA=r.pk.law.FA * 0.0)
    n = r.n
    assert p.Sd.shape[2] == 3 * n
    assert p.TA.shape[-1] == 1 + 3 * n
    B = r.sw.agents.B[:, 0]
    delta = np.concatenate([0.1 * B, np.full(n, amp), np.zeros(n)])  # const, sin, cos
    x = res.x[:, 0]
    worst = 0.0
    for i in range(r.N):
        for k in (0, 1500, 3000, 4500):
            out = np.zeros(p.P * n)
            mpc_predict(p, 0, i, k, x[k, i].copy(), np.zeros(n), np.array([0.85]), delta, out)
            ks = k + p.ends
            ok = ks <= n_steps
            worst = max(worst, np.abs(out.reshape(p.P, n)[ok] - x[ks[ok], i]).max())
    assert worst <= 1e-10
    nt = p.TA.shape[-1]
    for i in range(r.N):  # the fit's normal equations at the run's end, solved here
        rhs = p.Tb[0, i] + p.prior * (np.arange(nt) < 1)
        th = np.linalg.solve(p.TA[0, i] + p.prior * np.eye(nt), rhs)
        np.testing.assert_allclose(th[0], 0.85, atol=1e-3)
        np.testing.assert_allclose(th[1:], delta, atol=2e-3)


def test_the_law_respects_the_saturation_and_talks_at_events():
    sc = load("example2").with_overrides([*BASE, "simulation.save_every=10"])
    ds, res = run(sc)
    assert res.status == "ok"
    u = ds["u_raw"].values
    assert np.abs(u).max() <= 1.2 + 1e-12  # its QP keeps the command in the box
    periodic = ds.sizes["follower"] * ds.attrs["n_steps_periodic"]
    assert ds["event_time"].size < periodic


def test_bad_keys_are_refused():
    from fomas.errors import ConfigError

    with pytest.raises(ConfigError, match="horizon"):
        load("example2").with_overrides(['controller={ law = "mpc", horizon = -1.0 }']).swarm()
    with pytest.raises(ConfigError, match="block"):
        load("example2").with_overrides(
            ['controller={ law = "mpc", horizon = 0.1, block = 0.5 }']
        ).swarm()


def _minimax_program(seed, nx=12, nb=40, gamma=0.0):
    rng = np.random.default_rng(seed)
    g, b = rng.normal(size=(nb, nx)), 3.0 * rng.normal(size=nb)
    lo, hi = -0.3 * np.ones(nx), 0.5 * np.ones(nx)
    if seed == 2:  # some bounds absent
        lo[::3], hi[1::4] = -np.inf, np.inf
    nz = nx + 1
    H = np.zeros((nz, nz))
    A = rng.normal(size=(nx, nx))
    H[:nx, :nx] = gamma * (A @ A.T)
    c = np.r_[gamma * rng.normal(size=nx), 1.0]
    return g, b, lo, hi, H, c


def _solve(g, b, lo, hi, H, c, iters=60):
    from fomas.control.mpc import _ipm

    nb, nx = g.shape
    nz, rows = nx + 1, 2 * nb + 2 * nx
    z, w = np.zeros(nz), [np.zeros(rows) for _ in range(6)]
    it = _ipm(
        H, c, g, b, lo, hi, nb, z, *w[:2], np.zeros(nz), *w[2:5], np.zeros((nz, nz)),
        np.zeros(nz), w[5], iters,
    )  # fmt: skip
    return it, z, w[0]


def _dense(g, b, lo, hi):
    """The program's rows as one dense ``G z <= h`` (finite bounds only)."""
    nb, nx = g.shape
    one = -np.ones((nb, 1))
    box = np.hstack([np.vstack([np.eye(nx), -np.eye(nx)]), np.zeros((2 * nx, 1))])
    G = np.vstack([np.hstack([g, one]), np.hstack([-g, one]), box])
    h = np.concatenate([-b, b, hi, -lo])
    keep = np.isfinite(h)
    return G[keep], h[keep]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_interior_point_solver_matches_highs(seed):
    # the minimax cost's solver on min s subject to |g x + b| <= s and a box, the
    # law's program with gamma = lam = 0, against scipy's HiGHS on the same LP
    from scipy.optimize import linprog

    g, b, lo, hi, H, c = _minimax_program(seed)
    G, h = _dense(g, b, lo, hi)
    ref = linprog(c, A_ub=G, b_ub=h, bounds=[(None, None)] * c.size, method="highs")
    it, z, _ = _solve(g, b, lo, hi, H, c)
    assert 0 <= it < 60  # converged
    assert z[-1] == pytest.approx(ref.fun, rel=1e-7)
    assert (G @ z <= h + 1e-8).all()  # feasible


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_interior_point_solver_meets_the_optimality_conditions(seed):
    # with the quadratic terms (gamma > 0): stationarity, feasibility, complementarity
    g, b, lo, hi, H, c = _minimax_program(seed, gamma=0.1)
    it, z, lam = _solve(g, b, lo, hi, H, c)
    assert 0 <= it < 60
    keep = np.isfinite(np.concatenate([-b, b, hi, -lo]))
    G, h = _dense(g, b, lo, hi)
    lam = lam[keep]
    assert (lam >= 0).all()
    assert np.abs(H @ z + c + G.T @ lam).max() < 1e-8
    assert (G @ z <= h + 1e-8).all()
    assert np.abs(lam * (h - G @ z)).max() < 1e-8


def test_the_cost_is_checked():
    from fomas.errors import ConfigError

    with pytest.raises(ConfigError, match=r"cost.*'minimax' or 'quadratic'.*'lp'"):
        load("example2").with_overrides(['controller={ law = "mpc", cost = "lp" }']).swarm()
