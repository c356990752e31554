"""Nothing lost, nothing outside --out: bad input refused before work, faults survived.

Every case of the reliability issue, as a user meets it through ``fomas`` (in-process
through :func:`fomas.cli.main`, or as a subprocess where signals are involved). Tests
that need to mount a filesystem skip where they cannot; none touches anything outside
its temporary directory.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import signal
import stat
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

import fomas.sim
from fomas.cli import main
from fomas.files import MARKER, STAGING_LOCK, clean_stale, owned

SHORT = ["--set", "simulation.t_end=0.3", "--quiet"]


def _sweep(out, *more: str, runs: int = 1) -> list[str]:
    """A short in-process sweep of example1 into ``out``."""
    return ["sweep", "example1", "--runs", str(runs), "--workers", "0", "--quiet",
            "--set", "simulation.t_end=0.05", "--out", str(out), *more]  # fmt: skip


def _tree(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


@pytest.fixture
def no_sim(monkeypatch):
    """Fail the test if a simulation starts (the refusal must come before any work)."""

    def boom(*a, **k):
        raise AssertionError("the simulation started before the input was refused")

    monkeypatch.setattr(fomas.sim, "simulate", boom)


def _err(capsys) -> str:
    return capsys.readouterr().err


# -- data loss and paths ---------------------------------------------------------------
@pytest.mark.parametrize("where", [".", "..", "HOME", "/"])
def test_force_never_removes_cwd_ancestors_home_or_root(
    where, tmp_path, monkeypatch, capsys, no_sim
):
    cwd = tmp_path / "work" / "project"
    cwd.mkdir(parents=True)
    (cwd / "notes.txt").write_text("mine")
    (tmp_path / "work" / "other.txt").write_text("mine too")
    monkeypatch.chdir(cwd)
    monkeypatch.setenv("HOME", str(tmp_path / "work"))
    for var in ("XDG_CACHE_HOME", "XDG_CONFIG_HOME", "MPLCONFIGDIR"):  # dependencies' caches
        monkeypatch.setenv(var, str(tmp_path.parent / f"{tmp_path.name}-{var}"))
    before = _tree(tmp_path)
    out = str(tmp_path / "work") if where == "HOME" else where
    for cmd in (["run", "example2"], ["compare", "example2"]):
        assert main([*cmd, "--out", out, "--force", *SHORT]) == 2
        assert "fomas: error: --out" in _err(capsys)
    assert (
        main(["sweep", "example2", "--runs", "1", "--workers", "0", "--out", out, "--force"]) == 2
    )
    assert "fomas: error: --out" in _err(capsys)
    assert _tree(tmp_path) == before


@pytest.mark.parametrize("cmd", ["run", "compare"])
@pytest.mark.parametrize("force", [False, True])
def test_a_refused_out_is_named_before_the_scenario_warns(cmd, force, tmp_path, capsys):
    # example2 warns about Lemma 5 when its parts are built; a refused --out comes first
    user = tmp_path / "mine"
    user.mkdir()
    (user / "data.csv").write_text("1,2")
    assert main([cmd, "example2", "--out", str(user), *(["--force"] * force), *SHORT]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert err[0].startswith(f"fomas: error: --out {user} ")
    assert (user / "data.csv").read_text() == "1,2"


def test_force_replaces_only_what_fomas_wrote(tmp_path, capsys):
    user = tmp_path / "mine"
    user.mkdir()
    (user / "data.csv").write_text("1,2")
    assert main(["run", "example1", "--out", str(user), "--force", *SHORT]) == 2
    assert "was not written by fomas" in _err(capsys)
    assert (user / "data.csv").read_text() == "1,2"

    out = tmp_path / "res"
    assert main(["run", "example1", "--out", str(out), *SHORT]) == 0
    files = owned(out)
    assert "results.nc" in files
    assert "figures/graph.png" in files
    assert set(files) == set(_tree(out)) - {MARKER}
    (out / "figures" / "my-edit.png").write_bytes(b"x")
    assert main(["run", "example1", "--out", str(out), "--force", *SHORT]) == 2
    assert "figures/my-edit.png" in _err(capsys)
    assert (out / "figures" / "my-edit.png").exists()
    (out / "figures" / "my-edit.png").unlink()
    stamp = (out / "results.nc").stat().st_mtime_ns
    assert main(["run", "example1", "--out", str(out), "--force", "--seed", "3", *SHORT]) == 0
    assert (out / "results.nc").stat().st_mtime_ns != stamp
    assert json.loads((out / "summary.json").read_text())["seed"] == 3
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".fomas-")] == []


def test_sweep_force_replaces_only_a_store_fomas_wrote(tmp_path, capsys):
    args = ["sweep", "example1", "--runs", "1", "--workers", "0", "--no-figures", "--quiet"]
    args += ["--set", "simulation.t_end=0.05"]
    plain = tmp_path / "plain"
    plain.mkdir()
    (plain / "keep.txt").write_text("k")
    assert main([*args, "--out", str(plain), "--force"]) == 2
    assert "not a sweep store" in _err(capsys)
    store = tmp_path / "store"
    assert main([*args, "--out", str(store)]) == 0
    (store / "batches" / "notes.txt").write_text("mine")
    assert main([*args, "--out", str(store), "--force"]) == 2
    assert "batches/notes.txt" in _err(capsys)
    (store / "batches" / "notes.txt").unlink()
    assert main([*args, "--out", str(store), "--force"]) == 0
    assert (plain / "keep.txt").exists()


@pytest.mark.parametrize("name", ["../../victim", "a/b", ".hidden", "-x", "", "x" * 101, "a b"])
def test_scenario_name_is_a_slug(name, tmp_path, monkeypatch, capsys, no_sim):
    from fomas.scenario import shipped_path

    text = shipped_path("example1").read_text().replace('name = "example1"', f"name = {name!r}")
    f = tmp_path / "s" / "sc.toml"
    f.parent.mkdir()
    f.write_text(text)
    monkeypatch.chdir(f.parent)
    before = _tree(tmp_path)
    assert main(["run", str(f), "--force", *SHORT]) == 2
    assert "`scenario.name`" in _err(capsys)
    assert main(["run", "example1", "--set", f"scenario.name={json.dumps(name)}", *SHORT]) == 2
    assert _tree(tmp_path) == before


def test_a_file_without_name_gets_a_slug_of_its_stem(tmp_path, monkeypatch):
    from fomas.scenario import load, shipped_path

    text = shipped_path("example1").read_text().replace('name = "example1"\n', "")
    f = tmp_path / "my scenario.v2.toml"
    f.write_text(text)
    assert load(str(f)).name == "my-scenario.v2"


def _ro_mount(path: Path):
    path.mkdir()
    r = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "ro,size=1m", "tmpfs", str(path)], capture_output=True
    )
    if r.returncode != 0:
        pytest.skip(f"cannot mount a read-only tmpfs here: {r.stderr.decode().strip()}")
    return path


@pytest.mark.parametrize(
    "case", ["under-file", "dangling-link", "link-to-dir", "proc", "read-only"]
)
def test_unwritable_out_is_refused_before_any_work(case, tmp_path, capsys, no_sim):
    mount = None
    if case == "under-file":
        (tmp_path / "f").write_text("x")
        out = tmp_path / "f" / "sub" / "out"
    elif case == "dangling-link":
        out = tmp_path / "link"
        out.symlink_to(tmp_path / "nowhere")
    elif case == "link-to-dir":
        (tmp_path / "real").mkdir()
        out = tmp_path / "link"
        out.symlink_to(tmp_path / "real")
    elif case == "proc":
        out = Path("/proc/fomas-test-out")
    else:
        mount = _ro_mount(tmp_path / "ro")
        out = mount / "out"
    try:
        assert main(["run", "example1", "--out", str(out), *SHORT]) == 2
        err = _err(capsys)
        assert err.splitlines()[-1].startswith("fomas: error: --out"), err
        assert "Traceback" not in err
        if case == "read-only":
            assert "read-only" in err
    finally:
        if mount is not None:
            subprocess.run(["umount", str(mount)], check=False)
    if case == "under-file":
        assert (tmp_path / "f").read_text() == "x"
    if case in ("dangling-link", "link-to-dir"):
        assert out.is_symlink()


def _tmpfs(path: Path, size: str) -> Path:
    path.mkdir()
    r = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)], capture_output=True
    )
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.decode().strip()}")
    return path


def test_disk_that_fills_up_keeps_the_complete_files(tmp_path, capsys):
    """results.nc and summary.json fit, the figures do not: kept and said so (exit 4)."""
    probe = tmp_path / "probe"
    assert main(["run", "example1", "--out", str(probe), *SHORT]) == 0
    data = sum((probe / n).stat().st_size for n in ("results.nc", "summary.json"))
    figs = sum(p.stat().st_size for p in (probe / "figures").iterdir())
    assert figs > 64 * 1024
    disk = _tmpfs(tmp_path / "disk", f"{(data + 64 * 1024) // 1024}k")
    try:
        out = disk / "out"
        rc = main(["run", "example1", "--out", str(out), *SHORT])
        err = _err(capsys)
        assert rc == 4, err
        assert "no space left" in err
        assert "kept in" in err
        assert "missing: figures" in err
        assert "Traceback" not in err
        assert (out / "summary.json").read_bytes() == (probe / "summary.json").read_bytes()
        with xr.open_dataset(out / "results.nc", engine="scipy") as ds:
            assert ds.sizes["time"] > 0
        mark = json.loads((out / MARKER).read_text())
        assert mark["complete"] is False
        assert mark["missing"] == ["figures"]
        assert not (out / "figures").exists()
        assert [p.name for p in disk.iterdir()] == ["out"]  # no staging left behind
    finally:
        subprocess.run(["umount", str(disk)], check=False)


def test_write_failure_of_the_results_leaves_out_as_it_was(tmp_path, monkeypatch, capsys):
    import fomas.files

    def full(ds, path, fmt="netcdf3"):
        Path(path).write_bytes(b"partial")
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr(fomas.files, "write_netcdf", full)
    monkeypatch.setattr(fomas.files, "write_nc3_plan", full)  # (written without xarray)
    out = tmp_path / "out"
    assert main(["run", "example1", "--out", str(out), *SHORT]) == 4
    err = _err(capsys)
    assert "could not write" in err
    assert "nothing was written" in err
    assert list(tmp_path.iterdir()) == []


def test_not_enough_disk_for_the_results_is_refused_before_work(tmp_path, capsys, no_sim):
    disk = _tmpfs(tmp_path / "disk", "64k")
    try:
        rc = main(
            [
                "run",
                "example1",
                "--out",
                str(disk / "o"),
                "--set",
                "simulation.save_every=1",
                "--quiet",
            ]
        )
        assert rc == 2
        err = _err(capsys)
        assert "free on that filesystem" in err
        assert list(disk.iterdir()) == []
    finally:
        subprocess.run(["umount", str(disk)], check=False)


def test_stale_staging_is_cleaned_locked_and_foreign_kept(tmp_path):
    old = time.time() - 3600
    stale = tmp_path / ".fomas-aaaaaaaa"
    stale.mkdir()
    (stale / "results.nc").write_bytes(b"half")
    (stale / STAGING_LOCK).write_text("")
    os.utime(stale / STAGING_LOCK, (old, old))
    busy = tmp_path / ".fomas-bbbbbbbb"
    busy.mkdir()
    (busy / STAGING_LOCK).write_text("")
    os.utime(busy / STAGING_LOCK, (old, old))
    fresh = tmp_path / ".fomas-cccccccc"
    fresh.mkdir()
    (fresh / STAGING_LOCK).write_text("")
    foreign = tmp_path / ".fomas-dddddddd"
    foreign.mkdir()
    (foreign / "mine.txt").write_text("x")
    with open(busy / STAGING_LOCK) as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        assert main(["run", "example1", "--out", str(tmp_path / "out"), *SHORT]) == 0
        assert not stale.exists()
        assert busy.exists()
        assert fresh.exists()
        assert foreign.exists()
    assert clean_stale(tmp_path) == [busy]


def test_killed_run_leaves_staging_that_the_next_run_removes(tmp_path):
    out = tmp_path / "out"
    p = subprocess.Popen(
        [sys.executable, "-m", "fomas.cli", "run", "example2", "--out", str(out), "--quiet"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    staged = []
    for _ in range(300):  # until the staging directory holds its lock
        staged = [d for d in tmp_path.iterdir() if d.name.startswith(".fomas-")]
        if staged and (staged[0] / STAGING_LOCK).exists():
            break
        time.sleep(0.05)
    p.kill()
    p.wait()
    assert len(staged) == 1
    assert not out.exists()
    lock = staged[0] / STAGING_LOCK
    old = time.time() - 3600
    os.utime(lock, (old, old))
    assert main(["run", "example1", "--out", str(out), *SHORT]) == 0
    assert [d.name for d in tmp_path.iterdir()] == ["out"]


def test_an_empty_staging_directory_left_by_a_kill_is_removed_when_old(tmp_path):
    # a fomas killed between making its staging directory and locking it leaves it empty
    from fomas.files import clean_stale

    early = tmp_path / ".fomas-abcd1234"
    early.mkdir()
    fresh = tmp_path / ".fomas-efgh5678"
    fresh.mkdir()
    kept = tmp_path / ".fomas-ijkl9012"  # not empty and no lock: not provably fomas's
    kept.mkdir()
    (kept / "data.csv").write_text("1,2")
    old = time.time() - 3600
    for d in (early, kept):
        os.utime(d, (old, old))
    assert clean_stale(tmp_path) == [early]
    assert sorted(d.name for d in tmp_path.iterdir()) == [fresh.name, kept.name]
    assert (kept / "data.csv").read_text() == "1,2"


@pytest.mark.parametrize("mask", [0o022, 0o077, 0o002])
def test_modes_follow_the_umask(mask, tmp_path):
    old = os.umask(mask)
    try:
        assert main(["run", "example1", "--out", str(tmp_path / "o"), *SHORT]) == 0
        assert main(_sweep(tmp_path / "s")) == 0
    finally:
        os.umask(old)
    for root in (tmp_path / "o", tmp_path / "s"):
        for p in [root, *root.rglob("*")]:
            if p.name == ".lock":
                continue
            want = (0o777 if p.is_dir() else 0o666) & ~mask
            assert stat.S_IMODE(p.stat().st_mode) == want, (p, oct(p.stat().st_mode))


# -- late or raw failures -----------------------------------------------------------------
@pytest.mark.parametrize("seed", [2**31, 2**32 + 5, 2**63 - 1])
def test_every_accepted_seed_round_trips(seed, tmp_path):
    out = tmp_path / "o"
    assert main(["run", "example1", "--out", str(out), "--seed", str(seed), *SHORT]) == 0
    with xr.open_dataset(out / "results.nc", engine="scipy") as ds:
        assert int(ds.attrs["seed"]) == seed
    assert json.loads((out / "summary.json").read_text())["seed"] == seed
    store = tmp_path / "s"
    args = ["sweep", "example1", "--runs", "1", "--workers", "0", "--quiet", "--save-series"]
    args += ["--set", "simulation.t_end=0.05", "--set", f"simulation.seed={seed}"]
    assert main([*args, "--out", str(store)]) == 0
    (series,) = (store / "series").iterdir()
    with xr.open_dataset(series, engine="scipy") as ds:
        assert int(ds.attrs["seed"]) == seed


def test_seed_beyond_63_bits_is_refused(capsys, no_sim):
    assert main(["run", "example1", "--seed", str(2**63), *SHORT]) == 2
    assert "`simulation.seed`" in _err(capsys)


def test_memory_estimate_refuses_before_anything_is_allocated(capsys, no_sim, monkeypatch):
    t0 = time.perf_counter()
    assert main(["run", "example2", "--set", "network.followers=200000", "--quiet"]) == 2
    err = _err(capsys)
    assert time.perf_counter() - t0 < 30  # refused from the sizes, not after building
    assert "needs about" in err
    assert "available" in err
    assert "save_every" in err
    assert "network.followers" in err
    monkeypatch.setenv("FOMAS_MEMORY_LIMIT", str(2 * 2**30))
    assert (
        main(
            [
                "run",
                "example2",
                "--set",
                "simulation.t_end=2000",
                "--set",
                "simulation.save_every=1",
                "--quiet",
            ]
        )
        == 2
    )
    err = _err(capsys)
    assert "GiB of memory" in err
    assert "saved series" in err


def test_memory_estimate_covers_the_python_api(monkeypatch):
    from fomas.errors import FomasWarning, InputError
    from fomas.scenario import load

    with pytest.warns(FomasWarning, match="Lemma 5"):
        sw = load("example1").swarm()
    monkeypatch.setenv("FOMAS_MEMORY_LIMIT", str(2**30))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FomasWarning)
        with pytest.raises(InputError, match=r"needs about .* shrink it with save_every"):
            fomas.sim.simulate(sw, 2000.0, 1e-3, n_realizations=4)


def test_footprint_estimate_is_near_the_measured_peak():
    """The estimate against the peak measured for example2 with every step saved
    (452 MiB at T = 20 s, 562 MiB at T = 40 s): within 25 %."""
    from fomas.scenario import load

    for t_end, peak in ((20, 452), (40, 562)):
        sc = load("example2").with_overrides(
            [f"simulation.t_end={t_end}", "simulation.save_every=1"]
        )
        est = sc.footprint().certain / 2**20
        assert abs(est - peak) / peak < 0.25, (t_end, est, peak)


def test_compare_checks_every_row_before_the_first_runs(capsys, no_sim, tmp_path):
    out = tmp_path / "c"
    assert main(["compare", "example1", "--out", str(out), "--set", "compare.eta=-1", *SHORT]) == 2
    err = _err(capsys)
    assert "eta" in err
    assert not out.exists()


def test_scenario_paths_that_are_not_files(tmp_path, capsys, no_sim):
    assert main(["run", str(tmp_path)]) == 2
    assert "is a directory" in _err(capsys)
    bad = tmp_path / "latin1.toml"
    bad.write_bytes("name = 'caf\xe9'\n".encode("latin-1"))
    assert main(["run", str(bad)]) == 2
    assert "not a UTF-8 text file" in _err(capsys)
    assert main(["validate", str(bad)]) == 2


def test_plot_refuses_what_is_not_a_fomas_results_file(tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["run", "example1", "--out", str(out), *SHORT]) == 0
    good = (out / "results.nc").read_bytes()
    cases = {"missing.nc": None, "truncated.nc": good[: len(good) // 3], "text.nc": b"hello\n"}
    for name, data in cases.items():
        if data is not None:
            (tmp_path / name).write_bytes(data)
    other = tmp_path / "other.nc"
    xr.Dataset({"a": ("x", np.arange(3.0))}).to_netcdf(other, engine="scipy")
    for p in [*(tmp_path / n for n in cases), other, tmp_path]:
        assert main(["plot", str(p)]) == 2, p
        err = _err(capsys)
        assert err.splitlines()[-1].startswith("fomas: error: "), err
        assert "Traceback" not in err
    assert main(["plot", str(other)]) == 2
    assert "not the results of a fomas run" in _err(capsys)
    assert main(["plot", str(out / "results.nc")]) == 0
    # figures remade in a fomas output stay fomas's own: --force still replaces it
    assert main(["run", "example1", "--out", str(out), "--force", *SHORT]) == 0


def _fomas(*args, **kw):
    return subprocess.Popen(
        [sys.executable, "-m", "fomas.cli", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **kw,
    )


@pytest.mark.parametrize("command", ["run", "compare"])
def test_ctrl_c_on_run_prints_one_line_and_exits_130(command, tmp_path):
    out = tmp_path / "o"
    p = _fomas(command, "example2", "--out", str(out), "--quiet")
    # wait until the work has started: the staging directory is there
    for _ in range(600):
        if any(d.name.startswith(".fomas-") for d in tmp_path.iterdir()):
            break
        time.sleep(0.05)
    time.sleep(0.5)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("warning:")]
    assert lines == [f"fomas: interrupted; nothing was written and {out} is as it was"]
    assert list(tmp_path.iterdir()) == []


def _descendants(pid: int) -> list[int]:
    """The live descendants of ``pid`` (Linux's /proc children lists)."""
    found, todo = [], [pid]
    while todo:
        p = todo.pop()
        for task in Path(f"/proc/{p}/task").glob("*"):
            with contextlib.suppress(OSError):
                kids = [int(k) for k in (task / "children").read_text().split()]
                found += kids
                todo += kids
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != "Z"


def test_ctrl_c_while_the_figures_are_drawn_stops_their_processes(tmp_path):
    # fomas run draws its figures in a process it forked (and that process's worker):
    # a Ctrl-C then stops both before the output is removed, so nothing is written after
    import multiprocessing as mp

    children = Path(f"/proc/{os.getpid()}/task/{os.getpid()}/children")
    if "fork" not in mp.get_all_start_methods() or not children.exists():
        pytest.skip("needs fork and Linux's /proc children lists")
    out = tmp_path / "o"
    env = {**os.environ, "FOMAS_FIGURE_WORKERS": "2"}
    p = _fomas("run", "example2", "--out", str(out), "--quiet", env=env)
    deadline = time.monotonic() + 300
    while p.poll() is None and time.monotonic() < deadline:
        if list(tmp_path.glob(".fomas-*/figures/*.png")):  # the figures are being drawn
            break
        time.sleep(0.002)
    else:
        p.kill()
        pytest.fail(f"no figure was drawn: {p.communicate()[1][-2000:]}")
    kids = _descendants(p.pid)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    assert list(tmp_path.iterdir()) == []
    assert kids, "no figure process"
    assert not [k for k in kids if _alive(k)]
    time.sleep(0.5)
    assert list(tmp_path.iterdir()) == []


def test_refused_scheduler_leaves_nothing(tmp_path, capsys):
    out = tmp_path / "store"
    assert (
        main(
            [
                "sweep",
                "example1",
                "--runs",
                "1",
                "--scheduler",
                "tcp://127.0.0.1:9",
                "--out",
                str(out),
                "--quiet",
            ]
        )
        == 2
    )
    assert "cannot connect" in _err(capsys)
    assert not out.exists()


def test_disk_full_while_a_sweep_commits_a_batch(tmp_path, monkeypatch, capsys):
    from fomas.sweep.store import Store

    real = Store.commit
    calls = []

    def commit(self, res):
        calls.append(res.batch.name)
        if len(calls) == 2:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(self, res)

    monkeypatch.setattr(Store, "commit", commit)
    args = _sweep(tmp_path / "s", "--batch", "1", runs=3)
    assert main(args) == 4
    err = _err(capsys)
    assert "could not commit batch" in err
    assert "1 of 3 realizations" in err
    assert "run the same command again" in err
    monkeypatch.setattr(Store, "commit", real)
    assert main(args) == 0
    assert "computed 2 of 3" not in _err(capsys)  # quiet
    with xr.open_dataset(tmp_path / "s" / "metrics.nc", engine="scipy") as m:
        assert bool(m["done"].all())


def test_lost_external_scheduler_ends_the_sweep_with_status_5(tmp_path):
    """A scheduler killed mid-sweep: one line (what is kept, how to resume), exit 5."""
    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    env = {**os.environ, "DASK_DISTRIBUTED__WORKER__DAEMON": "False"}
    sched = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "distributed.cli.dask_scheduler",
            "--host",
            "127.0.0.1",
            "--port",
            str(port),
            "--no-dashboard",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=env,
    )
    worker = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "distributed.cli.dask_worker",
            addr,
            "--nthreads",
            "1",
            "--no-dashboard",
            "--death-timeout",
            "5",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=env,
    )
    try:
        out = tmp_path / "s"
        p = _fomas(
            "sweep",
            "example1",
            "--runs",
            "200",
            "--batch",
            "2",
            "--scheduler",
            addr,
            "--set",
            "simulation.t_end=0.5",
            "--out",
            str(out),
            "--quiet",
        )
        for _ in range(1200):
            if (out / "batches").exists() and any((out / "batches").glob("g*.nc")):
                break
            if p.poll() is not None:
                break
            time.sleep(0.05)
        sched.kill()
        t0 = time.monotonic()
        _, err = p.communicate(timeout=90)
        assert time.monotonic() - t0 < 60
        assert p.returncode == 5, err
        lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("warning:")]
        assert len(lines) == 1, err
        assert "was lost mid-sweep" in lines[0]
        assert "run the same command again" in lines[0]
    finally:
        for proc in (sched, worker):
            with contextlib.suppress(ProcessLookupError):
                proc.kill()
            proc.wait()


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# -- physically void input ---------------------------------------------------------------
@pytest.mark.parametrize(
    "sets", [["saturation.limit=0"], ["saturation={ u_min = 0.5, u_max = 0.5 }"]]
)
def test_saturation_that_leaves_no_input_is_refused(sets, capsys, no_sim):
    assert main(["run", "example1", *(a for s in sets for a in ("--set", s)), "--quiet"]) == 2
    assert "saturation" in _err(capsys)


def test_delays_that_never_arrive_are_warned(tmp_path, capsys):
    out = tmp_path / "o"
    assert (
        main(
            [
                "run",
                "example2",
                "--out",
                str(out),
                "--set",
                "delay.tau=0.5",
                "--set",
                "simulation.t_end=0.4",
                "--quiet",
            ]
        )
        == 0
    )
    assert "no control input arrives during the run" in _err(capsys)
    assert main(["validate", "example2"]) == 0
    assert "no control input" not in _err(capsys)
    assert (
        main(
            [
                "run",
                "platoon",
                "--out",
                str(tmp_path / "p"),
                "--set",
                "links.delay=1.0",
                "--set",
                "simulation.t_end=0.5",
                "--quiet",
            ]
        )
        == 0
    )
    assert "no message arrives" in _err(capsys)


def test_rho_hat_never_leaves_its_interval(tmp_path):
    """The case that overshot: adaptive sliding-mode law, rho = 1, bias 0.3, no
    saturation (seen: -0.39 at t = 0.008 s, and 1.00003 above the top at q = 1)."""
    for q in ("0.85", "1"):
        out = tmp_path / f"q{q}"
        sets = [
            "controller={ law = 'smc', K = 2.5, C = [1.0, 1.0], eta = 0.1, gamma_rho = 50.0 }",
            "fault={ rho = 1.0, bias = 0.3 }",
            "saturation={}",
            f"simulation.q={q}",
            "simulation.t_end=1.0",
            "simulation.save_every=1",
        ]
        assert (
            main(
                [
                    "run",
                    "example2",
                    "--out",
                    str(out),
                    "--quiet",
                    *(a for s in sets for a in ("--set", s)),
                ]
            )
            == 0
        )
        with xr.open_dataset(out / "results.nc", engine="scipy") as ds:
            r = ds["rho_hat"].values
            assert r.min() >= 0.1, (q, r.min())
            assert r.max() <= 1.0, (q, r.max())
            assert r.min() == 0.1 or r.max() == 1.0  # the bounds were reached


# -- Python API -----------------------------------------------------------------------------
def test_solve_api_errors_and_partial_solution():
    import numba

    from fomas.errors import DivergenceError, InputError, SolverError
    from fomas.fractional import solve

    with pytest.raises(InputError, match="`y0` must hold at least one value"):
        solve(lambda t, y: y, np.zeros((0, 2)), 1.0, 0.1, 0.5)
    with pytest.raises(SolverError, match="`f` returned str"):
        solve(lambda t, y: "x", [1.0], 1.0, 0.1, 0.5)
    with pytest.raises(SolverError, match="`f` returned list"):
        solve(lambda t, y: [object()], [1.0], 1.0, 0.1, 0.5)

    @numba.njit
    def grow(t, y):
        return y * y

    for f in (lambda t, y: y * y, grow):
        with np.errstate(over="ignore"), pytest.raises(DivergenceError) as info:
            solve(f, np.array([1.0]), 10.0, 0.01, 0.9)
        sol = info.value.solution
        assert sol is not None
        assert sol.t.size > 50
        assert np.isfinite(sol.y).all()
        assert sol.y.shape == (sol.t.size, 1)
        assert sol.t[-1] < 1.0


def test_solve_accepts_a_constant_jacobian():
    from fomas.fractional import solve

    A = np.array([[-1.0, 0.3], [0.0, -2.0]])
    a = solve(lambda t, y: A @ y, [1.0, 1.0], 1.0, 0.01, 0.8, method="trap", jac=A)
    b = solve(lambda t, y: A @ y, [1.0, 1.0], 1.0, 0.01, 0.8, method="trap", jac=lambda t, y: A)
    assert np.array_equal(a.y, b.y)


# -- security -------------------------------------------------------------------------------
def test_embedded_cluster_refuses_an_outside_client():
    from fomas.sweep.runner import _client

    # the outsiders run in processes of their own: a refused Client left to the garbage
    # collector in this process can deadlock Dask's event loop
    outsider = (
        "import sys\n"
        "from distributed import Client\n"
        "from distributed.security import Security\n"
        "sec = Security.temporary() if sys.argv[2] == 'own' else None\n"
        "try:\n"
        "    c = Client(sys.argv[1], timeout='3s', security=sec)\n"
        "    print(c.submit(sum, [1, 2]).result())\n"
        "except Exception as exc:\n"
        "    print('refused', type(exc).__name__)\n"
    )
    with _client(1, None) as client:
        addr = client.scheduler.address
        assert addr.startswith("tls://127.0.0.1:")
        assert client.submit(int, "7").result() == 7
        for target, creds in ((addr, "none"), (addr, "own"), (addr.replace("tls", "tcp"), "none")):
            r = subprocess.run(
                [sys.executable, "-c", outsider, target, creds],
                capture_output=True,
                text=True,
                timeout=120,
            )
            assert r.stdout.startswith("refused"), (target, creds, r.stdout, r.stderr[-500:])


def test_sweep_on_a_tls_scheduler_with_credential_files(tmp_path, capsys):
    from distributed import LocalCluster
    from distributed.security import Security

    sec = Security.temporary()
    files = {}
    for flag, pem in (
        ("--tls-ca-file", sec.tls_ca_file),
        ("--tls-cert", sec.tls_client_cert),
        ("--tls-key", sec.tls_client_key),
    ):
        p = tmp_path / f"{flag.strip('-')}.pem"
        p.write_text(pem)
        files[flag] = str(p)
    with LocalCluster(
        n_workers=1,
        threads_per_worker=1,
        protocol="tls://",
        host="127.0.0.1",
        security=sec,
        dashboard_address=None,
    ) as cluster:
        args = [
            "sweep",
            "example1",
            "--runs",
            "2",
            "--scheduler",
            cluster.scheduler_address,
            "--set",
            "simulation.t_end=0.05",
            "--out",
            str(tmp_path / "s"),
            "--quiet",
            "--no-figures",
        ]
        assert main(args) == 2  # no credentials: refused, with the way to give them
        assert "--tls-ca-file" in _err(capsys)
        assert not (tmp_path / "s").exists()
        assert main([*args, *(a for kv in files.items() for a in kv)]) == 0
    assert (tmp_path / "s" / "metrics.nc").exists()


@pytest.mark.parametrize("case", ["file", "link", "dangling"])
def test_sweep_and_plot_out_that_is_a_file_or_a_link(case, tmp_path, capsys, no_sim):
    target = tmp_path / "target"
    if case == "file":
        out = tmp_path / "f.txt"
        out.write_text("x")
    else:
        if case == "link":
            target.mkdir()
        out = tmp_path / "link"
        out.symlink_to(target)
    for force in ([], ["--force"]):
        rc = main(["sweep", "example1", "--runs", "1", "--workers", "0", "--out", str(out), *force])
        assert rc == 2
        assert "fomas: error: --out" in _err(capsys)
    assert main(["plot", str(tmp_path / "none.nc"), "--out", str(out)]) == 2
    assert "fomas: error: --out" in _err(capsys)
    assert out.is_symlink() or out.read_text() == "x"
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        {out.name} | ({"target"} if case == "link" else set())
    )


def test_processes_writing_the_same_file_at_once_never_fail(tmp_path):
    """Two processes replacing one file atomically at the same time (a cold kernel cache
    that two of fomas's processes fill): neither sees its temporary file taken."""
    import os
    import sys

    from fomas.files import atomic_write

    if not hasattr(os, "fork") or not sys.platform.startswith("linux"):
        pytest.skip("forks")
    path = tmp_path / "module.py"
    pids = []
    for who in "ab":
        pid = os.fork()
        if pid == 0:  # pragma: no cover - the child's side
            code = 1
            try:
                for _ in range(300):
                    atomic_write(path, lambda p, w=who: p.write_text(w * 1000))
                code = 0
            finally:
                os._exit(code)
        pids.append(pid)
    codes = [os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1]) for pid in pids]
    assert codes == [0, 0]
    assert path.read_text() in ("a" * 1000, "b" * 1000)
    assert [p.name for p in tmp_path.iterdir()] == ["module.py"]  # no temporary file left
