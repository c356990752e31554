"""fomas sweep: bit-reproducible, resumable, on Dask (tiny horizons)."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
import xarray as xr
from scipy import stats as sps

from fomas.analysis import FOLLOWER_METRICS, SWARM_METRICS
from fomas.cli import main
from fomas.errors import ConfigError
from fomas.sweep import Grid, Store, sweep
from fomas.sweep import batch as batch_mod

NAME = "example1"
SETS = ["simulation.t_end=0.2"]
GRID = ["simulation.q=0.8,0.9"]
RUNS = 4


def _open(path):
    with xr.open_dataset(path, engine="scipy") as ds:
        return ds.load()


def assert_same_bits(a: xr.Dataset, b: xr.Dataset) -> None:
    """Every variable of ``a`` and ``b`` equal bit for bit (NaN where NaN)."""
    assert sorted(a.data_vars) == sorted(b.data_vars)
    assert dict(a.sizes) == dict(b.sizes)
    for name in a.data_vars:
        x, y = a[name].values, b[name].transpose(*a[name].dims).values
        assert x.dtype.kind == y.dtype.kind, name  # int32 in the NetCDF file, int64 in memory
        if x.dtype.kind == "f":
            assert np.array_equal(x.view(np.int64), y.view(np.int64)), name
        else:
            assert np.array_equal(x, y), name


def _store_batches(root):
    with Store.open(root) as st:
        return [(g, r0, r1) for g, r0, r1, _ in st.batches()]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The sweep run in this process, one realization per batch."""
    out = tmp_path_factory.mktemp("ref") / "store"
    res = sweep(NAME, RUNS, out, grid=GRID, sets=SETS, workers=0, batch=1)
    return out, res


@pytest.fixture(scope="module")
def cluster():
    """A local cluster of two worker processes, as the default embedded one."""
    import logging

    from distributed import Client, LocalCluster

    with (
        LocalCluster(
            n_workers=2,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address="127.0.0.1:0",  # loopback, any free port
            silence_logs=logging.ERROR,
        ) as c,
        Client(c) as client,
    ):
        yield c, client


# ---------------------------------------------------------------------- grid


def test_grid_points_last_key_fastest():
    g = Grid.parse(["a.x=1,2", "b.y=10,20,30"])
    assert g.shape == (2, 3)
    assert g.point_sets(0) == ["a.x=1", "b.y=10"]
    assert g.point_sets(1) == ["a.x=1", "b.y=20"]
    assert g.point_sets(3) == ["a.x=2", "b.y=10"]
    assert g.points()[5] == ("2", "30")
    assert Grid.parse(["gps_spoofing.0.onset=1,2"]).point_sets(1) == ["gps_spoofing.0.onset=2"]
    assert Grid.parse([]).size == 1
    assert Grid.parse([]).point_sets(0) == []
    coords = Grid.parse(["a.x=1,2.5", "b.y='eq4',periodic"]).coords()
    assert coords["a.x"].dtype == float
    assert list(coords["b.y"]) == ["'eq4'", "periodic"]


# ---------------------------------------------------------------------- reproducibility


def test_store_holds_every_summary_metric(reference):
    out, res = reference
    m = _open(out / "metrics.nc")
    assert m["done"].all()
    assert m.sizes["simulation.q"] == 2
    assert m.sizes["realization"] == RUNS
    assert m.sizes["follower"] == 12
    assert list(m["simulation.q"].values) == [0.8, 0.9]
    for k in FOLLOWER_METRICS:
        assert m[k].dims == ("simulation.q", "realization", "follower")
    for k in SWARM_METRICS:
        assert m[f"swarm_{k}"].dims == ("simulation.q", "realization")
    assert {"diverged", "claim_abstract", "claim_section_5", "claim_table_1"} <= set(m)
    assert res.computed == 2 * RUNS
    names = {p.name for p in (out / "figures").iterdir()}
    assert names == {
        "vs_simulation_q.png",
        "settling_time_distribution.png",
        "events_distribution.png",
    }
    manifest = json.loads((out / "sweep.json").read_text())
    assert manifest["grid_keys"] == ["simulation.q"]
    assert manifest["runs"] == RUNS


@pytest.mark.parametrize(("g", "r"), [(0, 0), (1, 3)])
def test_metrics_bit_identical_to_fomas_run(reference, tmp_path, g, r):
    out, _ = reference
    m = _open(out / "metrics.nc").isel({"simulation.q": g, "realization": r})
    grid_set = Grid.parse(GRID).point_sets(g)
    args = ["run", NAME, "--out", str(tmp_path / "run"), "--quiet"]
    for s in [*SETS, *grid_set]:
        args += ["--set", s]
    assert main([*args, "--grid-point", str(g), "--realization", str(r)]) == 0
    s = json.loads((tmp_path / "run" / "summary.json").read_text())

    def same(stored, value):
        if value is None:
            return bool(np.isnan(stored))
        if isinstance(value, bool):
            return bool(stored) == value
        return float(stored) == float(value)  # exact: JSON keeps every bit of a float

    for i, f in enumerate(s["followers"]):
        for k in FOLLOWER_METRICS:
            assert same(m[k].values[i], f[k]), (k, i)
    for k in SWARM_METRICS:
        assert same(m[f"swarm_{k}"].values, s["swarm"][k]), k
    assert bool(m["diverged"]) == (s["status"] != "ok")


def test_same_bits_across_batch_sizes_and_worker_counts(reference, cluster, tmp_path):
    out, _ = reference
    ref = _open(out / "metrics.nc")
    # in this process, one batch per grid point
    a = sweep(NAME, RUNS, tmp_path / "a", grid=GRID, sets=SETS, workers=0, figures=False)
    assert a.batch_size == RUNS
    assert_same_bits(ref, a.metrics)
    # the embedded local cluster with one worker, through the command
    args = ["sweep", NAME, "--runs", str(RUNS), "--out", str(tmp_path / "b"), "--quiet"]
    args += ["--grid", GRID[0], "--set", SETS[0], "--workers", "1", "--batch", "3"]
    env = dict(os.environ)
    assert main([*args, "--no-figures"]) == 0
    assert dict(os.environ) == env  # the embedded cluster leaves no variables behind
    assert_same_bits(ref, _open(tmp_path / "b" / "metrics.nc"))
    assert _store_batches(tmp_path / "b") == [(0, 0, 3), (0, 3, 4), (1, 0, 3), (1, 3, 4)]
    # an existing cluster of two workers, batches of two
    c, _ = cluster
    d = sweep(
        NAME, RUNS, tmp_path / "d", grid=GRID, sets=SETS, scheduler=c.scheduler_address, batch=2
    )
    assert d.workers == 2
    assert_same_bits(ref, d.metrics)


def test_diverging_batch_is_split_so_others_keep_their_bits(reference, tmp_path, monkeypatch):
    """A batch the engine stopped for one realization is rerun in halves."""
    out, _ = reference
    real = batch_mod._simulate
    calls = []

    def fake(sc, g, r0, n, caught, series=True):
        calls.append((g, r0, n))
        status, ds = real(sc, g, r0, n, caught, series)
        return ("diverged" if n > 1 and r0 <= 2 < r0 + n else status), ds

    monkeypatch.setattr(batch_mod, "_simulate", fake)
    res = sweep(NAME, RUNS, tmp_path / "s", grid=GRID, sets=SETS, workers=0, figures=False)
    assert (0, 0, 4) in calls
    assert (0, 2, 1) in calls  # realization 2 ended up alone
    assert_same_bits(_open(out / "metrics.nc"), res.metrics)


# ---------------------------------------------------------------------- resume and retry


def test_interrupt_then_resume_computes_only_the_missing(reference, tmp_path):
    out, _ = reference
    store = tmp_path / "s"
    seen = []

    def stop_after_three(b, done, total):
        seen.append((b.g, b.r0, b.r1))
        if len(seen) == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        sweep(
            NAME, RUNS, store, grid=GRID, sets=SETS, workers=0, batch=1, on_commit=stop_after_three
        )
    assert sorted(seen) == _store_batches(store)
    assert not (store / "metrics.nc").exists()  # never a complete-looking result
    (store / "batches" / ".g000001-r00000000-00000004.nc.tmp").write_bytes(b"half a file")
    again = []
    res = sweep(
        NAME,
        RUNS,
        store,
        grid=GRID,
        sets=SETS,
        workers=0,
        batch=4,
        on_commit=lambda b, done, total: again.append((b.g, b.r0, b.r1)),
    )
    assert res.computed == 2 * RUNS - 3
    assert again == [(0, 3, 4), (1, 0, 4)]
    assert sorted(seen + again) == _store_batches(store)
    assert not list((store / "batches").glob(".*"))
    assert_same_bits(_open(out / "metrics.nc"), res.metrics)
    done = sweep(NAME, RUNS, store, grid=GRID, sets=SETS, workers=0, figures=False)
    assert done.computed == 0


def test_killed_process_then_same_command_resumes(reference, tmp_path):
    out, _ = reference
    store = tmp_path / "s"
    code = textwrap.dedent(
        f"""
        import time
        from fomas.sweep import sweep
        sweep({NAME!r}, {RUNS}, {str(store)!r}, grid={GRID!r}, sets={SETS!r}, workers=0,
              batch=1, figures=False, on_commit=lambda *a: time.sleep(0.5))
        """
    )
    proc = subprocess.Popen([sys.executable, "-c", code], stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if (store / "batches").exists() and len(list((store / "batches").glob("g*.nc"))) >= 2:
                break
            time.sleep(0.05)
        assert proc.poll() is None, proc.stderr.read().decode()
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    before = _store_batches(store)
    assert 2 <= len(before) < 2 * RUNS
    args = ["sweep", NAME, "--runs", str(RUNS), "--out", str(store), "--quiet", "--workers", "0"]
    assert main([*args, "--grid", GRID[0], "--set", SETS[0], "--no-figures"]) == 0
    after = _store_batches(store)
    covered = np.zeros((2, RUNS), dtype=int)
    for g, r0, r1 in after:
        covered[g, r0:r1] += 1
    assert (covered == 1).all()
    assert set(before) <= set(after)
    assert_same_bits(_open(out / "metrics.nc"), _open(store / "metrics.nc"))


def test_killed_worker_is_retried(reference, cluster, tmp_path):
    """A worker process killed while it holds a batch: the batch reruns elsewhere."""
    import threading

    out, _ = reference
    c, client = cluster
    pids = client.run(os.getpid)
    killed: list[tuple[int, list[str]]] = []
    stop = threading.Event()

    def kill_the_first_busy_worker():
        while not stop.is_set():
            busy = {w: keys for w, keys in client.processing().items() if keys and w in pids}
            if busy:
                w, keys = next(iter(busy.items()))
                os.kill(pids[w], signal.SIGKILL)
                killed.append((pids[w], [str(k) for k in keys]))
                return
            time.sleep(0.002)

    killer = threading.Thread(target=kill_the_first_busy_worker, daemon=True)
    killer.start()
    try:
        res = sweep(
            NAME,
            RUNS,
            tmp_path / "s",
            grid=GRID,
            sets=SETS,
            scheduler=c.scheduler_address,
            batch=2,
            figures=False,
        )
    finally:
        stop.set()
        killer.join()
    assert killed, "no worker held a batch"
    pid, keys = killed[0]
    lost = {re.search(r"g\d+-r\d+-\d+", k)[0] for k in keys}
    committed = {p.stem for p in (tmp_path / "s" / "batches").glob("g*.nc")}
    assert lost <= committed  # the killed worker's batches were rerun and committed
    assert res.computed == 2 * RUNS
    assert_same_bits(_open(out / "metrics.nc"), res.metrics)
    client.wait_for_workers(2, timeout=60)
    assert pid not in client.run(os.getpid).values()  # the nanny started a new worker


# ---------------------------------------------------------------------- refusals


@pytest.mark.parametrize(
    ("change", "field"),
    [
        (["--grid", "simulation.q=0.8,0.95"], "grid_values"),
        (["--grid", "trigger.delta=0.01,0.02"], "grid_keys"),
        (["--grid", GRID[0], "--set", "simulation.seed=9"], "sets"),
        (["--grid", GRID[0], "--runs", "5"], "runs"),
    ],
)
def test_store_of_another_sweep_is_refused(reference, capsys, change, field):
    out, _ = reference
    before = _store_batches(out)
    args = ["sweep", NAME, "--out", str(out), "--quiet", "--workers", "0", "--set", SETS[0]]
    if "--runs" not in change:
        args += ["--runs", str(RUNS)]
    assert main([*args, *change]) == 2
    err = capsys.readouterr().err
    assert "made by a different sweep" in err
    assert f"`{field}`" in err
    assert _store_batches(out) == before


def test_other_directory_and_other_scenario_refused(reference, tmp_path, capsys):
    out, _ = reference
    (tmp_path / "keep.txt").write_text("x")
    args = ["--runs", str(RUNS), "--quiet", "--workers", "0", "--set", SETS[0], "--grid", GRID[0]]
    assert main(["sweep", NAME, "--out", str(tmp_path), *args]) == 2
    assert "not empty" in capsys.readouterr().err
    assert main(["sweep", "example2", "--out", str(out), *args]) == 2
    assert "`scenario_sha256`" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("grid", "match"),
    [
        ("simulation.qq=0.8,0.9", r"unknown key `simulation.qq`; did you mean `q`.*t_end"),
        ("simulaton.q=0.8", r"unknown table `\[simulaton\]`; did you mean `simulation`"),
        ("simulation.q=0.8,abc", r"simulation.q=abc.*must be a finite number"),
        ("simulation.q=0.8,1.5", r"simulation.q=1.5.*`simulation\.q` = 1\.5: must be in \(0, 1\]"),
        ("controller.law=plain,pid", r"controller.law=pid.*must be one of 'plain', 'smc'"),
        ("simulation.q=", r"empty value"),
        ("simulation.q=0.8,0.80", r"given twice"),
        ("q=0.8", r"keys are table.key"),
        ("simulation.t_end=0.3", r"also given with --set"),
    ],
)
def test_bad_grid_refused_with_valid_names(tmp_path, capsys, grid, match):
    out = tmp_path / "s"
    args = ["sweep", NAME, "--runs", "2", "--out", str(out), "--quiet", "--workers", "0"]
    assert main([*args, "--set", SETS[0], "--grid", grid]) == 2
    assert re.search(match, capsys.readouterr().err)
    assert not out.exists()


def test_bad_runs_and_batch_refused(tmp_path):
    from fomas.errors import InputError

    with pytest.raises(InputError, match="`runs` must be an integer >= 1, got 0"):
        sweep(NAME, 0, tmp_path / "s", workers=0)
    with pytest.raises(InputError, match="`batch` must be an integer >= 1, got 0"):
        sweep(NAME, 2, tmp_path / "s", workers=0, batch=0)
    with pytest.raises(InputError, match="not both"):
        sweep(NAME, 2, tmp_path / "s", workers=2, scheduler="tcp://127.0.0.1:1")


# ---------------------------------------------------------------------- statistics


def test_summary_statistics_match_numpy(reference):
    out, _ = reference
    m = _open(out / "metrics.nc")
    st = _open(out / "stats.nc")
    names = ["swarm_mean_final_error", "swarm_events_total", "swarm_max_error", "max_error"]
    names += ["claim_table_1", "swarm_mean_settling_time"]
    for name in names:
        for gi in range(m.sizes["simulation.q"]):
            vals = m[name].isel({"simulation.q": gi}).values.astype(float)
            s = st[name].isel({"simulation.q": gi})
            vals = np.moveaxis(vals, 0, -1)  # realization last
            ok = np.isfinite(vals)
            n = ok.sum(axis=-1)
            assert np.array_equal(s.sel(stat="n").values, n)
            if not ok.all():
                assert np.isnan(s.sel(stat="mean").values[n == 0]).all()
                continue
            mean = vals.mean(axis=-1)
            std = vals.std(axis=-1, ddof=1)
            half = sps.t.ppf(0.975, RUNS - 1) * std / np.sqrt(RUNS)
            np.testing.assert_allclose(s.sel(stat="mean").values, mean, rtol=1e-12)
            np.testing.assert_allclose(s.sel(stat="std").values, std, rtol=1e-10, atol=1e-300)
            np.testing.assert_allclose(s.sel(stat="ci95_low").values, mean - half, rtol=1e-10)
            np.testing.assert_allclose(s.sel(stat="ci95_high").values, mean + half, rtol=1e-10)
            q = np.quantile(vals, [0.025, 0.975], axis=-1)
            np.testing.assert_allclose(s.sel(stat="q025").values, q[0], rtol=1e-12)
            np.testing.assert_allclose(s.sel(stat="q975").values, q[1], rtol=1e-12)
    csv = (out / "summary.csv").read_text().splitlines()
    assert csv[0] == "grid_point,simulation.q,metric,n,mean,std,ci95_low,ci95_high,q025,q975"
    row = next(r for r in csv if r.startswith("1,0.9,swarm_mean_final_error,"))
    mean = float(row.split(",")[4])
    vals = m["swarm_mean_final_error"].isel({"simulation.q": 1}).values
    assert mean == pytest.approx(vals.mean(), rel=1e-15)


def test_save_series_and_cli_table(tmp_path, capsys):
    out = tmp_path / "s"
    args = ["sweep", NAME, "--runs", "2", "--out", str(out), "--workers", "0", "--save-series"]
    assert main([*args, "--set", SETS[0], "--no-figures"]) == 0
    text = capsys.readouterr().out
    assert "grid point 0: the scenario (2 runs)" in text
    assert re.search(r"swarm_mean_final_error\s+2\s", text)
    assert "computed 2 of 2 realizations in 1 batches" in text
    (series,) = (out / "series").iterdir()
    ds = _open(series)
    assert list(ds["realization"].values) == [0, 1]
    m = _open(out / "metrics.nc")
    assert dict(m.sizes) == {"realization": 2, "follower": 12}
    from fomas.analysis import summary

    s = summary(ds, realization=1)
    assert s["swarm"]["mean_final_error"] == float(m["swarm_mean_final_error"].values[1])


def test_force_replaces_a_store_and_orphan_series_are_dropped(tmp_path):
    out = tmp_path / "s"
    args = ["sweep", NAME, "--runs", "2", "--out", str(out), "--quiet", "--workers", "0"]
    args += ["--set", SETS[0], "--no-figures"]
    assert main([*args, "--grid", "simulation.q=0.8"]) == 0
    assert main([*args, "--grid", "simulation.q=0.9"]) == 2
    assert main([*args, "--grid", "simulation.q=0.9", "--force", "--save-series"]) == 0
    assert _open(out / "metrics.nc")["simulation.q"].values.tolist() == [0.9]
    # series whose batch never committed (killed between the two writes) are removed
    (out / "batches" / "g000000-r00000000-00000002.nc").unlink()
    orphan = out / "series" / "g000000-r00000000-00000002-p0.nc"
    assert orphan.exists()
    with Store.open(out) as st:
        assert st.missing() == [(0, 0, 2)]
    assert not orphan.exists()


def test_padded_followers_are_not_counted(tmp_path):
    """A grid over the swarm size pads the smaller points' follower counts with -1."""
    res = sweep(
        "example2",
        2,
        tmp_path / "s",
        grid=["network.followers=4,6"],
        sets=["simulation.t_end=0.2"],
        workers=0,
        figures=False,
    )
    ev = res.stats["events"].sel(stat="n")
    small = ev.isel({"network.followers": 0})
    assert small.sel(follower=[0, 1, 2, 3]).values.tolist() == [2.0] * 4
    assert small.sel(follower=[4, 5]).values.tolist() == [0.0, 0.0]
    assert np.isnan(res.stats["events"].sel(stat="mean").isel({"network.followers": 0})[4])
    assert (res.stats["events"].sel(stat="mean").isel({"network.followers": 1}) > 0).all()


def test_scenario_object_overrides_belong_to_the_store(tmp_path):
    from fomas.errors import ConfigError as _ConfigError
    from fomas.scenario import load

    base = load("example1")
    a = base.with_overrides(["simulation.t_end=0.2"])
    sweep(a, 1, tmp_path / "s", workers=0, figures=False)
    b = base.with_overrides(["simulation.t_end=0.3"])
    with pytest.raises(_ConfigError, match="different sweep"):
        sweep(b, 1, tmp_path / "s", workers=0, figures=False)


def test_netcdf4_store_same_numbers_and_resumed_only_in_its_format(reference, tmp_path):
    pytest.importorskip("h5netcdf")
    ref_out, ref = reference
    out = tmp_path / "nc4"
    res = sweep(NAME, RUNS, out, grid=GRID, sets=SETS, workers=0, results_format="netcdf4")
    assert json.loads((out / "sweep.json").read_text())["results_format"] == "netcdf4"
    for p in [*sorted((out / "batches").glob("*.nc")), out / "metrics.nc", out / "stats.nc"]:
        assert p.read_bytes()[:4] == b"\x89HDF", p
    with xr.open_dataset(out / "metrics.nc", engine="h5netcdf") as ds:
        nc4 = ds.load()
    assert int(nc4.attrs["runs"]) == RUNS
    assert_same_bits(_open(ref_out / "metrics.nc"), nc4)
    assert_same_bits(ref.metrics, res.metrics)
    # the same sweep asked for in the other format is refused, naming the field and the fix
    with pytest.raises(ConfigError, match=r"results_format.*add --format netcdf4"):
        sweep(NAME, RUNS, out, grid=GRID, sets=SETS, workers=0, results_format="netcdf3")
    # without a format it resumes in its own
    assert sweep(NAME, RUNS, out, grid=GRID, sets=SETS, workers=0, figures=False).computed == 0
    # and the report reads it
    from fomas.report import write_report

    assert write_report(out).exists()


def test_store_made_before_the_format_field_resumes_as_netcdf3(reference, tmp_path):
    import shutil

    ref_out, _ = reference
    old = tmp_path / "old"
    shutil.copytree(ref_out, old)
    man = json.loads((old / "sweep.json").read_text())
    del man["results_format"]
    (old / "sweep.json").write_text(json.dumps(man))
    again = sweep(NAME, RUNS, old, grid=GRID, sets=SETS, workers=0, figures=False)
    assert again.computed == 0


def test_bad_format_refused_before_any_work(tmp_path):
    with pytest.raises(ConfigError, match="--format must be one of"):
        sweep(NAME, 2, tmp_path / "s", workers=0, results_format="zarr")
    assert not (tmp_path / "s").exists()


def test_a_users_files_in_the_store_never_become_fomas_s(reference, tmp_path):
    import shutil

    from fomas.report import write_report

    ref_out, _ = reference
    store = tmp_path / "store"
    shutil.copytree(ref_out, store)
    (store / "report.html").write_text("my notes")
    (store / "notes.txt").write_text("mine")
    # the sweep resumed (nothing to compute) rewrites its marker: the user's files stay out
    sweep(NAME, RUNS, store, grid=GRID, sets=SETS, workers=0, figures=False)
    marker = json.loads((store / ".fomas-output").read_text())
    assert "report.html" not in marker["files"]
    assert "notes.txt" not in marker["files"]
    with pytest.raises(ConfigError, match="fomas did not write it"):
        write_report(store)
    assert (store / "report.html").read_text() == "my notes"
    with pytest.raises(ConfigError, match=r"notes\.txt, report\.html"):
        sweep(NAME, RUNS, store, grid=GRID, sets=SETS, workers=0, force=True)
    assert (store / "report.html").read_text() == "my notes"
