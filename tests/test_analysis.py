"""fomas.analysis: metrics with known answers, claims, tables and figures on synthetic runs."""

from __future__ import annotations

import csv
import json
import math
import warnings

import numpy as np
import pytest
import xarray as xr

from fomas.analysis import (
    FIGURES,
    claims,
    compare_table,
    follower_metrics,
    format_table,
    make_figures,
    per_realization_metrics,
    summary,
    swarm_metrics,
    to_csv,
    to_latex,
    to_markdown,
)
from fomas.errors import InputError
from fomas.network import hull_distance

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
TIME_SERIES = ("x", "xL", "ref", "e", "yhat", "s", "u_raw", "u_sat", "hull_distance")


def make_dataset(
    *,
    n_followers: int = 4,
    n_leaders: int = 4,
    pos_dims: int = 2,
    t_end: float = 10.0,
    h: float = 0.01,
    rates: float | list[float] = 1.0,
    e0: float | list[float] = 1.0,
    seed: int = 0,
    kind: str | None = None,
    event_periods: list[float] | None = None,
    u_limit: float = 1.0,
    realizations: int | None = None,
) -> xr.Dataset:
    """A run as the engine gives it back: followers converging exponentially to targets.

    Leaders (``pos_dims``-D fractional double integrators: states ``[positions,
    velocities]``) oscillate around fixed centres while drifting; each follower's
    containment error is ``e0_i exp(-rate_i t)`` along a random unit direction, so
    ``|e_i(t)| = e0_i exp(-rate_i t)`` exactly. Follower ``i`` fires events every
    ``event_periods[i]`` seconds from t = 0 (default ``0.5 (i + 1)``). With
    ``kind="platoon"`` two leaders (lead and tail) cruise at 1 m/s, 20 m apart.
    ``realizations=R`` stacks R runs with seeds ``seed, seed + 1, ...``.
    """
    if realizations is not None:
        runs = [
            make_dataset(
                n_followers=n_followers,
                n_leaders=n_leaders,
                pos_dims=pos_dims,
                t_end=t_end,
                h=h,
                rates=rates,
                e0=e0,
                seed=seed + r,
                kind=kind,
                event_periods=event_periods,
                u_limit=u_limit,
            )
            for r in range(realizations)
        ]
        return stack_realizations(runs)
    rng = np.random.default_rng(seed)
    topo = np.random.default_rng(1234)  # the same graph and weights for every seed
    n_steps = round(t_end / h)
    t = np.arange(n_steps + 1) * h
    N, d = n_followers, pos_dims
    n = 2 * d
    if kind == "platoon":
        n_leaders = 2
        centres = np.array([[20.0], [0.0]])
        p = centres[None] + 1.0 * t[:, None, None]
        v = np.ones_like(p)
    else:
        if d == 1:
            centres = np.linspace(-2.0, 2.0, n_leaders)[:, None]
        elif d == 2:
            a = 2 * np.pi * np.arange(n_leaders) / n_leaders
            centres = 2.0 * np.stack([np.cos(a), np.sin(a)], axis=1)
        else:
            c = topo.normal(size=(n_leaders, d))
            centres = 2.0 * c / np.linalg.norm(c, axis=1, keepdims=True)
        phase = topo.uniform(0, 2 * np.pi, size=(n_leaders, d))
        w, amp, drift = 0.5, 0.6, 0.1
        arg = w * t[:, None, None] + phase[None]
        p = centres[None] + amp * np.sin(arg) + drift * t[:, None, None]
        v = amp * w * np.cos(arg) + drift
    xL = np.concatenate([p, v], axis=-1)  # (T, M, n)
    alpha = topo.dirichlet(np.ones(n_leaders), size=N)
    ref = np.einsum("ij,tjs->tis", alpha, xL)
    dirs = rng.normal(size=(N, n))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    rates_ = np.broadcast_to(np.asarray(rates, dtype=float), (N,))
    e0_ = np.broadcast_to(np.asarray(e0, dtype=float), (N,))
    e = (e0_ * np.exp(-np.outer(t, rates_)))[:, :, None] * dirs[None]
    x = ref + e
    s = e[..., d:] + 2.0 * e[..., :d]  # (T, N, m = d)
    u_raw = -3.0 * s
    delay = 20
    u_del = np.concatenate([np.repeat(u_raw[:1], delay, axis=0), u_raw[:-delay]], axis=0)
    u_sat = np.clip(u_del, -u_limit, u_limit)
    pos = list(range(d))
    dist = hull_distance(x[..., pos], xL[..., pos])
    periods = event_periods or [0.5 * (i + 1) for i in range(N)]
    ev = [np.arange(0.0, t_end, periods[i]) for i in range(N)]
    A = np.zeros((N, N))
    for i in range(N):
        A[i, (i - 1) % N] = 1.0
        if N > 3:
            A[i, (i + 2) % N] = 0.5
    pin = np.zeros((N, n_leaders))
    for i in range(N):
        if i % 2 == 0:
            pin[i, (i // 2) % n_leaders] = 1.0
    ts3 = ("time", "follower", "state")
    tsu = ("time", "follower", "input")
    ds = xr.Dataset(
        {
            "x": (ts3, x),
            "xL": (("time", "leader", "state"), xL),
            "ref": (ts3, ref),
            "e": (ts3, e),
            "yhat": (ts3, ref + 0.5 * e),
            "s": (tsu, s),
            "u_raw": (tsu, u_raw),
            "u_sat": (tsu, u_sat),
            "hull_distance": (("time", "follower"), dist),
            "event_time": ("event", np.concatenate(ev)),
            "event_follower": (
                "event",
                np.concatenate([np.full(len(v), i) for i, v in enumerate(ev)]),
            ),
            "alpha": (("follower", "leader"), alpha),
            "adjacency": (("follower", "follower_src"), A),
            "pinning": (("follower", "leader"), pin),
        },
        coords={
            "time": t,
            "follower": np.arange(N),
            "leader": np.arange(n_leaders),
            "state": np.arange(n),
            "input": np.arange(d),
        },
        attrs={
            "scenario": f'name = "synthetic"\nseed = {seed}\n',
            "scenario_name": "synthetic",
            "q": 0.9,
            "h": h,
            "t_end": t_end,
            "seed": seed,
            "position_index": pos,
            "u_min": -u_limit,
            "u_max": u_limit,
            "status": "ok",
            "save_every": 1,
            "n_steps_periodic": n_steps,
            "controller": "et-smc",
        },
    )
    if kind is not None:
        ds.attrs["kind"] = kind
    return ds


def stack_realizations(runs: list[xr.Dataset]) -> xr.Dataset:
    """Stack runs along a leading `realization` dim, events flattened with their index."""
    first = runs[0]
    data = {}
    for name in TIME_SERIES:
        da = first[name]
        data[name] = (("realization", *da.dims), np.stack([r[name].values for r in runs]))
    for name in ("alpha", "adjacency", "pinning"):
        data[name] = first[name]
    data["event_time"] = ("event", np.concatenate([r["event_time"].values for r in runs]))
    data["event_follower"] = (
        "event",
        np.concatenate([r["event_follower"].values for r in runs]),
    )
    data["event_realization"] = (
        "event",
        np.concatenate([np.full(r.sizes["event"], k) for k, r in enumerate(runs)]),
    )
    coords = dict(first.coords.items())
    coords["realization"] = np.arange(len(runs))
    return xr.Dataset(data, coords=coords, attrs=dict(first.attrs))


# ---------------------------------------------------------------------- metrics


def test_known_answers_for_exponential_errors():
    ds = make_dataset(rates=1.0, e0=1.0)
    h, T = ds.attrs["h"], ds.attrs["t_end"]
    fm = follower_metrics(ds)
    assert [f["id"] for f in fm] == [0, 1, 2, 3]
    for f in fm:
        assert f["settling_time"] == pytest.approx(math.log(50.0), abs=h)
        assert f["settling_time_2pct"] == pytest.approx(math.log(50.0), abs=h)
        assert f["settling_time_5pct"] == pytest.approx(math.log(20.0), abs=h)
        assert f["max_error"] == pytest.approx(1.0)
        assert f["final_error"] == pytest.approx(math.exp(-T))
        assert f["iae"] == pytest.approx(1.0 - math.exp(-T), rel=1e-4)
        assert f["final_hull_distance"] <= 1e-9
    # linear interpolation of the crossing is far better than the grid resolution
    assert fm[0]["settling_time"] == pytest.approx(math.log(50.0), abs=1e-4)
    # a band of 0.1 is reached at ln 10, a relative 5 % band of e0 = 2 at ln 20 too
    fm2 = follower_metrics(make_dataset(e0=2.0), band=0.1)
    assert fm2[0]["settling_time"] == pytest.approx(math.log(20.0), abs=1e-4)
    assert fm2[0]["settling_time_5pct"] == pytest.approx(math.log(20.0), abs=1e-4)
    sw = swarm_metrics(ds)
    assert sw["mean_settling_time"] == pytest.approx(math.log(50.0), abs=1e-4)
    assert sw["mean_error_curve_below_band_at"] == pytest.approx(math.log(50.0), abs=1e-4)
    assert sw["mean_final_error"] == pytest.approx(math.exp(-T))
    assert sw["all_contained_final"] is True


def test_settling_with_different_rates_and_band_units():
    ds = make_dataset(rates=[1.0, 2.0, 0.5, 4.0])
    st = [f["settling_time"] for f in follower_metrics(ds)]
    assert st == pytest.approx(np.log(50.0) / np.array([1.0, 2.0, 0.5, 4.0]), abs=1e-3)
    sw = swarm_metrics(ds)
    assert sw["mean_settling_time"] == pytest.approx(np.mean(st))
    # the mean curve: first time (1/4) sum exp(-r t) stays at or below the band
    t = ds["time"].values
    curve = np.mean(np.exp(-np.outer(t, [1.0, 2.0, 0.5, 4.0])), axis=1)
    k = np.flatnonzero(curve > 0.02)[-1]
    assert t[k] <= sw["mean_error_curve_below_band_at"] <= t[k + 1]


def test_never_settled_gives_null():
    ds = make_dataset(rates=[1.0, 0.0, 1.0, 1.0], e0=[1.0, 0.5, 1.0, 1.0])
    fm = follower_metrics(ds)
    assert fm[1]["settling_time"] is None
    assert fm[1]["settling_time_2pct"] is None
    assert fm[1]["settling_time_5pct"] is None
    assert fm[1]["final_error"] == pytest.approx(0.5)
    assert fm[1]["iae"] == pytest.approx(0.5 * ds.attrs["t_end"])
    assert fm[0]["settling_time"] is not None
    sw = swarm_metrics(ds)
    assert sw["mean_settling_time"] is None
    assert sw["mean_error_curve_below_band_at"] is None  # mean >= 0.5 / 4
    assert sw["max_final_error"] == pytest.approx(0.5)


def test_events_and_communication_saving():
    ds = make_dataset(event_periods=[0.5, 1.0, 2.0, 2.5])
    fm = follower_metrics(ds)
    assert [f["events"] for f in fm] == [20, 10, 5, 4]
    assert [f["min_inter_event_time"] for f in fm] == pytest.approx([0.5, 1.0, 2.0, 2.5])
    sw = swarm_metrics(ds)
    assert sw["events_total"] == 39
    assert sw["events_periodic"] == 1000 * 4
    assert sw["communication_saving"] == pytest.approx(1.0 - 39 / 4000)
    assert sw["min_inter_event_time"] == pytest.approx(0.5)
    # one event only: no inter-event time; none anywhere: swarm null
    one = ds.isel(event=[0, 20, 30, 35])
    assert [f["events"] for f in follower_metrics(one)] == [1, 1, 1, 1]
    assert all(f["min_inter_event_time"] is None for f in follower_metrics(one))
    assert swarm_metrics(one)["min_inter_event_time"] is None
    none = ds.isel(event=slice(0, 0))
    assert swarm_metrics(none)["events_total"] == 0
    assert swarm_metrics(none)["communication_saving"] == 1.0
    # followers given as floats (a dataset built by hand), or no events of any type
    as_float = ds.assign(event_follower=ds["event_follower"].astype(float))
    assert follower_metrics(as_float) == fm
    empty = ds.drop_vars(["event_time", "event_follower"]).assign(
        event_time=("event", []), event_follower=("event", [])
    )
    assert swarm_metrics(empty)["events_total"] == 0


def test_saturated_fraction_and_control_effort():
    ds = make_dataset(pos_dims=2)  # two input channels
    T = ds.sizes["time"]
    u = np.zeros((T, 4, 2))
    u[:250, 0, 0] = 2.0  # beyond u_max = 1 on 250 samples
    u[:, 1, 0] = 1.0  # exactly at the limit: not saturated
    u[:, 1, 1] = -1.0 - 1e-13  # within the 1e-12 slack
    u[100:200, 2, 1] = -1.5  # the second channel counts too
    u[100:150, 2, 0] = 3.0  # overlapping samples count once
    ds["u_raw"] = (("time", "follower", "input"), u)
    ds["u_sat"] = (("time", "follower", "input"), np.full((T, 4, 2), 0.5))
    fm = follower_metrics(ds)
    assert [f["saturated_fraction"] for f in fm] == pytest.approx([250 / T, 0.0, 100 / T, 0.0])
    # |u_sat|^2 summed over two channels = 0.5, over 10 s
    assert [f["control_effort"] for f in fm] == pytest.approx([5.0] * 4)
    # limits per input channel
    ds.attrs["u_min"], ds.attrs["u_max"] = [-1.0, -2.0], [1.0, 2.0]
    assert follower_metrics(ds)[2]["saturated_fraction"] == pytest.approx(50 / T)


def test_containment_and_hull_tolerance():
    ds = make_dataset(rates=[1.0, 0.0, 1.0, 1.0], e0=[1.0, 30.0, 1.0, 1.0])
    fm = follower_metrics(ds)
    assert fm[1]["final_hull_distance"] > 1.0
    assert all(fm[i]["final_hull_distance"] == pytest.approx(0.0, abs=1e-9) for i in (0, 2, 3))
    assert swarm_metrics(ds)["all_contained_final"] is False
    assert swarm_metrics(ds, hull_tol=100.0)["all_contained_final"] is True
    # without `hull_distance`, it is computed from x, xL and the position index
    ds2 = ds.drop_vars("hull_distance")
    assert [f["final_hull_distance"] for f in follower_metrics(ds2)] == pytest.approx(
        [f["final_hull_distance"] for f in fm], abs=1e-12
    )
    # e from x - ref when `e` is absent
    ds3 = ds.drop_vars("e")
    assert follower_metrics(ds3)[0]["iae"] == pytest.approx(fm[0]["iae"])


def test_summary_structure_and_json():
    ds = make_dataset()
    s = summary(ds)
    json.dumps(s, allow_nan=False)  # strictly JSON-able
    for key, typ in [
        ("scenario", str),
        ("seed", int),
        ("q", float),
        ("t_end", float),
        ("h", float),
        ("status", str),
    ]:
        assert isinstance(s[key], typ), key
    assert s["scenario"] == "synthetic"
    assert s["status"] == "ok"
    assert s["controller"] == "et-smc"
    keys = {
        "id",
        "settling_time",
        "settling_time_2pct",
        "settling_time_5pct",
        "max_error",
        "final_error",
        "iae",
        "events",
        "saturated_fraction",
        "final_hull_distance",
        "control_effort",
        "min_inter_event_time",
    }
    assert all(keys <= set(f) for f in s["followers"])
    assert {
        "mean_final_error",
        "max_final_error",
        "mean_settling_time",
        "events_total",
        "events_periodic",
        "communication_saving",
        "min_inter_event_time",
        "all_contained_final",
        "mean_error_curve_below_band_at",
    } <= set(s["swarm"])
    assert [c["source"] for c in s["claims"]] == ["abstract", "section 5", "table 2", "table 1"]
    assert all(set(c) == {"claim", "source", "holds", "measured"} for c in s["claims"])
    text = format_table(s)
    assert "synthetic" in text
    assert len(text.splitlines()) >= 2 + 4 + 2 + 3
    assert "[holds]" in text


def test_summary_survives_a_netcdf_round_trip(tmp_path):
    ds = make_dataset()
    path = tmp_path / "run.nc"
    ds.to_netcdf(path, engine="scipy")  # netCDF3 through scipy: no extra dependency
    with xr.open_dataset(path, engine="scipy") as back:
        s_back = summary(back.load())
    assert s_back == summary(ds)


def test_diverged_run_measured_before_the_blow_up():
    ds = make_dataset()
    e = ds["e"].values.copy()
    k = 600  # t = 6 s
    e[k:] = np.nan
    ds["e"] = (("time", "follower", "state"), e)
    ds.attrs["status"] = "diverged"
    s = summary(ds)
    assert s["status"] == "diverged"
    assert s["t_final"] == pytest.approx(ds["time"].values[k - 1])
    assert s["followers"][0]["final_error"] == pytest.approx(math.exp(-s["t_final"]))
    abstract = s["claims"][0]
    assert abstract["holds"] is False
    assert "diverged" in abstract["measured"]
    json.dumps(s, allow_nan=False)


# ---------------------------------------------------------------------- claims


def test_claims_true_and_false():
    good = claims(make_dataset(rates=2.0))
    assert [c["holds"] for c in good] == [True, True, True, True]
    assert good[0]["claim"] == "average follower tracking error below 0.02 within 5 s"
    assert good[0]["source"] == "abstract"
    assert "below 0.02 from t = 1.96 s" in good[0]["measured"]
    assert good[1]["claim"] == "every follower ends inside the leaders' convex hull"
    assert good[2]["source"] == "table 2"
    assert good[2]["measured"] == "4 of 4 followers settle into the band, the last at t = 1.96 s"
    assert good[3]["source"] == "table 1"
    assert "saving" in good[3]["measured"]

    # slow convergence: mean error exp(-0.3 * 5) = 0.22 at t = 5 s
    slow = make_dataset(rates=0.3)
    verdict = claims(slow)
    assert verdict[0]["holds"] is False
    assert "at most 0.223 for t >= 5 s" in verdict[0]["measured"]
    assert verdict[2]["holds"] is False  # would settle at ln(50) / 0.3 = 13 s
    assert verdict[2]["measured"] == "0 of 4 followers settle into the band"  # run ends at 10 s
    # a follower left outside the hull
    out = make_dataset(rates=[1.0, 0.0, 1.0, 1.0], e0=[1.0, 30.0, 1.0, 1.0])
    assert claims(out)[1]["holds"] is False
    assert "3 of 4 followers" in claims(out)[1]["measured"]
    # events at every step: no saving against periodic
    ds = make_dataset()
    t = ds["time"].values[:-1]
    every = ds.drop_dims("event").assign(
        event_time=("event", np.tile(t, 4)),
        event_follower=("event", np.repeat(np.arange(4), t.size)),
    )
    table1 = claims(every)[3]
    assert table1["holds"] is False
    assert "saving 0.0 %" in table1["measured"]
    # a run shorter than the claim's 5 s cannot support it
    short = make_dataset(t_end=4.0, rates=5.0)
    assert claims(short)[0]["holds"] is False
    # metrics may be passed in; the summary's own claims agree
    s = summary(slow)
    assert claims(slow, s) == s["claims"]


# ---------------------------------------------------------------------- realizations


def test_per_realization_metrics_match_each_realization():
    runs = [make_dataset(seed=s, rates=[1.0 + 0.5 * s, 1.0, 2.0, 0.5]) for s in range(3)]
    ds = stack_realizations(runs)
    with pytest.raises(InputError, match="realization"):
        summary(ds)
    with pytest.raises(InputError, match=r"\[0, 2\]"):
        summary(ds, realization=3)
    pr = per_realization_metrics(ds)
    assert pr["settling_time"].dims == ("realization", "follower")
    assert pr["swarm_mean_final_error"].dims == ("realization",)
    assert pr.sizes == {"realization": 3, "follower": 4}
    for r, run in enumerate(runs):
        expect = summary(run)
        got = summary(ds, realization=r)
        assert got["followers"] == expect["followers"]
        assert got["swarm"] == expect["swarm"]
        for i, f in enumerate(expect["followers"]):
            for key in (
                "settling_time",
                "iae",
                "events",
                "saturated_fraction",
                "min_inter_event_time",
            ):
                assert float(pr[key][r, i]) == pytest.approx(f[key])
        for key in (
            "mean_final_error",
            "events_total",
            "communication_saving",
            "mean_settling_time",
        ):
            assert float(pr[f"swarm_{key}"][r]) == pytest.approx(expect["swarm"][key])
        assert bool(pr["claim_abstract"][r]) == expect["claims"][0]["holds"]
    # null -> NaN
    never = make_dataset(rates=[1.0, 0.0, 1.0, 1.0], realizations=2)
    pr2 = per_realization_metrics(never)
    assert np.isnan(pr2["settling_time"][:, 1]).all()
    assert np.isnan(pr2["swarm_mean_settling_time"]).all()
    # without a realization dim: one realization
    assert per_realization_metrics(runs[0]).sizes["realization"] == 1


# ---------------------------------------------------------------------- tables


def _three_controllers() -> dict[str, dict]:
    return {
        "ET-SMC (ours)": summary(make_dataset(rates=2.0)),
        "periodic_SMC": summary(make_dataset(rates=1.0, event_periods=[0.01] * 4)),
        "PID": summary(make_dataset(rates=[1.0, 0.0, 1.0, 1.0])),
    }


def test_compare_table_outputs(tmp_path):
    rows = _three_controllers()
    table = compare_table(rows)
    assert [r["controller"] for r in table] == list(rows)
    assert table[0]["max_error_norm"] == pytest.approx(1.0)
    assert table[2]["settling_time"] is None
    assert table[0]["communication_saving_pct"] == pytest.approx(
        100 * rows["ET-SMC (ours)"]["swarm"]["communication_saving"]
    )

    md = to_markdown(rows).splitlines()
    assert md[0].startswith("| Controller | Max error norm | Max error, 2nd half | Settling")
    assert "Settling, all 5 % [s]" in md[0]
    assert table[0]["late_max_error"] <= table[0]["max_error_norm"]
    assert set(md[1]) <= set("|:- ")
    assert len(md) == 2 + 3
    assert "—" in md[4]  # PID never settles
    assert to_markdown(table) == to_markdown(rows)

    tex = to_latex(rows)
    assert tex.startswith(r"\begin{tabular}{lrrrrrrr}")
    assert tex.rstrip().endswith(r"\end{tabular}")
    assert r"periodic\_SMC" in tex
    assert r"[\%]" in tex
    assert "—" in tex
    assert r"\hline" in to_latex(rows, booktabs=False)

    path = to_csv(rows, tmp_path / "sub" / "table.csv")
    with path.open(newline="", encoding="utf-8") as fh:
        back = list(csv.DictReader(fh))
    assert [r["controller"] for r in back] == list(rows)
    for row, orig in zip(back, table, strict=True):
        for key, value in orig.items():
            if value is None:
                assert row[key] == ""
            elif isinstance(value, str):
                assert row[key] == value
            else:
                assert float(row[key]) == value  # full precision


# ---------------------------------------------------------------------- figures


def _check_pngs(paths, out_dir, expected):
    assert [p.name for p in paths] == [f"{n}.png" for n in expected]
    for p in paths:
        assert p.parent == out_dir
        data = p.read_bytes()
        assert data[:8] == PNG_MAGIC
        assert len(data) > 2000
    assert not list(out_dir.glob(".*"))  # no temporary files left behind


def test_figures_two_state_agents(tmp_path):
    ds = make_dataset(pos_dims=1, n_followers=6, n_leaders=4)
    assert ds.sizes["state"] == 2
    paths = make_figures(ds, tmp_path)
    expected = [n for n in FIGURES if n not in ("trajectories_3d", "spacing")]
    _check_pngs(paths, tmp_path, expected)


def test_figures_3d_and_realizations(tmp_path):
    ds = make_dataset(pos_dims=3, n_followers=5, n_leaders=5, t_end=8.0, h=0.02, realizations=2)
    paths = make_figures(ds, tmp_path, realization=1)
    expected = [n for n in FIGURES if n != "spacing"]
    _check_pngs(paths, tmp_path, expected)
    with pytest.raises(InputError, match="realization"):
        make_figures(ds, tmp_path, realization=2)


def test_figures_platoon(tmp_path):
    ds = make_dataset(pos_dims=1, n_followers=4, kind="platoon", t_end=8.0, h=0.02, e0=0.8)
    paths = make_figures(ds, tmp_path, figures=["trajectories_2d", "spacing", "graph"])
    _check_pngs(paths, tmp_path, ["trajectories_2d", "graph", "spacing"])


def test_figures_skip_what_is_absent(tmp_path):
    ds = make_dataset(t_end=4.0, rates=[1.0, 0.0, 1.0, 1.0], e0=[1.0, 30.0, 1.0, 1.0])
    ds = ds.drop_vars(["s", "adjacency", "pinning", "hull_distance"]).drop_dims("event")
    paths = make_figures(ds, tmp_path)
    names = [p.stem for p in paths]
    assert names == ["trajectories_2d", "containment_error", "control", "hull_distance"]
    # the hull distance is computed from x, xL and position_index
    assert paths[-1].stat().st_size > 2000
    only = make_figures(ds.drop_vars(["x", "xL"]), tmp_path / "only")
    assert [p.stem for p in only] == ["containment_error", "control"]


# ---------------------------------------------------------------------- bad input


def test_bad_input_is_named():
    ds = make_dataset()
    with pytest.raises(InputError, match="`u_raw`"):
        summary(ds.drop_vars("u_raw"))
    with pytest.raises(InputError, match="`e`"):
        summary(ds.drop_vars(["e", "ref"]))
    with pytest.raises(InputError, match="`event_time`"):
        follower_metrics(ds.drop_vars("event_time"))
    no_attr = ds.copy()
    del no_attr.attrs["n_steps_periodic"]
    with pytest.raises(InputError, match="`n_steps_periodic`"):
        swarm_metrics(no_attr)
    with pytest.raises(InputError, match="`hull_distance`"):
        summary(ds.drop_vars(["hull_distance", "xL"]))
    with pytest.raises(InputError, match=r"xarray\.Dataset"):
        summary({"e": [1.0]})
    with pytest.raises(InputError, match="`band`"):
        summary(ds, band=-0.1)
    with pytest.raises(InputError, match="`hull_tol`"):
        summary(ds, hull_tol=float("nan"))
    with pytest.raises(InputError, match="`e` must have dims"):
        summary(ds.assign(e=ds["e"].isel(state=0)))
    with pytest.raises(InputError, match="not followers"):
        summary(ds.assign(event_follower=ds["event_follower"] + 10))
    with pytest.raises(InputError, match=r"`figures`.*trajectories_2d"):
        make_figures(ds, ".", figures=["trajectory"])
    with pytest.raises(InputError, match="`rows`"):
        to_markdown("ET-SMC")


def test_each_analysis_module_imports_first_in_a_fresh_process():
    # fomas.paper.claims reads runs through fomas.analysis.data; imported first, it must
    # not find fomas.analysis half-initialised
    import subprocess
    import sys

    for mod in ("fomas.paper.claims", "fomas.analysis.metrics", "fomas.paper"):
        r = subprocess.run([sys.executable, "-c", f"import {mod}"], capture_output=True, text=True)
        assert r.returncode == 0, (mod, r.stderr)


def test_events_figure_with_every_gap_equal(tmp_path):
    # every inter-event time one step: a 30-bin histogram over a zero-width range failed
    from fomas.cli import main

    out = tmp_path / "run"
    args = ["run", "platoon", "--out", str(out), "--quiet", "--set", "simulation.t_end=0.04"]
    assert main(args) == 0
    assert (out / "figures" / "events.png").stat().st_size > 0


def _example1_run(tmp_path):
    """A 1 s run of example1 in ``tmp_path / "run"`` (skips without ``fork``)."""
    import multiprocessing as mp

    from fomas.cli import main

    if "fork" not in mp.get_all_start_methods():
        pytest.skip("no fork start method on this platform")
    out = tmp_path / "run"
    args = ["run", "example1", "--out", str(out), "--quiet", "--set", "simulation.t_end=1"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert main(args) == 0
    return out


def test_figures_drawn_in_forked_workers_are_the_same_bytes(tmp_path, monkeypatch):
    from fomas._figure_process import figure_workers

    out = _example1_run(tmp_path)
    with xr.open_dataset(out / "results.nc", engine="scipy") as ds:
        ds = ds.load()
    paths = {}
    import threading

    for workers in ("1", "2"):
        monkeypatch.setenv("FOMAS_FIGURE_WORKERS", workers)
        if threading.active_count() == 1:  # a thread left by another test: no fork
            assert figure_workers(7) == int(workers)
        paths[workers] = make_figures(ds, tmp_path / f"w{workers}")
    assert [p.name for p in paths["1"]] == [p.name for p in paths["2"]]
    assert len(paths["1"]) >= 6
    for a, b in zip(paths["1"], paths["2"], strict=True):
        assert a.read_bytes() == b.read_bytes(), a.name
    monkeypatch.setenv("FOMAS_FIGURE_WORKERS", "two")
    with pytest.raises(InputError, match="FOMAS_FIGURE_WORKERS"):
        make_figures(ds, tmp_path / "bad")


def test_a_figure_worker_that_dies_does_not_hang_the_run(tmp_path, monkeypatch):
    import multiprocessing as mp
    import os
    import signal

    from fomas.analysis import figures as figmod
    from fomas.cli import main

    if "fork" not in mp.get_all_start_methods():
        pytest.skip("no fork start method on this platform")
    out = tmp_path / "run"
    args = ["run", "platoon", "--out", str(out), "--quiet", "--set", "simulation.t_end=0.2"]
    assert main(args) == 0
    with xr.open_dataset(out / "results.nc", engine="scipy") as ds:
        ds = ds.load()
    parent, draw = os.getpid(), figmod._draw_one

    def dies_in_a_worker(data, job):
        if os.getpid() != parent and job[0] == "events":
            os.kill(os.getpid(), signal.SIGKILL)  # as the kernel's out-of-memory killer
        return draw(data, job)

    monkeypatch.setattr(figmod, "_draw_one", dies_in_a_worker)
    monkeypatch.setenv("FOMAS_FIGURE_WORKERS", "2")
    paths = make_figures(ds, tmp_path / "figs")  # drawn again in this process
    assert "events.png" in [p.name for p in paths]


_FIGURE_PROCESS_SCRIPT = r"""
import os, signal, sys, warnings
from pathlib import Path
warnings.simplefilter("ignore")
import xarray as xr
import fomas._figure_process as fp
from fomas.errors import InputError

tmp = Path(sys.argv[1])
with xr.open_dataset(sys.argv[2], engine="scipy") as ds:
    ds = ds.load()
os.environ["FOMAS_FIGURE_WORKERS"] = "1"
assert fp.FigureProcess.start() is None  # one process asked for: drawn in this one
from fomas.analysis import make_figures
here = {p.name: p.read_bytes() for p in make_figures(ds, tmp / "here")}
assert len(here) >= 6, sorted(here)
os.environ["FOMAS_FIGURE_WORKERS"] = "2"

def same(paths, where):
    assert [p.parent for p in paths] == [tmp / where] * len(paths), paths
    got = {p.name: p.read_bytes() for p in paths}
    assert got == here, sorted(got)
    assert sorted(p.name for p in (tmp / where).iterdir()) == sorted(here)  # no job file

def gone(pid):
    try:
        os.waitpid(pid, os.WNOHANG)
    except ChildProcessError:
        return True
    return False

# drawn by the process and its worker: the same bytes
with fp.FigureProcess.start() as proc:
    pid = proc.pid
    proc.submit(ds, tmp / "forked")
    same(proc.result(tmp / "forked"), "forked")
assert gone(pid)

# the graph handed over before the run, as fomas run does: drawn at once, the same files
import time
from fomas.results import graph_dataset
from fomas.scenario import load

early = graph_dataset(load("example1").with_overrides(["simulation.t_end=1"]).swarm())
with fp.FigureProcess.start() as proc:
    proc.submit_early(early, tmp / "early", fp.EARLY)
    time.sleep(0.5)  # drawn meanwhile, kept in memory: nothing is written before the run's
    assert not list((tmp / "early").glob("*"))
    proc.submit(ds, tmp / "early")
    same(proc.result(tmp / "early"), "early")

# the early figure is the one drawn: another swarm's graph handed early is what is kept
other = graph_dataset(load("example2").swarm())
want = make_figures(other, tmp / "other_ref", figures=list(fp.EARLY))[0].read_bytes()
assert want != here["graph.png"]
with fp.FigureProcess.start() as proc:
    proc.submit_early(other, tmp / "other", fp.EARLY)
    proc.submit(ds, tmp / "other")
    got = {p.name: p.read_bytes() for p in proc.result()}
assert got.pop("graph.png") == want and got == {k: v for k, v in here.items() if k != "graph.png"}

# a large swarm's graph: not handed over early, drawn with the rest, the same files
import numpy as np
big = xr.Dataset({"adjacency": (("follower", "follower_src"), np.zeros((400, 400)))})
with fp.FigureProcess.start() as proc:
    proc.submit_early(big, tmp / "early_big", fp.EARLY)
    proc.submit(ds, tmp / "early_big")
    same(proc.result(), "early_big")

# an early job the process cannot draw: left to the run's job, the same files
with fp.FigureProcess.start() as proc:
    proc.submit_early("not a dataset", tmp / "early_bad", fp.EARLY)
    proc.submit(ds, tmp / "early_bad")
    same(proc.result(), "early_bad")
    assert proc.pid is None

# the process killed before the job: drawn here, the same files
proc = fp.FigureProcess.start()
os.kill(proc.pid, signal.SIGKILL)
proc.submit(ds, tmp / "killed")
same(proc.result(), "killed")
proc.close()

# a job the process cannot draw: the error make_figures gives, raised here
with fp.FigureProcess.start() as proc:
    proc.submit(ds, tmp / "bad", figures=["no_such_figure"])
    try:
        proc.result()
    except InputError as exc:
        assert "no_such_figure" in str(exc)
    else:
        raise AssertionError("no error")
    assert proc.pid is None

# a dataset too large to hand over: drawn here
fp.MAX_DATASET_BYTES = 0
with fp.FigureProcess.start() as proc:
    proc.submit(ds, tmp / "large")
    assert proc.pid is None  # stopped at once
    same(proc.result(), "large")

# closed before any job: stopped and waited for
proc = fp.FigureProcess.start()
pid = proc.pid
proc.close()
assert gone(pid) and proc.pid is None
print("ok")
"""


def test_figures_from_the_figure_process_are_those_drawn_here(tmp_path):
    # in a fresh process: the figure process forks, which a test process running other
    # threads must not do
    import subprocess
    import sys

    out = _example1_run(tmp_path)
    r = subprocess.run(
        [sys.executable, "-c", _FIGURE_PROCESS_SCRIPT, str(tmp_path), str(out / "results.nc")],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    assert r.stdout.strip() == "ok", r.stderr[-3000:]


def test_the_figure_process_ends_with_its_command(tmp_path):
    """A command killed outright (SIGKILL: no handler runs) just after handing over its
    figures takes the figure process with it: no figure is written into the output the
    command left (an orphan would draw and write them all)."""
    import signal
    import subprocess
    import sys
    import time

    out = _example1_run(tmp_path)
    figs = tmp_path / "orphan"
    code = (
        "import os, sys, time, warnings\n"
        "warnings.simplefilter('ignore')\n"
        "os.environ['FOMAS_FIGURE_WORKERS'] = '2'\n"
        "import xarray as xr\n"
        "import fomas._figure_process as fp\n"
        "proc = fp.FigureProcess.start()\n"
        f"ds = xr.load_dataset({str(out / 'results.nc')!r}, engine='scipy')\n"
        "time.sleep(2.0)  # the process has imported what it draws with\n"
        f"proc and proc.submit(ds, {str(figs)!r})\n"
        "print(proc.pid if proc else 0, flush=True)\n"
        "time.sleep(60)\n"
    )
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    with p.stdout:
        pid = int(p.stdout.readline())
        p.send_signal(signal.SIGKILL)
        p.wait()
    if pid == 0:
        pytest.skip("no figure process here (one core, or no fork)")
    time.sleep(3.0)  # an orphan would have drawn and written them by now
    assert not list(figs.glob("*.png"))


def test_a_large_early_job_never_waits_on_the_figure_process():
    """Handing a large swarm's graph over early would wait until the process, still
    importing matplotlib, reads it: it is kept for the run's job instead, at once."""
    import subprocess
    import sys

    code = (
        "import os, time\n"
        "os.environ['FOMAS_FIGURE_WORKERS'] = '2'\n"
        "import numpy as np, xarray as xr\n"
        "import fomas._figure_process as fp\n"
        "big = xr.Dataset({'adjacency': (('follower', 'follower_src'), np.zeros((400, 400)))})\n"
        "proc = fp.FigureProcess.start()\n"
        "t = time.monotonic()\n"
        "proc and proc.submit_early(big, '/nonexistent/figures', fp.EARLY)\n"
        "print(proc is None or time.monotonic() - t < 0.2, proc is None or proc.pid is not None)\n"
        "proc and proc.close()\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.stdout.split() == ["True", "True"], r.stdout + r.stderr[-2000:]


def test_a_frame_draws_the_same_figures_as_its_dataset(tmp_path):
    """The figure process draws from a ``Frame`` (the dataset's arrays, no xarray): every
    figure is the same PNG as the one drawn from the dataset itself."""
    import xarray as xr

    from fomas.analysis import figures as fig
    from fomas.analysis._frame import Frame

    out = _example1_run(tmp_path)
    ds = xr.load_dataset(out / "results.nc")
    frame = Frame.of(ds)
    assert "time" in frame
    assert "time" in frame.coords
    assert "e" not in frame.coords
    assert frame.values("e", ("follower", "time", "state")).shape == tuple(
        ds.sizes[d] for d in ("follower", "time", "state")
    )
    a, jobs = fig._plan(ds, tmp_path / "a", make=False)
    b, jobs_b = fig._plan(frame, tmp_path / "a", make=False)
    assert jobs == jobs_b
    drawn = [job[0] for job in jobs if fig._render(a, job) is not None]
    assert len(drawn) >= 5
    for job in jobs:
        assert fig._render(a, job) == fig._render(b, job), job[0]


def test_the_figures_import_neither_xarray_nor_numba():
    """What keeps the figure process quick to start (``fomas run``'s figures): the
    figures, with their package and the hull, import matplotlib, not xarray, pandas or
    numba; the packages' other names are still there, imported at their first use."""
    import subprocess
    import sys

    code = (
        "import sys\n"
        "import fomas.analysis.figures\n"
        "print(sorted(m for m in ('xarray', 'pandas', 'numba') if m in sys.modules))\n"
        "from fomas.analysis import summary\n"
        "from fomas.network import Topology\n"
        "import fomas.analysis as a, fomas.network as n\n"
        "print(callable(summary), Topology.__name__, 'format_table' in dir(a))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.split("\n")[:2] == ["[]", "True Topology True"], r.stdout


def test_the_graph_frame_is_the_graph_dataset():
    """``fomas run`` hands its figure process the graph as a frame built without xarray:
    the same arrays, dims and coordinates as :func:`fomas.results.graph_dataset`'s."""
    from fomas.analysis._frame import Frame
    from fomas.results import _graph_frame, graph_dataset
    from fomas.scenario import load

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sw = load("example2").swarm()
    a, b = Frame.of(graph_dataset(sw)), _graph_frame(sw)
    assert a.coords == b.coords
    assert a.attrs == b.attrs
    assert a.variables.keys() == b.variables.keys()
    for name, (dims, arr) in a.variables.items():
        assert b.dims(name) == dims
        assert b.values(name).dtype == arr.dtype
        np.testing.assert_array_equal(b.values(name), arr)


def test_the_figures_hull_is_qhulls():
    """The 2-D hull the figures shade (without scipy.spatial): qhull's vertices, the same
    cycle, on random sets, rounded ones (points on an edge) included."""
    from scipy.spatial import ConvexHull

    from fomas.analysis.figures import _hull_2d

    rng = np.random.default_rng(0)
    checked = 0
    for k in range(600):
        P = rng.normal(size=(int(rng.integers(3, 40)), 2)) * rng.uniform(0.01, 100, size=2)
        P = np.unique(np.round(P, 1) if k % 2 else P, axis=0)
        if len(P) < 3 or np.linalg.matrix_rank(P - P.mean(axis=0)) < 2:
            continue
        v, w = ConvexHull(P).vertices, _hull_2d(P)
        assert len(w) == len(v)
        assert v[0] in w
        np.testing.assert_array_equal(np.roll(w, -list(w).index(v[0])), v)
        checked += 1
    assert checked > 500


def test_the_result_frame_is_the_run_dataset():
    """``fomas run`` hands its figure process the run's arrays before it imports xarray:
    every variable, dim, dtype, array, coordinate and attribute of the dataset
    :func:`fomas.results.to_dataset` then builds (one realization; a batch is refused)."""
    from fomas.analysis._frame import Frame
    from fomas.results import _dataset_parts, _frame_of, to_dataset
    from fomas.scenario import load
    from fomas.scenario.run import simulated
    from fomas.seeds import realization_seeds

    sc = load("example2").with_overrides(["simulation.t_end=0.3"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res, sw, extra, label = simulated(sc, realization=1)
        two, *_ = simulated(sc, realization_seeds(2, 2))
    a = Frame.of(to_dataset(res, sw, extra, scenario=sc, realization=label))
    b = _frame_of(_dataset_parts(res, sw, extra, sc, label, True))
    assert a.coords == b.coords
    assert a.attrs == b.attrs
    assert set(a.variables) == set(b.variables)
    for name, (dims, arr) in a.variables.items():
        assert b.dims(name) == dims, name
        assert b.values(name).dtype == arr.dtype, name
        assert np.ascontiguousarray(b.values(name)).tobytes() == arr.tobytes(), name
    with pytest.raises(ValueError, match="one realization"):
        _frame_of(_dataset_parts(two, sw, extra, sc, None, True))


@pytest.mark.parametrize(
    ("name", "sets"),
    [
        ("example2", []),
        ("surveillance-3d", []),  # the adaptive law's estimates, 3-D states
        ("platoon", []),
        ("example2", ['controller={ law = "mpc" }']),
        ("example1", ["simulation.seed=4294967296"]),  # a seed beyond 32 bits: text
    ],
)
def test_the_run_file_written_without_xarray_is_xarrays_byte_for_byte(name, sets, tmp_path):
    """``fomas run`` writes ``results.nc`` from its frame, without xarray: the very bytes
    :func:`fomas.files.write_netcdf` writes for the dataset of the same run, and the
    same summary from the same arrays."""
    from fomas.analysis import summary
    from fomas.analysis.metrics import _summary
    from fomas.files import write_nc3_plan, write_netcdf
    from fomas.results import _dataset_of, _dataset_parts, _frame_of, _nc3_of
    from fomas.scenario import load
    from fomas.scenario.run import simulated

    sc = load(name).with_overrides([*sets, "simulation.t_end=0.4"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res, sw, extra, label = simulated(sc)
    parts = _dataset_parts(res, sw, extra, sc, label, True)
    frame = _frame_of(parts)
    plan = _nc3_of(frame)
    assert plan is not None
    write_nc3_plan(plan, tmp_path / "direct.nc")
    ds = _dataset_of(parts)
    write_netcdf(ds, tmp_path / "xarray.nc")
    assert (tmp_path / "direct.nc").read_bytes() == (tmp_path / "xarray.nc").read_bytes()
    assert _summary(frame) == summary(ds)


def test_what_the_direct_writer_does_not_encode_is_left_to_xarray():
    """:func:`fomas.files.nc3_plan` takes float64 and integer arrays with plain names
    and attributes, and declines the rest (xarray then writes the dataset)."""
    from fomas.files import nc3_plan

    x = np.arange(6.0).reshape(3, 2)
    good = [("x", ("time", "state"), x, {"units": "m"}), ("time", ("time",), np.arange(3), {})]
    plan = nc3_plan(good, {"seed": 2**40, "q": 0.9, "on": True, "ids": [1, 2], "note": "§"})
    assert plan is not None
    attrs, dims, variables = plan
    assert attrs["seed"] == b"1099511627776"
    assert attrs["on"].dtype == np.int32
    assert attrs["note"] == "§".encode()
    assert attrs["ids"].dtype == np.int32
    assert dims == {"time": 3, "state": 2}
    assert list(variables[0][3]) == ["units", "_FillValue"]
    assert variables[1][2].dtype == np.int32
    for bad in [
        [("x", ("t",), np.ones(3, dtype=np.float32), {})],  # another float type
        [("x", ("t",), np.array([True, False]), {})],  # booleans
        [("x", ("t",), np.array([2**40]), {})],  # beyond 32 bits
        [("x", ("t",), np.zeros(0), {})],  # a zero length: NetCDF-3's unlimited dim
        [("x y", ("t",), np.zeros(2), {})],  # a name xarray checks
        [("x", ("t",), np.zeros(2), {"_FillValue": 0.0})],  # an encoding of its own
        [("x", ("t",), np.zeros(2), {}), ("y", ("t",), np.zeros(3), {})],  # two lengths
        [("x", (), np.float64(1.0), {})],  # a scalar
    ]:
        assert nc3_plan(bad, {}) is None, bad
    for attrs in [{"d": {"a": 1}}, {"e": []}, {"f": np.zeros((2, 2))}, {"g": None}]:
        assert nc3_plan(good, attrs) is None, attrs


def test_fomas_run_imports_no_xarray(tmp_path):
    """With its figure process, ``fomas run`` measures its frame and writes its NetCDF-3
    file without importing xarray (nor pandas): the files are those xarray writes."""
    import subprocess
    import sys

    from fomas._forked import can_fork

    if not can_fork():
        pytest.skip("no figure process here (one core, not Linux, FOMAS_FORK=0)")
    code = (
        "import sys\n"
        "from fomas.cli import main\n"
        f"rc = main(['run', 'platoon', '--set', 'simulation.t_end=0.3', '--out', "
        f"{str(tmp_path / 'out')!r}, '--quiet'])\n"
        "print(rc, sorted(m for m in ('xarray', 'pandas') if m in sys.modules))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.strip().splitlines()[-1] == "0 []", r.stdout
    import xarray as xr

    with xr.open_dataset(tmp_path / "out" / "results.nc") as ds:
        assert ds["x"].dims == ("time", "follower", "state")
        assert ds.attrs["scenario_name"]
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == [
        ".fomas-output", "figures", "results.nc", "summary.json"
    ]  # fmt: skip
