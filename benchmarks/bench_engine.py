"""Closed-loop engine timing: the paper's Example 2 size and a 1000-follower swarm.

    python benchmarks/bench_engine.py            (median of 3 runs; peak RSS via /usr/bin/time)
    python benchmarks/bench_engine.py --quick    (one run each)

(a) 18 followers, 6 leaders, n = 2, distributed estimator, delay 0.25 s, faults,
    saturation, noise, eq. 4 trigger, 20 s at h = 1e-3 (the adaptive sliding-mode law
    with C = [1, 1] is timed too, since the paper's C = [1 0] admits only the plain law);
(b) 1000 followers, 10 leaders, 1e4 steps; and the cost per step against swarm size.
"""

from __future__ import annotations

import argparse
import json
import statistics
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
        r = simulate(sw, spec["t_end"], spec["h"], seed=1, save_every=spec.get("save_every", 1))
        return time.perf_counter() - t0, r


def rss(spec: dict) -> float | None:
    """Peak resident set (MiB) of a fresh process running one configuration."""
    return peak_rss_mib(__file__, spec)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--single", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.single:
        run(json.loads(args.single))
        return
    reps = 1 if args.quick else 3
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
    for label, spec in rows:
        times = []
        for _ in range(reps if spec["N"] < 1000 else 1):
            tw, r = run(spec)
            times.append(tw)
        tm = statistics.median(times)
        steps = r.n_steps
        mem = rss(spec)
        print(
            f"{label:36} {steps:>7} {tm:>9.2f} {1e6 * tm / steps:>9.1f} "
            f"{1e6 * tm / steps / spec['N']:>14.2f} {'' if mem is None else f'{mem:.0f}Mi':>9}",
            flush=True,
        )


if __name__ == "__main__":
    main()
