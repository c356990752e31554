"""
Reproducing the paper: Examples 1 and 2, tables 1 and 2, the claims as measured
================================================================================

The paper's two examples ship as scenario files (``fomas show example2``). This tutorial
runs both, draws the figures the paper shows, rebuilds its table 2 (settling and
maximum error per follower) and its table 1 (every baseline on the same draws) and
prints the paper's checkable claims judged on what was measured. On the command line
the same is ``fomas run example2`` and ``fomas compare example2``.
"""

# %%
# Example 2: one run
# ------------------
# :func:`fomas.scenario.load` reads and checks a scenario; :func:`fomas.scenario.run.run`
# simulates it and returns an xarray dataset (time, follower, state, ...) with the
# scenario embedded; :func:`fomas.analysis.summary` computes the metrics and claims.
import json
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from fomas.analysis import summary
from fomas.cli import main
from fomas.scenario import load
from fomas.scenario.run import run

sc2 = load("example2")
ds2, res2 = run(sc2)
s2 = summary(ds2)
print(f"{ds2.sizes['follower']} followers, {ds2.sizes['leader']} leaders, q = {ds2.attrs['q']}")
print(f"{res2.n_steps} steps in {res2.wall_time:.2f} s, status {res2.status}")

# %%
# The claims, as measured
# -----------------------
# Each claim of the paper is judged on this run, not taken from the paper.
for c in s2["claims"]:
    print(f"[{'holds' if c['holds'] else 'FAILS'}] {c['claim']} ({c['source']}): {c['measured']}")


# %%
# Trajectories and the containment error (the paper's figures)
# ------------------------------------------------------------
# Followers in the position-velocity plane with the leaders' convex hull at the end,
# and each follower's error norm ``||e_i(t)||`` with the 0.02 band of the claims.
def trajectories(ds, title):
    from scipy.spatial import ConvexHull

    x, xl = ds["x"].values, ds["xL"].values
    fig, ax = plt.subplots(figsize=(6, 4.2))
    for i in range(x.shape[1]):
        ax.plot(x[:, i, 0], x[:, i, 1], lw=0.8)
        ax.plot(*x[-1, i], "o", ms=3, color="k")
    for j in range(xl.shape[1]):
        ax.plot(xl[:, j, 0], xl[:, j, 1], "--", color="0.4", lw=0.8)
    hull = ConvexHull(xl[-1])
    ring = np.r_[hull.vertices, hull.vertices[0]]
    ax.fill(xl[-1, ring, 0], xl[-1, ring, 1], alpha=0.25, label="leaders' hull at t_end")
    ax.set(xlabel="position [m]", ylabel="velocity [m/s]", title=title)
    ax.legend(loc="upper right")
    fig.tight_layout()


def errors(ds, title):
    e = np.linalg.norm(ds["e"].values, axis=-1)
    fig, ax = plt.subplots(figsize=(6, 3.6))
    ax.semilogy(ds["time"], e, lw=0.7)
    ax.semilogy(ds["time"], e.mean(axis=1), "k", lw=2, label="swarm mean")
    ax.axhline(0.02, color="r", ls="--", label="band 0.02")
    ax.set(xlabel="time [s]", ylabel="||e_i(t)||", title=title)
    ax.legend()
    fig.tight_layout()


trajectories(ds2, "Example 2: trajectories")
errors(ds2, "Example 2: containment error")

# %%
# Table 2: settling and maximum error per follower
# ------------------------------------------------
# The paper's table 2 lists settling times of 4.8-5.2 s and maximum tracking errors of
# 0.017-0.020. Measured (settling: the error enters the 0.02 band and stays; "never"
# when it does not):
print("follower  settling [s]  max error after 5 s  final error")
t = ds2["time"].values
e2 = np.linalg.norm(ds2["e"].values, axis=-1)
for f in s2["followers"]:
    late = e2[t >= 5.0, f["id"]].max()
    st = "never" if f["settling_time"] is None else f"{f['settling_time']:.2f}"
    print(f"{f['id']:8d}  {st:>12}  {late:19.3f}  {f['final_error']:11.3f}")

# %%
# Example 1
# ---------
sc1 = load("example1")
ds1, _ = run(sc1)
s1 = summary(ds1)
for c in s1["claims"]:
    print(f"[{'holds' if c['holds'] else 'FAILS'}] {c['claim']}: {c['measured']}")
trajectories(ds1, "Example 1: trajectories")
errors(ds1, "Example 1: containment error")

# %%
# Table 1: every baseline on the same draws
# -----------------------------------------
# ``fomas compare`` runs the paper's baselines and the proposed scheme on the scenario's
# seed, and the bound of what any controller can reach (``gap to bound``: 1 is
# optimal). It writes compare.md (and .csv, .tex, .json, one directory per row).
with tempfile.TemporaryDirectory() as tmp:
    out = Path(tmp) / "compare"
    assert main(["compare", "example2", "--out", str(out), "--quiet"]) == 0
    print((out / "compare.md").read_text())
    rows = json.loads((out / "compare.json").read_text())["rows"]

fig, ax = plt.subplots(figsize=(6, 3.4))
names = [r["controller"] for r in rows]
ax.bar(names, [r["gap_to_bound"] for r in rows])
ax.axhline(1.0, color="k", lw=0.8)
ax.set(ylabel="gap to bound on [5, 20] s", title="Table 1 rows against the bound")
ax.tick_params(axis="x", labelrotation=25, labelsize=7)
fig.tight_layout()
