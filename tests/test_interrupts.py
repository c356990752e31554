"""Ctrl-C on ``fomas sweep`` at any moment: it ends in time, says what it kept, resumes.

SIGINT is sent at seeded random offsets into a sweep on the embedded Dask cluster:
during the cluster's start, while batches run, while one is committed, while the
statistics and figures are written. Every try must end within a few seconds with exit
status 130 and one line saying what was kept and how to resume (or 0 when the sweep had
already finished), leave every committed batch readable, and the next run of the same
command must complete the store with the same bits as an uninterrupted sweep.
"""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from fomas.sweep import sweep

SETS = ["simulation.t_end=2"]
RUNS = 16
#: Seconds a try may take from SIGINT to exit (the sweep's own grace is 8 s).
EXIT_WITHIN_S = 10.0


def _cmd(out: Path) -> list[str]:
    args = ["sweep", "example1", "--runs", str(RUNS), "--workers", "2", "--out", str(out)]
    for s in SETS:
        args += ["--set", s]
    return [sys.executable, "-m", "fomas.cli", *args, "--quiet"]


def _metrics(store: Path) -> xr.Dataset:
    with xr.open_dataset(store / "metrics.nc", engine="scipy") as ds:
        return ds.load()


def _same(a: xr.Dataset, b: xr.Dataset) -> None:
    assert set(a.data_vars) == set(b.data_vars)
    for v in a.data_vars:
        np.testing.assert_array_equal(a[v].values, b[v].values, err_msg=v)


def _interrupt(
    out: Path, delay: float, group: bool, after_store: bool = False
) -> tuple[int, str, float]:
    """SIGINT ``delay`` seconds after the sweep starts (``after_store``: after its store
    exists)."""
    p = subprocess.Popen(
        _cmd(out),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own process group, as under a terminal
    )
    deadline = time.monotonic() + 120
    while after_store and not (out / "sweep.json").exists() and p.poll() is None:
        if time.monotonic() > deadline:
            break
        time.sleep(0.02)
    time.sleep(delay)
    t0 = time.monotonic()
    if group:
        os.killpg(p.pid, signal.SIGINT)  # what a terminal's Ctrl-C does
    else:
        p.send_signal(signal.SIGINT)
    try:
        _, err = p.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        p.communicate()
        pytest.fail(f"the sweep hung after SIGINT at {delay:.2f} s")
    return p.returncode, err, time.monotonic() - t0


def _check_store(out: Path) -> None:
    for f in (out / "batches").glob("g*.nc") if out.exists() else ():
        with xr.open_dataset(f, engine="scipy") as ds:  # complete, readable
            assert ds.sizes["realization"] >= 1


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> xr.Dataset:
    out = tmp_path_factory.mktemp("ref") / "store"
    sweep("example1", RUNS, out, sets=SETS, workers=0, figures=False)
    return _metrics(out)


@pytest.mark.slow
def test_sigint_at_random_moments_of_a_sweep(tmp_path, reference):
    rng = random.Random(16)
    outcomes = []
    last = None
    for k in range(12):  # about 4 s each (a longer stress run: raise the count)
        out = tmp_path / f"s{k}"
        delay = rng.uniform(0.2, 7.0)
        rc, err, took = _interrupt(out, delay, group=False)
        outcomes.append((round(delay, 2), rc, round(took, 2)))
        assert took < EXIT_WITHIN_S, (delay, took, err)
        assert "Traceback" not in err, (delay, err)
        lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("warning:")]
        if rc == 0:  # it had finished: the store is complete
            assert lines == [], err
            _same(_metrics(out), reference)
            continue
        assert rc == 130, (delay, rc, err)
        assert len(lines) == 1, err
        assert lines[0].startswith("fomas: interrupted; "), err
        assert ("nothing was written" in lines[0]) or (
            "run the same command again" in lines[0] and str(out) in lines[0]
        ), err
        _check_store(out)
        if (out / "sweep.json").exists():
            last = out
    assert sum(rc == 130 for _, rc, _ in outcomes) >= 6, outcomes
    if last is None:  # (a slow machine: every moment came before the store) one after it
        out = tmp_path / "after-store"
        rc, err, took = _interrupt(out, 0.3, group=False, after_store=True)
        assert took < EXIT_WITHIN_S, (took, err)
        assert "Traceback" not in err, err
        assert rc in (0, 130), (rc, err)
        _check_store(out)
        last = out
    # the same command resumes an interrupted store to the same bits
    assert last is not None, outcomes
    r = subprocess.run(_cmd(last), capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    _same(_metrics(last), reference)
    assert not list(last.rglob("*.tmp"))


@pytest.mark.slow
def test_ctrl_c_to_the_whole_process_group(tmp_path, reference):
    """A terminal's Ctrl-C reaches the workers too: they ignore it, the sweep stops."""
    rng = random.Random(61)
    for k in range(4):
        out = tmp_path / f"g{k}"
        delay = rng.uniform(2.0, 6.0)
        rc, err, took = _interrupt(out, delay, group=True)
        assert took < EXIT_WITHIN_S, (delay, took, err)
        assert rc in (0, 130), (delay, rc, err)
        if rc == 130:
            assert err.splitlines()[-1].startswith("fomas: interrupted; "), err
        _check_store(out)
