"""The memory-aware receding-horizon law (controller.law = "mpc")."""

import copy

import numba
import numpy as np
import pytest

from fomas.control import mpc
from fomas.control.mpc import MPCHistoryParams
from fomas.scenario import load
from fomas.scenario.run import run
from fomas.seeds import realization_seeds
from fomas.sim.loop import Run

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")


@numba.njit
def mpc_predict(p, r, i, k, vm, yh, rho, delta, out):
    """The law's prediction, called from Python (the law's own is for compiled callers
    only)."""
    mpc.mpc_predict(p, r, i, k, vm, yh, rho, delta, out)


BASE = [
    'controller={ law = "mpc" }', "noise.sigma=0", 'disturbance={ kind = "none" }',
    "simulation.t_end=3", "simulation.save_every=1",
]  # fmt: skip


def _engine_run(sc):
    """The engine's :class:`Run` of a scenario (its first realization), and its steps."""
    sw, sim = sc.swarm(), sc.data["simulation"]
    h = float(sim["h"])
    n_steps = round(float(sim["t_end"]) / h)
    solver = (sim["method"], sim["history"], sim["start"], float(sim["history_tol"]))
    return Run(sw, h, n_steps, realization_seeds(int(sim["seed"]), 1), solver), n_steps


def _run(sets):
    r, n_steps = _engine_run(load("example2").with_overrides([*BASE, *sets]))
    return r, r.loop(1, None, 0.0), n_steps


@pytest.mark.parametrize(("tau", "spacing"), [(0.0, 0.0), (0.25, 0.0), (0.25, 0.05)])
def test_the_prediction_is_the_simulated_response(tau, spacing):
    # with the plant's own rho and bias (a constant input B b on the states), the law's
    # superposition of its command changes is the engine's trajectory to rounding, at
    # the blocks' ends or at horizon points of their own (`spacing`)
    law = f'controller={{ law = "mpc", spacing = {spacing} }}'
    r, res, n_steps = _run([f"delay.tau={tau}", "fault.rho=0.85", "fault.bias=0.1", law])
    p = r.pk.law._replace(FA=r.pk.law.FA * 0.0)  # the state alone, no target model
    if spacing == 0:
        np.testing.assert_array_equal(p.pts, p.ends)
    else:
        assert p.pts.shape[0] > p.P
        assert np.all(np.diff(p.pts)[:-1] == 50)
        assert p.pts[-1] == p.ends[-1]
    B = r.sw.agents.B[:, 0]
    x = res.x[:, 0]
    K = p.pts.shape[0]
    worst, moved = 0.0, 0.0
    for i in range(r.N):
        assert p.nj[0, i] >= 1  # the law set its command, at its own events
        for k in (0, 700, 1500, 2200):
            out = np.zeros(K * r.n)
            delta = 0.1 * B
            mpc_predict(p, 0, i, k, x[k, i].copy(), np.zeros(r.n), np.array([0.85]), delta, out)
            ks = k + p.pts
            ok = ks <= n_steps
            pred = out.reshape(K, r.n)[ok]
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
            out = np.zeros(p.pts.shape[0] * n)
            mpc_predict(p, 0, i, k, x[k, i].copy(), np.zeros(n), np.array([0.85]), delta, out)
            ks = k + p.pts
            ok = ks <= n_steps
            worst = max(worst, np.abs(out.reshape(-1, n)[ok] - x[ks[ok], i]).max())
    assert worst <= 1e-10
    nt = p.TA.shape[-1]
    for i in range(r.N):  # the fit's normal equations at the run's end, solved here
        rhs = p.Tb[0, i] + p.prior * (np.arange(nt) < 1)
        th = np.linalg.solve(p.TA[0, i] + p.prior * np.eye(nt), rhs)
        np.testing.assert_allclose(th[0], 0.85, atol=1e-3)
        np.testing.assert_allclose(th[1:], delta, atol=2e-3)


def test_the_lumped_inputs_history_is_rebuilt_and_predicts_exactly():
    # lumped = "history": at each update the law takes the constant input on the states
    # over the last interval that makes its model meet the measured state. With the
    # plant's own rho (held at 1) and a constant bias, that history is the bias B b from
    # the first interval on, and the prediction, the history's memory included, is the
    # engine's trajectory to rounding
    law = 'controller={ law = "mpc", lumped = "history", rho_min = 1.0 }'
    r, res, n_steps = _run(["delay.tau=0.25", "fault.rho=1.0", "fault.bias=0.1", law])
    p = r.pk.law._replace(FA=r.pk.law.FA * 0.0)
    B = r.sw.agents.B[:, 0]
    assert isinstance(p, MPCHistoryParams)
    assert np.all(p.nr[0] > 100)  # an interval at every update
    np.testing.assert_allclose(p.rd[0, :, 0], np.tile(0.1 * B, (r.N, 1)), atol=1e-10)
    assert np.abs(p.rd[0, :, 1:]).max() <= 1e-10  # nothing changes after
    np.testing.assert_allclose(p.rbar[0], p.rlev[0], atol=1e-10)
    x = res.x[:, 0]
    K = p.pts.shape[0]
    worst, moved = 0.0, 0.0
    for i in range(r.N):
        for k in (0, 700, 1500, 2200):
            out = np.zeros(K * r.n)
            mpc_predict(p, 0, i, k, x[k, i].copy(), np.zeros(r.n), np.ones(1), 0 * B, out)
            ks = k + p.pts
            ok = ks <= n_steps
            worst = max(worst, np.abs(out.reshape(K, r.n)[ok] - x[ks[ok], i]).max())
            moved = max(moved, np.abs(x[ks[ok], i] - x[k, i]).max())
    assert moved > 0.1
    assert worst <= 1e-10


def test_the_harmonic_fit_of_the_history_finds_the_sinusoid():
    # with omega, the history's levels are fitted as c0 + c1 sin(omega t) + c2 cos(omega
    # t) on each state: the bias on the input's state, the file's amplitude on both
    r, _, _ = _run([
        'controller={ law = "mpc", lumped = "history", omega = 0.3, rho_min = 1.0, '
        "smooth = 10.0 }", "delay.tau=0", "fault.rho=1.0", "fault.bias=0.1",
        'disturbance={ kind = "sinusoid", amplitude = 0.08, omega = 0.3, channel = "state" }',
        "simulation.t_end=6",
    ])  # fmt: skip
    assert not isinstance(_run([])[0].pk.law, MPCHistoryParams)  # "fit": none kept
    true = np.array([0.1 * r.sw.agents.B[:, 0], [0.08, 0.08], [0.0, 0.0]])
    assert np.abs(r.pk.law.Hc[0] - true).max() <= 5e-3


WINDOW_LAW = (
    'controller={ law = "mpc", horizon = 8.0, spacing = 0.1, block = 0.1, growth = 1.1, '
    "every = 0.1, gamma = 0.0, lam = 0.0, t_fit = 0.0, t_from = %s%s }"
)


def _window_case(t_from, late=""):
    # Example 2 for 8 s with the true target, no fault, disturbance, delay or noise: the
    # law knows what the bound knows; the spec's window is [3, 8] s
    return load("example2").with_overrides([
        "noise.sigma=0", "delay.tau=0", 'disturbance={ kind = "none" }',
        "fault={ rho = { uniform = [1.0, 1.0] }, bias = { normal = [0.0, 0.0] } }",
        'reference={ kind = "ideal" }', "simulation.t_end=8", WINDOW_LAW % (t_from, late),
        'trigger={ kind = "periodic", period = 0.1 }',
    ])  # fmt: skip


def test_with_the_specs_window_the_law_comes_to_the_bound():
    # the bound's linear program (HiGHS, piecewise-linear input) and the law's minimax
    # plan (its own interior point, blocks) are two programs for the same question;
    # with the window's start (t_from) and a horizon over the whole run, the law's first
    # plan promises within 25 % of the bound and its closed loop keeps within 10 % on
    # average (measured 1.10 and 1.05); without the window it spends nothing before 3 s
    # on the memory the window inherits, and lands about 8 times the bound
    from fomas.bound import reach, window_errors
    from fomas.control.mpc import mpc_control

    sc = _window_case(3.0)
    b = reach(sc, t0=3.0, swarm=False, hull=False, noise=False).bounds
    r, _ = _engine_run(sc)
    ds, _ = run(sc)
    x0 = ds["x"].isel(time=0).transpose("follower", "state").values
    ref0 = ds["ref"].isel(time=0).transpose("follower", "state").values
    s = np.empty(r.N)
    for i in range(r.N):  # the law's first plan for each follower, from a fresh memory
        p = copy.deepcopy(r.pk.law)
        mpc_control(p, 0.0, i, (None, None, x0[i].copy(), ref0[i].copy(), *[None] * 4, 0),
                    np.zeros(1))  # fmt: skip
        s[i] = p.zz[-1]
    assert np.all(s >= 0.98 * b)
    assert np.all(s <= 1.25 * b)
    gap = window_errors(ds, 3.0) / b
    assert gap.min() >= 0.98  # the bound is a lower bound
    assert gap.mean() <= 1.10
    ds0, _ = run(_window_case(0.0))
    assert (window_errors(ds0, 3.0) / b).mean() >= 4.0
    # a second, later window [6, 8] weighed 1.5 times more: the law gives up some of
    # [3, 8] for less inside [6, 8] (still never below the bound)
    ds1, _ = run(_window_case(3.0, ", t_late = 6.0, late_weight = 1.5"))
    late0, late1 = window_errors(ds, 6.0), window_errors(ds1, 6.0)
    gap1 = window_errors(ds1, 3.0) / b
    assert late1.mean() <= 0.9 * late0.mean()  # measured 0.78
    assert gap1.min() >= 0.98


def test_the_window_ends_with_the_run_and_a_later_window_weighs_more():
    # the rows |g_j x + b_j| <= s of an update at 4 s of the 8 s run (horizon 8 s): the
    # points after the run's end are out of the max; with t_late = 6, late_weight = 1.5
    # the points from 6 s on weigh 1.5 times more, the others the same. A late window
    # alone (no t_from) ends with the run too; with neither, the points after it count
    from fomas.control.mpc import mpc_control

    rows = []
    cases = [(3.0, ""), (3.0, ", t_late = 6.0, late_weight = 1.5"),
             (0.0, ", t_late = 6.0, late_weight = 1.5"), (0.0, "")]  # fmt: skip
    for t_from, late in cases:
        r, n_steps = _engine_run(_window_case(t_from, late))
        p = copy.deepcopy(r.pk.law)
        vm = np.array([0.3, -0.2])
        mpc_control(p, 4.0, 0, (None, None, vm, np.zeros(2), *[None] * 4, 0), np.zeros(1))
        nb = p.base.shape[0]
        rows.append((p.Gm[:nb].copy(), p.hv[:nb].copy()))
    (G0, b0), (G1, b1), (G2, b2), (G3, _) = rows
    ts = np.repeat(4000 + p.pts, r.n)  # each row's step
    past, late = ts > n_steps, (ts >= 6000) & (ts <= n_steps)
    assert past.sum() > 0
    assert late.sum() > 0
    for G, b in rows[:3]:
        assert not np.any(G[past])
        assert not np.any(b[past])
    np.testing.assert_array_equal(G2, G1)  # (every point of an update at 4 s is past 3 s)
    np.testing.assert_array_equal(b2, b1)
    assert np.count_nonzero(np.any(G3[past] != 0, axis=1)) > 0.9 * np.sum(past)
    assert np.count_nonzero(np.any(G0[~past] != 0, axis=1)) > 0.9 * np.sum(~past)
    np.testing.assert_array_equal(G1[~late], G0[~late])
    np.testing.assert_allclose(G1[late], 1.5 * G0[late], rtol=1e-14, atol=0)
    np.testing.assert_allclose(b1[late], 1.5 * b0[late], rtol=1e-14, atol=0)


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
    with pytest.raises(ConfigError, match="late_weight"):
        load("example2").with_overrides(['controller={ law = "mpc", late_weight = 0.0 }']).swarm()
    with pytest.raises(ConfigError, match="lumped"):
        load("example2").with_overrides(['controller={ law = "mpc", lumped = "both" }']).swarm()
    with pytest.raises(ConfigError, match="smooth"):
        load("example2").with_overrides(['controller={ law = "mpc", smooth = -1.0 }']).swarm()
    with pytest.raises(ConfigError, match="smooth"):
        load("example2").with_overrides(
            ['controller={ law = "mpc", lumped = "history", omega = 0.3, smooth = 0.0 }']
        ).swarm()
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


@numba.njit
def _ipm(H, c, g, b, lo, hi, nb, z, lam, sl, dz, ds, dla, dsa, K, rhs, wr, iters):
    """The law's interior-point solver, called from Python (the law's own is for
    compiled callers only)."""
    return mpc._ipm(H, c, g, b, lo, hi, nb, z, lam, sl, dz, ds, dla, dsa, K, rhs, wr, iters)


def _solve(g, b, lo, hi, H, c, iters=60):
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
