"""
Writing your own controller as a plug-in
========================================

A control law is a part (:mod:`fomas.parts`): a frozen dataclass deriving
:class:`fomas.control.laws.Law` whose fields are its scenario keys, with compiled
``kernel`` functions for one follower's command and, if it has states of its own, their
rates. The engine composes the kernels of the chosen parts into one compiled step.

``examples/plugin-law`` in the repository is a complete package: a PI law on the
sliding surface, ``u = -Kp s - Ki z`` with ``z' = s``, whose integral stops while a
channel saturates. Installed (``pip install ./examples/plugin-law``), its entry point

.. code-block:: toml

   [project.entry-points."fomas.laws"]
   pi = "fomas_pi_law:SurfacePI"

lets any scenario select it by name, with its keys checked like a built-in law's:
``fomas run example2 --set 'controller={ law = "pi", Kp = 2.5, Ki = 1.0 }'``. Here we
use the class directly, without installing it.
"""

# %%
# The law's source
# ----------------
import inspect
import sys
from dataclasses import replace
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

root = Path.cwd()
while not (root / "examples" / "plugin-law").exists() and root != root.parent:
    root = root.parent
sys.path.insert(0, str(root / "examples" / "plugin-law" / "src"))
import fomas_pi_law  # noqa: E402

print(inspect.getsource(fomas_pi_law.SurfacePI))

# %%
# Run it against the scenario's own law
# -------------------------------------
# The scenario builds the swarm (agents, graph, faults, delay, trigger...); we swap its
# controller for the plug-in and run both on the same draws.
from fomas.analysis import summary  # noqa: E402
from fomas.scenario import load  # noqa: E402
from fomas.scenario.run import run  # noqa: E402

sc = load("example2").with_overrides(["simulation.t_end=10"])
sw = sc.swarm()
pi = fomas_pi_law.SurfacePI(Kp=2.5, Ki=1.0, C=(1.0, 0.0))
rows = {"scenario law (plain)": sw, "plug-in PI": replace(sw, controller=pi)}
fig, ax = plt.subplots(figsize=(6, 3.4))
for label, swarm in rows.items():
    ds, _ = run(sc, swarm=swarm)
    e = np.linalg.norm(ds["e"].values, axis=-1).mean(axis=1)
    ax.semilogy(ds["time"], e, label=label)
    sm = summary(ds)["swarm"]
    print(f"{label:22s} mean final error {sm['mean_final_error']:.4f}, events {sm['events_total']}")
ax.set(xlabel="time [s]", ylabel="swarm-mean ||e||", title="A plug-in law on Example 2")
ax.legend()
fig.tight_layout()

# %%
# Its keys are checked before any work
# ------------------------------------
# A law's ``check`` runs when the swarm is validated: a bad gain is refused with the
# key, the value and what is allowed.
from fomas.errors import FomasError  # noqa: E402

try:
    run(sc, swarm=replace(sw, controller=fomas_pi_law.SurfacePI(Kp=[[1.0, 2.0]])))
except FomasError as exc:
    print(type(exc).__name__, exc)
