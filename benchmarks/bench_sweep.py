"""Sweep throughput: batching in one process, 2 workers against 1, 1000 realizations.

    python benchmarks/bench_sweep.py            (example2, T = 20 s, h = 1e-3; ~20 min on 2 cores)
    python benchmarks/bench_sweep.py --quick    (T = 2 s, smaller counts)

(a) realizations per second of one batch (engine + metrics, as a sweep's worker runs
    it) at batch sizes 1, 10, 100, 1000 in this process, and the time per
    realization-step. A fit ``t(b) = n_steps * (a + c b)`` of the batch times gives the
    per-step overhead ``a`` that batching amortizes and the per-realization arithmetic
    ``c`` that it cannot: batching can at most gain ``(a + c) / c`` per realization.
(b) ``fomas.sweep.sweep`` on an embedded local cluster of 1 and of 2 workers (same
    batches), wall time from the call to the stored result, cluster start included.
(c) 1000 realizations of example2 through ``sweep`` with the defaults (one worker per
    core, automatic batches), statistics and figures included.

Targets: batch 100 >= 20x the per-realization throughput of batch 1;
2 workers >= 1.7x one; 1000 realizations <= 150 s on a 2-core machine.
"""

from __future__ import annotations

import argparse
import os
import resource
import tempfile
import time
from pathlib import Path

import numpy as np

from fomas.analysis import per_realization_metrics
from fomas.scenario import load
from fomas.sweep import default_workers, sweep
from fomas.sweep.batch import _simulate


def peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def one_process(sc, sizes: list[int]) -> list[dict]:
    """Time ``_simulate`` (engine + dataset) and the metrics of one batch per size."""
    caught: list[str] = []
    _simulate(sc, 0, 0, 1, caught, series=False)  # warm-up: compiled kernels, caches
    rows = []
    for b in sizes:
        t0 = time.perf_counter()
        status, ds = _simulate(sc, 0, 0, b, caught, series=False)  # as a worker runs it
        t1 = time.perf_counter()
        per_realization_metrics(ds)
        t2 = time.perf_counter()
        rows.append(
            {
                "batch": b,
                "engine": t1 - t0,
                "metrics": t2 - t1,
                "status": status,
                "rss": peak_rss_mib(),
            }
        )
        del ds
    return rows


def on_cluster(name: str, runs: int, sets: list[str], workers: int, batch: int) -> float:
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        res = sweep(
            name, runs, Path(d) / "s", sets=sets, workers=workers, batch=batch, figures=False
        )
        dt = time.perf_counter() - t0
        assert res.computed == runs
    return dt


def cluster_start_stop(workers: int) -> float:
    """Wall time to start and close an embedded local cluster (what (b) includes)."""
    from fomas.sweep.runner import _client

    t0 = time.perf_counter()
    with _client(workers, None) as client:
        client.run(lambda: __import__("fomas.sweep.batch"))
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="T = 2 s and smaller counts")
    ap.add_argument("--t-end", type=float, help="horizon in seconds (default 20, quick 2)")
    ap.add_argument("--sizes", help="batch sizes, comma-separated (default 1,10,100,1000)")
    ap.add_argument("--workers-runs", type=int, help="realizations for 2 workers vs 1")
    ap.add_argument("--runs", type=int, help="realizations of part (c) (default 1000)")
    ap.add_argument("--parts", default="abc", help="which parts to run (default abc)")
    args = ap.parse_args()
    t_end = args.t_end or (2.0 if args.quick else 20.0)
    sizes = [
        int(s) for s in (args.sizes or ("1,10,100" if args.quick else "1,10,100,1000")).split(",")
    ]
    w_runs = args.workers_runs or (20 if args.quick else 80)
    runs = args.runs or (200 if args.quick else 1000)
    sets = [f"simulation.t_end={t_end}", "simulation.h=0.001"]
    sc = load("example2").with_overrides(sets)
    n_steps = round(t_end / 1e-3)
    print(
        f"example2: 18 followers, 6 leaders, T = {t_end:g} s, h = 1e-3 ({n_steps} steps), "
        f"{os.cpu_count()} cores, numpy {np.__version__}"
    )
    print(f"load average at start {os.getloadavg()[0]:.2f} (other processes share the cores)")

    if "a" in args.parts:
        print("\n(a) one batch in one process (engine + dataset, then per-realization metrics)")
        rows = one_process(sc, sizes)
        base = None
        print(
            f"{'batch':>6} {'wall [s]':>9} {'engine':>8} {'metrics':>8} {'real/s':>8} "
            f"{'us/(real*step)':>15} {'x batch 1':>10} {'peak RSS [MiB]':>15}"
        )
        for r in rows:
            wall = r["engine"] + r["metrics"]
            rate = r["batch"] / wall
            base = base or rate
            us = 1e6 * wall / (r["batch"] * n_steps)
            print(
                f"{r['batch']:>6} {wall:>9.2f} {r['engine']:>8.2f} {r['metrics']:>8.2f} "
                f"{rate:>8.2f} {us:>15.2f} {rate / base:>10.2f} {r['rss']:>15.0f}"
            )
        b = np.array([r["batch"] for r in rows], dtype=float)
        t = np.array([r["engine"] for r in rows]) / n_steps
        if b.size >= 2:
            A = np.stack([np.ones_like(b), b], axis=1)
            (a, c), *_ = np.linalg.lstsq(A / t[:, None], np.ones_like(t), rcond=None)  # rel. fit
            print(
                f"engine fit t/step = a + c*b: a = {1e6 * a:.1f} us per step (amortized by "
                f"batching), c = {1e6 * c:.1f} us per realization-step (not amortized)"
            )
            if c > 0:
                print(
                    f"  -> batching can gain at most (a + c) / c = {(a + c) / c:.1f}x per "
                    f"realization over batch 1 (target 20x at batch 100: "
                    f"{'reachable' if (a + c) / (a / 100 + c) >= 20 else 'not reachable'} "
                    f"with this engine)"
                )

    if "b" in args.parts:
        print(
            f"\n(b) sweep on an embedded local cluster, {w_runs} realizations, batches of "
            f"{max(1, w_runs // 4)}"
        )
        t1 = on_cluster("example2", w_runs, sets, 1, max(1, w_runs // 4))
        t2 = on_cluster("example2", w_runs, sets, 2, max(1, w_runs // 4))
        s1, s2 = cluster_start_stop(1), cluster_start_stop(2)
        print(f"(cluster start, fomas import and close: {s1:.1f} s for 1 worker, {s2:.1f} s for 2)")
        print(f"1 worker  {t1:7.2f} s  {w_runs / t1:6.2f} real/s")
        print(
            f"2 workers {t2:7.2f} s  {w_runs / t2:6.2f} real/s   speed-up {t1 / t2:.2f}x "
            f"(target >= 1.7x)"
        )

    if "c" in args.parts:
        w = default_workers()
        print(
            f"\n(c) {runs} realizations, defaults ({w} workers, automatic batches), "
            f"statistics and figures"
        )
        with tempfile.TemporaryDirectory() as d:
            t0 = time.perf_counter()
            res = sweep("example2", runs, Path(d) / "s", sets=sets, progress=True)
            dt = time.perf_counter() - t0
        print(f"load average at the end {os.getloadavg()[0]:.2f}")
        cores = max(1, res.workers)
        print(
            f"{runs} realizations in {dt:.1f} s ({runs / dt:.2f} real/s, "
            f"{runs / dt / cores:.2f} realizations per core-second, batches of "
            f"{res.batch_size} on {res.workers} workers)"
        )
        at_1000 = dt * 1000 / runs
        print(
            f"target: 1000 realizations <= 150 s on 2 cores; measured {at_1000:.0f} s "
            f"(scaled from {runs}), ratio {at_1000 / 150:.2f}"
            f" {'meets' if at_1000 <= 150 else 'misses'}"
        )


if __name__ == "__main__":
    main()
