"""The function computed in a forked process (fomas._forked) and its use by compare."""

from __future__ import annotations

import json
import os
import sys
import threading
import time
import warnings

import pytest

from fomas._forked import Forked, can_fork, fork_map
from fomas.errors import ConfigError, FomasWarning

pytestmark = pytest.mark.skipif(
    not can_fork(), reason="forks only on Linux with two cores, no other thread"
)


@pytest.fixture(autouse=True)
def _can_still_fork():
    """Nothing forks while another thread runs: a test run before these in the same
    process may have left one for good (dask's offload thread, after a sweep on a
    cluster), and then these are skipped, not failed."""
    if not can_fork():
        names = [th.name for th in threading.enumerate()]
        pytest.skip(f"forks only with no other thread; this process runs {names}")


def test_the_value_its_warnings_and_its_error_come_back():
    def value():
        warnings.warn("from the process", FomasWarning, stacklevel=1)
        return {"pid": os.getpid(), "x": list(range(5))}

    job = Forked.start(value)
    assert job is not None
    with pytest.warns(FomasWarning, match="from the process"):
        got = job.result()
    assert got["x"] == [0, 1, 2, 3, 4]
    assert got["pid"] != os.getpid()  # computed there
    assert job.pid is None  # and reaped

    def refuse():
        raise ConfigError("[fault]: `Delta` is not covered")

    job = Forked.start(refuse)
    with pytest.raises(ConfigError, match="not covered"):
        job.result()


def test_a_large_value_crosses_the_pipe_whole():
    import numpy as np

    job = Forked.start(lambda: np.arange(3_000_000, dtype=np.float64))
    got = job.result()
    assert got.shape == (3_000_000,)
    assert got[-1] == 2_999_999.0


def test_what_the_process_cannot_give_is_computed_here():
    parent = os.getpid()

    def dies_there():
        if os.getpid() != parent:
            os._exit(3)  # the process dies before it writes anything
        return "here"

    assert Forked.start(dies_there).result() == "here"

    def unpicklable():
        return lambda: os.getpid()  # a value pickle refuses: computed here

    f = Forked.start(unpicklable).result()
    assert f() == parent


def test_stop_ends_a_running_process_and_reaps_it():
    job = Forked.start(lambda: time.sleep(60))
    pid = job.pid
    os.kill(pid, 0)
    t = time.monotonic()
    with job:
        pass  # the context's exit stops it
    assert time.monotonic() - t < 5
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)
    job.stop()  # twice: nothing


def test_nothing_is_forked_where_it_is_not_safe_or_not_wanted(monkeypatch):
    stop = threading.Event()
    other = threading.Thread(target=stop.wait)
    other.start()
    try:
        assert Forked.start(lambda: 1) is None  # beside another thread
    finally:
        stop.set()
        other.join()
    monkeypatch.setenv("FOMAS_FORK", "0")
    assert Forked.start(lambda: 1) is None


def test_fork_map_gives_the_serial_list_half_of_it_computed_there(monkeypatch):
    parent = os.getpid()
    got = fork_map(lambda x: (x * x, os.getpid()), range(7))
    assert [v for v, _ in got] == [x * x for x in range(7)]  # in the items' order
    assert [pid == parent for _, pid in got] == [True, False] * 3 + [True]
    assert fork_map(lambda x: (x, os.getpid()), [5]) == [(5, parent)]  # one item: here
    assert fork_map(str, []) == []
    monkeypatch.setenv("FOMAS_FORK", "0")  # nothing forked: all here, the same values
    assert fork_map(lambda x: (x * x, os.getpid()), range(7)) == [(x * x, parent) for x in range(7)]


def test_fork_map_raises_the_error_of_either_half_and_leaves_no_process():
    def fails_at_3(x):
        if x == 3:  # an odd item: computed in the forked process
            raise ConfigError(f"item {x} refused")
        return x

    with pytest.raises(ConfigError, match="item 3 refused"):
        fork_map(fails_at_3, range(6))
    kids = f"/proc/{os.getpid()}/task/{os.getpid()}/children"

    def slow_odd_fails_even(x):
        if x % 2:
            time.sleep(60)  # the forked half would take a minute
        raise ValueError("here first")

    t = time.monotonic()
    with pytest.raises(ValueError, match="here first"):
        fork_map(slow_odd_fails_even, range(4))
    assert time.monotonic() - t < 10  # the forked half was stopped, not waited for
    if os.path.exists(kids):
        with open(kids) as fh:
            assert fh.read().split() == []  # and reaped


def test_the_bound_is_the_same_with_its_programs_forked(monkeypatch):
    import numpy as np

    import fomas.bound
    from fomas.bound import bound_claims, reach
    from fomas.scenario import load

    # the swarm's bound by its duality rounds (Example 2's size), not as one program
    monkeypatch.setattr(fomas.bound, "DIRECT_NNZ", 0)
    sc = load("example2").with_overrides([
        "simulation.t_end=2", "simulation.h=0.01", "noise.sigma=0",
        "network.followers=4", "network.leaders=2", 'trigger={ kind = "periodic" }',
    ])  # fmt: skip

    def bound():
        b = reach(sc, t0=1.0, grid_h=0.1, noise=False)
        claims = bound_claims(b, within=1.0, settle_by=1.2)
        return b.bounds, b.swarm_mean_bound, b.hull_bounds, [c["measured"] for c in claims]

    forked = bound()
    monkeypatch.setenv("FOMAS_FORK", "0")
    serial = bound()
    for a, b in zip(forked[:3], serial[:3], strict=True):
        np.testing.assert_array_equal(a, b)  # the same bits
    assert forked[3] == serial[3]


def test_compare_computes_the_bound_beside_its_rows_with_the_same_document(tmp_path, monkeypatch):
    """``fomas compare`` forks the bound while its rows run: the same compare.json (rows,
    gaps and the bound's figures) as with the bound computed after the rows."""
    from fomas.cli import main

    started = []
    orig = Forked.start.__func__

    def spy(cls, fn):
        job = orig(cls, fn)
        started.append(job is not None)
        return job

    monkeypatch.setattr(Forked, "start", classmethod(spy))
    args = ["compare", "example2", "--quiet", "--set", "simulation.t_end=0.6"]
    assert main([*args, "--out", str(tmp_path / "a")]) == 0
    assert started == [True]
    monkeypatch.setenv("FOMAS_FORK", "0")
    assert main([*args, "--out", str(tmp_path / "b")]) == 0
    # nothing forked: the bound computed here, its programs too (fomas._forked.fork_map)
    assert len(started) > 1
    assert not any(started[1:])
    a, b = (json.loads((tmp_path / d / "compare.json").read_text()) for d in "ab")
    assert a["bound"]["followers"] == b["bound"]["followers"]
    assert a == b


def test_a_ctrl_c_during_compare_leaves_no_process_behind(tmp_path):
    """Ctrl-C to the process group while compare's rows run beside its bound's process:
    exit 130, the output as it was, and every process it forked gone."""
    from forking import assert_stopped_cleanly, interrupt_after_fork

    out = tmp_path / "o"
    cmd = [sys.executable, "-m", "fomas.cli", "compare", "example2", "--out", str(out),
           "--quiet", "--set", "simulation.t_end=4"]  # fmt: skip
    rc, err, kids = interrupt_after_fork(cmd, cwd=tmp_path, settle=0.5)
    assert kids, "compare forked nothing"
    assert_stopped_cleanly(rc, err, kids, out)


def test_a_ctrl_c_during_the_bounds_programs_leaves_no_process_behind(tmp_path):
    """Ctrl-C while ``fomas bound`` solves its programs in two processes: exit 130, no
    JSON file, and the forked process gone."""
    from forking import assert_stopped_cleanly, interrupt_after_fork

    out = tmp_path / "bound.json"
    cmd = [sys.executable, "-m", "fomas.cli", "bound", "example2", "--json", str(out)]
    rc, err, kids = interrupt_after_fork(cmd, cwd=tmp_path, settle=0.5)
    assert kids, "bound forked nothing"
    assert_stopped_cleanly(rc, err, kids, out)


def test_the_warmer_does_each_job_once_from_the_end_and_never_job_0(tmp_path):
    from fomas._forked import Warmer

    def job(k, seconds):
        def do():
            time.sleep(seconds)
            (tmp_path / f"{k}-{os.getpid()}").write_text("")

        return do

    jobs = [job(k, 0.3) for k in range(6)]
    warm = Warmer.start(jobs)
    assert warm is not None
    for k in range(6):  # this process: job k unless the warmer did it (or does it now)
        warm.before(k)
        if not list(tmp_path.glob(f"{k}-*")):
            job(k, 0.5)()
    warm.stop()
    done = {int(p.name.split("-")[0]): int(p.name.split("-")[1]) for p in tmp_path.iterdir()}
    assert len(list(tmp_path.iterdir())) == 6  # each job once
    assert sorted(done) == list(range(6))
    assert done[0] == os.getpid()  # the warmer never does job 0
    assert done[5] != os.getpid()  # it starts from the end
    assert Warmer.start(jobs[:1]) is None  # one job: nothing to do ahead


def test_compare_warms_its_later_rows_on_a_cold_cache_with_the_same_document(tmp_path, monkeypatch):
    """When the first row compiled (a cold cache), compare forks the warmer for the later
    rows: each row still runs in the command's own process, so compare.json is the same."""
    import contextlib

    import fomas.cli as cli
    from fomas._forked import Warmer

    warmed = []
    orig = Warmer.start.__func__

    def spy(cls, jobs):
        w = orig(cls, jobs)
        warmed.append((len(jobs), w is not None))
        return w

    @contextlib.contextmanager
    def cold():
        yield ["compiled"]  # as if the first row had compiled

    monkeypatch.setattr(Warmer, "start", classmethod(spy))
    monkeypatch.setattr(cli, "_compiles", cold)
    args = ["compare", "example2", "--quiet", "--set", "simulation.t_end=0.6", "--no-bound"]
    assert cli.main([*args, "--out", str(tmp_path / "a")]) == 0
    assert warmed == [(6, True)]
    monkeypatch.setenv("FOMAS_FORK", "0")
    assert cli.main([*args, "--out", str(tmp_path / "b")]) == 0
    assert warmed == [(6, True), (6, False)]
    a, b = (json.loads((tmp_path / d / "compare.json").read_text()) for d in "ab")
    assert a == b


def test_compare_forks_its_helpers_in_the_first_row_when_its_loop_is_not_cached(
    tmp_path, monkeypatch
):
    """Where the first row's compiled loop is not in the cache, the warmer (and the
    bound's process) fork while the first row runs, once its PECE kernels are compiled
    (the later rows compile beside it from then on, and inherit those kernels), once."""
    import fomas.cli as cli
    import fomas.sim.blocks as blocks
    from fomas._forked import Warmer
    from fomas.compose import compose_block
    from fomas.scenario import load
    from fomas.sim.loop import kernel_bindings

    asked = []
    monkeypatch.setattr(blocks, "_cached", lambda d: asked.append(d) or False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FomasWarning)  # (the eq. 4 trigger's Lemma 5)
        sw = load("example2").swarm()
    assert cli._first_row_cold({"first": sw, "second": None})
    assert asked == [compose_block(kernel_bindings(sw.parts()))]  # the first row's own block

    started, ran = [], []
    orig_start, orig_sim = Warmer.start.__func__, cli._simulate
    monkeypatch.setattr(
        Warmer, "start", classmethod(lambda c, j: started.append(len(ran)) or orig_start(c, j))
    )
    monkeypatch.setattr(cli, "_simulate", lambda *a, **k: ran.append(1) or orig_sim(*a, **k))
    args = ["compare", "example2", "--quiet", "--set", "simulation.t_end=0.3", "--no-bound"]
    assert cli.main([*args, "--out", str(tmp_path / "a")]) == 0
    assert started == [1]  # during the first row, and not again after it
    assert len(ran) == 6
    assert cli.main([*args, "--out", str(tmp_path / "b"), "--set", "controller.K=2.0"]) == 0
    assert started == [1, 7]  # (nothing left waiting from the command before)
    assert not blocks.AFTER_PECE


def test_compiles_sees_what_numba_compiles_and_not_what_it_has():
    import numba

    from fomas.cli import _compiles

    @numba.njit
    def twice(x):
        return 2 * x

    with _compiles() as seen:
        assert twice(2) == 4
    assert len(seen) == 1
    with _compiles() as seen:
        assert twice(3) == 6  # compiled already
    assert seen == []


def test_a_failed_fork_means_no_helper_not_an_error(monkeypatch):
    from fomas._forked import Warmer

    def no_fork():
        raise BlockingIOError(11, "Resource temporarily unavailable")

    monkeypatch.setattr(os, "fork", no_fork)
    assert Forked.start(lambda: 1) is None
    assert Warmer.start([lambda: 1, lambda: 2]) is None


def test_a_helper_forks_no_helper_of_its_own():
    assert Forked.start(can_fork).result() is False  # FOMAS_FORK=0 there
    assert can_fork()  # and here nothing changed


def test_a_warmer_killed_holding_its_lock_costs_no_wait():
    import signal

    from fomas._forked import Warmer

    warm = Warmer.start([lambda: None, lambda: time.sleep(60), lambda: time.sleep(60)])
    time.sleep(0.3)
    pid = warm.pid
    os.kill(pid, signal.SIGKILL)
    deadline = time.monotonic() + 10
    from pathlib import Path

    stat = Path(f"/proc/{pid}/stat")
    while stat.read_text().split(") ")[1][0] != "Z":  # dead, not yet reaped
        assert time.monotonic() < deadline
        time.sleep(0.01)
    assert warm._lock.acquire(timeout=5)  # as if the dead process still held it
    t = time.monotonic()
    for k in range(3):
        warm.before(k)
    assert time.monotonic() - t < 1.0
    assert warm.pid is None  # reaped


def test_an_exclusive_write_keeps_the_file_another_process_made(tmp_path):
    from fomas.files import atomic_write

    path = tmp_path / "fomas_step_0123.py"
    atomic_write(path, lambda p: p.write_text("first"), exclusive=True)
    stamp = path.stat().st_mtime_ns
    time.sleep(0.01)
    atomic_write(path, lambda p: p.write_text("second"), exclusive=True)
    assert path.read_text() == "first"
    assert path.stat().st_mtime_ns == stamp  # numba's cache entries stay fresh
    assert [p.name for p in tmp_path.iterdir()] == [path.name]
