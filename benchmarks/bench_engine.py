"""Closed-loop engine timing: the paper's Example 2 size and a 1000-follower swarm.

    python benchmarks/bench_engine.py            (median of 3 runs; peak RSS via /usr/bin/time)
    python benchmarks/bench_engine.py --quick    (one run each)
    python benchmarks/bench_engine.py --first-runs   (only a user's first runs, below)

(a) 18 followers, 6 leaders, n = 2, distributed estimator, delay 0.25 s, faults,
    saturation, noise, eq. 4 trigger, 20 s at h = 1e-3 (the adaptive sliding-mode law
    with C = [1, 1] is timed too, since the paper's C = [1 0] admits only the plain law);
(b) 1000 followers, 10 leaders, 1e4 steps; and the cost per step against swarm size;
(c) batched throughput: run (a) (plain law) with n_realizations = 1, 10, 100 (realizations
    on the leading axis), in realizations per second and relative to R = 1 (recording every
    step as (a) does, and every 100th step as a Monte Carlo study would); then the floor:
    the cost per realization-step of the fractional history kernels and the Brownian draws
    alone at R = 100, which no batching removes.

``--first-runs``: ``fomas run example2`` and ``fomas compare example2`` with empty kernel
caches (cold) and then warm, with fomas's forked helpers and without them
(``FOMAS_FORK=0 NUMBA_OPT=3``), interleaved, medians of 3 (about 12 minutes; one
with ``--quick``).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
import warnings

import numpy as np

from _rss import peak_rss_mib
from fomas.agents import (
    ActuatorFault,
    Leaders,
    LinearAgents,
    Normal,
    Saturation,
    Sinusoid,
    Uniform,
)
from fomas.control import Eq4Trigger, PlainLaw, ReferenceEstimator, SlidingModeLaw
from fomas.fractional import ConstantDelay
from fomas.network import Topology
from fomas.sim import Disturbance, Swarm, simulate


def example2_like(N=18, M=6, smc=False, seed=1):
    top = Topology.random(N, M, min(0.15, 3.0 / N), np.random.default_rng(seed))
    law = SlidingModeLaw(K=2.5, eta=0.1, C=[1.0, 1.0]) if smc else PlainLaw(K=2.5, C=[1.0, 0.0])
    return Swarm(
        agents=LinearAgents([[0, 1], [-2.5, -0.6]], [0, 1]),
        leaders=Leaders([[0, 1], [-1.2, -0.25]]),
        topology=top,
        controller=law,
        q=0.85,
        reference=ReferenceEstimator(kappa=2.0, boundary_layer=0.01),
        trigger=Eq4Trigger(delta=0.015),
        fault=ActuatorFault(rho=Uniform(0.8, 1.0), bias=Normal(0.0, 0.05)),
        saturation=Saturation.symmetric(1.2),
        delay=ConstantDelay(0.25),
        disturbance=Disturbance(Sinusoid(0.08, 0.3)),
        sigma=0.04,
        x0=Uniform(-1.5, 1.5),
        x0_leaders=Uniform(1.0, 2.5),
    )


def run(spec):
    sw = example2_like(spec["N"], spec["M"], spec.get("smc", False))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # Lemma 5 (C = [1 0])
        t0 = time.perf_counter()
        r = simulate(
            sw,
            spec["t_end"],
            spec["h"],
            seed=1,
            n_realizations=spec.get("R", 1),
            save_every=spec.get("save_every", 1),
        )
        return time.perf_counter() - t0, r


def floor(R: int = 100, steps: int = 512, reps: int = 3) -> dict[str, float]:
    """Microseconds per realization-step of the kernels batching cannot amortize (best of reps).

    The state of run (a) at R realizations: the PECE history of every state, the noise
    history of the noisy ones (a block of steps per call) and the Brownian draws, as the
    engine's stepper builds them (20 s at h = 1e-3: 83 modes for q = 0.85).
    """
    from fomas.fractional import Stepper

    sw = example2_like()
    q1 = np.r_[np.full(2 * (sw.N + sw.M), 0.85), np.full(2 * sw.N, 1.0)]
    sig = np.r_[np.full(2 * sw.N, 0.04), np.zeros(2 * (sw.M + sw.N))]
    st = Stepper("pece", q=np.tile(q1, (R, 1)), h=1e-3, n_steps=20000, sigma=np.tile(sig, (R, 1)))
    st.init(np.zeros((R, q1.size)), rng=[np.random.default_rng(i) for i in range(R)])
    f = np.random.default_rng(0).standard_normal(R * q1.size)
    G = np.random.default_rng(1).standard_normal((64, R * q1.size)) * np.tile(sig, R)
    for _ in range(64):  # past the window: the modes are in use
        st.hist.push(f)
    st.noise_hist.push_block(G)
    best = {"pece history": np.inf, "noise history": np.inf, "Brownian draws": np.inf}
    for _ in range(reps):
        t0 = time.perf_counter()
        for _ in range(steps):
            st.hist.push(f)
        t1 = time.perf_counter()
        for _ in range(steps // 64):
            st.noise_hist.push_block(G)
        t2 = time.perf_counter()
        st.noise._refill()  # one block of draws: all R generators
        t3 = time.perf_counter()
        us = 1e6 / R
        best["pece history"] = min(best["pece history"], (t1 - t0) * us / steps)
        best["noise history"] = min(best["noise history"], (t2 - t1) * us / (steps // 64 * 64))
        best["Brownian draws"] = min(best["Brownian draws"], (t3 - t2) * us / st.noise.block)
    return best


def rss(spec: dict) -> float | None:
    """Peak resident set (MiB) of a fresh process running one configuration."""
    return peak_rss_mib(__file__, spec)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--no-batch", action="store_true", help="skip (c), the batched runs")
    ap.add_argument(
        "--first-runs", action="store_true",
        help="only the cold and warm fomas run/compare example2, with and without helpers",
    )  # fmt: skip
    ap.add_argument("--single", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.single:
        run(json.loads(args.single))
        return
    reps = 1 if args.quick else 3
    if args.first_runs:
        first_runs(max(reps, 2) if not args.quick else 1)
        return
    run({"N": 18, "M": 6, "t_end": 0.1, "h": 1e-3})  # JIT warm-up
    rows = [
        ("(a) example 2 size, plain law", {"N": 18, "M": 6, "t_end": 20.0, "h": 1e-3}),
        (
            "(a) example 2 size, adaptive SMC",
            {"N": 18, "M": 6, "t_end": 20.0, "h": 1e-3, "smc": True},
        ),
        (
            "(b) 1000 followers, 10 leaders",
            {"N": 1000, "M": 10, "t_end": 10.0, "h": 1e-3, "save_every": 10},
        ),
        ("    100 followers", {"N": 100, "M": 10, "t_end": 2.0, "h": 1e-3}),
        ("    300 followers", {"N": 300, "M": 10, "t_end": 2.0, "h": 1e-3}),
    ]
    print(
        f"{'case':36} {'steps':>7} {'wall [s]':>9} {'us/step':>9} "
        f"{'us/step/agent':>14} {'peak RSS':>9}"
    )
    measured = {}
    for label, spec in rows:
        times = []
        for _ in range(reps if spec["N"] < 1000 else 1):
            tw, r = run(spec)
            times.append(tw)
        tm = statistics.median(times)
        steps = r.n_steps
        mem = rss(spec)
        measured[label] = (spec, tm, steps)
        print(
            f"{label:36} {steps:>7} {tm:>9.2f} {1e6 * tm / steps:>9.1f} "
            f"{1e6 * tm / steps / spec['N']:>14.2f} {'' if mem is None else f'{mem:.0f}Mi':>9}",
            flush=True,
        )
    if not args.no_batch:
        batched(reps)
    targets(measured, reps)


def _wall(cmd: list[str], env: dict | None = None) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, env=env, check=True, capture_output=True)
    return time.perf_counter() - t0


def targets(measured: dict, reps: int) -> None:
    """The issue's targets for the closed loop and the command, measured against them."""
    print("\ntargets (measured here; ratio = measured / target, <= 1 meets it)")

    def line(what: str, value: float, target: float, unit: str) -> None:
        ok = "meets" if value <= target else "misses"
        print(
            f"  {what:58} {value:8.2f} {unit:4} target <= {target:g} {unit:4} "
            f"ratio {value / target:5.2f}  {ok}"
        )

    a = measured["(a) example 2 size, plain law"][1]
    line("engine, Example 2 size, 20 s at h = 1e-3", a, 0.35, "s")
    # the fixed cost per step: the intercept of us/step against the number of followers
    ns, us = [], []
    for label in ("(a) example 2 size, plain law", "    100 followers", "    300 followers"):
        spec, tm, steps = measured[label]
        ns.append(spec["N"])
        us.append(1e6 * tm / steps)
    slope, fixed = np.polyfit(ns, us, 1)
    line(f"fixed cost per step (fit; +{slope:.2f} us per follower)", fixed, 15.0, "us")
    b = measured["(b) 1000 followers, 10 leaders"]
    line("1000 followers x 1e4 steps", b[1] * 1e4 / b[2], 4.0, "s")
    mem = rss({"N": 1000, "M": 10, "t_end": 100.0, "h": 1e-3, "save_every": 100})
    if mem is not None:
        line("peak RSS, 1000 followers x 1e5 steps (every 100th saved)", mem / 1024, 1.0, "GiB")
    import os
    import shutil
    import tempfile
    from pathlib import Path

    # the console script a user runs (``python -m fomas.cli`` compiles cli.py each time)
    script = Path(sys.executable).parent / "fomas"
    fomas = [str(script)] if script.exists() else [sys.executable, "-m", "fomas.cli"]
    # as an installed package runs: Python's bytecode cached (pip writes it at install)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        cmd = [*fomas, "run", "example2", "--out", str(out), "--force", "--quiet"]
        cold = {**env, "FOMAS_CACHE_DIR": f"{tmp}/fc", "NUMBA_CACHE_DIR": f"{tmp}/nc"}
        t_cold = _wall(cmd, cold)
        _wall(cmd, env)  # the warm caches
        t_warm = statistics.median(_wall(cmd, env) for _ in range(max(reps, 5)))
        shutil.rmtree(out, ignore_errors=True)
    line("fomas run example2, warm (figures included)", t_warm, 2.0, "s")
    line("fomas run example2, cold (empty kernel caches)", t_cold, 6.0, "s")
    t_imp = statistics.median(_wall([sys.executable, "-c", "import fomas"], env) for _ in range(3))
    line("import fomas", t_imp, 0.15, "s")
    t_help = statistics.median(_wall([*fomas, "--help"], env) for _ in range(3))
    line("fomas --help", t_help, 0.3, "s")


def first_runs(reps: int) -> None:
    """A user's first runs: ``fomas run example2`` and ``fomas compare example2`` cold (empty
    kernel caches) and warm, with fomas's helpers and without them (``FOMAS_FORK=0
    NUMBA_OPT=3``: everything compiled in the command's process, at LLVM's level 3),
    interleaved so that both see the same machine; medians of ``reps``."""
    import os
    import tempfile
    from pathlib import Path

    script = Path(sys.executable).parent / "fomas"
    fomas = [str(script)] if script.exists() else [sys.executable, "-m", "fomas.cli"]
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONDONTWRITEBYTECODE", "NUMBA_OPT")}
    modes = {"helpers": {}, "without": {"FOMAS_FORK": "0", "NUMBA_OPT": "3"}}
    head = f"first runs (medians of {reps})"
    print(f"\n{head:44} {'helpers':>9} {'without':>9} {'ratio':>6}")
    for what in ("run", "compare"):
        got: dict[tuple[str, str], list[float]] = {}
        for _ in range(reps):
            for mode, extra in modes.items():
                with tempfile.TemporaryDirectory() as tmp:
                    caches = {"FOMAS_CACHE_DIR": f"{tmp}/fc", "NUMBA_CACHE_DIR": f"{tmp}/nc"}
                    e = {**env, **extra, **caches}
                    cmd = [*fomas, what, "example2", "--out", f"{tmp}/o", "--force", "--quiet"]
                    got.setdefault((mode, "cold"), []).append(_wall(cmd, e))
                    got.setdefault((mode, "warm"), []).append(_wall(cmd, e))
        for state in ("cold", "warm"):
            a, b = (statistics.median(got[m, state]) for m in modes)
            print(f"  fomas {what} example2, {state:33} {a:8.2f}s {b:8.2f}s {a / b:6.2f}")


def batched(reps: int) -> None:
    print(
        f"\n{'(c) batched, run (a) plain law':36} {'R':>4} {'save':>5} {'wall [s]':>9} "
        f"{'us/step':>9} {'real./s':>8} {'x R=1':>6} {'peak RSS':>9}"
    )
    base = {}
    for R, every in ((1, 1), (10, 1), (100, 1), (1, 100), (10, 100), (100, 100)):
        spec = {"N": 18, "M": 6, "t_end": 20.0, "h": 1e-3, "R": R, "save_every": every}
        times = [run(spec)[0] for _ in range(reps if R < 100 else 1)]
        tm = statistics.median(times)
        thr = R / tm
        base.setdefault(every, thr)
        mem = rss(spec)
        print(
            f"{'':36} {R:>4} {every:>5} {tm:>9.2f} {1e6 * tm / 20000:>9.1f} {thr:>8.2f} "
            f"{thr / base[every]:>6.1f} {'' if mem is None else f'{mem:.0f}Mi':>9}",
            flush=True,
        )
    fl = floor()
    tot = sum(fl.values())
    t1 = 1e6 / base[1] / 20000  # us per step at R = 1, recording every step
    print(
        "    floor at R = 100, us per realization-step: "
        + ", ".join(f"{k} {v:.2f}" for k, v in fl.items())
        + f"; sum {tot:.2f}: R = 1 takes {t1:.1f} us a step, so batching can give at most "
        f"{t1 / tot:.1f}x the R = 1 throughput"
    )


if __name__ == "__main__":
    main()
