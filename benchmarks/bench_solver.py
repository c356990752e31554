"""fomas's Caputo solver against pycaputo, side by side, on D^q y = A y.

Problem: A = [[0, 1], [-2, -0.5]], y0 = [1, 0], t in [0, 10], q = 0.9 (``--q``); the
exact solution is E_q(A t^q) y0. Prints, for each solver and number of steps N: the
median wall time over ``--repeats`` runs, the max error over the grid, the time per
step, the history's own memory, the speed-up over pycaputo's method of the same family
at the same N, and (for a few rows) the peak resident memory of a fresh process
running only that configuration (``/usr/bin/time -v``; the first line gives a
baseline process that only imports and runs 10 steps, so the difference is the run's).
Then a batch of 1000 noisy realizations for 1e4 steps,
with its multiply-add rate next to the machine's single-core dgemm rate.

Run:  python benchmarks/bench_solver.py            (needs: pip install -e ".[bench]")
      python benchmarks/bench_solver.py --quick     (one repeat, pycaputo at N = 1e3 only)
      python benchmarks/bench_solver.py --no-rss    (skip the fresh-process memory rows)
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # single-core reference rate
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import json
import math
import statistics
import time

import numba
import numpy as np

from _rss import peak_rss_mib
from fomas.fractional import linear_solution, solve, spawn_generators

A = np.array([[0.0, 1.0], [-2.0, -0.5]])
Y0 = np.array([1.0, 0.0])
T = 10.0


@numba.njit
def f_numba(t, y):
    out = np.empty_like(y)
    out[0] = y[1]
    out[1] = -2.0 * y[0] - 0.5 * y[1]
    return out


@numba.njit
def f_batch(t, y):
    out = np.empty_like(y)
    for r in range(y.shape[0]):
        out[r, 0] = y[r, 1]
        out[r, 1] = -2.0 * y[r, 0] - 0.5 * y[r, 1]
    return out


def f_python(t, y):
    return A @ y


@numba.njit
def jac_numba(t, y):
    return A.copy()


def jac_python(t, y):
    return A


# -- runners: each returns (t, y) --------------------------------------------------
def run_fomas(n, q, method, history, compiled):
    f = f_numba if compiled else f_python
    jac = (jac_numba if compiled else jac_python) if method == "trap" else None
    sol = solve(f, Y0, T, T / n, q, method=method, history=history, jac=jac)
    return sol.t, sol.y, sol.stats["history_nbytes"]


def run_pycaputo(n, q, method):
    from pycaputo.controller import make_fixed_controller
    from pycaputo.derivatives import CaputoDerivative
    from pycaputo.events import StepCompleted
    from pycaputo.fode import caputo
    from pycaputo.stepping import evolve

    ds = (CaputoDerivative(q),) * 2
    ctrl = make_fixed_controller(T / n, tstart=0.0, tfinal=T)
    src = lambda t, y: A @ y  # noqa: E731
    if method == "PECE":
        m = caputo.PECE(ds=ds, control=ctrl, source=src, y0=(Y0,), corrector_iterations=1)
    elif method == "Trapezoidal":
        m = caputo.Trapezoidal(ds=ds, control=ctrl, source=src, y0=(Y0,), source_jac=lambda t, y: A)
    else:
        m = caputo.ForwardEuler(ds=ds, control=ctrl, source=src, y0=(Y0,))
    ts, ys = [], []
    for ev in evolve(m, dtinit=T / n):
        if isinstance(ev, StepCompleted):
            ts.append(ev.t)
            ys.append(ev.y)
    return np.array(ts), np.array(ys), None


def measure(fn, repeats, q):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        t, y, hist = fn()
        times.append(time.perf_counter() - t0)
    err = float(np.abs(y - linear_solution(A, Y0, t, q)).max())
    return statistics.median(times), err, hist


def rss_of(spec: dict) -> float | None:
    """Peak resident set (MiB) of a fresh process running one configuration."""
    return peak_rss_mib(__file__, spec)


def single(spec: dict) -> None:
    if spec["solver"] == "pycaputo":
        run_pycaputo(spec["n"], spec["q"], spec["method"])
    else:
        run_fomas(spec["n"], spec["q"], spec["method"], spec["history"], spec["compiled"])


def machine_ma_rate() -> float:
    """Single-core dgemm multiply-adds per second (the machine's practical peak)."""
    n = 1500
    a = np.random.default_rng(0).random((n, n))
    a @ a
    best = min(_timed(lambda: a @ a) for _ in range(3))
    return n**3 / best


def _timed(fn):
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def batch_benchmark(q, repeats):
    R, n = 1000, 10_000
    y0 = np.tile(Y0, (R, 1))

    def run():
        return solve(
            f_batch, y0, T, T / n, q, sigma=0.05, rng=spawn_generators(1, R), save_every=100
        )

    run()  # compile
    times = [_timed(run) for _ in range(repeats)]
    sol = run()
    P, K = sol.stats["n_modes"], sol.stats["window"]
    # multiply-adds per state per step: rect + trapezoid windows (2K), 7 per mode for the
    # two mode sets, and the noise convolution (K + 3 per mode)
    ma = (2 * K + 7 * P + K + 3 * P) * R * 2 * n
    return statistics.median(times), ma, P, K


def start_section(args, reps, q=0.5):
    """Small q: the error at the start (t = h) decides the max norm."""
    print(f"\nstart accuracy, q = {q} (same problem; max error over the whole grid):")
    ns = [1000] if args.quick else [1000, 10_000]
    rows = []
    if not args.no_pycaputo:
        for n in ns:
            for m in ("PECE", "Trapezoidal"):
                tm, err, _ = measure(lambda n=n, m=m: run_pycaputo(n, q, m), reps, q)
                rows.append((f"pycaputo {m}", n, tm, err))
    for n in [*ns, 100_000]:
        for m in ("pece", "trap"):
            tm, err, _ = measure(lambda n=n, m=m: run_fomas(n, q, m, "soe", True), reps, q)
            label = "fomas trap (auto start: lubich)" if m == "trap" else "fomas pece (no start)"
            rows.append((label, n, tm, err))
    for label, n, tm, err in rows:
        print(f"  {label:32} {n:>8} {tm:>10.4f} s {err:>10.2e}")
    pairs = {(lbl, n): e for lbl, n, _, e in rows}
    for lbl in ("fomas pece (no start)", "fomas trap (auto start: lubich)"):
        e1, e2 = pairs[(lbl, ns[0])], pairs[(lbl, 100_000)]
        order = math.log10(e1 / e2) / math.log10(100_000 / ns[0])
        print(f"  max-norm order {lbl}, N = {ns[0]} -> 1e5: {order:.2f}")


_FRESH = """
import time
t0 = time.perf_counter()
import numba, numpy as np
from fomas.fractional import solve

@numba.njit
def f(t, y):
    out = np.empty_like(y)
    out[0] = y[1]
    out[1] = -2.0 * y[0] - 0.5 * y[1]
    return out

sol = solve(f, np.array([1.0, 0.0]), 10.0, 1e-3, {q}, start="{start}")
assert sol.stats["compiled_loop"]
print(time.perf_counter() - t0)
"""


def fresh_process(q: float, start: str, repeats: int) -> float:
    """Median wall time of a new process that imports fomas, defines a numba f and solves
    N = 1e4 steps (the compile of f, and the loading of the cached loop, included)."""
    import subprocess
    import sys

    code = _FRESH.format(q=q, start=start)
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)  # disk cache
    out = [
        float(subprocess.run([sys.executable, "-c", code], check=True, capture_output=True,
                             text=True).stdout)
        for _ in range(repeats)
    ]  # fmt: skip
    return statistics.median(out)


def targets_section(q, reps, fomas_time, ref_time):
    """The speed targets of the plain-Python and the fresh-process paths, measured."""
    n = 10**4
    calls = [min(_timed(lambda: [f_python(0.1, Y0) for _ in range(2 * n)]) for _ in range(3))]
    t_py = fomas_time.get(("fomas pece soe (python f)", n))
    print("\ntargets (measured; the issue's target in brackets):")
    if t_py is not None:
        over = 1e6 * (t_py - calls[0]) / n
        print(f"  python f, pece, N = 1e4: {1e6 * t_py / n:.2f} us/step, of which two calls of f "
              f"{1e6 * calls[0] / n:.2f} us: fomas overhead {over:.2f} us/step [<= 2]")  # fmt: skip
        if ("PECE", n) in ref_time:
            print(f"    {ref_time[('PECE', n)] / t_py:.0f}x pycaputo PECE [>= 120x]")
    for start in ("none", "lubich"):
        tf = fresh_process(q, start, reps)
        print(f"  numba f in a new process, N = 1e4, start = {start!r}, compile included: "
              f"{tf:.2f} s [<= 1.5 s], whole run compiled")  # fmt: skip


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--q", type=float, default=0.9)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--no-rss", action="store_true", help="skip peak RSS of fresh processes")
    ap.add_argument("--no-pycaputo", action="store_true")
    ap.add_argument("--single", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.single:
        single(json.loads(args.single))
        return
    q = args.q
    reps = 1 if args.quick else args.repeats
    # warm the JIT (compile time is reported, not counted in the rows)
    t0 = time.perf_counter()
    for m in ("pece", "rect", "trap"):
        run_fomas(100, q, m, "soe", True)
        run_fomas(1000, q, m, "soe", True)
        run_fomas(1000, q, m, "soe", False)
    print(f"numba compile / cache load: {time.perf_counter() - t0:.2f} s")
    print(
        f"problem: D^q y = A y, A = {A.tolist()}, y0 = {Y0.tolist()}, T = {T}, q = {q}; "
        f"median of {reps} runs\n"
    )

    rows = []
    py_ns = [] if args.no_pycaputo else ([1000] if args.quick else [1000, 10_000])
    ref_time = {}
    for n in py_ns:
        for m in ("PECE", "Trapezoidal", "ForwardEuler"):
            tm, err, _ = measure(lambda n=n, m=m: run_pycaputo(n, q, m), reps, q)
            ref_time[(m, n)] = tm
            rows.append(
                (
                    "pycaputo " + m,
                    n,
                    tm,
                    err,
                    None,
                    None,
                    {"solver": "pycaputo", "n": n, "q": q, "method": m},
                )
            )
    configs = [
        ("fomas pece soe (numba f)", "pece", "soe", True, [10**3, 10**4, 10**5, 10**6], "PECE"),
        (
            "fomas rect soe (numba f)",
            "rect",
            "soe",
            True,
            [10**3, 10**4, 10**5, 10**6],
            "ForwardEuler",
        ),
        (
            "fomas trap soe (numba f, jac)",
            "trap",
            "soe",
            True,
            [10**3, 10**4, 10**5],
            "Trapezoidal",
        ),
        ("fomas trap soe (python f, jac)", "trap", "soe", False, [10**3, 10**4], "Trapezoidal"),
        ("fomas pece soe (python f)", "pece", "soe", False, [10**3, 10**4, 10**5], "PECE"),
        ("fomas pece direct (python f)", "pece", "direct", False, [10**3, 10**4], "PECE"),
    ]
    for label, m, hist, compiled, ns, family in configs:
        for n in ns:
            r = 1 if n >= 10**5 and not compiled else reps
            tm, err, hb = measure(
                lambda n=n, m=m, hist=hist, compiled=compiled: run_fomas(n, q, m, hist, compiled),
                r,
                q,
            )
            ratio = ref_time[(family, n)] / tm if (family, n) in ref_time else None
            rows.append(
                (
                    label,
                    n,
                    tm,
                    err,
                    hb,
                    ratio,
                    {
                        "solver": "fomas",
                        "n": n,
                        "q": q,
                        "method": m,
                        "history": hist,
                        "compiled": compiled,
                    },
                )
            )

    hdr = (
        f"{'solver':30} {'N':>8} {'time [s]':>10} {'max error':>10} {'us/step':>8} "
        f"{'history':>9} {'speed-up':>9} {'peak RSS':>9}"
    )
    print(hdr)
    print("-" * len(hdr))
    if not args.no_rss:
        base = rss_of(
            {
                "solver": "fomas",
                "n": 10,
                "q": q,
                "method": "pece",
                "history": "soe",
                "compiled": True,
            }
        )
        print(
            f"{'(baseline process, N = 10)':30} {'':>8} {'':>10} {'':>10} {'':>8} {'':>9} "
            f"{'':>9} {'' if base is None else f'{base:.0f}Mi':>9}"
        )
    for label, n, tm, err, hb, ratio, spec in rows:
        line = (
            f"{label:30} {n:>8} {tm:>10.4f} {err:>10.2e} {1e6 * tm / n:>8.2f} "
            f"{'' if hb is None else f'{hb / 1024:.1f}Ki':>9} "
            f"{'' if ratio is None else f'{ratio:.0f}x':>9}"
        )
        if not args.no_rss and (n in (10**4, 10**6) or spec["solver"] == "pycaputo"):
            rss = rss_of(spec)
            line += f" {'' if rss is None else f'{rss:.0f}Mi':>9}"
        print(line, flush=True)

    start_section(args, reps)
    targets_section(q, reps, {(r[0], r[1]): r[2] for r in rows}, ref_time)

    t_b, ma, P, K = batch_benchmark(q, reps)
    rate = machine_ma_rate()
    print(
        f"\nbatch: 1000 noisy realizations x 2 states x 1e4 steps (pece, soe, P = {P} modes, "
        f"window {K}): {t_b:.2f} s"
    )
    print(
        f"  history multiply-adds: {ma:.3g} -> {ma / t_b / 1e9:.2f} G/s; single-core dgemm: "
        f"{rate / 1e9:.2f} G/s ({100 * ma / t_b / rate:.0f} % of it)"
    )


if __name__ == "__main__":
    main()
