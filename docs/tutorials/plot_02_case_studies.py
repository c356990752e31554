"""
Case studies: drone surveillance under GPS spoofing, a vehicle platoon under false data
========================================================================================

Beyond the paper's examples, fomas ships the case studies its introduction motivates:

- ``surveillance-2d`` and ``surveillance-3d``: drones with per-axis fractional double
  integrator dynamics follow virtual leaders that sweep a moving area (volume), while
  some drones' GPS is spoofed and every sensor is noisy;
- ``platoon``: vehicles with longitudinal (engine-lag) dynamics contained between a lead
  and a tail vehicle, under false data injected on links, packet loss and noise.

``fomas show surveillance-2d`` prints the file; every key is in the
:doc:`scenario reference </scenario-reference>`.
"""

# %%
# Surveillance in 2-D
# -------------------
import matplotlib.pyplot as plt
import numpy as np
from scipy.spatial import ConvexHull

from fomas.analysis import summary
from fomas.scenario import load
from fomas.scenario.run import run

sc = load("surveillance-2d")
spoof = sc.data["gps_spoofing"]
print(f"spoofed drones: {[g['agents'] for g in spoof]}, onsets {[g['onset'] for g in spoof]} s")
ds, _ = run(sc)
s = summary(ds)
for c in s["claims"]:
    print(f"[{'holds' if c['holds'] else 'FAILS'}] {c['claim']}: {c['measured']}")

x, xl, t = ds["x"].values, ds["xL"].values, ds["time"].values
fig, ax = plt.subplots(figsize=(6, 4.5))
for i in range(x.shape[1]):
    ax.plot(x[:, i, 0], x[:, i, 1], lw=0.8)
for j in range(xl.shape[1]):
    ax.plot(xl[:, j, 0], xl[:, j, 1], "k--", lw=0.7)
for k in np.linspace(0, len(t) - 1, 4).astype(int):
    v = ConvexHull(xl[k, :, :2]).vertices
    ring = np.r_[v, v[0]]
    ax.fill(xl[k, ring, 0], xl[k, ring, 1], alpha=0.15, color="tab:blue")
    ax.annotate(f"t={t[k]:.0f} s", xl[k, :, :2].mean(axis=0), fontsize=7, ha="center")
ax.set(xlabel="x [m]", ylabel="y [m]", title="Drones and the moving area (hull at 4 times)")
ax.set_aspect("equal", adjustable="datalim")
fig.tight_layout()

# %%
# The distance of each drone to the hull, with the spoofing onset marked: the
# containment law measures positions through the spoofed GPS, so what the attack does
# to containment is read here, not assumed.
fig, ax = plt.subplots(figsize=(6, 3.2))
ax.plot(t, ds["hull_distance"].values, lw=0.8)
for g in spoof:
    ax.axvline(g["onset"], color="r", ls=":")
ax.set(xlabel="time [s]", ylabel="distance to the hull [m]", title="Containment under spoofing")
fig.tight_layout()
onset = min(g["onset"] for g in spoof)
after = ds["hull_distance"].values[t >= onset].max()
print(f"largest distance to the hull after the onset at {onset:g} s: {after:.3g} m")

# %%
# Surveillance in 3-D
# -------------------
ds3, _ = run(load("surveillance-3d"))
x3, xl3 = ds3["x"].values, ds3["xL"].values
fig = plt.figure(figsize=(6, 4.5))
ax = fig.add_subplot(projection="3d")
for i in range(x3.shape[1]):
    ax.plot(x3[:, i, 0], x3[:, i, 1], x3[:, i, 2], lw=0.7)
for j in range(xl3.shape[1]):
    ax.plot(xl3[:, j, 0], xl3[:, j, 1], xl3[:, j, 2], "k--", lw=0.6)
ax.set(xlabel="x [m]", ylabel="y [m]", zlabel="z [m]", title="3-D sweep")
fig.tight_layout()
print(f"max final hull distance in 3-D: {summary(ds3)['swarm']['max_final_hull_distance']:.3f} m")

# %%
# The platoon
# -----------
# Inter-vehicle spacing (consecutive vehicles ordered by position) under false data
# and packet loss.
scp = load("platoon")
print("links:", scp.data["links"])
dsp, _ = run(scp)
pos = np.concatenate([dsp["xL"].values[:, :, 0], dsp["x"].values[:, :, 0]], axis=1)
gaps = np.diff(np.sort(pos, axis=1), axis=1)
fig, ax = plt.subplots(figsize=(6, 3.2))
ax.plot(dsp["time"], gaps, lw=0.9)
ax.set(xlabel="time [s]", ylabel="spacing [m]", title="Platoon: spacing between vehicles")
fig.tight_layout()
print(f"smallest spacing over the run: {gaps.min():.3f} m")
