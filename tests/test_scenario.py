"""Scenario files reach every part of the engine, and refuse bad input by its key path."""

import re
import warnings

import numpy as np
import pytest

from fomas.agents import Sinusoid, Step, Sum
from fomas.errors import ConfigError
from fomas.fractional import VaryingDelay
from fomas.scenario import Scenario, load

FULL = {
    "scenario": {"name": "full", "kind": "surveillance"},
    "simulation": {"q": 0.9, "t_end": 0.2, "h": 0.01, "seed": 3, "divergence_limit": 1e4},
    "network": {"followers": 4, "leaders": 3, "kind": "ring"},
    "agents": {"model": "double-integrator", "dim": 2, "damping": 0.1, "x0": {"uniform": [-1, 1]}},
    "leaders": {
        "B": [[0, 0], [0, 0], [1, 0], [0, 1]],
        "reference": {"kind": "sinusoid", "amplitude": [0.0, 0.2], "omega": 0.5},
        "x0": {"uniform": [1, 2]},
    },
    "controller": {"law": "smc", "C": [[1, 0, 1, 0], [0, 1, 0, 1]], "K": 2.0, "H": 0.5},
    "reference": {"kind": "estimator", "kappa": 1.0, "drift": True},
    "trigger": {"kind": "theorem3", "mu": 0.01, "delta": 1e-3, "dwell": 0.02},
    "fault": {
        "rho": {"uniform": [0.7, 1.0]},
        "rho_onset": 0.1,
        "bias": 0.1,
        "bias_onset": 0.05,
        "bias_signal": {"kind": "step", "value": 2.0, "t0": 0.1},
        "Delta": [[0.1, 0, 0, 0], [0, 0.1, 0, 0]],
        "Delta_onset": 0.1,
    },
    "saturation": {"u_min": [-1.0, -2.0], "u_max": [1.0, 2.0]},
    "delay": {"kind": "sinusoid", "mean": 0.05, "amplitude": 0.01, "omega": 2.0},
    "disturbance": {
        "kind": "sum",
        "terms": [
            {"kind": "sinusoid", "amplitude": 0.1, "omega": 0.5},
            {"kind": "step", "value": 0.05, "t0": 0.1},
        ],
        "channel": "input",
    },
    "noise": {"sigma": 0.01, "sensor_std": [0.01, 0.01, 0.0, 0.0]},
    "gps_spoofing": [{"agents": [1], "bias": [0.5, 0.0], "drift": 0.1, "onset": 0.1}],
    "links": {
        "packet_loss": 0.1,
        "delay": 0.02,
        "false_data": [{"links": [[0, 1]], "value": 0.3, "onset": 0.1}],
    },
}


def _full(**changes):
    import copy

    d = copy.deepcopy(FULL)
    for key, value in changes.items():
        table, k = key.split("__")
        d[table][k] = value
    return Scenario(d, "full.toml", "")


def test_every_part_reaches_the_swarm():
    sw = _full().swarm()
    assert sw.agents.n == 4
    assert sw.agents.m == 2
    assert sw.topology.n_followers == 4
    assert sw.topology.n_leaders == 3
    assert isinstance(sw.leaders.reference, Sinusoid)
    assert sw.controller.H == 0.5
    assert sw.reference.drift
    assert sw.trigger.dwell == 0.02
    assert sw.fault.rho_onset == 0.1
    assert isinstance(sw.fault.bias_signal, Step)
    assert sw.fault.Delta.shape == (2, 4)
    assert sw.saturation.u_max.tolist() == [1.0, 2.0]
    assert isinstance(sw.delay, VaryingDelay)
    assert sw.delay.tau_max == pytest.approx(0.06)
    assert isinstance(sw.disturbance.signal, Sum)
    assert sw.disturbance.channel == "input"
    assert sw.sensor_noise.std.tolist() == [0.01, 0.01, 0.0, 0.0]
    assert sw.gps_spoofing[0].agents == (1,)
    assert sw.links.packet_loss == 0.1
    assert sw.links.false_data[0].links == ((0, 1),)
    assert sw.divergence_limit == 1e4


def test_the_full_scenario_runs_and_draws_from_its_seed():
    import warnings

    from fomas.sim import simulate

    sc = _full()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a = simulate(sc.swarm(), 0.2, 0.01, seed=3)
        b = simulate(_full().swarm(), 0.2, 0.01, seed=3)
    assert a.status == "ok"
    assert np.array_equal(a.x, b.x)
    # the graph is drawn from the file's seed: the same edges every time
    assert sc.swarm().topology.edges == _full().swarm().topology.edges


def test_k_nearest_graph_from_the_seed():
    a = _full(network__kind="k-nearest", network__k=2, links__false_data=[]).swarm()
    b = _full(network__kind="k-nearest", network__k=2, links__false_data=[]).swarm()
    assert a.topology.edges == b.topology.edges
    assert a.topology.unreached_followers() == []
    with pytest.raises(ConfigError, match=r"missing key `network.k`"):
        _full(network__kind="k-nearest").swarm()


def test_explicit_weights_and_edges():
    sc = _full(
        network__kind="edges",
        network__edges=[[4, 0], [5, 1], [6, 2], [0, 3, 0.5], [1, 3], [0, 1]],
        network__alpha=[[1, 0, 0], [0, 1, 0], [0, 0, 1], [0.4, 0.6, 0.0]],
    )
    sw = sc.swarm()
    assert len(sw.topology.edges) == 6
    assert sw.alpha[3] == [0.4, 0.6, 0.0]
    bad = _full(network__alpha=[[1, 0, 0]] * 3 + [[0.5, 0.6, 0.0]])  # a row sums to 1.1
    with pytest.raises(ConfigError, match=r"full.toml: the assembled swarm: .*sum"):
        bad.swarm()


@pytest.mark.parametrize(
    ("sets", "match"),
    [
        (["gps_spoofing.0.onset=0.5"], None),
        (["links.false_data.0.value=0.2"], None),
        (["disturbance.terms.1.t0=0.3"], None),
        (["gps_spoofing.3.onset=0.5"], r"`gps_spoofing` has indices 0\.\.0, got '3'"),
        (["controller.K.0=3"], r"`controller.K` is a value, not a table"),
        (["controller.eta.x=3"], r"`controller.eta` = \{'x': 3\}: must be a finite number"),
        (["trigger.period=0.1"], r"`trigger.period`.*kind = 'theorem3' does not use it"),
        (['trigger={ kind = "periodic", period = 0.1 }'], None),
        (["trigger=3"], r"a whole table takes an inline table"),
        (["saturation.limit=2.0"], r"give either `limit` or `u_min`/`u_max`"),
        (["simulation.seed=-1"], r"`simulation.seed` = -1: must be in \[0, 2\*\*63 - 1"),
        (["simulation.t_end=0.205"], r"must be a whole number of steps h = 0.01"),
        (["gps_spoofing.0.agents=[1.7]"], r"must be a list of integer indices"),
        (["links.packet_los=0.1"], r"unknown key `links.packet_los`; did you mean `packet_loss`"),
        (["links.false_data.0.valeu=1"], r"unknown key `links.false_data.0.valeu`"),
        (["disturbance.terms.0.omga=1"], r"`disturbance.terms.0.omga` for a 'sinusoid' signal"),
        (["leaders.reference={ kind = 'ramp' }"], r"`leaders.reference`.*kind one of"),
        (["agents.A=[[0.0]]"], r"`agents.A`.*model = 'double-integrator' does not use it"),
        (["network.kind='edges'"], r"missing key `network.edges`"),
        (["fault.rho=1.5"], r"\[fault\]: `rho` \(actuator effectiveness\) must be in \[0, 1\]"),
        (["fault.rho=2"], r"must be in \[0, 1\], got 2\.0$"),
        (["simulation.t_end=-1"], r"`simulation\.t_end` = -1: must be > 0 s"),
        (["simulation.h=0"], r"`simulation\.h` = 0: must be > 0 s"),
        (["simulation.q=1.5"], r"`simulation\.q` = 1\.5: must be in \(0, 1\]"),
        (["simulation.save_every=0"], r"`simulation\.save_every` = 0: must be at least 1"),
        (["noise.sigma=[0.1, -0.1]"], r"`noise\.sigma` = \[0\.1, -0\.1\]: must be >= 0"),
        (["agents.x0={ uniform = [2.0, 1.0] }"], r"`agents\.x0` = \{'uniform'.*`low` must be <="),
        (["fault.bias={ normal = [0.0, -1.0] }"], r"`fault\.bias` = \{'normal'.*`std` must be"),
        (["network.followers=0"], r"`network\.followers` = 0: must be at least 1"),
        (["network.leaders=0"], r"`network\.leaders` = 0: must be at least 1"),
        (["delay.amplitude=0.5"], r"\[delay\]: `amplitude` must be <= `mean`"),
        (["links.packet_loss=1.0"], r"\[links\]: `packet_loss` must be a probability"),
        (["simulation.q=0.4"], r"`sigma` > 0 needs q > 1/2"),
        (["simulation.start='exact'"], r"`simulation.start` = 'exact'.*one of"),
        (["simulation.history_tol=0.1"], r"`simulation.history_tol` = 0.1: must be in \[1e-15"),
        (["simulation.method='gl'", "simulation.start='lubich'"], r"`simulation.start` = 'lubich'"),
    ],
)
def test_overrides_are_validated(sets, match):
    if match is None:
        _full().with_overrides(sets).swarm()
        return
    with pytest.raises(ConfigError, match=match):
        _full().with_overrides(sets).swarm()


@pytest.mark.parametrize(
    "sets",
    [
        ['controller={ law = "mpc", horizon = -1.0 }'],
        ['controller={ law = "smc", eta = -1.0 }'],
        ["reference.kappa=-1"],
    ],
)
def test_a_part_refused_names_the_file_once(sets):
    # the part's error is named by its table, not prefixed again by the memory check
    with pytest.raises(ConfigError) as info:
        load("example2").with_overrides(sets).swarm()
    msg = str(info.value)
    assert msg.count("example2.toml") == 1
    assert re.match(r"example2\.toml \(with --set\): \[(controller|reference)\]: ", msg)


def test_keys_a_kind_would_ignore_are_refused():
    sc = load("example2")  # the plain law u = -K C e
    with pytest.raises(ConfigError, match=r"`controller.eta` = 0.5: law = 'plain' does not use"):
        sc.with_overrides(["controller.eta=0.5"])
    with pytest.raises(ConfigError, match=r"`reference.kappa` = 1.0: kind = 'ideal' does not"):
        sc.with_overrides(['reference={ kind = "ideal", kappa = 1.0 }'])
    with pytest.raises(ConfigError, match=r"has no entries"):
        sc.with_overrides(["gps_spoofing.0.onset=1.0"])
    ideal = sc.with_overrides(['reference={ kind = "ideal" }'])
    assert ideal.data["reference"] == {"kind": "ideal"}


def test_override_values_land():
    sc = _full().with_overrides(["gps_spoofing.0.onset=0.5", "disturbance.terms.1.t0=0.3"])
    assert sc.data["gps_spoofing"][0]["onset"] == 0.5
    assert sc.data["disturbance"]["terms"][1]["t0"] == 0.3
    sw = sc.swarm()
    assert sw.gps_spoofing[0].onset == 0.5
    assert sw.disturbance.signal.terms[1].t0 == 0.3


def test_toml_errors_have_line_numbers(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text("[simulation]\nq = 0.9\nt_end = = 2\n")
    with pytest.raises(ConfigError, match=re.escape(str(f)) + r": not valid TOML: .*line 3"):
        load(str(f))


@pytest.mark.parametrize("name", ["surveillance-2d", "surveillance-3d", "platoon", "large"])
def test_shipped_application_scenarios_build(name):
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sw = load(name).swarm()
    if name == "platoon":
        # the two-way chain between lead and tail interpolates the two linearly
        alpha = sw.topology.containment_weights()
        np.testing.assert_allclose(alpha[:, 0], [6 / 7, 5 / 7, 4 / 7, 3 / 7, 2 / 7, 1 / 7])
    if name.startswith("surveillance"):
        assert sw.gps_spoofing
        assert sw.sensor_noise is not None
    if name == "large":
        assert sw.N >= 100


@pytest.mark.parametrize(
    ("method", "start", "ran"),
    [("pece", "auto", "none"), ("pece", "lubich", "lubich"), ("trap", "auto", "lubich"),
     ("rect", "none", "none")],
)  # fmt: skip
def test_the_stepper_is_chosen_in_the_file_and_recorded(method, start, ran):
    """`simulation.method`, `history` and `start` reach the stepper; the dataset says what ran."""
    from fomas.scenario.run import run

    sc = _full().with_overrides(
        [f"simulation.method='{method}'", f"simulation.start='{start}'", "simulation.t_end=0.1"]
    )
    ds, _ = run(sc)
    assert (ds.attrs["method"], ds.attrs["start"], ds.attrs["history"]) == (method, ran, "direct")
    assert ds.attrs["history_tol"] == 1e-12


def test_history_tolerance_reaches_the_stepper():
    """`simulation.history_tol` sets the compressed memory's tolerance: fewer modes, results
    within about that tolerance of the default's."""
    from fomas.errors import FomasWarning
    from fomas.scenario.run import run

    sets = ["simulation.t_end=2", "simulation.history='soe'"]
    with pytest.warns(FomasWarning, match="Lemma 5"):  # example2's C = [1 0]
        a, _ = run(load("example2").with_overrides(sets))
    with pytest.warns(FomasWarning, match="Lemma 5"):
        b, _ = run(load("example2").with_overrides([*sets, "simulation.history_tol=1e-9"]))
    assert b.attrs["history_tol"] == 1e-9
    d = float(np.abs(a.x - b.x).max())
    assert 0 < d < 1e-8


def test_a_per_follower_delta_must_have_one_matrix_per_follower():
    # 2 matrices for 18 followers: the compiled fault would read past the array
    from fomas.errors import ConfigError
    from fomas.scenario import load

    sc = load("example2").with_overrides(["fault.Delta=[[[0.1, 0.0]], [[0.2, 0.0]]]"])
    ok = "[" + ", ".join(["[[0.1, 0.0]]"] * 18) + "]"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # Lemma 5's warning on example2's trigger
        with pytest.raises(ConfigError, match=r"\(N, m, n\) = \(18, 1, 2\) one per follower"):
            sc.swarm()
        load("example2").with_overrides([f"fault.Delta={ok}"]).swarm()
