r"""A memory-aware receding-horizon law (``controller.law = "mpc"``).

The follower's model is linear and time-invariant, so its discrete trajectory (the
fractional stepper's, with the same weights) is a superposition: the response to its
initial state, ``Phi(t) v(0)``, plus a shifted step response ``S(t - t_j - tau) du_j`` for
every change ``du_j`` of the law's own command (delivered ``tau`` later). The law keeps
its command changes, so at an update it predicts, with the exact Caputo memory, where the
follower goes if the command stays as it is:

    v(t_k) = v_meas(t) + (Phi(t_k) - Phi(t)) v(0)
             + sum_j (S(t_k - t_j - tau) - S(t - t_j - tau)) du_j,

anchored on the measurement (offset-free: whatever the model lacks, the bias, slow
disturbances, ``rho``, is held at its current effect). ``rho`` and a lumped input on the
states (a constant, plus a sinusoid of a frequency ``omega`` the designer gives, with
its amplitude and phase learned) are fitted online to the measured trajectory, and the
prediction carries them over the horizon. The target, the leaders'
combination ``y = alpha x_L``, obeys ``D^q y = A_L y``; its initial state is fitted
online by recursive least squares (with forgetting) to the reference the follower uses,
so ``y(t_k) = y_hat(t) + (Phi_L(t_k) - Phi_L(t)) y0_hat``.

The decision is the command on ``P`` blocks of the horizon; its effect on the predicted
error is ``M x`` with ``M`` built once from the step response (the model is
time-invariant). The default cost is the bound's own (``fomas bound``): the largest
max-norm error over the horizon, ``min s`` subject to ``|e_j + (M x)_j| <= s`` at every
horizon point and state, plus ``gamma / 2`` times the squared errors (so the plan also
lowers the errors below the peak) and ``lam / 2`` times the squared block-to-block moves,
inside the saturation box. It is a small dense convex QP (``P + 1`` variables, ``6 P``
rows for Example 2), solved in the compiled step by a primal-dual interior point method
(Mehrotra's predictor-corrector on the normal equations, about 15 iterations): no solver
call leaves the compiled loop, which scipy's HiGHS or OSQP would need at every update
(18 000 of them in Example 2), and the problem is too small for a sparse solver to pay.
``cost = "quadratic"`` keeps the older least-squares cost, solved by accelerated
projected gradient (FISTA, warm-started). The law runs at its updates (every ``every``
seconds at least, at events; between, it holds its command).

The prediction is exact: with the plant's own ``rho`` and a constant input it equals the
engine's trajectory to rounding (``tests/test_mpc.py``), for a start without correction
(the default of PECE, ``rect`` and ``gl``). A Lubich start correction, ``trap``'s
default, is not shift-invariant, so with it the superposition is approximate (1.2e-3 on
Example 2 with ``trap``; ``simulation.start = "none"`` makes it exact again).

``lumped = "history"`` models the input on the states that is not the law's own command
(the bias, the disturbance, the noise) another way. At each update the law takes the one
constant input over the interval since its last update that makes its model (the free
response, its commands with the fitted ``rho``, the inputs before) meet the measured
state, so it rebuilds that input's whole history, and the prediction carries the
history's Caputo memory: a velocity the noise gave the follower a moment ago goes on
moving its position in the prediction, where ``"fit"`` holds the present deviation as
an offset. From now on it expects the history's level smoothed over ``smooth`` seconds
or, given ``omega``, the sinusoid fitted to the levels: a least-squares fit in the
input, where the noise is white, not in the state, where its memory makes it look like
a drift. With the plant's own ``rho`` and a constant bias it rebuilds the bias to
1e-12 and predicts the engine's trajectory to rounding (``tests/test_mpc.py``). On
Example 2 as in the file (``benchmarks/bench_mpc.py``) it answers the noise better: gap
to the bound 2.90 against 3.17, largest error on [5, 20] s 0.251 against 0.265 (means
over seeds 1 to 6: 0.244 against 0.250, and 0.195 against 0.204 per follower), the
final error unchanged (0.094); with the noise alone, its velocity error's spread after
10 s is 0.029 against 0.038 (the sliding-mode law's 0.027). Given ``omega``, the noise
no longer spoils the fit: 2.84 and 0.242, against 4.20 and 0.416 with ``"fit"``. With
noise and delay off it is worse (1.83 on [5, 20] s against 1.49): the smoothed level
lags the disturbance's swing, which the held present effect does not.

The law does not reach the bound's figures: on Example 2 with noise and delay off,
sampled at its updates, its mean gap to the bound is 1.49 on [5, 20] s and 2.35 on
[15, 20] s (the sliding-mode law's 1.77 and 2.49); with the file's noise and delay 3.17
(3.49). The bound knows the disturbance's future; a law that believes it constant sees
its present only (see the README, "Is the spec reachable?"). Given the disturbance's
frequency (``omega``) and finer blocks, the law predicts the swing and comes to 1.18 and
1.70 with noise and delay off, but not with the noise.

A law that minimizes the largest error over a horizon from now is pinned by the error it
has now: it never spends error before the spec's window for less inside it, which the
bound's input does (the Caputo memory of the transient is what the window inherits).
``t_from`` leaves the horizon points before the window out of the max; with a horizon
that covers the run, points every 0.1 s (``spacing``) and blocks that re-plans can keep
(0.1 s, growing by 1.1, an update every 0.1 s), and the true target (``reference.kind
= "ideal"``), the law comes to 1.21 of the bound on [5, 20] s with no fault or
disturbance (4.45 with its defaults), and to 1.15 (1.60 on [15, 20] s) with the file's
faults and disturbance given ``omega``, where the disturbance's future dominates. With
the reference estimator instead of the true target, the same settings give 4.3 when the
followers broadcast every 0.1 s (the estimator is then 0.225 off at 5 s) and 2.1 when
every 0.02 s (0.048 off); given ``omega``, ``gamma = 0.01`` and the target fit from 2 s
on (``t_fit = 2``, after the estimator's transient), 1.07 (1.66 on [15, 20] s), as with
the true target. A window ends with the run: points after it leave the max. A second
window weighed more (``t_late = 15, late_weight = 1.35``) brings the law to 1.26 on
[5, 20] s and 1.46 on [15, 20] s with the estimator (noise and delay off); with the
file's noise the window settings are worse than the defaults. The same weight on the
run's last instants makes the final error the law's spec: with ``lumped = "history"``,
``t_late = 19.8, late_weight = 4`` (points after the run's end leave the max) and
``spacing = 0.1``, Example 2 as in the file ends at 0.045, under half the
sliding-mode law's 0.094 (seeds 1 to 6: 0.045 against 0.105), its largest error on
[5, 20] s 0.269 (the default's 0.265).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar, NamedTuple

import numpy as np
from numba.extending import overload

from fomas._checks import finite_array
from fomas._jit import OVERLOAD, inner, kernel, linker
from fomas.control.laws import Law, no_rates
from fomas.errors import InputError
from fomas.parts import Context

__all__ = ["MPCLaw"]


class MPCParams(NamedTuple):
    h: float
    every: int  # steps between updates, at least
    P: int  # blocks of the horizon
    Bs: int  # steps of the first block
    ends: np.ndarray  # (P,) the blocks' ends, in steps from the update
    pts: np.ndarray  # (K,) the horizon points, in steps from the update
    k_from: int  # points before this step are left out of the max
    k_end: int  # ... and after this one (the run's end, with a window or a late one)
    k_late: int  # from this step on, points weigh `w_late` times more in the max
    w_late: float
    lag: int  # input delay, steps
    Phi: np.ndarray  # (T, n, n): v(t) = Phi(t) v(0) with no input
    S0: np.ndarray  # (T, n, m): the response to a unit command set at step 0
    S: np.ndarray  # (T, n, m): ... changed at a later step (d steps after the change)
    Sd: np.ndarray  # (T, n, n nd): the responses to the lumped input's basis on each state
    PhiL: np.ndarray  # (T, n, n): the target's free response
    M: np.ndarray  # (K n, P m): the blocks' effect on the error at the horizon points
    MtQ: np.ndarray  # (P m, K n)
    MQM: np.ndarray  # (P m, P m): M^T Q M
    DtD: np.ndarray  # (P m, P m): the moves' penalty
    lam: float
    L1: float  # the largest eigenvalue of M^T Q M
    lo: np.ndarray  # (N, m)
    hi: np.ndarray  # (N, m)
    iters: int
    forget: float
    t_fit: float
    # per realization and follower
    jt: np.ndarray  # (R, N, C) the steps of the command changes
    ju: np.ndarray  # (R, N, C, m) the changes
    nj: np.ndarray  # (R, N)
    ucur: np.ndarray  # (R, N, m) the command in force
    last: np.ndarray  # (R, N) the step of the last update
    v0: np.ndarray  # (R, N, n)
    FA: np.ndarray  # (R, N, n, n) the target fit's normal matrix
    Fb: np.ndarray  # (R, N, n)
    TA: np.ndarray  # (R, N, m + n nd, m + n nd) the fit of rho and the lumped input's
    Tb: np.ndarray  # (R, N, m + n nd)
    rho_lo: float  # the fit's rho is held in [rho_lo, 1]
    prior: float  # weight of the prior rho = 1, delta = 0
    plan: np.ndarray  # (R, N, P m) the last plan (warm start)
    # scratch
    base: np.ndarray  # (K n,)
    g: np.ndarray  # (P m,)
    xk: np.ndarray  # (P m,)
    yk: np.ndarray  # (P m,)
    xo: np.ndarray  # (P m,)
    y0: np.ndarray  # (n,)
    W: np.ndarray  # (m + n nd, m + n nd + 1)
    th: np.ndarray  # (m + n nd,): rho, then delta (the basis' coefficients)
    U: np.ndarray  # (n, m)
    Hq: np.ndarray  # (P m, P m)
    # the minimax cost (cost = 1): min s + gamma/2 |e|_Q^2 + lam/2 |D x|^2, |w e_j| <= s
    cost: int  # 0: quadratic (FISTA), 1: minimax (interior point)
    gamma: float
    wq: np.ndarray  # (n,) the states' weights in the max
    ipm_iters: int
    Gm: np.ndarray  # (2 K n + 2 P m, P m + 1): rows :K n hold the pairs' g_j
    hv: np.ndarray  # (2 K n + 2 P m,): b (K n), then the box's lo and hi (P m each)
    Hz: np.ndarray  # (P m + 1, P m + 1)
    cz: np.ndarray  # (P m + 1,)
    zz: np.ndarray  # (P m + 1,) the solution: x, then s
    lm: np.ndarray  # (rows,) multipliers
    sl: np.ndarray  # (rows,) slacks
    dz: np.ndarray  # (P m + 1,)
    dla: np.ndarray  # (rows,)
    dsa: np.ndarray  # (rows,)
    dsv: np.ndarray  # (rows,) the primal residual
    Kc: np.ndarray  # (P m + 1, P m + 1) the normal matrix's Cholesky factor
    rz: np.ndarray  # (P m + 1,) the dual residual
    wr: np.ndarray  # (rows,) work


#: The law's memory of the lumped input's history (``lumped = "history"``), beside
#: :class:`MPCParams`'s fields in :data:`MPCHistoryParams`: its changes, like ``ju``'s.
HISTORY_FIELDS = [
    ("rt", np.ndarray),  # (R, N, C) the steps from which each change holds
    ("rd", np.ndarray),  # (R, N, C, n) the changes
    ("nr", np.ndarray),  # (R, N)
    ("rlev", np.ndarray),  # (R, N, n) the level now (the last interval's input)
    ("rbar", np.ndarray),  # (R, N, n) ... smoothed: what the law expects from now on
    ("smooth", float),  # seconds of the smoothing and of the harmonic fit's memory
    ("om", float),  # omega
    ("HF", np.ndarray),  # (R, N, nh, nh) the harmonic fit's normal matrix (nh 3, or 1)
    ("Hb", np.ndarray),  # (R, N, nh, n)
    ("Hc", np.ndarray),  # (R, N, nh, n) its coefficients: constant, sin, cos
    ("Wr", np.ndarray),  # (max(n, 3), max(n, 3) + 1)
    ("dr", np.ndarray),  # (max(n, 3),)
]

#: The law's parameters with ``lumped = "history"``: another type, so that numba
#: compiles the history's kernels only into the laws that keep one
#: (:func:`_is_history`).
MPCHistoryParams = NamedTuple(  # type: ignore[misc]
    "MPCHistoryParams", [*MPCParams.__annotations__.items(), *HISTORY_FIELDS]
)


def _is_history(p) -> bool:
    """Whether ``p`` keeps the lumped input's history (a constant in compiled code)."""
    return isinstance(p, MPCHistoryParams)


def _lumped_update(p, r, i, k, kp, vm, rho) -> None:
    """:func:`_history_update` where ``p`` keeps a history; else nothing."""
    if _is_history(p):
        _history_update(p, r, i, k, kp, vm, rho)


def _lumped_effect(p, r, i, k, tk, a) -> float:
    """:func:`_history_effect` where ``p`` keeps a history; else 0."""
    if _is_history(p):
        return _history_effect(p, r, i, k, tk, a)
    return 0.0


def _keeps_history(p) -> bool:
    """Whether a numba type is :data:`MPCHistoryParams`'s (the overloads' dispatch)."""
    return getattr(p, "instance_class", None) is MPCHistoryParams


@overload(_is_history, jit_options=OVERLOAD, inline="always")
def _ol_is_history(p):
    yes = _keeps_history(p)
    return lambda p: yes


@overload(_lumped_update, jit_options=OVERLOAD, inline="always")
def _ol_lumped_update(p, r, i, k, kp, vm, rho):
    if _keeps_history(p):
        return lambda p, r, i, k, kp, vm, rho: _history_update(p, r, i, k, kp, vm, rho)
    return lambda p, r, i, k, kp, vm, rho: None


@overload(_lumped_effect, jit_options=OVERLOAD, inline="always")
def _ol_lumped_effect(p, r, i, k, tk, a):
    if _keeps_history(p):
        return lambda p, r, i, k, tk, a: _history_effect(p, r, i, k, tk, a)
    return lambda p, r, i, k, tk, a: 0.0


@kernel
def _at(T, k):
    """Row ``k`` of a response table, clipped to its end (``k >= 0``)."""
    return T[min(k, T.shape[0] - 1)]


@inner
def mpc_predict(p, r, i, k, vm, yh, rho, delta, out):
    """The predicted error ``(K n,)`` at the horizon points if the command stays, with
    the effectiveness ``rho`` (m,) and the lumped input's coefficients ``delta``
    (``n nd``: the basis' responses ``Sd``); ``vm``, ``yh`` the measured state and the
    reference at step ``k``."""
    n, m = vm.shape[0], p.S.shape[2]
    nd = p.Sd.shape[2]
    lag = p.lag
    nj = p.nj[r, i]
    fitted = p.FA[r, i, 0, 0] > 0.0
    fit = not _is_history(p)
    for kk in range(p.pts.shape[0]):
        tk = k + p.pts[kk]
        Pk, P0 = _at(p.Phi, tk), _at(p.Phi, k)
        Lk, L0 = _at(p.PhiL, tk), _at(p.PhiL, k)
        Dk, D0 = _at(p.Sd, tk), _at(p.Sd, k)
        for a in range(n):
            acc = vm[a] - yh[a]
            for b in range(n):
                acc += (Pk[a, b] - P0[a, b]) * p.v0[r, i, b]
                if fit:
                    acc += (Dk[a, b] - D0[a, b]) * delta[b]
                if fitted:
                    acc -= (Lk[a, b] - L0[a, b]) * p.y0[b]
            if fit:
                for b in range(n, nd):  # the harmonic pair's columns
                    acc += (Dk[a, b] - D0[a, b]) * delta[b]
            else:  # lumped = "history"
                acc += _lumped_effect(p, r, i, k, tk, a)
            for j in range(nj):
                T = p.S0 if p.jt[r, i, j] + lag == 0 else p.S
                d1 = tk - p.jt[r, i, j] - lag
                d0 = k - p.jt[r, i, j] - lag
                for c in range(m):
                    s1 = _at(T, d1)[a, c] if d1 > 0 else 0.0
                    s0 = _at(T, d0)[a, c] if d0 > 0 else 0.0
                    acc += (s1 - s0) * p.ju[r, i, j, c] * rho[c]
            out[kk * n + a] = acc


@inner
def _history_effect(p, r, i, k, tk, a):
    """State ``a``'s part of the prediction at step ``tk`` from the lumped input's
    history (``lumped = "history"``): how the inputs measured so far go on acting (their
    Caputo memory, the noise's included), and the change from the last interval's level
    to the one the law expects (the smoothed level, or the fitted sinusoid)."""
    n = p.rlev.shape[2]
    acc = 0.0
    for q in range(p.nr[r, i]):
        d1, d0 = tk - p.rt[r, i, q], k - p.rt[r, i, q]
        for b in range(n):
            g1 = _at(p.Sd, d1)[a, b] if d1 > 0 else 0.0
            g0 = _at(p.Sd, d0)[a, b] if d0 > 0 else 0.0
            acc += (g1 - g0) * p.rd[r, i, q, b]
    G = _at(p.Sd, tk - k)
    if p.HF.shape[2] == 1:
        for b in range(n):
            acc += G[a, b] * (p.rbar[r, i, b] - p.rlev[r, i, b])
    else:  # c0 + c1 sin(omega t) + c2 cos(omega t), t = (k + d) h: Sd's sin and cos columns
        sk, ck = math.sin(p.om * k * p.h), math.cos(p.om * k * p.h)
        for b in range(n):
            c0, c1, c2 = p.Hc[r, i, 0, b], p.Hc[r, i, 1, b], p.Hc[r, i, 2, b]
            gs, gc = G[a, n + b], G[a, 2 * n + b]
            acc += G[a, b] * (c0 - p.rlev[r, i, b])
            acc += (sk * gc + ck * gs) * c1 + (ck * gc - sk * gs) * c2
    return acc


@inner
def _history_update(p, r, i, k, kp, vm, rho):
    """At an update (step ``k``; the last at ``kp``): the lumped input on the states over
    ``[kp, k)``, the one constant that makes the law's model (the free response, the
    commands with ``rho``, the inputs before) meet the measured state ``vm``; then its
    smoothed level and, when ``omega > 0``, the harmonic fit of the levels (least
    squares, forgetting over ``smooth`` seconds). ``p.U`` holds the commands' response
    at step ``k``: :func:`_fit_plant` has just computed it."""
    n, m = vm.shape[0], p.S.shape[2]
    U = p.U
    P0 = _at(p.Phi, k)
    G = _at(p.Sd, k - kp)
    W = p.Wr
    for a in range(n):
        y = vm[a]
        for b in range(n):
            y -= P0[a, b] * p.v0[r, i, b]
        for c in range(m):
            y -= U[a, c] * rho[c]
        for q in range(p.nr[r, i]):
            Gq = _at(p.Sd, k - p.rt[r, i, q])
            for b in range(n):
                y -= Gq[a, b] * p.rd[r, i, q, b]
        for b in range(n):
            W[a, b] = G[a, b]
        W[a, n] = y
    q = p.nr[r, i]
    if q >= p.rt.shape[2] or not _solve(W, n, p.dr):
        return
    f = math.exp(-(k - kp) * p.h / p.smooth) if p.smooth > 0 else 0.0
    p.rt[r, i, q] = kp
    for b in range(n):
        p.rd[r, i, q, b] = p.dr[b]
        p.rlev[r, i, b] += p.dr[b]
        old = p.rbar[r, i, b] if q > 0 else p.rlev[r, i, b]
        p.rbar[r, i, b] = f * old + (1.0 - f) * p.rlev[r, i, b]
    p.nr[r, i] = q + 1
    nh = p.HF.shape[2]
    if nh == 1:
        return
    tm = 0.5 * (k + kp) * p.h  # the interval's middle
    st, ct = math.sin(p.om * tm), math.cos(p.om * tm)
    F, g = p.HF[r, i], p.Hb[r, i]
    for a in range(nh):
        pa = 1.0 if a == 0 else (st if a == 1 else ct)
        for b in range(n):
            g[a, b] = f * g[a, b] + pa * p.rlev[r, i, b]
        for c in range(nh):
            F[a, c] = f * F[a, c] + pa * (1.0 if c == 0 else (st if c == 1 else ct))
    for b in range(n):
        for a in range(nh):
            for c in range(nh):
                W[a, c] = F[a, c] + (1e-9 if a == c else 0.0)
            W[a, nh] = g[a, b]
        if _solve(W, nh, p.dr):
            for a in range(nh):
                p.Hc[r, i, a, b] = p.dr[a]


@kernel
def _solve(W, size, out):
    """``out[:size]`` solving the system ``W[:size, :size] x = W[:size, size]`` (Gaussian
    elimination with partial pivoting; ``size`` is small); False if singular."""
    for c in range(size):
        piv = c
        for a in range(c + 1, size):
            if abs(W[a, c]) > abs(W[piv, c]):
                piv = a
        if piv != c:
            for b in range(size + 1):
                W[c, b], W[piv, b] = W[piv, b], W[c, b]
        if W[c, c] == 0.0:
            return False
        for a in range(c + 1, size):
            f = W[a, c] / W[c, c]
            for b in range(c, size + 1):
                W[a, b] -= f * W[c, b]
    for a in range(size - 1, -1, -1):
        s = W[a, size]
        for b in range(a + 1, size):
            s -= W[a, b] * out[b]
        out[a] = s / W[a, a]
    return True


@inner
def _fit_target(p, r, i, k, yh):
    """One step of the target fit: ``y0_hat`` into ``p.y0`` (zeros until fitted)."""
    n = yh.shape[0]
    L = _at(p.PhiL, k)
    f = p.forget
    for a in range(n):
        s = 0.0
        for c in range(n):
            s += L[c, a] * yh[c]
        p.Fb[r, i, a] = f * p.Fb[r, i, a] + s
        for b in range(n):
            s = 0.0
            for c in range(n):
                s += L[c, a] * L[c, b]
            p.FA[r, i, a, b] = f * p.FA[r, i, a, b] + s
    W = p.W
    for a in range(n):
        for b in range(n):
            W[a, b] = p.FA[r, i, a, b]
        W[a, n] = p.Fb[r, i, a]
    if not _solve(W, n, p.y0):
        for a in range(n):
            p.y0[a] = 0.0


@kernel
def _command_response(p, r, i, k, U):
    """``U (n, m)``: the response at step ``k`` to the law's past command changes."""
    n, m = U.shape
    for a in range(n):
        for c in range(m):
            U[a, c] = 0.0
    for j in range(p.nj[r, i]):
        d = k - p.jt[r, i, j] - p.lag
        if d > 0:
            Sd = _at(p.S0 if p.jt[r, i, j] + p.lag == 0 else p.S, d)
            for a in range(n):
                for c in range(m):
                    U[a, c] += Sd[a, c] * p.ju[r, i, j, c]


@inner
def _fit_plant(p, r, i, k, vm):
    """One step of the fit of ``rho`` (per channel) and the lumped input on the states
    (the bias, slow disturbances) as coefficients ``delta`` of its basis (a constant, and
    a harmonic pair when ``omega > 0``): ``v - Phi v0 = U rho + Sd delta``, by least
    squares with forgetting and a prior ``rho = 1, delta = 0``; into ``p.th``."""
    n, m = vm.shape[0], p.S.shape[2]
    nt = m + p.Sd.shape[2]
    U = p.U
    _command_response(p, r, i, k, U)
    Sk, P0 = _at(p.Sd, k), _at(p.Phi, k)
    f = p.forget
    TA, Tb = p.TA[r, i], p.Tb[r, i]
    for a in range(nt):
        Tb[a] *= f
        for b in range(nt):
            TA[a, b] *= f
    for row in range(n):
        y = vm[row]
        for b in range(n):
            y -= P0[row, b] * p.v0[r, i, b]
        for a in range(nt):
            xa = U[row, a] if a < m else Sk[row, a - m]
            Tb[a] += xa * y
            for b in range(nt):
                xb = U[row, b] if b < m else Sk[row, b - m]
                TA[a, b] += xa * xb
    W = p.W
    for a in range(nt):
        for b in range(nt):
            W[a, b] = TA[a, b] + (p.prior if a == b else 0.0)
        W[a, nt] = Tb[a] + (p.prior if a < m else 0.0)
    if not _solve(W, nt, p.th):
        for a in range(nt):
            p.th[a] = 1.0 if a < m else 0.0
    for c in range(m):
        p.th[c] = min(max(p.th[c], p.rho_lo), 1.0)


@inner
def _qp(p, i, u, x):
    """FISTA on ``min x^T Hq x + 2 g^T x`` over the box ``lo - u <= x <= hi - u`` (per
    block and channel), from ``x`` (warm start) into ``x``."""
    nx = x.shape[0]
    m = u.shape[0]
    rmax = 0.0
    for c in range(m):
        rmax = max(rmax, p.th[c])
    step = 1.0 / (rmax * rmax * p.L1 + 4.0 * p.lam + 1e-300)  # >= the Hessian's eigenvalues
    yk, xo = p.yk, p.xo
    for a in range(nx):
        yk[a] = x[a]
        xo[a] = x[a]
    tk = 1.0
    for _ in range(p.iters):
        for a in range(nx):
            grad = p.g[a]
            for b in range(nx):
                grad += p.Hq[a, b] * yk[b]
            c = a % m
            v = yk[a] - step * grad
            lo, hi = p.lo[i, c] - u[c], p.hi[i, c] - u[c]
            x[a] = lo if v < lo else (hi if v > hi else v)
        t1 = 0.5 * (1.0 + math.sqrt(1.0 + 4.0 * tk * tk))
        beta = (tk - 1.0) / t1
        for a in range(nx):
            yk[a] = x[a] + beta * (x[a] - xo[a])
            xo[a] = x[a]
        tk = t1


@kernel
def _bound(b, lo, hi, nb, nx, r):
    """The right-hand side of row ``r`` of the minimax program (``inf``: no such row)."""
    if r < nb:
        return -b[r]
    if r < 2 * nb:
        return b[r - nb]
    if r < 2 * nb + nx:
        return hi[r - 2 * nb]
    return -lo[r - 2 * nb - nx]


@kernel
def _rows(g, nb, nx, v, out):
    """``out = G v`` for ``v = (x, s)``: the rows ``g_j x - s``, ``-g_j x - s``, ``x_a``
    and ``-x_a``."""
    for j in range(nb):
        acc = 0.0
        for a in range(nx):
            acc += g[j, a] * v[a]
        out[j] = acc - v[nx]
        out[nb + j] = -acc - v[nx]
    for a in range(nx):
        out[2 * nb + a] = v[a]
        out[2 * nb + nx + a] = -v[a]


@kernel
def _rows_t(g, nb, nx, w, sign, out):
    """``out += sign G^T w`` over the rows of :func:`_rows`."""
    for j in range(nb):
        d = sign * (w[j] - w[nb + j])
        for a in range(nx):
            out[a] += g[j, a] * d
        out[nx] -= sign * (w[j] + w[nb + j])
    for a in range(nx):
        out[a] += sign * (w[2 * nb + a] - w[2 * nb + nx + a])


@inner
def _ipm(H, c, g, b, lo, hi, nb, z, lam, sl, dz, ds, dla, dsa, K, rhs, wr, iters):
    """The minimax program ``min 1/2 z^T H z + c^T z`` over ``z = (x, s)`` subject to
    ``|g_j x + b_j| <= s`` (``j < nb``) and ``lo <= x <= hi`` (infinite bounds: no row):
    a dense primal-dual interior point method (Mehrotra's predictor-corrector on the
    normal equations, from an infeasible start), the solution into ``z``.

    The rows come in pairs ``(g_j, -1)``, ``(-g_j, -1)`` and the box's are unit rows, so
    the normal matrix ``H + G^T D G`` is built from one outer product per pair and a
    diagonal. ``wr`` is a work array of ``2 nb + 2 nx`` rows. Returns the number of
    iterations, or ``-1`` when the normal equations broke down (``z`` then holds the last
    iterate)."""
    nz = z.shape[0]
    nx = nz - 1
    nrow = 2 * nb + 2 * nx
    for a in range(nz):
        z[a] = 0.0
    nact = 0
    for r in range(nrow):
        h = _bound(b, lo, hi, nb, nx, r)
        if math.isfinite(h):
            sl[r] = max(h, 1.0)
            lam[r] = 1.0
            nact += 1
        else:  # no row: no slack, no multiplier, no step
            sl[r] = 1.0
            lam[r] = 0.0
        dsa[r] = 0.0
        dla[r] = 0.0
    for it in range(iters):
        mu = 0.0
        for r in range(nrow):
            mu += sl[r] * lam[r]
        mu /= max(nact, 1)
        gap_ok = mu < 1e-11
        # the dual residual H z + c + G^T lam (into rhs), the primal G z + sl - h (ds)
        for a in range(nz):
            acc = c[a]
            for e in range(nz):
                acc += H[a, e] * z[e]
            rhs[a] = acc
        _rows_t(g, nb, nx, lam, 1.0, rhs)
        dual = 0.0
        for a in range(nz):
            dual = max(dual, abs(rhs[a]))
        _rows(g, nb, nx, z, ds)
        prim = 0.0
        for r in range(nrow):
            h = _bound(b, lo, hi, nb, nx, r)
            if math.isfinite(h):
                ds[r] += sl[r] - h
                prim = max(prim, abs(ds[r]))
            else:
                ds[r] = 0.0
        if gap_ok and dual < 1e-9 and prim < 1e-9:
            return it
        # the normal matrix H + G^T diag(lam / sl) G (lower triangle), Cholesky in place
        for a in range(nz):
            for e in range(a + 1):
                K[a, e] = H[a, e]
        for j in range(nb):
            dp, dm = lam[j] / sl[j], lam[nb + j] / sl[nb + j]
            both, diff = dp + dm, dp - dm
            for a in range(nx):
                ga = both * g[j, a]
                for e in range(a + 1):
                    K[a, e] += ga * g[j, e]
                K[nx, a] -= diff * g[j, a]
            K[nx, nx] += both
        for a in range(nx):
            K[a, a] += lam[2 * nb + a] / sl[2 * nb + a] + lam[2 * nb + nx + a] / sl[2 * nb + nx + a]
        for a in range(nz):
            K[a, a] += 1e-12
        for a in range(nz):
            acc = K[a, a]
            for e in range(a):
                acc -= K[a, e] * K[a, e]
            if acc <= 0.0:
                return -1
            K[a, a] = math.sqrt(acc)
            for e in range(a + 1, nz):
                acc = K[e, a]
                for f in range(a):
                    acc -= K[e, f] * K[a, f]
                K[e, a] = acc / K[a, a]
        sigma_mu = 0.0
        for phase in range(2):  # 0: the affine (predictor) step, 1: the corrected one
            # rc = lam sl (+ dsa dla - sigma mu); K dz = -rd - G^T ((lam rp - rc) / sl)
            for r in range(nrow):
                wr[r] = 0.0
                if math.isfinite(_bound(b, lo, hi, nb, nx, r)):
                    rc = lam[r] * sl[r]
                    if phase == 1:
                        rc += dsa[r] * dla[r] - sigma_mu
                    wr[r] = (lam[r] * ds[r] - rc) / sl[r]
            for a in range(nz):
                dz[a] = -rhs[a]
            _rows_t(g, nb, nx, wr, -1.0, dz)
            for a in range(nz):  # forward, then backward substitution
                acc = dz[a]
                for e in range(a):
                    acc -= K[a, e] * dz[e]
                dz[a] = acc / K[a, a]
            for a in range(nz - 1, -1, -1):
                acc = dz[a]
                for e in range(a + 1, nz):
                    acc -= K[e, a] * dz[e]
                dz[a] = acc / K[a, a]
            _rows(g, nb, nx, dz, wr)  # G dz
            amax = 1.0
            for r in range(nrow):
                if not math.isfinite(_bound(b, lo, hi, nb, nx, r)):
                    continue
                rc = lam[r] * sl[r]
                if phase == 1:
                    rc += dsa[r] * dla[r] - sigma_mu
                dsr = -ds[r] - wr[r]
                dlr = (-rc - lam[r] * dsr) / sl[r]
                dsa[r], dla[r] = dsr, dlr  # the corrector's replace the predictor's
                if dsr < 0.0:
                    amax = min(amax, -sl[r] / dsr)
                if dlr < 0.0:
                    amax = min(amax, -lam[r] / dlr)
            if phase == 0:
                mua = 0.0
                for r in range(nrow):
                    mua += (sl[r] + amax * dsa[r]) * (lam[r] + amax * dla[r])
                mua /= max(nact, 1)
                sigma = (mua / mu) ** 3 if mu > 0.0 else 0.0
                sigma_mu = sigma * mu
        step = min(1.0, 0.99 * amax)
        for a in range(nz):
            z[a] += step * dz[a]
        for r in range(nrow):
            if math.isfinite(_bound(b, lo, hi, nb, nx, r)):
                sl[r] = max(sl[r] + step * dsa[r], 1e-300)
                lam[r] = max(lam[r] + step * dla[r], 1e-300)
    return iters


@linker
@inner
def _mpc_minimax(p, i, k, u, rho, x):
    """The minimax plan: with ``e = base + M (rho x)`` the predicted error at the
    horizon points, ``min s + gamma/2 e^T Q e + lam/2 |D x|^2`` subject to ``|w_a e_ja| <=
    s`` at the horizon points from ``t_from`` on and the saturation box ``lo - u <= x <=
    hi - u``; into ``x`` (unchanged when the solver breaks down)."""
    nx, n = x.shape[0], p.wq.shape[0]
    m = u.shape[0]
    nz = nx + 1
    G, hv, H, c = p.Gm, p.hv, p.Hz, p.cz
    for a in range(nz):
        for b in range(nz):
            H[a, b] = 0.0
        c[a] = 0.0
    for a in range(nx):
        c[a] = p.gamma * p.g[a]
        for b in range(nx):
            H[a, b] = p.gamma * (p.Hq[a, b] - p.lam * p.DtD[a, b]) + p.lam * p.DtD[a, b]
    c[nx] = 1.0
    nb = p.base.shape[0]
    bv, lo, hi = hv[:nb], hv[nb : nb + nx], hv[nb + nx : nb + 2 * nx]
    for j in range(nb):  # the pair |g_j x + b_j| <= s: g_j = w M_j rho, b_j = w base_j
        tj = k + p.pts[j // n]  # the point's step
        w = p.wq[j % n] if p.k_from <= tj <= p.k_end else 0.0
        if tj >= p.k_late:
            w *= p.w_late
        for e in range(nx):
            G[j, e] = w * p.M[j, e] * rho[e % m]
        bv[j] = w * p.base[j]
    for a in range(nx):
        cc = a % m
        lo[a], hi[a] = p.lo[i, cc] - u[cc], p.hi[i, cc] - u[cc]
    done = _ipm(
        H, c, G, bv, lo, hi, nb, p.zz, p.lm, p.sl, p.dz, p.dsv, p.dla, p.dsa, p.Kc, p.rz,
        p.wr, p.ipm_iters,
    )  # fmt: skip
    if done < 0:
        return
    for a in range(nx):
        x[a] = min(max(p.zz[a], lo[a]), hi[a])


@kernel
def mpc_args(io, r, i, vm, yh, est, lin):
    """The law's ``x`` with the realization's index appended (its memory is per ``r``)."""
    return (io.s[r, i], io.e, vm[r, i], yh[r, i], io.z[r, i], est, lin, io.sdel[r, i], r)


@kernel
def mpc_control(p, t, i, x, out):
    """At an update: predict, solve the QP, apply the first block; else hold
    (:func:`_mpc_update`)."""
    _mpc_update(p, t, i, x[2], x[3], x[8], out)


@linker
@inner
def _mpc_update(p, t, i, vm, yh, r, out):
    """:func:`mpc_control` of follower ``i`` of realization ``r``, from its measured
    state ``vm`` and its reference ``yh``. Never inlined: its types are the same in
    every combination of parts, so it compiles once, not inside each composed step;
    and a linker (:func:`fomas._jit.linker`): the fit, the prediction and the solvers
    are compiled functions of their own, each optimized once, not again in its
    module."""
    m = out.shape[0]
    k = int(np.rint(t / p.h))
    if k == 0 and p.nj[r, i] == 0:
        for a in range(vm.shape[0]):
            p.v0[r, i, a] = vm[a]
    if p.last[r, i] >= 0 and k - p.last[r, i] < p.every:
        for c in range(m):
            out[c] = p.ucur[r, i, c]
        return
    kp = p.last[r, i]
    p.last[r, i] = k
    if t >= p.t_fit:
        _fit_target(p, r, i, k, yh)
    else:
        for a in range(p.y0.shape[0]):
            p.y0[a] = 0.0
    _fit_plant(p, r, i, k, vm)
    rho, delta = p.th[:m], p.th[m:]
    if 0 <= kp < k:
        _lumped_update(p, r, i, k, kp, vm, rho)
    mpc_predict(p, r, i, k, vm, yh, rho, delta, p.base)
    nx = p.g.shape[0]
    for a in range(nx):
        s = 0.0
        for b in range(p.base.shape[0]):
            s += p.MtQ[a, b] * p.base[b]
        p.g[a] = s * rho[a % m]
        for b in range(nx):
            p.Hq[a, b] = rho[a % m] * p.MQM[a, b] * rho[b % m] + p.lam * p.DtD[a, b]
    u = p.ucur[r, i]
    plan = p.plan[r, i]
    for a in range(nx):  # warm start: the last plan, one block on, against the command now
        b = a + m if a + m < nx else a
        p.xk[a] = plan[b]
    if p.cost == 1:
        _mpc_minimax(p, i, k, u, rho, p.xk)
    else:
        _qp(p, i, u, p.xk)
    changed = False
    for c in range(m):
        du = p.xk[c]
        if du != 0.0:
            changed = True
    if changed and p.nj[r, i] < p.jt.shape[2]:
        j = p.nj[r, i]
        p.jt[r, i, j] = k
        for c in range(m):
            p.ju[r, i, j, c] = p.xk[c]
        p.nj[r, i] = j + 1
    for c in range(m):
        u[c] = u[c] + p.xk[c]
        out[c] = u[c]
    for a in range(nx):  # the plan, relative to the new command
        plan[a] = p.xk[a] - p.xk[a % m]


def _tables(A, B, AL, q: float, h: float, steps: int, solver: tuple, omega: float = 0.0):
    """``Phi``, ``S0``, ``S``, ``Phi_L`` and ``Sd`` on ``steps + 1`` points, by the
    engine's own stepper (its method, history, start and tolerance), so that the
    superposition is the engine's to rounding: ``S0`` the response to a command set at
    step 0, ``S`` to one changed at a later step (set between two steps, as the engine
    does; the first weights of a scheme differ from the rest, so the two differ).
    ``Sd`` holds the responses to a unit constant input on each state, then, when
    ``omega > 0``, to ``sin(omega t)`` and to ``cos(omega t)`` on each (``(., n, nd n)``,
    ``nd`` 1 or 3)."""
    from fomas.fractional import Stepper

    n, m = B.shape
    eye = np.eye(n)
    nh = 2 * n if omega > 0 else 0
    blocks = 3 * n + 2 * m + nh  # Phi, Phi_L, Sd, S0, S, then sin, cos (n rows each)
    on = [0.0]
    e0 = 3 * n + 2 * m

    def f(t, y):
        Y = y.reshape(blocks, n)
        out = np.empty_like(Y)
        out[:n] = Y[:n] @ A.T
        out[n : 2 * n] = Y[n : 2 * n] @ AL.T
        out[2 * n : 3 * n] = Y[2 * n : 3 * n] @ A.T + eye
        out[3 * n : 3 * n + m] = Y[3 * n : 3 * n + m] @ A.T + B.T
        out[3 * n + m : e0] = Y[3 * n + m : e0] @ A.T + on[0] * B.T
        if nh:
            out[e0 : e0 + n] = Y[e0 : e0 + n] @ A.T + math.sin(omega * t) * eye
            out[e0 + n :] = Y[e0 + n :] @ A.T + math.cos(omega * t) * eye
        return out.reshape(1, -1)

    method, history, start, tol = solver
    st = Stepper(
        method, q=np.full(blocks * n, q), h=h, n_steps=steps + 1, history=history,
        start=start, tol=tol, check=False,
    )  # fmt: skip
    y0 = np.concatenate([eye, eye, np.zeros((n + 2 * m + nh, n))]).reshape(1, -1)
    st.init(y0)
    Y = np.empty((steps + 2, blocks, n))
    Y[0] = y0.reshape(blocks, n)
    for k in range(steps + 1):
        on[0] = 1.0 if k >= 1 else 0.0  # the change at step 1, between steps 0 and 1
        st.step(f)
        Y[k + 1] = st.y.reshape(blocks, n)
    T = lambda Z: np.ascontiguousarray(np.swapaxes(Z, 1, 2))  # noqa: E731
    Phi, PhiL, Sd = T(Y[:-1, :n]), T(Y[:-1, n : 2 * n]), T(Y[:-1, 2 * n : 3 * n])
    S0, S = T(Y[:-1, 3 * n : 3 * n + m]), T(Y[1:, 3 * n + m : e0])  # S[d]: d steps after
    if nh:
        Sd = np.ascontiguousarray(np.concatenate([Sd, T(Y[:-1, e0:])], axis=2))
    return Phi, S0, S, PhiL, Sd


@dataclass(frozen=True)
class MPCLaw(Law):
    """Receding-horizon control with the exact Caputo memory (module docstring).

    At an update the law predicts each follower's error over the horizon if its command
    stays, and solves one small convex program for the command's changes on the horizon's
    blocks; it applies the first block's and holds it until the next update. The law
    needs one shared follower model and one shared leader model, and leaders without a
    reference input. Its response tables are computed when it is packed, by the run's
    own stepper.

    Parameters
    ----------
    horizon : float, default 6.0
        Seconds ahead the error is predicted and weighed, ``> 0``.
    block : float, default 0.02
        Seconds of the horizon's first decision block, ``> 0`` and at most
        ``horizon``; rounded to whole steps.
    growth : float, default 1.5
        Each block is ``growth`` times longer than the one before, ``>= 1`` (1: equal
        blocks), to the horizon's end: fine blocks for the near future, where the
        command acts on the noise, and few for the far one, where the plan looks ahead.
    every : float, default 0.02
        Seconds between two updates at least (between, the command is held), ``> 0``.
    lam : float, default 0.01
        Weight of the command's block-to-block changes against the squared error,
        ``>= 0``.
    Qv : float, default 1.0
        Weight of the non-position states' error (positions weigh 1), ``>= 0``.
    iters : int, default 60
        FISTA iterations per update, ``>= 1``.
    forget : float, default 0.995
        Forgetting factor of the fits, per update, in (0, 1].
    t_fit : float, default 0.5
        The target fit starts here (s), ``>= 0``: before, the reference estimate
        settles.
    rho_min : float, default 0.1
        The fitted effectiveness is held in ``[rho_min, 1]``.
    prior : float, default 1e-3
        The weight of ``rho = 1, delta = 0`` in the fit (what it believes before data).
    u_min : float or array_like, default -inf
        Lower bound of each input (the scenario's saturation): one number, one per
        input ``(m,)`` or one per follower and input ``(N, m)``.
    u_max : float or array_like, default inf
        Upper bound, shapes as for ``u_min``.
    tau : float, default 0.0
        The input delay, in seconds, ``>= 0`` (the scenario's delay).
    cost : {"minimax", "quadratic"}, default "minimax"
        The plan's cost: the largest max-norm error over the horizon (the bound's
        measure; interior point), or the sum of squared errors (FISTA).
    gamma : float, default 0.1
        Weight of the squared errors beside the largest one (minimax cost), ``>= 0``.
    ipm_iters : int, default 30
        Interior-point iterations per update at most (minimax cost), ``>= 1``.
    omega : float, default 0.0
        A frequency (rad/s) the designer knows the disturbance has, ``>= 0``: the
        lumped input is then fitted as a constant plus ``a sin(omega t) + b cos(omega
        t)`` on each state, its amplitude and phase learned online like ``rho`` and the
        bias, and the prediction follows the sinusoid over the horizon (an internal
        model); with ``lumped = "history"``, fitted to the rebuilt input. 0: a constant
        lumped input only.
    spacing : float, default 0.0
        Seconds between the horizon points where the error is predicted and weighed,
        ``>= 0`` (rounded to whole steps; the horizon's end is always one): points on
        their own grid, apart from the decision blocks, so that long blocks far ahead do
        not leave long stretches unwatched. 0: the blocks' ends.
    t_from : float, default 0.0
        The start of the spec's window (s), ``>= 0``: horizon points before it are left
        out of the largest error (minimax cost; the squared errors keep them), as the
        bound leaves them out (``fomas bound --from``). With a horizon that reaches the
        window, the law then spends the time before it on the state the window starts
        from, memory included, as the bound's own input does.
        A window ends with the run: with ``t_from > 0`` the points after the run's end
        leave the max too.
    t_late : float, default 0.0
        From this time (s) on, ``>= 0``, the horizon points weigh ``late_weight`` times
        more in the largest error: a tighter tolerance for a second, later window of the
        spec (such as ``[15, 20]`` beside ``[5, 20]``), or, close to the run's end, the
        final error as the spec. It ends with the run too: with ``t_late > 0`` the
        points after the run's end leave the max.
    late_weight : float, default 1.0
        The weight from ``t_late`` on, ``> 0`` (1: none).
    lumped : {"fit", "history"}, default "fit"
        How the law models the input on the states that is not its own command (the
        bias, the disturbance, the noise): ``"fit"``, a constant (plus a sinusoid, with
        ``omega``) fitted to the measured trajectory, its present effect held over the
        horizon; ``"history"``, rebuilt at every update from the measurements and
        carried in the prediction with its Caputo memory (see the module docstring).
    smooth : float, default 1.0
        Seconds, ``>= 0``, over which ``lumped = "history"`` smooths the rebuilt input
        for what it expects from now on (0: the last interval's input), and the memory
        of its harmonic fit when ``omega > 0`` (then ``> 0``).
    name : str, default "mpc"
        The law's name in results and tables.

    Raises
    ------
    fomas.errors.InputError
        When a time is not positive (``horizon``, ``block``, ``every``) or negative
        (``t_fit``, ``tau``, ``spacing``, ``t_from``, ``t_late``, ``smooth``), ``lam``,
        ``Qv``, ``gamma`` or ``omega`` is negative, ``late_weight`` is not positive,
        ``forget`` is not in (0, 1], ``growth < 1``, ``iters < 1`` or ``ipm_iters < 1``,
        ``cost`` or ``lumped`` is unknown, ``block > horizon``, or ``smooth = 0`` with
        ``lumped = "history"`` and ``omega > 0``.

    Examples
    --------
    >>> from fomas.agents import Leaders, LinearAgents
    >>> from fomas.control.mpc import MPCLaw
    >>> from fomas.network import Topology
    >>> from fomas.swarm import Swarm
    >>> law = MPCLaw(horizon=0.5, block=0.1, every=0.1, u_min=-1.0, u_max=1.0)
    >>> sw = Swarm(
    ...     agents=LinearAgents([[0.0, 1.0], [-2.0, -0.5]], [0.0, 1.0]),
    ...     leaders=Leaders([[0.0, 1.0], [-1.0, -0.2]]),
    ...     topology=Topology.from_edges(2, 1, [(2, 0), (0, 1)]),
    ...     controller=law,
    ... )
    >>> ctx = sw.context(h=0.05, n_steps=20)  # 1 s at h = 0.05 s
    >>> law.check(ctx)
    >>> p = law.pack(ctx)
    >>> p.P, p.Bs, p.every  # 3 blocks, the first of 2 steps; an update every 2 steps
    (3, 2, 2)
    >>> p.ends.tolist()  # the blocks' ends (steps ahead): 2, then 3 and 5 steps long
    [2, 5, 10]
    >>> p.M.shape  # the blocks' effect on the error: (P n, P m)
    (6, 3)
    """

    horizon: float = 6.0
    block: float = 0.02
    every: float = 0.02
    lam: float = 0.01
    Qv: float = 1.0
    iters: int = 60
    forget: float = 0.995
    t_fit: float = 0.5
    rho_min: float = 0.1
    prior: float = 1e-3
    u_min: Any = -np.inf
    u_max: Any = np.inf
    tau: float = 0.0
    growth: float = 1.5
    cost: str = "minimax"
    gamma: float = 0.1
    ipm_iters: int = 30
    omega: float = 0.0
    spacing: float = 0.0
    t_from: float = 0.0
    t_late: float = 0.0
    late_weight: float = 1.0
    lumped: str = "fit"
    smooth: float = 1.0
    name: str = "mpc"
    kernels: ClassVar = {"control": mpc_control, "rates": no_rates, "args": mpc_args}
    keys: ClassVar = {
        "horizon": "number", "block": "number", "every": "number", "lam": "number",
        "Qv": "number", "iters": "integer", "forget": "number", "t_fit": "number",
        "rho_min": "number", "prior": "number", "cost": "string", "gamma": "number",
        "growth": "number", "ipm_iters": "integer", "omega": "number",
        "spacing": "number", "t_from": "number", "t_late": "number",
        "late_weight": "number", "lumped": "string", "smooth": "number",
    }  # fmt: skip

    @classmethod
    def from_table(cls, table: dict, env: dict) -> MPCLaw:
        """The law of a scenario's ``[controller]`` table, its saturation and its delay.

        Parameters
        ----------
        table : dict
            The controller table (``law`` dropped): any of the keys of ``keys``.
        env : dict
            ``"saturation"``, the scenario's saturation table (``limit`` gives the
            bounds ``-limit, limit``, else ``u_min``, ``u_max``, else none), and
            ``"delay"``, its delay table (``tau``, else ``mean``, else 0; the largest
            value is the law's ``tau``).

        Returns
        -------
        MPCLaw
            The law.

        Raises
        ------
        TypeError
            When the table holds a key the law does not take.
        fomas.errors.InputError
            When a value is refused (see the class).

        Examples
        --------
        >>> from fomas.control.mpc import MPCLaw
        >>> env = {"n": 2, "saturation": {"limit": 1.2}, "delay": {"tau": 0.25}}
        >>> law = MPCLaw.from_table({"horizon": 2.0}, env)
        >>> law.horizon, float(law.u_min), float(law.u_max), law.tau
        (2.0, -1.2, 1.2, 0.25)
        """
        sat = env.get("saturation", {})
        lim = sat.get("limit")
        lo = sat.get("u_min", -np.asarray(lim) if lim is not None else -np.inf)
        hi = sat.get("u_max", np.asarray(lim) if lim is not None else np.inf)
        dl = env.get("delay", {})
        tau = float(np.max(dl.get("tau", dl.get("mean", 0.0))))
        return cls(**table, u_min=lo, u_max=hi, tau=tau)

    def __post_init__(self):
        for nm in ("horizon", "block", "every"):
            v = float(finite_array(nm, getattr(self, nm)))
            if v <= 0:
                raise InputError(f"`controller.{nm}` must be > 0 s, got {v!r}")
        if self.cost not in ("minimax", "quadratic"):
            raise InputError(
                f"`controller.cost` must be 'minimax' or 'quadratic', got {self.cost!r}"
            )
        if self.lumped not in ("fit", "history"):
            raise InputError(f"`controller.lumped` must be 'fit' or 'history', got {self.lumped!r}")
        if self.lumped == "history" and float(self.omega) > 0 and not float(self.smooth) > 0:
            raise InputError(
                f"`controller.smooth` must be > 0 s with `lumped = 'history'` and `omega` > 0 "
                f"(the seconds its sinusoid is fitted over), got {self.smooth!r}"
            )
        if not (math.isfinite(float(self.growth)) and float(self.growth) >= 1.0):
            raise InputError(f"`controller.growth` must be >= 1, got {self.growth!r}")
        if int(self.ipm_iters) < 1:
            raise InputError(f"`controller.ipm_iters` must be >= 1, got {self.ipm_iters!r}")
        for nm in (
            "lam", "Qv", "tau", "t_fit", "gamma", "omega", "spacing", "t_from", "t_late",
            "smooth",
        ):  # fmt: skip
            if float(finite_array(nm, getattr(self, nm))) < 0:
                raise InputError(f"`controller.{nm}` must be >= 0, got {getattr(self, nm)!r}")
        lw = float(finite_array("late_weight", self.late_weight))
        if lw <= 0:
            raise InputError(f"`controller.late_weight` must be > 0, got {self.late_weight!r}")
        if not 0 < float(self.forget) <= 1:
            raise InputError(f"`controller.forget` must be in (0, 1], got {self.forget!r}")
        if int(self.iters) < 1:
            raise InputError(f"`controller.iters` must be >= 1, got {self.iters!r}")
        if self.block > self.horizon:
            raise InputError(
                f"`controller.block` ({self.block:g} s) must be <= `controller.horizon` "
                f"({self.horizon:g} s)"
            )

    def check(self, ctx: Context) -> None:
        """Refuse the models the law cannot predict.

        Parameters
        ----------
        ctx : fomas.parts.Context
            The swarm's sizes, models and draws.

        Raises
        ------
        fomas.errors.InputError
            When the followers or the leaders do not share one model, or the leaders
            have a reference input.
        """
        if ctx.A.shape[0] != 1 or ctx.B.shape[0] != 1 or ctx.AL.shape[0] != 1:
            raise InputError("the mpc law needs one shared follower model and leader model")
        if ctx.BL is not None:
            raise InputError(
                "the mpc law predicts the target from the leaders' free motion; leaders "
                "with a reference input (`leaders.reference`) are not supported"
            )

    def pack(self, ctx: Context) -> MPCParams:
        """The response tables, the condensed QP and the law's memory, for the kernels.

        The tables (free response, step responses, the target's free response) are
        integrated here by the run's stepper over the run and one horizon beyond; the
        memory (the command changes, the fits, the last plan) is kept per realization
        and follower, ``(R, N, ...)``.

        Parameters
        ----------
        ctx : fomas.parts.Context
            The swarm's sizes, models and draws.

        Returns
        -------
        MPCParams
            The tables, ``M`` ``(P n, P m)`` and the QP's matrices, the bounds
            ``(N, m)``, the settings in steps (``every``, ``Bs``, ``lag``), the memory
            and the work arrays.
        """
        h, n, m, R, N = ctx.h, ctx.n, ctx.m, ctx.R, ctx.N
        Bs = max(1, round(self.block / h))
        ends, size, end = [], float(Bs), 0  # blocks growing by `growth`, to the horizon
        H = max(Bs, round(self.horizon / h))
        while end < H:
            end = min(H, end + max(1, round(size)))
            ends.append(end)
            size *= float(self.growth)
        if len(ends) > 1 and 2 * (ends[-1] - ends[-2]) < ends[-2] - ([0, 0, *ends])[-3]:
            ends.pop(-2)  # no sliver of a last block: it joins the one before
        P = len(ends)
        starts = [0, *ends[:-1]]
        lag = math.ceil(self.tau / h - 1e-9)
        steps = ctx.n_steps + ends[-1] + Bs + lag + 2
        A, B, AL = ctx.A[0], ctx.B[0], ctx.AL[0]
        Phi, S0, S, PhiL, Sd = _tables(A, B, AL, ctx.q, h, steps, ctx.solver, float(self.omega))
        nt = m + Sd.shape[2]
        if float(self.spacing) > 0:  # horizon points every `spacing` seconds, to the end
            dk = max(1, round(float(self.spacing) / h))
            pts = [*range(dk, ends[-1], dk), ends[-1]]
        else:
            pts = list(ends)
        K = len(pts)
        M = np.zeros((K * n, P * m))

        def s_at(d):
            return S[min(d, S.shape[0] - 1)] if d > 0 else np.zeros((n, m))

        for kk in range(K):  # the error at horizon point kk
            tk = pts[kk]
            for pp in range(P):  # block pp holds x_pp from its start (delivered lag later)
                d = tk - starts[pp] - lag
                end = s_at(tk - ends[pp] - lag) if pp < P - 1 else np.zeros((n, m))
                M[kk * n : (kk + 1) * n, pp * m : (pp + 1) * m] = s_at(d) - end
        w = np.full(n, float(self.Qv))
        w[list(ctx.position_index)] = 1.0
        Q = np.diag(np.tile(w, K))
        D = np.eye(P * m) - np.eye(P * m, k=-m)  # block-to-block changes (x_0 = 0)
        MQM = M.T @ Q @ M
        f64 = lambda a: np.ascontiguousarray(np.broadcast_to(a, (N, m)), dtype=float)  # noqa: E731
        C = ctx.n_steps // max(1, round(self.every / h)) + 2  # at most one change per update
        rows, nz = 2 * K * n + 2 * P * m, P * m + 1
        p = MPCParams(
            h=float(h), every=max(1, round(self.every / h)), P=P, Bs=Bs,
            ends=np.asarray(ends, dtype=np.int64), lag=lag,
            pts=np.asarray(pts, dtype=np.int64), k_from=round(float(self.t_from) / h),
            k_end=ctx.n_steps if float(self.t_from) > 0 or float(self.t_late) > 0 else 1 << 60,
            k_late=round(float(self.t_late) / h), w_late=float(self.late_weight),
            Phi=Phi, S0=S0, S=S, Sd=Sd, PhiL=PhiL, M=M, MtQ=np.ascontiguousarray(M.T @ Q),
            MQM=np.ascontiguousarray(MQM), DtD=np.ascontiguousarray(D.T @ D),
            lam=float(self.lam), L1=float(np.linalg.eigvalsh(MQM).max()),
            lo=f64(np.asarray(self.u_min, float)), hi=f64(np.asarray(self.u_max, float)),
            iters=int(self.iters), forget=float(self.forget), t_fit=float(self.t_fit),
            jt=np.zeros((R, N, C), dtype=np.int64), ju=np.zeros((R, N, C, m)),
            nj=np.zeros((R, N), dtype=np.int64), ucur=np.zeros((R, N, m)),
            last=np.full((R, N), -1, dtype=np.int64), v0=np.zeros((R, N, n)),
            FA=np.zeros((R, N, n, n)), Fb=np.zeros((R, N, n)),
            TA=np.zeros((R, N, nt, nt)), Tb=np.zeros((R, N, nt)),
            rho_lo=float(self.rho_min), prior=float(self.prior), plan=np.zeros((R, N, P * m)),
            base=np.zeros(K * n), g=np.zeros(P * m), xk=np.zeros(P * m), yk=np.zeros(P * m),
            xo=np.zeros(P * m), y0=np.zeros(n), W=np.zeros((nt, nt + 1)),
            th=np.concatenate([np.ones(m), np.zeros(nt - m)]), U=np.zeros((n, m)),
            Hq=np.zeros((P * m, P * m)),
            cost=1 if self.cost == "minimax" else 0, gamma=float(self.gamma), wq=w,
            ipm_iters=int(self.ipm_iters), Gm=np.zeros((rows, nz)), hv=np.zeros(rows),
            Hz=np.zeros((nz, nz)), cz=np.zeros(nz), zz=np.zeros(nz), lm=np.zeros(rows),
            sl=np.zeros(rows), dz=np.zeros(nz), dla=np.zeros(rows), dsa=np.zeros(rows),
            dsv=np.zeros(rows), Kc=np.zeros((nz, nz)), rz=np.zeros(nz), wr=np.zeros(rows),
        )  # fmt: skip
        if self.lumped != "history":
            return p
        nh, nw = (3 if float(self.omega) > 0 else 1), max(n, 3)
        return MPCHistoryParams(
            *p, rt=np.zeros((R, N, C), dtype=np.int64), rd=np.zeros((R, N, C, n)),
            nr=np.zeros((R, N), dtype=np.int64), rlev=np.zeros((R, N, n)),
            rbar=np.zeros((R, N, n)), smooth=float(self.smooth), om=float(self.omega),
            HF=np.zeros((R, N, nh, nh)), Hb=np.zeros((R, N, nh, n)), Hc=np.zeros((R, N, nh, n)),
            Wr=np.zeros((nw, nw + 1)), dr=np.zeros(nw),
        )  # fmt: skip
