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


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_interior_point_solver_matches_highs(seed):
    # the minimax cost's solver on min s subject to |base + M x| <= s and a box, the
    # law's program with gamma = lam = 0, against scipy's HiGHS on the same LP
    from scipy.optimize import linprog

    from fomas.control.mpc import _ipm

    rng = np.random.default_rng(seed)
    nx, ne = 12, 40
    M, base = rng.normal(size=(ne, nx)), 3.0 * rng.normal(size=ne)
    lo, hi = -0.3 * np.ones(nx), 0.5 * np.ones(nx)
    one = -np.ones((ne, 1))
    G = np.vstack([np.hstack([M, one]), np.hstack([-M, one])])
    hv = np.concatenate([-base, base])
    ref = linprog(
        np.r_[np.zeros(nx), 1.0], A_ub=G, b_ub=hv, bounds=[*zip(lo, hi, strict=True), (0, None)],
        method="highs",
    )  # fmt: skip
    box = np.hstack([np.vstack([np.eye(nx), -np.eye(nx)]), np.zeros((2 * nx, 1))])
    Ga = np.ascontiguousarray(np.vstack([G, box]))
    ha = np.concatenate([hv, hi, -lo])
    nz, rows = nx + 1, Ga.shape[0]
    z, w = np.zeros(nz), [np.zeros(rows) for _ in range(5)]
    it = _ipm(
        np.zeros((nz, nz)), np.r_[np.zeros(nx), 1.0], Ga, ha, rows, z, *w[:2], np.zeros(nz),
        *w[2:], np.zeros((nz, nz)), np.zeros(nz), 60,
    )  # fmt: skip
    assert 0 <= it < 60  # converged
    assert z[-1] == pytest.approx(ref.fun, rel=1e-7)
    assert (Ga @ z <= ha + 1e-8).all()  # feasible


def test_the_cost_is_checked():
    from fomas.errors import ConfigError

    with pytest.raises(ConfigError, match=r"cost.*'minimax' or 'quadratic'.*'lp'"):
        load("example2").with_overrides(['controller={ law = "mpc", cost = "lp" }']).swarm()
