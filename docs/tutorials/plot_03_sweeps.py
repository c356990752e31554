"""
Monte Carlo sweeps, locally and on an external Dask scheduler
=============================================================

:func:`fomas.sweep.sweep` (the command ``fomas sweep``) runs ``R`` seeded realizations
at every point of a parameter grid, in batches on Dask distributed. Realization ``r``
of grid point ``g`` draws from ``SeedSequence(seed, spawn_key=(g, r))``, so its numbers
are the same bits however the work is split: in this process, on the embedded local
cluster, or on a cluster of your own. Finished batches are committed to the store as
they land; re-running the same sweep computes only what is missing.
"""

# %%
# A sweep on the embedded cluster
# -------------------------------
# Example 2 at two fractional orders, 12 realizations each, 5 s of simulated time.
# ``workers=2`` starts an embedded ``LocalCluster`` (TLS on loopback, credentials made
# for this sweep and thrown away after it).
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from fomas.sweep import sweep

tmp = Path(tempfile.mkdtemp())
grid = ["simulation.q=0.85,1.0"]
sets = ["simulation.t_end=5"]
local = sweep("example2", 12, tmp / "local", grid=grid, sets=sets, workers=2, figures=False)
print(f"{local.computed} realizations in {local.batches} batches on {local.workers} workers")
print((tmp / "local" / "summary.md").read_text()[:1500])

# %%
# The distributions over realizations
# -----------------------------------
m = local.metrics
fig, axes = plt.subplots(1, 2, figsize=(7, 3.2))
key = next(d for d in m.dims if d not in ("realization", "follower"))
for ax, metric in zip(axes, ["swarm_mean_final_error", "swarm_communication_saving"], strict=True):
    data = [m[metric].sel({key: v}).values for v in m[key].values]
    ax.boxplot(data)
    ax.set_xticks(range(1, len(data) + 1), [f"{key}={v:g}" for v in m[key].values])
    ax.set_title(metric.replace("_", " "), fontsize=9)
fig.tight_layout()

# %%
# The same sweep on an external scheduler
# ---------------------------------------
# Any Dask cluster works: here one started beside fomas in this process (in practice
# ``dask scheduler`` and ``dask worker`` on your machines, see the README). Its
# numbers are identical, bit for bit.
from distributed import LocalCluster  # noqa: E402

with LocalCluster(n_workers=2, threads_per_worker=1, host="127.0.0.1") as cluster:
    remote = sweep(
        "example2",
        12,
        tmp / "remote",
        grid=grid,
        sets=sets,
        scheduler=cluster.scheduler_address,
        figures=False,
    )
a = local.metrics["swarm_mean_final_error"].values
b = remote.metrics["swarm_mean_final_error"].values
print(f"identical on the external scheduler: {np.array_equal(a, b)}")

# %%
# Resuming
# --------
# Asking again for the same sweep finds every batch committed and computes nothing.
again = sweep("example2", 12, tmp / "local", grid=grid, sets=sets, workers=0, figures=False)
print(f"computed on the second call: {again.computed} of {again.total}")

# %%
# The stores are ordinary directories; this tutorial's are removed at the end.
import shutil  # noqa: E402

shutil.rmtree(tmp)
