"""The closed loop in compiled blocks (fomas.sim.blocks) against the step-by-step loop.

The blocks tabulate what depends on time only (signals, spoofing, sensor noise, the
plant noise's sums) and run many steps per compiled call; every result must be the
bits of the Python loop around the compiled step.
"""

from __future__ import annotations

import os
import sys
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import fomas.sim.loop as loop_mod
from fomas.agents import Constant, Sinusoid, Step
from fomas.agents.sensors import GPSSpoofing, Measurement, SensorNoise
from fomas.agents.signals import Signal, Sum
from fomas.errors import FomasWarning
from fomas.results import Recorder
from fomas.sim import simulate
from fomas.sim.blocks import Blocks
from fomas.swarm import Disturbance

sys.path.insert(0, str(Path(__file__).parent))
from test_engine import _compiled_cases, _more_cases


def _bits(a) -> bytes:
    a = np.ascontiguousarray(a)
    return a.dtype.str.encode() + str(a.shape).encode() + a.tobytes()


class _Doubled(Sinusoid):
    """A subclass with its own formula: its table must come from its own calls."""

    def __call__(self, t):
        return 2.0 * super().__call__(t)


SIGNALS = {
    "sinusoid": Sinusoid(0.1, 0.5),
    "sinusoid-vector": Sinusoid(amplitude=[0.0, 0.3], omega=0.4, phase=1.5708),
    "sinusoid-matrix": Sinusoid([[1.0, 2.0], [3.0, 4.0]], 1.3, phase=[0.1, 0.2], offset=0.5),
    "constant": Constant([1.0, -2.0]),
    "step": Step([1.0, -1.0], t0=3.3),
    "sum": Constant(1.0) + Step([2.0, 3.0], t0=1.0) + Sinusoid(0.2, 3.0),
    "empty-sum": Sum(()),
    "subclass": _Doubled(0.3, 2.0),
}


@pytest.mark.parametrize("name", SIGNALS)
def test_signal_table_is_its_calls_bit_for_bit(name):
    sig = SIGNALS[name]
    ts = np.arange(0, 20001) * 0.001 + 0.0
    ref = np.stack([np.asarray(sig(float(t)), dtype=float) for t in ts])
    assert _bits(sig.table(ts)) == _bits(ref)


def test_a_signal_of_its_own_is_called_time_by_time():
    class Ramp(Signal):
        def __call__(self, t):
            return np.array([t, -t])

    tab = Ramp().table([0.0, 0.5, 2.0])
    assert tab.tolist() == [[0.0, -0.0], [0.5, -0.5], [2.0, -2.0]]
    d = Disturbance(Ramp())
    assert _bits(d.table([0.5, 1.0])) == _bits(np.stack([d.at(0.5), d.at(1.0)]))


@pytest.mark.parametrize("name", ["sinusoid", "sinusoid-vector", "sinusoid-matrix", "sum"])
def test_disturbance_table_is_at(name):
    d = Disturbance(SIGNALS[name])
    ts = np.arange(0, 500) * 0.01
    assert _bits(d.table(ts)) == _bits(np.stack([d.at(float(t)) for t in ts]))


def test_measurement_table_adds_what_the_calls_add():
    sw = replace(
        _compiled_cases()["plain-eq4-delay-noise"],
        sensor_noise=SensorNoise(0.02),
        gps_spoofing=(
            GPSSpoofing(agents=(0, 3), bias=0.2, drift=0.05, onset=0.2),
            GPSSpoofing(agents=(3,), bias=[-0.3], onset=0.0),
        ),
    )
    seeds = np.random.SeedSequence(8).spawn(3)
    calls, table = Measurement(sw, seeds), Measurement(sw, seeds)
    ts = np.arange(0, 300) * 0.002
    index, offsets, noise = table.table(ts)
    rng = np.random.default_rng(0)
    for k, t in enumerate(ts):
        v = rng.standard_normal((3, sw.N, sw.agents.n))
        vm = v.copy()
        for e, (a, j) in enumerate(index):
            vm[:, a, j] = vm[:, a, j] + offsets[k, e]
        vm = vm + noise[k].reshape(v.shape)
        assert _bits(vm) == _bits(calls(float(t), v))


def test_fired_block_records_what_fired_records():
    rng = np.random.default_rng(3)
    fire = rng.random((9, 2, 5)) < 0.3
    fire[4] = False
    one, many = Recorder(8, 1, (2, 5, 1, 2, 1, 0)), Recorder(8, 1, (2, 5, 1, 2, 1, 0))
    for k in range(9):
        if fire[k].any():
            one.fired(k, fire[k])
    ks = np.flatnonzero(fire.reshape(9, -1).any(axis=1))
    many.fired_block(ks, fire[ks])
    assert one.steps == many.steps
    assert all(np.array_equal(a, b) for a, b in zip(one.bits, many.bits, strict=True))


CASES = {**_compiled_cases(), **_more_cases()}


def _run(sw, stepwise: bool, monkeypatch, **kw):
    monkeypatch.setattr(loop_mod, "_STEPWISE", stepwise)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FomasWarning)
        return simulate(sw, kw.pop("t_end", 0.3), 1e-3, **kw)


def _same(a, b):
    assert a.status == b.status
    assert a.message == b.message
    for name in ("t", "x", "x_leaders", "yhat", "s", "u_raw", "u_sat", "est"):
        assert _bits(getattr(a, name)) == _bits(getattr(b, name)), name
    for name in ("event_step", "event_realization", "event_follower"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert a.info == b.info


@pytest.mark.parametrize("case", sorted(CASES))
def test_blocks_give_the_bits_of_the_step_by_step_loop(case, monkeypatch):
    """Every engine configuration: in blocks where it can, step by step otherwise."""
    sw = CASES[case]
    kw = {"seed": 11, "n_realizations": 2, "save_every": 7}
    _same(_run(sw, True, monkeypatch, **kw), _run(sw, False, monkeypatch, **kw))


@pytest.mark.parametrize("save_every", [1, 3, 1000])
def test_blocks_record_every_step_asked_for(save_every, monkeypatch):
    sw = CASES["ideal-theorem3-dwell-sensors"]
    kw = {"seed": 2, "n_realizations": 3, "save_every": save_every, "t_end": 0.5}
    _same(_run(sw, True, monkeypatch, **kw), _run(sw, False, monkeypatch, **kw))


def test_blocks_cross_their_tables_and_noise_sums(monkeypatch):
    """Runs longer than a chunk of tables and many noise blocks (64 steps each)."""
    import fomas.sim.blocks as blocks_mod

    monkeypatch.setattr(blocks_mod, "MAX_CHUNK", 37)
    monkeypatch.setattr(blocks_mod, "MAX_STEPS", 11)
    sw = replace(
        CASES["leader-input"],
        sensor_noise=SensorNoise(0.01),
        gps_spoofing=(GPSSpoofing(agents=(1,), bias=0.1, drift=0.2, onset=0.1),),
    )
    kw = {"seed": 4, "n_realizations": 2, "save_every": 5, "t_end": 0.6}
    _same(_run(sw, True, monkeypatch, **kw), _run(sw, False, monkeypatch, **kw))


def test_a_divergence_in_a_block_is_reported_as_step_by_step(monkeypatch):
    sw = replace(
        CASES["plain-eq4-delay-noise"], disturbance=Disturbance(Step(50.0, t0=0.1)), sigma=0.0
    )
    sw = replace(sw, divergence_limit=3.0)
    kw = {"seed": 1, "n_realizations": 2, "save_every": 4, "t_end": 1.0}
    a, b = _run(sw, True, monkeypatch, **kw), _run(sw, False, monkeypatch, **kw)
    assert a.status == "diverged"
    _same(a, b)


def test_which_runs_take_the_blocks():
    from fomas.scenario import load
    from fomas.seeds import realization_seeds
    from fomas.sim.loop import Run

    def run_of(sc, start="auto", method="pece"):
        sw = sc if not hasattr(sc, "swarm") else sc.swarm()
        return Run(sw, 0.002, 20, realization_seeds(7, 1), (method, "auto", start, 1e-12))

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FomasWarning)
        for name in ("example1", "example2", "platoon", "surveillance-2d", "surveillance-3d"):
            assert Blocks.usable(run_of(load(name))), name
        sc = load("example2")
        assert not Blocks.usable(run_of(sc, start="lubich"))
        assert not Blocks.usable(run_of(sc, method="trap"))
        # packet loss: its hook tabulates its draws; a varying delay's hook does not
        assert Blocks.usable(run_of(sc.with_overrides(["links.packet_loss=0.1"])))
        assert not Blocks.usable(run_of(CASES["varying-delay"]))


@pytest.mark.parametrize("diverge", [False, True])
def test_the_noise_thread_gives_the_same_bits_and_ends(diverge, monkeypatch):
    """The plant noise's sums computed in a thread beside the blocks (forced here on a
    small state) are the bits of the step-by-step loop, and the thread is gone after
    the run, also when the run stops early (the block being computed is dropped)."""
    import os
    import threading

    import fomas.sim.blocks as blocks_mod

    monkeypatch.setattr(blocks_mod, "NOISE_THREAD_STATES", 1)
    monkeypatch.setenv("FOMAS_NOISE_THREAD", "1")
    started = []
    orig = Blocks.start

    def start(self):
        orig(self)
        started.append(self.pool is not None)

    monkeypatch.setattr(Blocks, "start", start)
    sw = CASES["plain-eq4-delay-noise"]
    if diverge:
        sw = replace(sw, disturbance=Disturbance(Step(50.0, t0=0.3)), divergence_limit=3.0)
    kw = {"seed": 3, "n_realizations": 2, "save_every": 3, "t_end": 0.7}
    a, b = _run(sw, False, monkeypatch, **kw), _run(sw, True, monkeypatch, **kw)
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 1
    assert started == [cores > 1]  # the stepwise run has no blocks to start
    assert (a.status == "diverged") == diverge
    _same(a, b)
    assert not [t for t in threading.enumerate() if t.name.startswith("fomas-noise")]


# -- the composed step and rhs compiled ahead, in a forked process --------------------
def _platoon_blocks():
    """Blocks of a short platoon run whose block is compiled (and cached) already."""
    from fomas._jit import Bound
    from fomas.compose import compose_block
    from fomas.scenario import load
    from fomas.seeds import realization_seeds
    from fomas.sim.loop import Run

    def make():
        run = Run(load("platoon").swarm(), 0.002, 20, realization_seeds(7, 1),
                  ("pece", "auto", "auto", 1e-12))  # fmt: skip
        rec = Recorder(run.n_steps, 10, (run.R, run.N, run.M, run.n, run.m, run.n_est))
        return Blocks(run, Bound(compose_block(run._bind)), rec)

    assert make().run.loop(10, None, 0.0).status == "ok"  # compiles the block
    return make()


def test_the_drivers_are_compiled_ahead_only_where_that_can_help(monkeypatch):
    import threading

    import fomas.sim.blocks as blocks_mod
    from fomas.sim.blocks import Ahead

    blocks = _platoon_blocks()
    assert blocks.ahead is None  # the block is compiled: nothing to do ahead
    assert Ahead.start(blocks) is None
    monkeypatch.setattr(blocks_mod, "_cached", lambda dispatcher: False)
    monkeypatch.setenv("FOMAS_COMPILE_AHEAD", "0")
    assert Ahead.start(blocks) is None
    monkeypatch.delenv("FOMAS_COMPILE_AHEAD")
    stop = threading.Event()
    other = threading.Thread(target=stop.wait)
    other.start()
    try:
        assert Ahead.start(blocks) is None  # forking beside another thread is not safe
    finally:
        stop.set()
        other.join()
    from fomas._forked import can_fork

    if not can_fork():
        assert Ahead.start(blocks) is None
        return
    ahead = Ahead.start(blocks)
    assert ahead is not None
    assert ahead.pid > 0
    ahead.wait()  # it compiled the step (here: found it compiled already)
    assert (ahead.pid, ahead.returncode) == (None, 0)


def test_a_compiling_process_is_stopped_and_reaped(monkeypatch):
    import os
    import time

    import fomas.sim.blocks as blocks_mod
    from fomas._forked import can_fork
    from fomas.sim.blocks import Ahead

    if not can_fork():
        pytest.skip("no helper is forked here (one core, not Linux, FOMAS_FORK=0)")
    blocks = _platoon_blocks()
    monkeypatch.setattr(blocks_mod, "_cached", lambda dispatcher: False)
    monkeypatch.setattr(Blocks, "_compile_drivers", lambda self, step, rhs: time.sleep(60))
    ahead = Ahead.start(blocks)
    pid = ahead.pid
    os.kill(pid, 0)  # it runs
    t = time.monotonic()
    ahead.stop()
    assert time.monotonic() - t < 5
    assert ahead.pid is None
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)  # gone, and reaped: no zombie is left either
    ahead.stop()  # a second stop does nothing


_COLD = """
import json, sys, warnings
import numpy as np
warnings.simplefilter("ignore")
import fomas.sim.blocks as B
from fomas.scenario import load
from fomas.scenario.run import run

seen = []
start = B.Ahead.start.__func__
def spy(cls, blocks):
    ahead = start(cls, blocks)
    names = blocks.block.fn.py_func.__globals__
    seen.append((ahead, names["step"], names["rhs"]))
    return ahead
B.Ahead.start = classmethod(spy)
wait = B.Ahead.wait
codes = []
def spy_wait(self):
    wait(self)
    codes.append(self.returncode)
B.Ahead.wait = spy_wait
ds, _ = run(load("platoon").with_overrides(["simulation.t_end=0.2", "noise.sigma=0.01"]))
np.save(sys.argv[1], ds["x"].values)
(ahead, step, rhs), = seen
from fomas.fractional._kernels import push_single_block as noise
print(json.dumps({
    "forked": ahead is not None, "codes": codes,
    "hits": [sum(d.stats.cache_hits.values()) for d in (step, rhs, noise)],
    "misses": [sum(d.stats.cache_misses.values()) for d in (step, rhs, noise)],
}))
"""


def test_on_a_cold_cache_the_block_loads_the_drivers_the_forked_process_compiled(tmp_path):
    """With empty caches, the forked process compiles the plant noise's block push and
    the composed step for the very types they are called with, and this process the rhs
    after PECE's kernels: the step and the noise push are found in the cache (a hit
    each, no miss) and the rhs compiled (its one miss was its compile here), and the run
    gives the bits of a run from a warm cache."""
    import json
    import os
    import subprocess

    from fomas._forked import can_fork
    from fomas.scenario import load
    from fomas.scenario.run import run

    if not can_fork():
        pytest.skip("no helper is forked here (one core, not Linux, FOMAS_FORK=0)")
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "nc"),
           "FOMAS_CACHE_DIR": str(tmp_path / "fc")}  # fmt: skip
    env.pop("FOMAS_COMPILE_AHEAD", None)
    r = subprocess.run(
        [sys.executable, "-c", _COLD, str(tmp_path / "x.npy")],
        capture_output=True, text=True, env=env, timeout=600, cwd=tmp_path,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout.strip().splitlines()[-1])
    # the step and the plant noise's push from the forked process, the rhs compiled here
    assert got == {"forked": True, "codes": [0], "hits": [1, 0, 1], "misses": [0, 1, 0]}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FomasWarning)
        ds, _ = run(load("platoon").with_overrides(["simulation.t_end=0.2", "noise.sigma=0.01"]))
    assert np.array_equal(np.load(tmp_path / "x.npy"), ds["x"].values)


def test_a_ctrl_c_while_the_drivers_compile_ahead_leaves_no_process(tmp_path):
    """Ctrl-C (to the whole process group, as a terminal sends it) while the forked
    process compiles: the command exits 130 as always, and the process is gone."""
    import os

    from fomas._forked import can_fork
    from forking import assert_stopped_cleanly, interrupt_after_fork

    if not can_fork():
        pytest.skip("no helper is forked here (one core, not Linux, FOMAS_FORK=0)")
    out = tmp_path / "o"
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "nc"),
           "FOMAS_CACHE_DIR": str(tmp_path / "fc"), "FOMAS_FIGURE_WORKERS": "1"}  # fmt: skip
    env.pop("FOMAS_COMPILE_AHEAD", None)
    cmd = [sys.executable, "-m", "fomas.cli", "run", "platoon", "--out", str(out), "--quiet"]
    rc, err, kids = interrupt_after_fork(cmd, cwd=tmp_path, env=env)
    assert kids, "the compiling process never started"
    assert_stopped_cleanly(rc, err, kids, out)


def test_a_linker_called_from_python_keeps_its_callees_code_and_its_results():
    """A :func:`~fomas._jit.linker` with numba's C-Python wrapper (the compiled block,
    which the engine calls from Python) skips LLVM's module passes over its final module
    only: it still calls its callee (not inlined again, as numba's final passes would)
    and computes what the usual compile does; the same loop compiled the usual way is
    optimized as always."""
    import numba as nb

    from fomas._jit import _LINKERS, linker

    @nb.njit(no_cfunc_wrapper=True)
    def callee(x, k):
        return x * 3.0 + k

    def glue_loop(x, n):
        acc = 0.0
        for k in range(n):
            acc = callee(acc, k) * 0.5 + x
        return acc

    def usual_loop(x, n):  # the same code, another name
        acc = 0.0
        for k in range(n):
            acc = callee(acc, k) * 0.5 + x
        return acc

    sig = (nb.float64, nb.int64)
    glued = linker(nb.njit(no_cfunc_wrapper=True)(glue_loop))
    usual = nb.njit(no_cfunc_wrapper=True)(usual_loop)
    try:
        usual.compile(sig)
        glued.compile(sig)

        def calls(f):  # the loop's calls of the callee (numba's mangled name holds "6callee")
            ir = f.inspect_llvm(sig)
            return [ln for ln in ir.splitlines() if " call " in ln and "6callee" in ln]

        assert calls(usual) == []  # the usual final passes inline the callee
        assert len(calls(glued)) >= 1  # the linker still calls it
        for x, n in [(0.1, 5), (-2.5, 17), (1e300, 3)]:
            assert usual(x, n) == glued(x, n)  # from Python, through its wrapper
    finally:
        _LINKERS.pop(glue_loop.__qualname__)
    assert glue_loop.__qualname__ not in _LINKERS


def test_a_linker_is_always_glue_and_only_it():
    """A :func:`~fomas._jit.linker` (the MPC law's update) is compiled as glue however it
    is reached (here from another compiled function, as the composed step reaches the
    law): it still calls its callee, and computes what the same loop compiled the usual
    way does."""
    import types

    import numba as nb

    from fomas._jit import _LINKERS, linker

    opts = {"no_cfunc_wrapper": True, "no_cpython_wrapper": True}

    @nb.njit(**opts)
    def lk_callee(x, k):
        return x * 3.0 + k

    def lk_glued(x, n):
        acc = 0.0
        for k in range(n):
            acc = lk_callee(acc, k) * 0.5 + x
        return acc

    def lk_usual(x, n):  # the same code, another name
        acc = 0.0
        for k in range(n):
            acc = lk_callee(acc, k) * 0.5 + x
        return acc

    glued, usual = linker(nb.njit(**opts)(lk_glued)), nb.njit(**opts)(lk_usual)
    # the linker's very name and code in another module: not a linker
    twin = types.FunctionType(lk_glued.__code__, {}, "lk_glued", None, lk_glued.__closure__)
    twin.__qualname__, twin.__module__ = lk_glued.__qualname__, "elsewhere"
    twin = nb.njit(**opts)(twin)

    @nb.njit
    def top(x, n):
        return glued(x, n), usual(x, n), twin(x, n)

    try:
        assert lk_glued.__qualname__ in _LINKERS
        assert lk_usual.__qualname__ not in _LINKERS
        for x, n in [(0.1, 5), (-2.5, 17), (1e300, 3)]:
            a, b, c = top(x, n)
            assert a == b == c

        def calls(f):  # the loop's calls of the callee (its mangled name holds "9lk_callee")
            (cr,) = f.overloads.values()
            ir = cr.library.get_llvm_str()
            return [ln for ln in ir.splitlines() if " call " in ln and "9lk_callee" in ln]

        assert len(calls(glued)) >= 1  # the linker still calls it
        assert calls(usual) == []  # the usual final passes inline it
        assert calls(twin) == []
    finally:
        _LINKERS.pop(lk_glued.__qualname__)


_INNER_MODULE = """
import numba as nb
from fomas._jit import inner

@inner
def lz_callee(x, k):
    if k < 0:
        raise ValueError("negative k")
    if k == 7:
        print("seven", x)
    return x * 2.0 + k

@nb.njit(cache=True)
def lz_top(x, k):
    return lz_callee(x, k) + 1.0
"""

_TWIN_MODULE = """
import numba as nb
import lzmod

@nb.njit
def lz_callee(x, k):  # the inner function's name, in another module, calling it
    return lzmod.lz_callee(x, k) - 1.0
"""

_INNER_RUN = """
import sys
sys.path.insert(0, sys.argv[1])
import lzmod, lztwin
out = [lzmod.lz_top(1.5, 3), lzmod.lz_top(1.5, 7), lztwin.lz_callee(1.5, 3)]
try:
    lzmod.lz_top(1.0, -2)
except ValueError as e:
    out.append(str(e))
libs = [cr.library for cr in lzmod.lz_callee.overloads.values()]
print(out, [getattr(lib, "_compiled_object", None) is None for lib in libs])
"""


def test_an_inner_function_has_no_machine_code_and_works_in_its_callers(tmp_path):
    """An :func:`~fomas._jit.inner` function's library stops at LLVM's IR (no machine
    code of its own: its caller's holds it), yet its caller computes, prints and raises
    through it, compiled and then loaded from the cache in a new process; a function of
    its name in another module that calls it is compiled as any other."""
    import subprocess

    (tmp_path / "lzmod.py").write_text(_INNER_MODULE)
    (tmp_path / "lztwin.py").write_text(_TWIN_MODULE)
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    for run in range(2):  # compiled, then from the cache (for the other module's call)
        r = subprocess.run(
            [sys.executable, "-c", _INNER_RUN, str(tmp_path)],
            env=env, capture_output=True, text=True, timeout=300,
        )  # fmt: skip
        assert r.returncode == 0, r.stderr[-2000:]
        lines = r.stdout.strip().splitlines()
        assert lines[0] == "seven 1.5"
        # the callee's library has no object code, compiled or loaded (its IR)
        assert lines[-1] == "[7.0, 11.0, 5.0, 'negative k'] [True]", run
