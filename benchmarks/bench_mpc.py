"""The memory-aware MPC against the bound and the sliding-mode law on Example 2.

    python benchmarks/bench_mpc.py [--seeds N]   (Example 2, T = 20 s; about 10 minutes)

For Example 2 with noise and delay off (faults and disturbance as in the file, unknown to
the laws), and for Example 2 as in the file, it prints each law's mean gap to the bound
(a follower's max inf-norm error on the window over its bound, ``fomas bound``) on
``[5, 20]`` and ``[15, 20]`` s, its max error on ``[5, 20]``, its final error and its
events, beside the issue's targets; and what an input path that knows the whole run
(the disturbance's future included) reaches on both windows at once: the smallest gap on
``[15, 20]`` among the paths whose gap on ``[5, 20]`` is at most 1.3 (one linear
program per follower). With the file's noise and delay, the noise floor
(``fomas.floor``): what the noise the delay leaves unanswered costs any law. Last, the
file's noise alone, every law's model exact: the spread of each state's error after
10 s; and the file's noise and delay alone with the true target, where the MPC and linear
state feedback updated at every step are set side by side (the swarm's largest error on
``[5, 20]`` and the final error, with the delay and without); and the file's noise alone
with no delay, where linear state feedback's gains grow, with the saturation and
without: the noise moves both states and the input reaches the position only through
the velocity, so no gain takes both errors down; and Example 2 as in the file with the
delay removed, where linear feedback can take gains the delay rules out. Times are the
runs' wall times on this machine.

The third row is the MPC law given the disturbance's frequency (``omega = 0.3``, the
file's; its amplitude and phase, ``rho`` and the bias are learned), with finer blocks
(``growth = 1.15``) and lighter move and squared-error weights: tuned on the first case,
it is printed on both. The fourth is the law with the spec's window (``t_from = 5``:
the horizon points before 5 s leave its largest error) over a horizon that covers the
run, with blocks its re-plans can keep (an update every 0.1 s; the followers still
broadcast every 0.02 s, since the reference estimator's error at 5 s grows fivefold
with broadcasts every 0.1 s); the fifth the same given the disturbance's frequency,
with a light squared-error weight (``gamma = 0.01``) and the target fit from 2 s on
(``t_fit = 2``: after the reference estimator's transient, which is 1.3 off at 1 s);
the sixth the same with the late window ``[15, 20]`` weighed 1.35 times more in its
largest error (``t_late = 15, late_weight = 1.35``): the issue's two windows as the
law's spec. Both are tuned on the first case. The seventh is the fifth's law given the
true target (``reference.kind = "ideal"``): what the law reaches with the information
the bound has. The eighth is the law with ``lumped = "history"``: the input on the
states that is not the law's own command (the bias, the disturbance, the noise) rebuilt
interval by interval from the measurements, and its memory carried in the prediction;
the ninth the same given the disturbance's frequency, its sinusoid fitted to that
history over 20 s; the tenth the eighth told that the final error counts: the last
0.2 s of the run weigh 4 times more in its largest error, the points after the run's
end leave it, and points every 0.1 s watch up to the end. The eleventh is linear state
feedback, ``u = -(e1 + 1.5 e2)`` (the plain law), the followers broadcasting every
0.02 s as the MPC's do: what a law with no model of the plant reaches. Last, since one
seed's errors are noisy, the proposed row, the MPC and the three history rows on seeds
1 to N (``--seeds``, default 6), as in the file: the means over the seeds.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from fomas._forked import fork_map
from fomas.bound import _bounds, _follower, _sub, reach, window_errors
from fomas.scenario import load
from fomas.scenario.run import run

WINDOW = (
    "t_from = 5.0, horizon = 20.0, spacing = 0.1, block = 0.1, growth = 1.1, every = 0.1, "
    "gamma = 0.0, lam = 0.0"
)
#: ... given the disturbance's frequency, a light squared-error weight, the target fit
#: from 2 s (after the estimator's transient)
OMEGA = WINDOW.replace("gamma = 0.0", "gamma = 0.01") + ", omega = 0.3"
TWO = f"{OMEGA}, t_fit = 2.0, t_late = 15.0, late_weight = 1.35"  # and a later window
#: the final instant as the law's spec: the last 0.2 s weigh 4 times more (the points
#: after the run's end leave the max), and points every 0.1 s watch up to the end
END = "t_late = 19.8, late_weight = 4.0, spacing = 0.1"
ROWS = {
    "proposed (sliding mode, eq. 4)": [
        "controller={ law = 'smc', C = [[1.0, 1.0]], K = 2.5, eta = 0.1, adaptive = true, "
        "anti_windup = true }"
    ],
    "memory-aware MPC (sampled)": [
        "controller={ law = 'mpc' }", "trigger={ kind = 'periodic', period = 0.02 }"
    ],
    "MPC, harmonic model (omega given)": [
        "controller={ law = 'mpc', omega = 0.3, gamma = 0.02, lam = 0.001, growth = 1.15 }",
        "trigger={ kind = 'periodic', period = 0.02 }",
    ],
    "MPC, the spec's window": [
        f"controller={{ law = 'mpc', {WINDOW} }}", "trigger={ kind = 'periodic', period = 0.02 }",
    ],
    "MPC, window, omega, t_fit 2": [
        f"controller={{ law = 'mpc', {OMEGA}, t_fit = 2.0 }}",
        "trigger={ kind = 'periodic', period = 0.02 }",
    ],
    "MPC, two windows (late weight)": [
        f"controller={{ law = 'mpc', {TWO} }}", "trigger={ kind = 'periodic', period = 0.02 }",
    ],
    "MPC, window, omega, true target": [
        f"controller={{ law = 'mpc', {OMEGA} }}",
        "trigger={ kind = 'periodic', period = 0.02 }", "reference={ kind = 'ideal' }",
    ],
    "MPC, the lumped input's history": [
        "controller={ law = 'mpc', lumped = 'history' }",
        "trigger={ kind = 'periodic', period = 0.02 }",
    ],
    "MPC, history, omega given": [
        "controller={ law = 'mpc', lumped = 'history', omega = 0.3, smooth = 20.0 }",
        "trigger={ kind = 'periodic', period = 0.02 }",
    ],
    "MPC, history, the run's end weighed": [
        f"controller={{ law = 'mpc', lumped = 'history', {END} }}",
        "trigger={ kind = 'periodic', period = 0.02 }",
    ],
    "linear, C = [1, 1.5], every 0.02 s": [
        "controller={ law = 'plain', K = 1.0, C = [[1.0, 1.5]] }",
        "trigger={ kind = 'periodic', period = 0.02 }",
    ],
}  # fmt: skip
#: the rows set side by side over several seeds (one seed's largest error is noisy)
SEEDED = ("proposed (sliding mode, eq. 4)", "memory-aware MPC (sampled)",
          "MPC, the lumped input's history", "MPC, history, omega given",
          "MPC, history, the run's end weighed")  # fmt: skip
QUIET = ["noise.sigma=0", "delay.tau=0"]
#: the true target, no fault and no disturbance: what is left is the noise (and the delay)
CLEAN = [
    "reference={ kind = 'ideal' }", "disturbance={ kind = 'none' }",
    "fault={ rho = { uniform = [1.0, 1.0] }, bias = { normal = [0.0, 0.0] } }",
]  # fmt: skip


def joint_gap(P, bounds5, bounds15, keep15, r5: float) -> np.ndarray:
    """Per follower: the smallest max error on the late window (``keep15``) over its bound
    there (``bounds15``), among the input paths whose max error on the whole window is at
    most ``r5`` times its bound (``bounds5``)."""
    from scipy.optimize import linprog

    def follower(i: int) -> float:
        b5, b15 = bounds5[i], bounds15[i]
        ef, G = P.e_free[:, i], P.G(i)
        K, n, J = G.shape
        Gs, es = G.reshape(-1, J), ef.ravel()
        late = np.repeat(keep15, n)
        z = np.zeros((K * n, 1))
        one = -np.ones((int(late.sum()), 1))
        A = np.vstack([
            np.hstack([Gs, z]), np.hstack([-Gs, z]),
            np.hstack([Gs[late], one]), np.hstack([-Gs[late], one]),
        ])  # fmt: skip
        b = np.concatenate([r5 * b5 - es, r5 * b5 + es, -es[late], es[late]])
        c = np.zeros(J + 1)
        c[-1] = 1.0
        bnds = [*map(tuple, _bounds(P.lo[i], P.hi[i])), (0.0, None)]
        sol = linprog(c, A_ub=A, b_ub=b, bounds=bnds, method="highs")
        return sol.x[-1] / b15 if sol.status == 0 and b15 > 0 else np.inf

    return np.asarray(fork_map(follower, range(len(bounds5))))  # both cores, as fomas bound


def measure(label: str, base: list[str]) -> None:
    sc = load("example2").with_overrides(base)
    t = time.perf_counter()
    b = reach(sc, t0=5.0, swarm=False, hull=False)
    P = b.problem
    times = P.out_steps * P.h
    keep15 = times >= 15.0 - 1e-9
    sub = _sub(P, keep15)  # the late window's programs on both cores, as fomas bound's
    b15 = np.array(fork_map(lambda i: _follower(sub, i)[0], range(len(b.bounds))))
    print(f"\n== Example 2, {label} (bound: {time.perf_counter() - t:.1f} s)")
    print(f"bound: mean {b.bounds.mean():.4f} on [5, 20] s, {b15.mean():.4f} on [15, 20] s")
    if b.noise is not None:  # what the noise the delay leaves unanswered costs any law
        nf = b.noise
        print(
            f"noise floor (in expectation): {nf.per_time.mean():.4f} at any time, largest "
            f"error on [5, 20] s {nf.window(5.0).mean():.4f} per follower, "
            f"{nf.window_swarm(5.0):.4f} over the swarm"
        )
    print(f"{'law':34s} {'gap 5-20':>9s} {'gap 15-20':>10s} {'max 5-20':>9s} "
          f"{'final':>7s} {'events':>8s} {'wall':>7s}")  # fmt: skip
    for name, sets in ROWS.items():
        t = time.perf_counter()
        ds, _ = run(sc.with_overrides(sets))
        wall = time.perf_counter() - t
        e5, e15 = window_errors(ds, 5.0), window_errors(ds, 15.0)
        en = np.linalg.norm(ds["e"].transpose("time", "follower", "state").values, axis=2)
        print(f"{name:34s} {np.mean(e5 / b.bounds):9.3f} {np.mean(e15 / b15):10.3f} "
              f"{e5.max():9.4f} {en[-1].mean():7.4f} {ds.sizes['event']:8d} "
              f"{wall:6.1f}s")  # fmt: skip
    if base == QUIET:
        g = joint_gap(P, b.bounds, b15, keep15, 1.3)
        print(f"{'the whole run known (one LP)':34s} {'<= 1.3':>9s} {np.mean(g):10.3f}")


def noise_floor() -> None:
    """The noise alone: no fault, disturbance or delay, every law's model exact."""
    sc = load("example2").with_overrides([
        "delay.tau=0", "fault={ rho = { uniform = [1.0, 1.0] }, bias = { normal = [0.0, 0.0] } }",
        "disturbance={ kind = 'none' }",
    ])  # fmt: skip
    print("\n== Example 2, the file's noise alone (no fault, disturbance or delay)")
    print(f"{'law':34s} {'std e1, e2 after 10 s':>22s} {'max after 10 s':>15s}")
    for name, sets in ROWS.items():
        ds, _ = run(sc.with_overrides(sets))
        e = ds["e"].transpose("time", "follower", "state").values
        late = e[ds["time"].values >= 10.0]
        sd = late.std(axis=0).mean(axis=0)
        peak = np.abs(late).max(axis=(0, 2)).mean()
        print(f"{name:34s} {sd[0]:10.4f} {sd[1]:10.4f} {peak:15.4f}")


def noise_and_delay() -> None:
    """The file's noise and delay alone, the true target: what simple laws reach there."""
    every_step = "trigger={ kind = 'periodic', period = 0.001 }"
    laws = {
        "memory-aware MPC (sampled)": ROWS["memory-aware MPC (sampled)"],
        "linear, C = [2, 2], every step": [
            "controller={ law = 'plain', K = 1.0, C = [[2.0, 2.0]] }", every_step
        ],
        "MPC, the lumped input's history": ROWS["MPC, the lumped input's history"],
        "linear, C = [1, 1.5], every step": [
            "controller={ law = 'plain', K = 1.0, C = [[1.0, 1.5]] }", every_step
        ],
    }  # fmt: skip
    print("\n== Example 2, the file's noise and delay alone (true target, no fault or disturbance)")
    print(f"{'law':34s} {'delay':>6s} {'swarm max 5-20':>15s} {'final':>7s}")
    for name, sets in laws.items():
        for delay in ([], ["delay.tau=0"]):
            ds, _ = run(load("example2").with_overrides([*CLEAN, *sets, *delay]))
            en = np.linalg.norm(ds["e"].transpose("time", "follower", "state").values, axis=2)
            tau = "0" if delay else "0.25"
            print(f"{name:34s} {tau:>6s} {window_errors(ds, 5.0).max():15.4f} {en[-1].mean():7.4f}")


def noise_tradeoff() -> None:
    """The file's noise alone, no delay, the true target: linear state feedback at every
    step, its gains growing, with the saturation and without. The noise moves both
    states, and the input reaches the position only through the velocity: a gain that
    takes the position's error down takes the velocity's up."""
    clean = [*CLEAN, "delay.tau=0"]
    laws = {name: ROWS[name] for name in ("memory-aware MPC (sampled)",
                                          "MPC, the lumped input's history")}  # fmt: skip
    for c1, c2 in ((2.0, 2.0), (10.0, 10.0), (50.0, 20.0), (200.0, 50.0)):
        laws[f"linear, C = [{c1:g}, {c2:g}], every step"] = [
            f"controller={{ law = 'plain', K = 1.0, C = [[{c1}, {c2}]] }}",
            "trigger={ kind = 'periodic', period = 0.001 }",
        ]
    print("\n== Example 2, the file's noise alone, no delay, true target: after 10 s")
    print(f"{'law':34s} {'saturation':>10s} {'std e1':>7s} {'std e2':>7s} "
          f"{'mean of followers max':>22s} {'swarm max':>10s}")  # fmt: skip
    for name, sets in laws.items():
        for sat in ([], ["saturation={}"]):
            if sat and "MPC" in name:
                continue  # the law plans inside the saturation it is given
            ds, _ = run(load("example2").with_overrides([*clean, *sets, *sat]))
            e = ds["e"].transpose("time", "follower", "state").values
            late = e[ds["time"].values >= 10.0]
            sd = late.std(axis=0).mean(axis=0)
            peak = np.abs(late).max(axis=(0, 2))
            print(f"{name:34s} {'none' if sat else '1.2':>10s} {sd[0]:7.4f} {sd[1]:7.4f} "
                  f"{peak.mean():22.4f} {peak.max():10.4f}")  # fmt: skip


def delay_free() -> None:
    """Example 2 as in the file with the delay removed: linear state feedback at high
    gains, which the delay rules out (with it, ``C = [[5, 5]]`` comes to 0.50)."""
    print("\n== Example 2 as in the file but no delay: linear state feedback, every 0.02 s")
    print(f"{'law':34s} {'max 5-20':>9s} {'mean of followers max 5-20':>27s} {'final':>7s}")
    for c in (5.0, 10.0, 20.0):
        sets = [
            f"controller={{ law = 'plain', K = 1.0, C = [[{c}, {c}]] }}",
            "trigger={ kind = 'periodic', period = 0.02 }", "delay.tau=0",
        ]  # fmt: skip
        ds, _ = run(load("example2").with_overrides(sets))
        e5 = window_errors(ds, 5.0)
        en = np.linalg.norm(ds["e"].transpose("time", "follower", "state").values, axis=2)
        print(f"{f'linear, C = [{c:g}, {c:g}]':34s} {e5.max():9.4f} {e5.mean():27.4f} "
              f"{en[-1].mean():7.4f}")  # fmt: skip


def seeds(n: int) -> None:
    """Example 2 as in the file, seeds 1 to ``n``: the means over the seeds."""
    print(f"\n== Example 2 as in the file, seeds 1 to {n} (means over the seeds)")
    print(f"{'law':34s} {'max 5-20':>9s} {'final':>7s} {'mean of followers max 5-20':>27s}")
    for name in SEEDED:
        got = []
        for seed in range(1, n + 1):
            sc = load("example2").with_overrides([f"simulation.seed={seed}", *ROWS[name]])
            ds, _ = run(sc)
            e5 = window_errors(ds, 5.0)
            en = np.linalg.norm(ds["e"].transpose("time", "follower", "state").values, axis=2)
            got.append((e5.max(), en[-1].mean(), e5.mean()))
        g = np.mean(got, axis=0)
        print(f"{name:34s} {g[0]:9.4f} {g[1]:7.4f} {g[2]:27.4f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=6, help="seeds of the last table (default 6)")
    args = ap.parse_args()
    measure("noise and delay off", QUIET)
    print("targets: mpc gap <= 1.3 on [5, 20] and <= 1.5 on [15, 20]")
    measure("as in the file", [])
    print("target: mpc max error on [5, 20] and final error each <= half the proposed row's,")
    print("        with fewer events than periodic (18 followers x 20001 steps)")
    noise_floor()
    noise_and_delay()
    noise_tradeoff()
    delay_free()
    seeds(args.seeds)


if __name__ == "__main__":
    main()
