"""One step of the closed loop and the plant's right-hand side, over realizations.

The functions named ``*_stage``, :func:`step` and :func:`rhs` are templates:
:mod:`fomas.compose` binds their free names (``law_control``, ``trig_fire``, ...,
and the stages themselves) to the kernels of the chosen parts and compiles them,
each stage cached on disk per combination of the kernels it calls. As a module, this
file binds the built-in defaults, so it reads, imports and runs as plain Python; under
``NUMBA_DISABLE_JIT=1`` the engine runs exactly this source.

Each step, for every realization ``r`` and follower ``i`` (SPEC §2-§5):

1. (:func:`trigger_stage`) the surface ``s = C (v_meas - y_hat)``; the trigger decides
   who fires (all at t = 0); a follower that fires records its state and broadcasts
   (its estimate, or its state);
2. (:func:`communicate_stage`) the links deliver the broadcasts and the leaders'
   states; the disagreement ``z_i = deg_i own_i - sum_e w_e recv_e`` (CSR order) and
   the estimator's input ``ref_rate(z_i)``;
3. (:func:`actuate_stage`) at an event, the law's command; then the actuator: delay,
   saturation, fault; the law's state rates; ``B w``.

:func:`rhs` is ``D^q`` of the whole state: ``A v + B w + zeta (+ B Delta v)`` for the
followers, ``A_L v_L (+ B_L r_L)`` for the leaders, the reference's and the law's
states. Every sum runs in a fixed order, entry by entry, so a realization's result
never depends on the batch it runs in.
"""

from fomas._jit import kernel, row_dot

# --- bindings: fomas.compose binds these names in each composed stage ---
from fomas.agents.actuators import fault_stage as fault
from fomas.agents.actuators import fault_state
from fomas.agents.actuators import saturation_stage as saturation
from fomas.agents.delay import delay_stage as delay
from fomas.control.estimator import estimator_rate as ref_rate
from fomas.control.estimator import estimator_rhs as ref_rhs
from fomas.control.laws import law_args
from fomas.control.laws import no_rates as law_rates
from fomas.control.laws import plain_control as law_control
from fomas.control.triggers import eq4_fire as trig_fire
from fomas.control.triggers import gate_dwell as trig_gate
from fomas.network.links import links_stage as links

__all__ = [
    "apply_B",
    "disagreement",
    "followers_rhs",
    "leaders_rhs",
    "surfaces",
]


# -- generic pieces: compiled once, whatever the parts --------------------------------
@kernel
def surfaces(io, r, vm, yh):
    """``s_i = C (v_meas_i - y_hat_i)`` for every follower of realization ``r``.

    Parameters
    ----------
    io : fomas.sim.engine.StepIO
        The engine's work arrays; ``io.s[r]`` ``(N, m)`` is written, ``io.e`` is
        scratch.
    r : int
        The realization.
    vm : numpy.ndarray, shape (R, N, n)
        The measured follower states.
    yh : numpy.ndarray, shape (R, N, n)
        The references in use.
    """
    N, m = io.s.shape[1], io.s.shape[2]
    n = vm.shape[2]
    e = io.e
    for i in range(N):
        for k in range(n):
            e[k] = vm[r, i, k] - yh[r, i, k]
        for k in range(m):
            io.s[r, i, k] = row_dot(e, io.C, k)


@kernel
def disagreement(io, r, i, own, vL, z):
    """``z = deg_i own - sum_e w_e recv_e`` over follower ``i``'s in-edges (CSR order).

    Without a link model, ``recv_e`` is the source's broadcast (a follower) or its
    state (a leader).

    Parameters
    ----------
    io : fomas.sim.engine.StepIO
        The engine's work arrays (the graph in CSR form, the broadcasts, ``recv``).
    r : int
        The realization.
    i : int
        The follower.
    own : numpy.ndarray, shape (n,)
        What follower ``i`` itself sends (its estimate, or its measured state).
    vL : numpy.ndarray, shape (M, n)
        The leaders' states of realization ``r``.
    z : numpy.ndarray, shape (n,)
        Written: the disagreement.
    """
    N = io.s.shape[1]
    j0, j1 = io.indptr[i], io.indptr[i + 1]
    for k in range(z.shape[0]):
        acc = 0.0
        if io.links_on:
            for jj in range(j0, j1):
                acc += io.data[jj] * io.recv[io.eidx[jj], k]
        else:
            for jj in range(j0, j1):
                sj = io.src[io.eidx[jj]]
                acc += io.data[jj] * (io.broadcast[r, sj, k] if sj < N else vL[sj - N, k])
        z[k] = io.deg[i] * own[k] - acc


@kernel
def apply_B(io, r, i):
    """``(B w)_i`` of the input that reached follower ``i``.

    Parameters
    ----------
    io : fomas.sim.engine.StepIO
        The engine's work arrays: reads ``io.w`` ``(m,)``, writes ``io.Bw[r, i]``
        ``(n,)``.
    r : int
        The realization.
    i : int
        The follower.
    """
    B = io.B[i if io.B.shape[0] > 1 else 0]
    for k in range(B.shape[0]):
        io.Bw[r, i, k] = row_dot(io.w, B, k)


@kernel
def followers_rhs(ro, r, i, y, zeta, acc):
    """``A_i v_i + (B w)_i + zeta_i`` (or ``B_i zeta_i`` on the input) into ``acc``.

    Parameters
    ----------
    ro : fomas.sim.engine.RhsIO
        The engine's arrays of the right-hand side.
    r : int
        The realization.
    i : int
        The follower.
    y : numpy.ndarray, shape (R, D)
        The whole state.
    zeta : numpy.ndarray, shape (N or 1, n or m or 1)
        The disturbance at the current time (unused without one).
    acc : numpy.ndarray, shape (n,)
        Written: follower ``i``'s ``D^q v_i`` before the state-dependent fault.
    """
    n = ro.Bw.shape[2]
    b = ro.v_off + i * n
    A = ro.A[i if ro.A.shape[0] > 1 else 0]
    B = ro.B[i if ro.B.shape[0] > 1 else 0]
    zi = i if zeta.shape[0] > 1 else 0
    v = y[r, b : b + n]
    for k in range(n):
        a = row_dot(v, A, k) + ro.Bw[r, i, k]
        if ro.zeta_state:
            a = a + zeta[zi, k if zeta.shape[1] > 1 else 0]
        elif ro.zeta_input:  # B zeta: the disturbance on the input channel
            z2 = zeta[zi, 0] * B[k, 0]
            for j in range(1, B.shape[1]):
                z2 = z2 + zeta[zi, j if zeta.shape[1] > 1 else 0] * B[k, j]
            a = a + z2
        acc[k] = a


@kernel
def leaders_rhs(ro, r, y, lin, out):
    """``A_L v_L (+ B_L r_L)`` for every leader, and the law's states' held rates.

    Parameters
    ----------
    ro : fomas.sim.engine.RhsIO
        The engine's arrays of the right-hand side.
    r : int
        The realization.
    y : numpy.ndarray, shape (R, D)
        The whole state.
    lin : numpy.ndarray, shape (k,)
        The leaders' known input ``r_L`` at the current time.
    out : numpy.ndarray, shape (R, D)
        Written: the leaders' and the law's entries of ``D^q y`` for realization
        ``r``.
    """
    N, n = ro.Bw.shape[1], ro.Bw.shape[2]
    for j in range(ro.M):
        b = ro.leaders_off + j * n
        AL = ro.AL[j if ro.AL.shape[0] > 1 else 0]
        vL = y[r, b : b + n]
        for k in range(n):
            a = row_dot(vL, AL, k)
            if ro.has_lin:
                a = a + row_dot(lin, ro.BL, k)
            out[r, b + k] = a
    for j in range(N * ro.n_est):
        out[r, ro.est_off + j] = ro.adapt[r, j]


# -- the stages: composed per combination of the kernels they call ------------------
@kernel
def trigger_stage(io, pt, pg, r, t, nstep, all_fire, vm, yh):
    """Stage 1 for realization ``r``: surfaces, events; the number that fired."""
    surfaces(io, r, vm, yh)
    nfire = 0
    for i in range(io.s.shape[1]):
        f = all_fire or (
            trig_fire(pt, t, nstep, io.s[r, i], vm[r, i], io.v_last[r, i])
            and trig_gate(pg, t, io.last_event[r, i])
        )
        io.fire[r, i] = f
        if f:
            nfire += 1
            io.last_event[r, i] = t
            for k in range(vm.shape[2]):
                io.v_last[r, i, k] = vm[r, i, k]
                io.broadcast[r, i, k] = yh[r, i, k] if io.bcast_estimate else vm[r, i, k]
    return nfire


@kernel
def communicate_stage(io, pl, pr, r, t, nstep, y, vm, yh):
    """Stage 2 for realization ``r``: deliveries, disagreements, the estimator's input."""
    n = io.z.shape[2]
    vL = y[r, io.leaders_off : io.leaders_off + io.M * n].reshape(io.M, n)
    if io.links_on:
        links(pl, r, nstep, t, io.broadcast[r], vL, io.recv)
    own = yh if io.bcast_estimate else vm
    for i in range(io.z.shape[1]):
        disagreement(io, r, i, own[r, i], vL, io.z[r, i])
        ref_rate(pr, io.z[r, i], io.rate[r, i])


@kernel
def actuate_stage(io, pa, r, t, nstep, y, vm, yh, lin):
    """Stage 3 for realization ``r``: commands at events, the actuator, state rates, B w.

    ``pa``: the parameters of the law, the delay, the surface's delay, the saturation and
    the fault."""
    p_law, p_delay, p_sdelay, p_sat, p_fault = pa
    ns = io.n_est
    for i in range(io.s.shape[1]):
        est = y[r, io.est_off + i * ns : io.est_off + (i + 1) * ns]
        if io.need_sdel:
            delay(p_sdelay, r, i, nstep, io.s[r, i], io.sdel[r, i])
        if io.fire[r, i]:
            for k in range(vm.shape[2]):
                io.e[k] = vm[r, i, k] - yh[r, i, k]
            x = law_args(io, r, i, vm, yh, est, lin)
            law_control(p_law, t, i, x, io.u_held[r, i])
        delay(p_delay, r, i, nstep, io.u_held[r, i], io.u_del)
        saturation(p_sat, i, io.u_del, io.u_sat[r, i], io.saturated)
        fault(p_fault, t, r, i, io.u_sat[r, i], io.w)
        if ns > 0:
            xr = (io.s[r, i], io.u_sat[r, i], io.saturated)
            law_rates(p_law, xr, est, io.adapt[r, i * ns : (i + 1) * ns])
        apply_B(io, r, i)


@kernel
def rhs_stage(ro, pf, pr, r, t, y, zeta, lin, out):
    """``D^q`` of realization ``r``'s followers (with the state-dependent fault) and of
    the reference's states."""
    N, n = ro.Bw.shape[1], ro.Bw.shape[2]
    for i in range(N):
        b = ro.v_off + i * n
        acc = out[r, b : b + n]
        followers_rhs(ro, r, i, y, zeta, acc)
        fault_state(pf, t, i, y[r, b : b + n], ro.B[i if ro.B.shape[0] > 1 else 0], acc)
    if ro.yh_off >= 0:
        for i in range(N):
            b = ro.yh_off + i * n
            ref_rhs(pr, y[r, b : b + n], ro.rate[r, i], lin, out[r, b : b + n])


@kernel
def step(y, vm, yh, lin, t, nstep, all_fire, io, pk):
    """One step from the measurement to ``B w`` and the rates (module docstring).

    ``y`` (R, D) the state, ``vm`` (R, N, n) the measured follower states, ``yh``
    (R, N, n) the references in use, ``lin`` (k,) the leaders' known input at ``t``;
    ``io`` the engine's work arrays, ``pk`` the parts' packed parameters. Returns the
    number of followers that fired.
    """
    nfire = 0
    pa = (pk.law, pk.delay, pk.sdelay, pk.saturation, pk.fault)
    for r in range(y.shape[0]):
        nfire += trigger_stage(io, pk.trigger, pk.gate, r, t, nstep, all_fire, vm, yh)
        if io.need_z:
            communicate_stage(io, pk.links, pk.reference, r, t, nstep, y, vm, yh)
        actuate_stage(io, pa, r, t, nstep, y, vm, yh, lin)
    return nfire


@kernel
def rhs(y, out, t, zeta, lin, ro, pf, pr):
    """``D^q`` of the whole state at ``t`` into ``out`` (R, D) (module docstring).

    ``zeta`` (N or 1, n or m or 1) the disturbance at ``t``, ``lin`` (k,) the leaders'
    known input at ``t``; ``ro`` the engine's arrays, ``pf`` and ``pr`` the fault's and
    the reference's parameters (only theirs: its compiled code depends on nothing else).
    """
    for r in range(y.shape[0]):
        rhs_stage(ro, pf, pr, r, t, y, zeta, lin, out)
        leaders_rhs(ro, r, y, lin, out)
