"""What any controller can reach (fomas.bound, SPEC §9): the LP lower bound."""

import json

import numpy as np
import pytest

import fomas.bound as fb
from fomas.bound import bound_claims, reach
from fomas.cli import main
from fomas.paper.baselines import baseline_overrides
from fomas.scenario import load
from fomas.scenario.run import run

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")

QUIET = ["delay.tau=0", "noise.sigma=0"]


def _max_err(ds, t0):
    """Each follower's ``max_{t >= t0} ||e_i(t)||_inf`` of a run."""
    e = ds["e"].transpose("time", "follower", "state").values
    keep = ds["time"].values >= t0 - 1e-9
    return np.abs(e[keep]).max(axis=(0, 2))


def test_example2_matches_the_independent_lp():
    # the LP (piecewise-linear input on 0.05 s, product trapezoid) on the same
    # draws: every follower above 0.02, mean 0.069, from 0.055 to 0.088
    b = reach(load("example2").with_overrides(QUIET), t0=5.0, swarm=False, hull=False)
    assert b.bounds.shape == (18,)
    assert (b.bounds > 0.02).all()
    assert b.bounds.mean() == pytest.approx(0.069, rel=0.05)
    assert b.bounds.min() == pytest.approx(0.055, rel=0.05)
    assert b.bounds.max() == pytest.approx(0.088, rel=0.05)


@pytest.fixture(scope="module")
def short():
    """Example 2 on [0, 8] s with the plant noise off, and its bounds from 4 s."""
    sc = load("example2").with_overrides(["simulation.t_end=8", "noise.sigma=0"])
    return sc, reach(sc, t0=4.0)


def test_no_simulated_controller_beats_the_bound(short):
    sc, b = short
    rows = baseline_overrides(sc)
    beaten = []
    for name, sets in rows.items():
        ds, res = run(sc.with_overrides(sets))
        assert res.status == "ok", name
        err = _max_err(ds, b.t0)
        assert err.shape == b.bounds.shape
        beaten += [(name, i) for i in np.flatnonzero(err < b.bounds * (1 - 1e-6))]
        assert (err > 1.05 * b.bounds).any(), f"{name}: suspiciously close to the bound"
    assert not beaten


def test_the_swarm_bound_split_by_duality_brackets_the_whole_program(short):
    _, b = short
    P = b.problem
    # small enough to be solved whole: the exact value
    assert b.swarm_mean_bound == b.swarm_mean_reached
    assert 0 < b.swarm_mean_bound <= b.bounds.mean() + 1e-9
    assert b.swarm_mean_bound >= b.bounds.mean() / 2
    # the split used for large swarms: a certified lower bound and a reached value
    sols = [fb._follower(P, i) for i in range(b.bounds.size)]
    lower, reached = fb._swarm(P, sols)
    assert lower <= b.swarm_mean_bound * (1 + 1e-7)
    assert reached >= b.swarm_mean_bound * (1 - 1e-7)
    # its budget is a count of programs, not a clock: no round after the first when it
    # holds fewer than one round's programs, and the first round's figures still bracket
    calls = []
    weighted = fb._weighted

    def counted(*args, **kw):
        calls.append(1)
        return weighted(*args, **kw)

    with pytest.MonkeyPatch.context() as m:
        m.setattr(fb, "_weighted", counted)
        m.setenv("FOMAS_FORK", "0")  # every program counted in this process
        first = fb._swarm(P, sols, rtol=0.0, max_solves=b.bounds.size - 1)
        assert len(calls) == b.bounds.size
        calls.clear()
        more = fb._swarm(P, sols, rtol=0.0, max_iter=2, max_solves=10**6)
        assert len(calls) == 3 * b.bounds.size
    assert first[0] <= b.swarm_mean_bound * (1 + 1e-7) <= first[1] * (1 + 2e-7)
    assert first[0] <= more[0] <= b.swarm_mean_bound * (1 + 1e-7)
    assert b.hull_bounds.shape == b.bounds.shape
    assert (b.hull_bounds >= 0).all()


def test_zero_where_the_target_is_reachable():
    # q = 1, no saturation, no delay, no unmatched disturbance, leaders at constant speed
    # (the followers' first row, so (A - A_L) x* is in the range of B): the input cancels
    # the initial error before t0, then a ramp holds the follower on its target
    sets = [
        "simulation.q=1",
        "simulation.t_end=6",
        "saturation={}",
        'disturbance={ kind = "none" }',
    ]
    rest = "leaders.A=[[0.0, 1.0], [0.0, 0.0]]"
    sc = load("example2").with_overrides([*QUIET, *sets, rest])
    assert reach(sc, t0=3.0, swarm=False, hull=False).bounds.max() < 1e-7
    # at rest with a velocity (x* = (p, v), v != 0, p fixed): no follower can hold it
    sc = load("example2").with_overrides([*QUIET, *sets, "leaders.A=[[0.0, 0.0], [0.0, 0.0]]"])
    assert reach(sc, t0=3.0, swarm=False, hull=False).bounds.min() > 0.1
    # the file's oscillating leaders: still reachable (on the grid times)
    sc = load("example2").with_overrides([*QUIET, *sets])
    assert reach(sc, t0=3.0, swarm=False, hull=False).bounds.max() < 1e-6


def test_the_bound_grows_with_the_initial_error():
    # leaders at rest at the origin, no bias or disturbance: the free error is the initial
    # error's memory alone, so scaling x0 scales it (the same draws: x0 = half (2 U - 1))
    base = ["simulation.t_end=8", 'disturbance={ kind = "none" }', "leaders.x0=0.0",
            "fault.bias=0.0", *QUIET]  # fmt: skip
    out = []
    for half in (0.5, 1.5, 3.0):
        sc = load("example2").with_overrides(
            [*base, f"agents.x0={{ uniform = [{-half}, {half}] }}"]
        )
        out.append(reach(sc, t0=4.0, swarm=False, hull=False).bounds)
    out = np.array(out)
    assert (np.diff(out, axis=0) >= -1e-9).all()
    assert out[-1].mean() > 2 * out[0].mean()


def test_halving_the_default_grid_moves_no_bound_by_2_percent():
    sc = load("example2").with_overrides([*QUIET, "simulation.t_end=10"])
    a = reach(sc, t0=5.0, swarm=False, hull=False)
    b = reach(sc, t0=5.0, grid_h=a.grid_h / 2, swarm=False, hull=False)
    assert a.grid_h == pytest.approx(0.05)
    assert np.abs(b.bounds / a.bounds - 1).max() <= 0.02


def test_the_claims_say_whose_failure(short):
    _, b = short
    by = {c["source"]: c for c in bound_claims(b)}
    # on [5, 8] s an input path keeps the mean error below 0.02 (the Euclidean norm too)
    assert by["abstract"]["reachable"] is True
    assert by["abstract"]["verdict"] == "the controller's"
    # but 0.02 from 5.2 s on is out of reach for some followers: no controller's failure
    t2 = by["table 2"]
    k = int(t2["measured"].split("infeasible for ")[1].split(" of ")[0])
    assert (k > 0) == (t2["reachable"] is False) == (t2["verdict"] == "no controller's")
    assert by["section 5"]["reachable"] is True  # every follower can end in the hull
    assert by["table 1"]["verdict"] == "the controller's"
    # a threshold below the swarm bound: unreachable, no controller's
    low = {c["source"]: c for c in bound_claims(b, threshold=b.swarm_mean_bound / 2, within=4.0)}
    assert low["abstract"]["reachable"] is False
    assert low["abstract"]["verdict"] == "no controller's"


def test_cli_bound_json_and_its_guard(tmp_path, capsys):
    out = tmp_path / "b.json"
    args = ["bound", "example2", "--set", "simulation.t_end=4", "--from", "2", "--json", str(out)]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "swarm mean error (the abstract's metric): at least" in text
    assert "noise floor (the plant noise the input delay of 250 steps leaves unanswered" in text
    doc = json.loads(out.read_text())
    assert {"t0", "t_end", "norm", "followers", "swarm_mean_bound", "claims"} <= set(doc)
    assert doc["noise_floor"]["times_in_window"] == 9  # [2, 4] s, every 0.25 s
    assert doc["noise_floor"]["swarm_mean_any_time"] == pytest.approx(0.0286, abs=1e-4)
    assert doc["norm"] == "inf"
    assert doc["t0"] == 2.0
    assert len(doc["followers"]) == 18
    assert {"id", "bound"} <= set(doc["followers"][0])
    assert main(args) == 2  # exists: --force needed
    assert main([*args, "--force", "--quiet"]) == 0
    foreign = tmp_path / "mine.json"
    foreign.write_text('{"my": "data"}')
    assert main([*args[:-1], str(foreign), "--force"]) == 2  # not fomas's: never replaced
    assert foreign.read_text() == '{"my": "data"}'
    assert main(["bound", "example2", "--from", "30"]) == 2  # beyond t_end, before any work


@pytest.mark.parametrize(
    ("opts", "msg"),
    [
        (["--from", "30"], "`--from` must be in [0, t_end) = [0, 20), got 30"),
        (["--from", "-1"], "`--from` must be in [0, t_end) = [0, 20), got -1"),
        (["--grid-h", "-1"], "`--grid-h` must be >= the run's step h = 0.001 s, got -1.0"),
        (["--grid-h", "nan"], "`--grid-h` must be >= the run's step h = 0.001 s, got nan"),
    ],
)
def test_bad_bound_options_are_refused_before_the_swarm_is_built(opts, msg, capsys):
    # the one error line, and none of the warnings building the swarm would print
    assert main(["bound", "example2", *opts]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"fomas: error: {msg}"]


def test_run_with_bound_names_whose_failure(tmp_path, capsys):
    out = tmp_path / "r"
    # without the plant noise (whose unanswered part alone rules the 0.02 out: see
    # tests/test_floor.py), on [5, 6] s an input path meets the abstract's 0.02; the
    # run's law does not
    sets = ["--set", "simulation.t_end=6", "--set", "noise.sigma=0"]
    assert main(["run", "example2", "--out", str(out), "--bound", *sets]) == 0
    printed = capsys.readouterr().out
    assert "the controller's failure: the smallest max of the mean" in printed
    summ = json.loads((out / "summary.json").read_text())
    abstract = next(c for c in summ["claims"] if c["source"] == "abstract")
    assert abstract["holds"] is False
    assert abstract["bound"]["verdict"] == "the controller's"
    assert all("bound" in c for c in summ["claims"])
    assert summ["bound"]["norm"] == "inf"


def test_compare_has_the_gap_to_bound_and_the_improvement(tmp_path, capsys):
    import csv

    out = tmp_path / "cmp"
    sets = ["--set", "simulation.t_end=8", "--set", "noise.sigma=0", "--from", "4"]
    assert main(["compare", "example2", "--out", str(out), "--quiet", *sets]) == 0
    doc = json.loads((out / "compare.json").read_text())
    assert doc["baseline"] == "scenario law"
    assert doc["bound"]["t0"] == 4.0
    bounds = np.array([f["bound"] for f in doc["bound"]["followers"]])
    for row in doc["rows"]:
        gaps = np.array(row["followers"]["gap"], dtype=float)
        err = np.array(row["followers"]["max_error"], dtype=float)
        assert np.allclose(gaps, err / bounds)
        assert (gaps >= 1 - 1e-6).all(), row["controller"]  # nobody beats the bound
        assert row["gap_to_bound"] == pytest.approx(gaps.mean())
        assert row["window_max_error"] == pytest.approx(err.max())
    by = {r["controller"]: r for r in doc["rows"]}
    assert by["scenario law"]["improvement_pct"] == 0.0
    base = np.mean(by["scenario law"]["followers"]["max_error"])
    prop = by["proposed (event-triggered)"]
    mine = np.mean(prop["followers"]["max_error"])
    assert prop["improvement_pct"] == pytest.approx(100 * (1 - mine / base))
    header = next(csv.reader((out / "compare.csv").open()))
    assert header[-3:] == ["window_max_error", "gap_to_bound", "improvement_pct"]
    assert "Gap to bound" in (out / "compare.md").read_text()
    assert "Gap to bound" in (out / "compare.tex").read_text()
    assert main(["compare", "example2", "--out", str(tmp_path / "x"), "--baseline", "nope"]) == 2
    assert "--baseline 'nope' is not a row" in capsys.readouterr().err


def test_the_free_run_keeps_the_scenarios_parts_and_their_compiled_loop():
    """The free response (input held at zero) is run with the scenario's own trigger,
    reference and sensors: the same states, to the bit, as the bare swarm's (ideal
    reference, periodic trigger, no sensor noise or spoofing), and, for a plain-law
    scenario, the same compiled step as the scenario's own run."""
    from fomas.seeds import realization_seeds
    from fomas.sim import simulate

    for name in ("example2", "surveillance-2d"):  # an estimator; spoofing and sensor noise
        sc = load(name).with_overrides(["simulation.t_end=0.5"])
        sim = sc.data["simulation"]
        first, bare = fb._free_swarms(sc.swarm())
        assert first.trigger == sc.swarm().trigger
        assert first.reference == sc.swarm().reference
        seeds = realization_seeds(int(sim["seed"]), 1)
        kw = {"seeds": seeds, "method": sim["method"], "save_every": 5}
        a = simulate(first, 0.5, float(sim["h"]), **kw)
        b = simulate(bare, 0.5, float(sim["h"]), **kw)
        assert a.status == b.status == "ok"
        np.testing.assert_array_equal(a.x, b.x)
        np.testing.assert_array_equal(a.x_leaders, b.x_leaders)
        if name == "example2":  # (the double integrators at rest stay at rest)
            assert np.abs(a.x[-1] - a.x[0]).max() > 1e-3  # the states moved

    # the kernels bound into the compiled loop: the scenario's own (a plain law) and the
    # free run's are the same, so one compiled step and block serve both
    from fomas.sim.loop import Run

    sc = load("example2").with_overrides(["simulation.t_end=0.1"])
    sim = sc.data["simulation"]
    solver = (sim["method"], sim["history"], sim["start"], float(sim["history_tol"]))
    first, bare = fb._free_swarms(sc.swarm())
    bind = {
        k: Run(sw, 0.001, 100, realization_seeds(2, 1), solver)._bind
        for k, sw in (("own", sc.swarm()), ("free", first), ("bare", bare))
    }
    assert bind["free"] == bind["own"]
    assert bind["bare"] != bind["own"]  # (what the free run compiled before)


def test_the_free_run_falls_back_to_the_bare_swarm(monkeypatch):
    """A part that does not take the zero-gain law (an error at its check) leaves the
    free response to the bare swarm, with the same bound."""
    from fomas.errors import ConfigError
    from fomas.sim import simulate

    sc = load("example2").with_overrides(["simulation.t_end=1.0", "simulation.h=0.01"])
    want = fb._problem(sc, 0.5, 0.05, 0, None).e_free
    seen = []

    def picky(sw, *a, **k):
        seen.append(type(sw.reference).__name__)
        if type(sw.reference).__name__ != "IdealReference":
            raise ConfigError("this reference needs a law with a gain")
        return simulate(sw, *a, **k)

    monkeypatch.setattr("fomas.sim.simulate", picky)
    got = fb._problem(sc, 0.5, 0.05, 0, None).e_free
    assert seen == ["ReferenceEstimator", "IdealReference"]
    np.testing.assert_array_equal(got, want)
