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

from fomas._jit import driver, kernel, row_dot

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
from fomas.fractional.methods.pece import correct_step, predict_step
from fomas.network.links import links_stage as links

__all__ = [
    "apply_B",
    "beyond",
    "disagreement",
    "followers_rhs",
    "leaders_rhs",
    "observe",
    "record",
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


@kernel
def beyond(y, limit):
    """Whether an entry of ``y`` is beyond ``limit`` in magnitude, or not a number.

    Parameters
    ----------
    y : numpy.ndarray
        The state, C-contiguous, any shape.
    limit : float
        The divergence limit.

    Returns
    -------
    bool
        True at the first entry with ``not |y| <= limit`` (NaN included).
    """
    for k in range(y.size):  # noqa: SIM110 - a compiled early exit, no generator
        if not abs(y.flat[k]) <= limit:
            return True
    return False


@kernel
def observe(bk, tb, y, k):
    """The measured states and the references in use at the ``k``-th step of a block.

    ``bk.vm = v + spoofing offsets (entry by entry) + sensor noise``, as
    :class:`fomas.agents.sensors.Measurement` adds them (the same operations, so the
    same bits), and ``bk.yh`` the estimates (a distributed reference) or ``alpha v_L``
    summed over the leaders in order (an ideal one).

    Parameters
    ----------
    bk : fomas.sim.engine.BlockIO
        The block's arrays; ``bk.vm`` and ``bk.yh`` ``(R, N, n)`` are written.
    tb : fomas.sim.engine.BlockTables
        The block's tables: ``tb.SP[k]`` the spoofing offsets, ``tb.SN[k]`` the sensor
        noise of the step.
    y : numpy.ndarray, shape (R, D)
        The state.
    k : int
        The step's index in the block.
    """
    vm, yh = bk.vm, bk.yh
    R, N, n = vm.shape[0], vm.shape[1], vm.shape[2]
    for r in range(R):
        for i in range(N):
            for j in range(n):
                vm[r, i, j] = y[r, i * n + j]
    for e in range(bk.sp_idx.shape[0]):
        a, j = bk.sp_idx[e, 0], bk.sp_idx[e, 1]
        for r in range(R):
            vm[r, a, j] = vm[r, a, j] + tb.SP[k, e]
    if bk.has_sn:
        for r in range(R):
            for i in range(N):
                for j in range(n):
                    vm[r, i, j] = vm[r, i, j] + tb.SN[k, (r * N + i) * n + j]
    for r in range(R):
        for i in range(N):
            for j in range(n):
                if bk.distributed:
                    yh[r, i, j] = y[r, bk.yh_off + i * n + j]
                else:
                    acc = 0.0
                    for l in range(bk.alpha.shape[1]):  # noqa: E741 - the leader
                        acc = acc + bk.alpha[i, l] * y[r, bk.leaders_off + l * n + j]
                    yh[r, i, j] = acc


@kernel
def record(rc, bk, y, io):
    """Record the current step into the recorder's arrays, row ``rc.k[0]`` (then ``+ 1``).

    The same values :meth:`fomas.results.Recorder.save` stores: the followers' and the
    leaders' states, the references in use, the surfaces, the control samples, the
    saturated inputs and the law's states.

    Parameters
    ----------
    rc : fomas.sim.engine.RecordIO
        The recorder's arrays and its next row.
    bk : fomas.sim.engine.BlockIO
        The block's arrays (``bk.yh``, the references in use).
    y : numpy.ndarray, shape (R, D)
        The state.
    io : fomas.sim.engine.StepIO
        The step's arrays (``s``, ``u_held``, ``u_sat``).
    """
    k = rc.k[0]
    R, N, n = rc.x.shape[1], rc.x.shape[2], rc.x.shape[3]
    m, M = rc.s.shape[3], rc.xL.shape[2]
    for r in range(R):
        for i in range(N):
            for j in range(n):
                rc.x[k, r, i, j] = y[r, i * n + j]
                rc.yhat[k, r, i, j] = bk.yh[r, i, j]
            for j in range(m):
                rc.s[k, r, i, j] = io.s[r, i, j]
                rc.u_raw[k, r, i, j] = io.u_held[r, i, j]
                rc.u_sat[k, r, i, j] = io.u_sat[r, i, j]
        for i in range(M):
            for j in range(n):
                rc.xL[k, r, i, j] = y[r, bk.leaders_off + i * n + j]
        if rc.has_est:
            ne = rc.est.shape[3]
            for i in range(N):
                for j in range(ne):
                    rc.est[k, r, i, j] = y[r, rc.est_off + i * ne + j]
    rc.k[0] = k + 1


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


@driver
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


@driver
def rhs(y, out, t, zeta, lin, ro, pf, pr):
    """``D^q`` of the whole state at ``t`` into ``out`` (R, D) (module docstring).

    ``zeta`` (N or 1, n or m or 1) the disturbance at ``t``, ``lin`` (k,) the leaders'
    known input at ``t``; ``ro`` the engine's arrays, ``pf`` and ``pr`` the fault's and
    the reference's parameters (only theirs: its compiled code depends on nothing else).
    """
    for r in range(y.shape[0]):
        rhs_stage(ro, pf, pr, r, t, y, zeta, lin, out)
        leaders_rhs(ro, r, y, lin, out)


@kernel
def block(y, y2, n0, n1, n_steps, bk, tb, rc, io, pk, ro):
    """Steps ``n0 .. n1 - 1`` of the closed loop and of PECE, in one call (module docstring).

    Each step ``n``: the divergence check, :func:`observe`, :func:`step` (its events
    kept in ``bk.fire``, row ``n - n0``), :func:`record` when ``n`` is recorded, then
    (before ``n_steps``) the PECE step of the whole state from ``t_n`` to ``t_{n+1}``
    with :func:`rhs`: the same kernels, in the same order, as the Python loop, so the
    same bits. ``y`` ``(R D,)`` is the stepper's state (``y2`` its ``(R, D)`` view),
    advanced in place; ``tb`` holds the time tables, row ``tb.k0 + n - n0`` for step
    ``n``.

    Returns ``(n, code, pece_steps)``: ``code`` 0 when all the steps were taken (``n``
    is ``n1``), 1 when step ``n_steps`` was taken (the run is done), 2 when the state
    at step ``n`` is beyond ``bk.limit`` (nothing of step ``n`` is taken).
    """
    done = 0
    t0, h = bk.t0, bk.h
    for nstep in range(n0, n1):
        k = tb.k0 + nstep - n0
        if beyond(y, bk.limit):
            return nstep, 2, done
        observe(bk, tb, y2, k)
        for j in range(len(bk.hk)):
            tgt, o = bk.hk[j], bk.hk_off[j]
            for e in range(tgt.size):
                tgt[e] = tb.HK[k, o + e]
        nf = step(y2, bk.vm, bk.yh, tb.L[k], nstep * h, nstep, nstep == 0, io, pk)
        bk.nfire[nstep - n0] = nf
        if nf:
            for r in range(io.fire.shape[0]):
                for i in range(io.fire.shape[1]):
                    bk.fire[nstep - n0, r, i] = io.fire[r, i]
        if rc.k[0] < rc.idx.shape[0] and rc.idx[rc.k[0]] == nstep:
            record(rc, bk, y2, io)
        if nstep == n_steps:
            return nstep, 1, done
        rhs(y2, bk.F2, t0 + nstep * h, tb.Z[k], tb.L[k], ro, pk.fault, pk.reference)
        Nz = tb.NZ[tb.nz0 + done] if bk.has_noise else bk.y0
        predict_step(
            nstep, bk.F, tb.H, tb.order, tb.use_order, Nz, bk.has_noise, bk.y0, bk.Rs, bk.Ts,
            bk.yp, bk.check,
        )  # fmt: skip
        t1 = t0 + (nstep + 1) * h
        rhs(bk.yp2, bk.FP2, t1, tb.Z[k + 1], tb.L[k + 1], ro, pk.fault, pk.reference)
        correct_step(bk.FP, bk.y0, bk.Ts, tb.newest, Nz, bk.has_noise, y, bk.check)
        done += 1
    return n1, 0, done
