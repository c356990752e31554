"""
Solving a Caputo system with the solver core
============================================

:func:`fomas.fractional.solve` integrates ``D^q y = f(t, y)`` in its Volterra form;
:class:`fomas.fractional.Stepper` advances one step at a time for closed loops. This
tutorial measures, against exact Mittag-Leffler solutions, what the methods, the memory
compression and the start correction cost and give.
"""

# %%
# Accuracy against the exact solution
# -----------------------------------
# ``D^q y = A y`` has ``y(t) = E_q(A t^q) y0`` (:func:`fomas.fractional.linear_solution`).
import time

import matplotlib.pyplot as plt
import numpy as np

from fomas.fractional import linear_solution, solve

A = np.array([[0.0, 1.0], [-2.0, -0.5]])
y0 = np.array([1.0, 0.0])
q, T = 0.8, 5.0
hs = [0.04, 0.02, 0.01, 0.005, 0.0025]
fig, ax = plt.subplots(figsize=(6, 3.8))
for method in ("rect", "gl", "pece", "trap"):
    errs = []
    for h in hs:
        sol = solve(
            lambda t, y: A @ y,
            y0=y0,
            t_end=T,
            h=h,
            q=q,
            method=method,
            jac=(lambda t, y: A) if method == "trap" else None,
        )
        errs.append(np.abs(sol.y - linear_solution(A, y0, sol.t, q)).max())
    order = np.polyfit(np.log(hs[-3:]), np.log(errs[-3:]), 1)[0]
    ax.loglog(hs, errs, "o-", label=f"{method}: order {order:.2f}")
    print(f"{method:5s} max error {errs[-1]:.2e} at h = {hs[-1]}, observed order {order:.2f}")
ax.set(xlabel="h [s]", ylabel="max error", title=f"Convergence at q = {q}")
ax.legend()
fig.tight_layout()

# %%
# The start correction
# --------------------
# The solution behaves like ``t^q`` at ``t = 0``, which caps the order of every method
# near 1 for small ``q``. ``start="lubich"`` adds starting weights that restore it.
q = 0.5
for start in ("none", "lubich"):
    errs = []
    for h in (0.01, 0.005, 0.0025):
        sol = solve(lambda t, y: A @ y, y0=y0, t_end=2.0, h=h, q=q, method="pece", start=start)
        errs.append(np.abs(sol.y - linear_solution(A, y0, sol.t, q)).max())
    order = np.log(errs[0] / errs[-1]) / np.log(4)
    print(f"q = 0.5, pece, start={start:6s}: errors {np.array(errs)}, order {order:.2f}")

# %%
# Memory: the direct sum against the compressed kernel
# ----------------------------------------------------
# ``history="direct"`` sums the whole past every step (O(N) a step); ``"soe"`` keeps the
# last steps exact and the older memory as a sum of exponentials with relative tolerance
# ``tol`` (O(1) a step). The cost and the difference:
q, h = 0.8, 1e-3
fig, ax = plt.subplots(figsize=(6, 3.4))
for n in (2_000, 8_000, 32_000):
    T = n * h
    times = {}
    sols = {}
    for history in ("direct", "soe"):
        t0 = time.perf_counter()
        sols[history] = solve(lambda t, y: A @ y, y0=y0, t_end=T, h=h, q=q, history=history)
        times[history] = time.perf_counter() - t0
    diff = np.abs(sols["direct"].y - sols["soe"].y).max()
    print(
        f"N = {n:6d}: direct {times['direct']:.2f} s, soe {times['soe']:.2f} s, "
        f"difference {diff:.1e}"
    )
    ax.loglog(n, times["direct"], "o", color="tab:red")
    ax.loglog(n, times["soe"], "s", color="tab:blue")
ax.set(xlabel="steps N", ylabel="wall time [s]", title="direct (circles) and soe (squares)")
fig.tight_layout()

# %%
# One step at a time
# ------------------
# A closed loop with an input delay: the stepper advances the state, a
# :class:`fomas.fractional.DelayBuffer` holds the control samples.
from fomas.fractional import DelayBuffer, Stepper  # noqa: E402

h, n = 1e-3, 10_000
st = Stepper("pece", q=0.9, h=h, n_steps=n).init(np.array([1.0, 0.0]))
buf = DelayBuffer.for_delay((1,), tau_max=0.2, h=h)
ys = [st.y.copy()]
for _ in range(n):
    buf.push(st.t, -2.0 * st.y[:1])
    u = buf.get(st.t, 0.2)
    st.step(lambda t, y, u=u: A @ y + np.array([0.0, u[0]]))
    ys.append(st.y.copy())
ys = np.array(ys)
fig, ax = plt.subplots(figsize=(6, 3.2))
ax.plot(np.arange(n + 1) * h, ys[:, 0], label="position")
ax.set(xlabel="time [s]", ylabel="y", title="Delayed feedback, q = 0.9, tau = 0.2 s")
fig.tight_layout()
