"""The closed-loop engine: containment, fault tolerance, reaching law, delay, triggers."""

import math
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from fomas.agents import (
    ActuatorFault,
    Leaders,
    LinearAgents,
    Normal,
    Saturation,
    SensorNoise,
    Sinusoid,
    Uniform,
)
from fomas.agents.sensors import GPSSpoofing
from fomas.control import (
    Eq4Trigger,
    LinearProtocol,
    Periodic,
    PlainLaw,
    ReferenceEstimator,
    SaturatedLinearLaw,
    SlidingModeLaw,
    Theorem3Trigger,
)
from fomas.control.estimator import IdealReference
from fomas.errors import FomasWarning, InputError
from fomas.fractional import ConstantDelay, Stepper, VaryingDelay
from fomas.network import FalseData, LinkModel, Topology, in_hull
from fomas.sim import Disturbance, Swarm, simulate

A2 = [[0.0, 1.0], [-2.0, -0.5]]
EDGES = [(0, 1), (1, 2), (2, 3), (3, 0), (4, 0), (5, 2), (6, 1)]  # 4 followers, 3 leaders


def _weights_numpy(N, M, edges):
    """Containment weights computed independently: W = -L1^{-1} L2."""
    Adj = np.zeros((N + M, N + M))
    for s, d in edges:
        Adj[d, s] = 1.0
    L = np.diag(Adj.sum(axis=1)) - Adj
    return -np.linalg.solve(L[:N, :N], L[:N, N:])


@pytest.mark.parametrize("q", [0.8, 1.0])
def test_linear_protocol_converges_to_containment_weights(q):
    """Static leaders, classical protocol: followers converge to W x_L within 1e-3."""
    N, M = 4, 3
    top = Topology.from_edges(N, M, EDGES)
    xl = np.array([[1.0], [3.0], [2.0]])
    sw = Swarm(
        agents=LinearAgents([[0.0]], [1.0]),
        leaders=Leaders([[0.0]]),
        topology=top,
        controller=LinearProtocol(K=[[40.0]]),
        q=q,
        x0=np.array([[-1.0], [0.5], [0.0], [2.0]]),
        x0_leaders=xl,
    )
    r = simulate(sw, 30.0, 2e-3, save_every=100)  # the Mittag-Leffler tail is ~ t^-q
    W = _weights_numpy(N, M, EDGES)
    assert np.abs(r.x[-1, 0] - W @ xl).max() <= 1e-3
    assert np.allclose(r.alpha, W)


def _smc_swarm(**kw):
    top = Topology.ring(4, 3)
    base = {
        "agents": LinearAgents(A2, [0.0, 1.0]),
        "leaders": Leaders([[0.0, 0.0], [0.0, 0.0]]),
        "topology": top,
        "controller": SlidingModeLaw(
            K=3.0, eta=0.2, C=[1.0, 1.0], gamma_rho=0.0, rho_hat0=0.7, gamma_f=8.0, gamma_d=0.0
        ),
        "q": 0.9,
        "fault": ActuatorFault(rho=0.7, bias=0.3),
        "saturation": Saturation.symmetric(5.0),
        "x0": np.random.default_rng(0).uniform(-1, 1, (4, 2)),
        "x0_leaders": [[1.0, 0.0], [2.0, 0.0], [1.5, 0.0]],
    }
    base.update(kw)
    return Swarm(**base)


def test_fault_tolerant_smc_contains_and_learns_the_bias():
    """rho = 0.7 (known to the law), unknown constant bias 0.3, no noise.

    (q = 0.9: the estimate's tail decays like a Mittag-Leffler function, ~ t^-q.)
    """
    r = simulate(_smc_swarm(), 80.0, 5e-3, save_every=10)
    pos = r.x[-1, 0][:, [0]]
    hull = r.x_leaders[-1, 0][:, [0]]
    assert in_hull(pos, hull, tol=1e-3).all()
    f_hat = r.est[-1, 0, :, 1, 0]
    assert np.abs(f_hat - 0.3).max() <= 0.05 * 0.3


def test_smc_with_unknown_rho_learns_the_effective_input():
    """Both unknown: s = 0 fixes only rho_hat u + f_hat = rho u + f (within 5 %)."""
    law = SlidingModeLaw(K=3.0, eta=0.2, C=[1.0, 1.0], gamma_rho=2.0, gamma_d=0.0)
    r = simulate(_smc_swarm(controller=law), 30.0, 2e-3)
    u = r.u_sat[-1, 0, :, 0]
    eff_true = 0.7 * u + 0.3
    eff_hat = r.est[-1, 0, :, 0, 0] * u + r.est[-1, 0, :, 1, 0]
    assert np.abs(eff_hat - eff_true).max() <= 0.05 * np.abs(eff_true).max()
    assert np.linalg.norm(r.e[-1, 0], axis=-1).max() <= 0.05


def test_fractional_reaching_law_time():
    """D^q s = -eta sign(s) reaches 0 at t_r = (Gamma(1+q) |s0| / eta)^(1/q) (= pi here)."""
    q, s0, eta, h = 0.5, 2.0, 1.0, 1e-4
    n = 40_000
    st = Stepper("pece", q=q, h=h, n_steps=n).init(np.array([s0]))
    t_hit = None
    for k in range(n):
        sg = np.sign(st.y[0])
        st.step(lambda t, y, sg=sg: np.array([-eta * sg]))
        if st.y[0] <= 0.0:
            t_hit = (k + 1) * h
            break
    t_r = (math.gamma(1 + q) * s0 / eta) ** (1 / q)
    assert t_r == pytest.approx(math.pi)
    assert abs(t_hit - t_r) <= 5 * h


def _delay_swarm(tau):
    """Single integrators, undirected follower path pinned by one leader; u = -(L1 e)."""
    N = 3
    edges = [(0, 1), (1, 0), (1, 2), (2, 1), (3, 0)]
    top = Topology.from_edges(N, 1, edges)
    sw = Swarm(
        agents=LinearAgents([[0.0]], [1.0]),
        leaders=Leaders([[0.0]]),
        topology=top,
        controller=LinearProtocol(K=[[1.0]]),
        q=1.0,
        delay=ConstantDelay(tau),
        x0=np.array([[1.0], [-1.0], [0.5]]),
        x0_leaders=[[0.0]],
    )
    return sw, np.linalg.eigvalsh(top.L1).max()


def test_uniform_input_delay_stability_threshold_at_q1():
    """x' = -L1 x(t - tau): stable below tau* = pi / (2 lambda_max), unstable above."""
    _, lam = _delay_swarm(0.1)
    tau_star = math.pi / (2 * lam)
    out = {}
    for f in (0.9, 1.1):
        sw, _ = _delay_swarm(f * tau_star)
        r = simulate(sw, 60.0, 1e-3, method="rect")
        e = np.abs(r.x[:, 0, :, 0]).max(axis=1)
        out[f] = (e[-1], e[len(e) // 2])
    assert out[0.9][0] < 0.05 * out[0.9][1] + 1e-3  # decays
    assert out[1.1][0] > 2 * out[1.1][1]  # grows


def test_applied_input_is_the_control_delayed_by_tau():
    """Through the engine: u_sat(t) equals the control sample at t - tau."""
    tau, h = 0.05, 1e-3
    sw = _smc_swarm(delay=ConstantDelay(tau), saturation=Saturation())
    r = simulate(sw, 1.0, h)
    lag = round(tau / h)
    assert np.array_equal(r.u_sat[lag:, 0], r.u_raw[:-lag, 0])
    assert (r.u_sat[:lag] == 0).all()
    sw = _smc_swarm(delay=VaryingDelay.sinusoid(tau, 0.0, 1.0), saturation=Saturation())
    r2 = simulate(sw, 1.0, h)
    assert np.array_equal(r2.u_sat, r.u_sat)  # the general buffer agrees


def _trigger_swarm(trigger):
    top = Topology.ring(6, 3)
    return Swarm(
        agents=LinearAgents(A2, [0.0, 1.0]),
        leaders=Leaders([[0.0, 1.0], [-1.0, -0.2]]),
        topology=top,
        controller=PlainLaw(K=2.5, C=[1.0, 0.0]),
        q=0.9,
        trigger=trigger,
        saturation=Saturation.symmetric(1.0),
        x0=Uniform(-1.0, 1.0),
        x0_leaders=Uniform(1.0, 2.0),
    )


def test_event_triggers_fewer_events_and_dwell():
    h = 1e-3
    per = simulate(_trigger_swarm(Periodic()), 10.0, h, seed=3)
    sw = _trigger_swarm(Eq4Trigger(delta=0.02, dwell=0.01))
    with pytest.warns(FomasWarning, match="Lemma 5"):  # C = [1 0]: C^T C is singular
        ev = simulate(sw, 10.0, h, seed=3)
    th3 = simulate(_trigger_swarm(Theorem3Trigger(mu=0.01, delta=1e-4)), 10.0, h, seed=3)
    n_per = per.events_per_follower().sum()
    assert n_per == 6 * (per.n_steps + 1)
    assert ev.events_per_follower().sum() < n_per
    assert th3.events_per_follower().sum() < n_per
    for i in range(6):
        ti = ev.event_time[ev.event_follower == i]
        assert ti[0] == 0.0
        assert np.diff(ti).min() >= 0.01 - 1e-9
    # the control is held between events
    i = 0
    steps = set(ev.event_step[ev.event_follower == i].tolist())
    u = ev.u_raw[:, 0, i, 0]
    changes = np.flatnonzero(np.diff(u) != 0) + 1
    assert set(changes.tolist()) <= steps


def test_distributed_estimator_converges_to_alpha_vL():
    top = Topology.random(8, 3, 0.3, np.random.default_rng(5))
    sw = Swarm(
        agents=LinearAgents(A2, [0.0, 1.0]),
        leaders=Leaders([[0.0, 0.0], [0.0, 0.0]]),
        topology=top,
        controller=PlainLaw(K=2.0, C=[1.0, 0.0]),
        reference=ReferenceEstimator(kappa=0.5, boundary_layer=1e-3),
        q=0.9,
        x0=Uniform(-1.0, 1.0),
        x0_leaders=[[1.0, 0.0], [2.0, 0.0], [1.5, 0.0]],
    )
    r = simulate(sw, 10.0, 1e-3, seed=1)
    err0 = np.abs(r.yhat[0] - r.ref[0]).max()
    err = np.abs(r.yhat[-1] - r.ref[-1]).max()
    assert err <= 5e-3
    assert err <= err0 / 100


def test_drift_estimator_follows_leaders_with_a_known_input():
    # leaders D^q v_L = A_L v_L + B_L r(t), r known to the followers: with the leader
    # model and r as drift, the estimation error obeys D^q e = A_L e - kappa sat(...),
    # whatever r is, so it is the same as for leaders without input
    top = Topology.random(6, 3, 0.4, np.random.default_rng(2))

    def run(ref_input):
        sw = Swarm(
            agents=LinearAgents(A2, [0.0, 1.0]),
            leaders=Leaders([[0.0, 1.0], [0.0, 0.0]], B=[0.0, 1.0], reference=ref_input),
            topology=top,
            controller=SlidingModeLaw(K=2.0, eta=0.1, C=[1.0, 1.0], adaptive=False),
            reference=ReferenceEstimator(kappa=2.0, boundary_layer=0.05, drift=True),
            q=0.9,
            x0=Uniform(-1.0, 1.0),
            x0_leaders=[[1.0, 0.5], [2.0, 0.5], [1.5, 0.5]],
        )
        return simulate(sw, 8.0, 1e-3, seed=1)

    moving, plain = run(Sinusoid(0.5, 1.0)), run(None)
    assert np.abs(moving.x_leaders - plain.x_leaders).max() > 0.5  # the input matters
    err_moving = moving.yhat - moving.ref
    np.testing.assert_allclose(err_moving, plain.yhat - plain.ref, atol=1e-8)
    late = moving.t >= 4.0
    assert np.abs(err_moving[late]).max() <= 1e-2
    # the sliding-mode law, told the same input, keeps the followers near the target
    assert np.abs(moving.e[-1]).max() <= 0.1


def test_same_seed_same_bits_and_batches_split():
    """Realization r is the same whatever batch it runs in (noise, sensors, packet loss)."""
    sw = _trigger_swarm(Periodic())
    kw = {
        "sigma": 0.05,
        "sensor_noise": SensorNoise(0.01),
        "links": LinkModel(packet_loss=0.2),
        "reference": ReferenceEstimator(kappa=2.0),
        "fault": ActuatorFault(rho=Uniform(0.8, 1.0), bias=Normal(0.0, 0.1)),
        "disturbance": Disturbance(Sinusoid(0.1, 0.5)),
        "delay": ConstantDelay(0.02),
    }
    sw = Swarm(**{**sw.__dict__, **kw})
    a = simulate(sw, 1.0, 1e-3, seed=9, n_realizations=3)
    b = simulate(sw, 1.0, 1e-3, seed=9, n_realizations=3)
    from fomas.sim import realization_seeds

    c = simulate(sw, 1.0, 1e-3, seeds=realization_seeds(9, 1, start=2))
    assert np.array_equal(a.x, b.x)
    assert np.array_equal(a.x[:, 2], c.x[:, 0])
    assert not np.array_equal(a.x[:, 0], a.x[:, 1])


_RESULT_FIELDS = ("x", "x_leaders", "yhat", "s", "u_raw", "u_sat", "event_step", "event_follower")


def _bits(a, b):
    """Same shapes and the same bytes, field by field (``est`` when both have it)."""
    for f in (*_RESULT_FIELDS, "est"):
        x, y = getattr(a, f), getattr(b, f)
        if x is None and y is None:
            continue
        assert x.shape == y.shape, f
        assert x.tobytes() == y.tobytes(), f


def _compiled_cases():
    top = Topology.random(7, 3, 0.3, np.random.default_rng(4))
    base = Swarm(
        agents=LinearAgents([[0.0, 1.0], [-2.5, -0.6]], [0.0, 1.0]),
        leaders=Leaders([[0.0, 1.0], [-1.2, -0.25]]),
        topology=top,
        controller=PlainLaw(K=2.5, C=[1.0, 0.3]),
        q=0.85,
        reference=ReferenceEstimator(kappa=2.0, boundary_layer=0.01),
        trigger=Eq4Trigger(delta=0.015),
        fault=ActuatorFault(rho=Uniform(0.8, 1.0), bias=Normal(0.0, 0.05)),
        saturation=Saturation.symmetric(1.2),
        delay=ConstantDelay(0.05),
        disturbance=Disturbance(Sinusoid(0.08, 0.3)),
        sigma=0.04,
        x0=Uniform(-1.5, 1.5),
        x0_leaders=Uniform(1.0, 2.5),
    )
    smc = SlidingModeLaw(K=2.5, eta=0.1, C=[1.0, 1.0], gamma_rho=0.5)
    return {
        "plain-eq4-delay-noise": base,
        "smc-adaptive": replace(base, controller=smc),
        "smc-plain-sign-drift": replace(
            base,
            controller=SlidingModeLaw(K=2.0, C=[0.5, 1.0], adaptive=False, boundary_layer=0.0),
            reference=ReferenceEstimator(kappa=2.0, drift=True),
            trigger=Periodic(),
            delay=None,
        ),
        "ideal-theorem3-dwell-sensors": replace(
            base,
            reference=IdealReference(),
            trigger=Theorem3Trigger(mu=0.05, delta=1e-4, dwell=0.01),
            sensor_noise=SensorNoise(0.01),
            gps_spoofing=(GPSSpoofing(agents=(0, 3), bias=0.2, drift=0.05, onset=0.2),),
        ),
        "three-states-theorem3": replace(
            base,
            agents=LinearAgents([[0, 1, 0], [0, 0, 1], [-1, -2, -1.5]], [0, 0, 1]),
            leaders=Leaders([[0, 1, 0], [0, 0, 1], [-0.5, -1, -1]]),
            controller=SlidingModeLaw(K=2.0, C=[1.0, 1.0, 0.5]),
            trigger=Theorem3Trigger(mu=0.02, delta=1e-4),
            x0=Uniform(-0.5, 0.5),
            x0_leaders=Uniform(0.2, 0.6),
        ),
        "three-states-eq4": replace(
            base,
            agents=LinearAgents([[0, 1, 0], [0, 0, 1], [-1, -2, -1.5]], [0, 0, 1]),
            leaders=Leaders([[0, 1, 0], [0, 0, 1], [-0.5, -1, -1]]),
            controller=PlainLaw(K=2.0, C=[1.0, 1.0, 0.5]),
            x0=Uniform(-0.5, 0.5),
            x0_leaders=Uniform(0.2, 0.6),
        ),
        "periodic-per-follower-delay-onsets": replace(
            base,
            controller=smc,
            trigger=Periodic(period=0.01),
            delay=ConstantDelay(np.linspace(0.02, 0.1, 7)),
            saturation=Saturation(-0.7, 1.1),
            fault=ActuatorFault(
                rho=Uniform(0.5, 0.9),
                bias=0.1,
                rho_onset=0.2,
                bias_onset=0.3,
                bias_signal=Sinusoid(1.0, 2.0),
            ),
            sigma=np.r_[np.zeros(3), np.full(4, 0.05)][:, None] * np.ones((7, 2)),
        ),
    }


def _more_cases():
    """Configurations beyond the common one: links, a leader input, the linear laws, a
    varying delay, Theorem 1's term, the state-dependent fault, an input-channel
    disturbance, per-agent dynamics."""
    base = _compiled_cases()["plain-eq4-delay-noise"]
    smc = _compiled_cases()["smc-adaptive"]
    e0 = base.topology.edges[0][:2]
    links = LinkModel(
        packet_loss=0.2, delay=0.01, false_data=(FalseData(links=(e0,), value=0.3, onset=0.1),)
    )
    A = np.stack([[[0.0, 1.0], [-2.0 - 0.1 * i, -0.6]] for i in range(7)])
    return {
        "links-loss-fdi-delay": replace(smc, links=links),
        "leader-input": replace(
            smc,
            leaders=Leaders([[0.0, 1.0], [-1.2, -0.25]], [0.0, 1.0], Sinusoid(0.5, 1.0)),
            reference=ReferenceEstimator(kappa=2.0, drift=True),
        ),
        "protocol": replace(
            base, controller=LinearProtocol(K=[[1.0, 1.5]]), reference=IdealReference()
        ),
        "saturated-linear": replace(
            base, controller=SaturatedLinearLaw(K=[[1.0, 1.0]], u_min=-0.8, u_max=0.9)
        ),
        "varying-delay": replace(smc, delay=VaryingDelay.sinusoid(0.05, 0.02, 3.0)),
        "theorem1-H": replace(smc, controller=replace(smc.controller, H=1.5)),
        "delta-fault": replace(
            base, fault=ActuatorFault(rho=0.9, bias=0.05, Delta=[[0.1, -0.2]], Delta_onset=0.2)
        ),
        "input-disturbance": replace(
            base, disturbance=Disturbance(Sinusoid(0.1, 2.0), channel="input")
        ),
        "per-agent-A": replace(base, agents=LinearAgents(A, [0.0, 1.0])),
    }


_REFERENCE = Path(__file__).parent / "data" / "engine_reference.npz"


@pytest.mark.parametrize("case", [*_compiled_cases(), *_more_cases()])
def test_same_results_as_recorded_and_in_any_batch(case):
    """Every configuration against the results recorded before the engine became a
    composition of parts (then a numpy path and a compiled one, equal to each other):
    the composed step reproduced them bit for bit when it was written; here to 1e-12,
    so that another numpy's last bits cannot fail the suite. A realization alone gives
    the same bits as inside a batch (600 steps: the compressed history)."""
    from fomas.sim import realization_seeds

    sw = {**_compiled_cases(), **_more_cases()}[case]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FomasWarning)
        res = simulate(sw, 0.6, 1e-3, seed=5, n_realizations=3)
        alone = simulate(sw, 0.6, 1e-3, seeds=realization_seeds(5, 1, start=2))
    ref = np.load(_REFERENCE)
    for f, got in (("x", res.x), ("u_sat", res.u_sat), ("yhat", res.yhat), ("est", res.est)):
        if got is None:
            assert f"{case}/{f}" not in ref.files
            continue
        np.testing.assert_allclose(got[::50], ref[f"{case}/{f}"], rtol=1e-12, atol=1e-12)
    assert np.array_equal(res.events_per_follower(), ref[f"{case}/events"])
    assert res.event_step.sum() == ref[f"{case}/event_step_sum"][0]
    assert res.event_step.size > 0
    sel = res.event_realization == 2
    for f in _RESULT_FIELDS[:6]:
        assert getattr(res, f)[:, 2].tobytes() == getattr(alone, f)[:, 0].tobytes(), f
    assert np.array_equal(res.event_step[sel], alone.event_step)
    assert np.array_equal(res.event_follower[sel], alone.event_follower)
    if res.est is not None:
        assert res.est[:, 2].tobytes() == alone.est[:, 0].tobytes()


def test_readable_python_run_is_the_same_source():
    """``NUMBA_DISABLE_JIT=1`` runs the same kernels as plain Python: same bits."""
    import subprocess
    import sys

    code = (
        "import sys, warnings, numpy as np\n"
        f"sys.path.insert(0, {str(Path(__file__).parent)!r})\n"
        "from test_engine import _compiled_cases\n"
        "from fomas.sim import simulate\n"
        "warnings.simplefilter('ignore')\n"
        "res = simulate(_compiled_cases()['smc-adaptive'], 0.02, 1e-3, seed=5, n_realizations=2)\n"
        "parts = [res.x.ravel(), res.u_sat.ravel(), res.est.ravel()]\n"
        "np.save(sys.argv[1], np.concatenate(parts))\n"
    )
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        out = {}
        for jit in ("0", "1"):
            f = Path(d) / f"jit{jit}.npy"
            env = {**__import__("os").environ, "NUMBA_DISABLE_JIT": jit}
            r = subprocess.run(
                [sys.executable, "-c", code, str(f)],
                env=env,
                capture_output=True,
                text=True,
                timeout=600,
            )
            assert r.returncode == 0, r.stderr[-2000:]
            out[jit] = np.load(f)
    assert out["0"].tobytes() == out["1"].tobytes()


@pytest.mark.parametrize("method", ["pece", "trap"])
def test_history_layouts_same_bits(method, monkeypatch):
    """Regrouped history columns (a batch's interleaved orders made contiguous) and noise
    sums computed a block of steps ahead give the bits of the plain per-step layout."""
    import fomas.fractional.stepper as stepper
    from fomas.sim import realization_seeds

    sw = _compiled_cases()["smc-adaptive"]
    sw = replace(sw, sigma=np.r_[np.zeros(3), np.full(4, 0.05)][:, None] * np.ones((7, 2)))
    runs = []
    for min_states, block in ((10**9, 1), (0, 64), (0, 7)):
        monkeypatch.setattr(stepper, "GROUPED_MIN_STATES", min_states)
        monkeypatch.setattr(stepper, "NOISE_BLOCK_STEPS", block)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FomasWarning)
            runs.append(simulate(sw, 0.6, 1e-3, seeds=realization_seeds(5, 3), method=method))
    for r in runs[1:]:
        _bits(runs[0], r)


def test_packed_events_unpack_in_logging_order():
    from fomas.results import unpack_events as _unpack_events

    rng = np.random.default_rng(2)
    R, N = 3, 5
    steps = [0, 4, 5, 9, 12]
    flags = [rng.random((R, N)) < 0.4 for _ in steps]
    want = [np.nonzero(f) for f in flags]
    for chunk in (1, 2, 1024):
        s_, r_, f_ = _unpack_events(steps, [np.packbits(f) for f in flags], R, N, chunk=chunk)
        # compact: steps int32, realization and follower int16 (they hold 32767)
        assert (s_.dtype, r_.dtype, f_.dtype) == (np.int32, np.int16, np.int16)
        assert np.array_equal(
            s_, np.concatenate([np.full(w[0].size, k) for k, w in zip(steps, want, strict=True)])
        )
        assert np.array_equal(r_, np.concatenate([w[0] for w in want]))
        assert np.array_equal(f_, np.concatenate([w[1] for w in want]))


def test_event_index_types_grow_with_the_swarm():
    from fomas.results import unpack_events as _unpack_events

    R, N = 2, 40_000  # followers beyond int16
    flags = np.zeros((R, N), dtype=bool)
    flags[1, 39_999] = flags[0, 3] = True
    s_, r_, f_ = _unpack_events([2**31 + 5], [np.packbits(flags)], R, N)
    assert (s_.dtype, r_.dtype, f_.dtype) == (np.int64, np.int16, np.int32)
    assert s_.tolist() == [2**31 + 5] * 2
    assert r_.tolist() == [0, 1]
    assert f_.tolist() == [3, 39_999]
    empty = _unpack_events([], [], R, N)
    assert [a.size for a in empty] == [0, 0, 0]
    # one realization: zeros that take no memory, and cannot be written by mistake
    one = np.zeros((1, 3), dtype=bool)
    one[0, 1] = True
    s_, r_, f_ = _unpack_events([0, 7], [np.packbits(one)] * 2, 1, 3)
    assert r_.tolist() == [0, 0]
    assert r_.strides == (0,)
    assert not r_.flags.writeable


def test_bad_input_named_before_stepping():
    top = Topology.ring(4, 3)
    good = {
        "agents": LinearAgents(A2, [0.0, 1.0]),
        "leaders": Leaders([[0.0, 1.0], [-1.0, -0.2]]),
        "topology": top,
        "controller": PlainLaw(K=2.5, C=[1.0, 0.0]),
    }
    with pytest.raises(InputError, match=r"C B invertible"):
        simulate(Swarm(**{**good, "controller": SlidingModeLaw(C=[1.0, 0.0])}), 1.0, 1e-2)
    with pytest.raises(InputError, match=r"`q` must be in \(0, 1\]"):
        simulate(Swarm(**{**good, "q": 1.5}), 1.0, 1e-2)
    with pytest.raises(InputError, match=r"`C` must have shape"):
        simulate(Swarm(**{**good, "controller": PlainLaw(C=[1.0, 0.0, 0.0])}), 1.0, 1e-2)
    with pytest.raises(InputError, match=r"`sigma` > 0 needs q > 1/2"):
        simulate(Swarm(**{**good, "q": 0.4, "sigma": 0.1}), 1.0, 1e-2)
    with pytest.raises(InputError, match=r"leaders have 3 states"):
        simulate(Swarm(**{**good, "leaders": Leaders(np.eye(3))}), 1.0, 1e-2)
    with pytest.raises(InputError, match=r"`rho` \(actuator effectiveness\) must be in \[0, 1\]"):
        ActuatorFault(rho=1.2)
    with pytest.raises(InputError, match=r"`u_min` must be <= `u_max`"):
        Saturation(1.0, -1.0)
    with pytest.raises(InputError, match=r"Assumption 3|theta"):
        simulate(Swarm(**{**good, "delay": VaryingDelay.sinusoid(0.2, 0.1, 20.0)}), 1.0, 1e-2)
    with pytest.raises(InputError, match=r"reached by no leader"):
        Topology.from_edges(3, 1, [(3, 0), (0, 1)])
    with pytest.raises(InputError, match=r"x0"):
        simulate(Swarm(**{**good, "x0": np.zeros((5, 2))}), 1.0, 1e-2)
    # shapes that fit no axis are named before stepping
    with pytest.raises(InputError, match=r"`sigma` of shape \(3,\) does not fit"):
        simulate(Swarm(**{**good, "sigma": [0.1, 0.1, 0.1]}), 1.0, 1e-2)
    with pytest.raises(InputError, match=r"`links.packet_loss` of shape \(2,\)"):
        simulate(Swarm(**{**good, "links": LinkModel(packet_loss=[0.1, 0.2])}), 1.0, 1e-2)
    with pytest.raises(InputError, match=r"`saturation.u_max` of shape \(2,\)"):
        simulate(Swarm(**{**good, "saturation": Saturation(-1.0, [1.0, 2.0])}), 1.0, 1e-2)
    dist = Disturbance(Sinusoid([0.1, 0.1, 0.1], 1.0))
    with pytest.raises(InputError, match=r"`disturbance` of shape \(3,\)"):
        simulate(Swarm(**{**good, "disturbance": dist}), 1.0, 1e-2)
    with pytest.raises(InputError, match=r"`x0` must give \(4, 2\) values"):
        simulate(Swarm(**{**good, "x0": Uniform([0.0] * 3, [1.0] * 3)}), 1.0, 1e-2)
    with pytest.raises(InputError, match=r"`divergence_limit` must be a number > 0"):
        simulate(Swarm(**{**good, "divergence_limit": -1.0}), 1.0, 1e-2)
    with pytest.raises(InputError, match=r"initial state is already beyond `divergence_limit`"):
        simulate(Swarm(**{**good, "x0": 1e7}), 1.0, 1e-2)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        simulate(Swarm(**good), 0.1, 1e-2)  # periodic trigger: no Lemma 5 warning


def test_theorem1_term_without_delay_and_delays_longer_than_the_run():
    base = {"saturation": Saturation()}
    h0 = simulate(_smc_swarm(**base), 1.0, 1e-2)
    sw_h = _smc_swarm(**base, controller=replace(_smc_swarm().controller, H=2.0))
    h2 = simulate(sw_h, 1.0, 1e-2)
    assert np.abs(h2.x - h0.x).max() > 1e-3  # -H s(t) acts with no delay (tau = 0)
    tau0 = simulate(replace(sw_h, delay=ConstantDelay(0.0)), 1.0, 1e-2)
    np.testing.assert_allclose(tau0.x, h2.x, rtol=0, atol=1e-12)
    # a delay longer than the run: the input never arrives, and the ring stays small
    with pytest.warns(FomasWarning, match="no control input arrives during the run"):
        late = simulate(_smc_swarm(delay=ConstantDelay(1e3)), 0.05, 1e-2)
    assert late.status == "ok"
    assert not late.u_sat.any()


def test_divergence_stops_with_a_diagnostic():
    sw = _trigger_swarm(Periodic())
    sw = Swarm(**{**sw.__dict__, "controller": PlainLaw(K=-50.0, C=[1.0, 0.0])})
    sw = Swarm(**{**sw.__dict__, "saturation": Saturation(), "divergence_limit": 1e3})
    r = simulate(sw, 20.0, 1e-3)
    assert r.status == "diverged"
    assert "diverged at t =" in r.message
    assert r.t.size < 20_001
    assert r.x.shape[0] == r.t.size


def test_the_incoming_edges_are_scipys_compressed_rows():
    """The followers' incoming edges, compressed without scipy.sparse (which a warm
    ``fomas run`` then never imports): the same row pointers, edge numbers, weights and
    row sums, to the bit, as ``scipy.sparse.csr_matrix`` gives."""
    import scipy.sparse as sp

    from fomas.sim.loop import _incoming

    rng = np.random.default_rng(4)
    for _ in range(300):
        N, E = int(rng.integers(1, 40)), int(rng.integers(0, 200))
        w = rng.normal(size=E) * (rng.random(E) > 0.1)  # with zeros, and -0.0
        edges = np.column_stack([rng.integers(0, N + 4, E), rng.integers(0, N, E), w])
        S = sp.csr_matrix((edges[:, 2], (edges[:, 1].astype(np.int64), np.arange(E))), (N, E))
        want = (
            S.indptr.astype(np.int64), S.indices.astype(np.int64), S.data.astype(float),
            np.asarray(S.sum(axis=1), float).reshape(N),
        )  # fmt: skip
        for got, ref in zip(_incoming(edges.reshape(E, 3), N), want, strict=True):
            assert got.dtype == ref.dtype
            assert got.tobytes() == ref.tobytes()


def test_the_sliding_mode_law_binds_one_step_adaptive_or_not():
    """Without ``adaptive`` the law has no states and its rates are never called: its
    compiled step is the adaptive law's (the paper's baselines compile it once), and
    the run is the one without rates."""
    from fomas.seeds import realization_seeds
    from fomas.sim.loop import Run

    sw = _compiled_cases()["smc-adaptive"]
    fixed = replace(sw, controller=replace(sw.controller, adaptive=False))
    solver = ("pece", "auto", "none", 1e-12)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FomasWarning)  # (the eq. 4 trigger's Lemma 5)
        binds = [Run(s, 1e-3, 10, realization_seeds(3, 1), solver)._bind for s in (sw, fixed)]
        res = simulate(fixed, 0.05, 1e-3, seed=3)
    assert binds[0] == binds[1]
    assert res.est is None
    assert res.status == "ok"
