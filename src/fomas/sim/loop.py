"""A run of the closed loop: the state layout, the packed parts, the Python time loop.

:class:`Run` draws each realization's parameters (stream 0: initial states, faults),
asks the parts for their states and parameters, builds the fractional stepper over the
whole state and the work arrays of the compiled step, and :meth:`Run.loop` advances it
(see :mod:`fomas.sim.engine` for what happens in a step).
"""

from __future__ import annotations

import os
import time as _time
from typing import Any, NamedTuple

import numpy as np

from fomas._jit import Bound
from fomas.agents.sensors import Measurement
from fomas.agents.signals import draw
from fomas.compose import SLOTS, compose
from fomas.errors import InputError
from fomas.fractional import Stepper
from fomas.network import check_weights
from fomas.seeds import stream

__all__ = ["Run"]

_EMPTY = np.zeros(0)
#: Run the loop step by step in Python even where the compiled blocks could take it.
_STEPWISE = os.environ.get("FOMAS_STEPWISE", "") not in ("", "0")


def _incoming(edges: np.ndarray, N: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Each follower's incoming edges ``(src, dst, weight)`` as compressed rows: the
    row pointers, the edges' numbers and weights, row by row in the edges' order, and the
    rows' weight sums (``scipy.sparse.csr_matrix((w, (dst, arange(E))), (N, E))``'s
    ``indptr``, ``indices``, ``data`` and ``sum(axis=1)``, the same bits: numpy's
    ``add.reduceat`` over the rows, as scipy sums them; without importing scipy)."""
    dst = edges[:, 1].astype(np.int64)
    eidx = np.argsort(dst, kind="stable").astype(np.int64)
    data = edges[eidx, 2].astype(float)
    indptr = np.zeros(N + 1, dtype=np.int64)
    np.cumsum(np.bincount(dst, minlength=N), out=indptr[1:])
    deg = np.zeros(N)
    rows = np.flatnonzero(np.diff(indptr))
    if rows.size:
        deg[rows] = np.add.reduceat(data, indptr[rows])
    return indptr, eidx, data, deg + 0.0  # (-0.0 as +0.0: scipy's sum adds its identity)


def kernel_bindings(parts: dict) -> dict:
    """The kernel bound to each name of the step's templates (:data:`fomas.compose.SLOTS`)
    for a swarm's parts (:meth:`fomas.swarm.Swarm.parts`): what the compiled step and
    block of a run are composed of."""
    from fomas.control.laws import law_args
    from fomas.network.links import LinkModel

    # the defaults of the optional kernels: the links' (never called without a link
    # model) and the law's x (a law's "args" kernel replaces it)
    bind = {SLOTS[("links", "links")]: LinkModel.kernels["links"], "law_args": law_args}
    for slot, p in parts.items():
        if p is not None:
            bind.update({SLOTS[(slot, k)]: fn for k, fn in p.kernel_map().items()})
    return bind


class _Parts(NamedTuple):
    law: tuple
    trigger: tuple
    gate: tuple
    reference: tuple
    delay: tuple
    sdelay: tuple
    saturation: tuple
    fault: tuple
    links: tuple


class Run:
    """Everything one call of :func:`fomas.sim.simulate` holds (internal).

    The constructor draws each realization's initial states and faults (stream 0 of
    its seed sequence, :func:`fomas.seeds.stream`), packs the parts' parameters and
    composes the compiled step and right-hand side from their kernels, lays out the
    state and builds the fractional stepper over it and the work arrays; :meth:`loop`
    then runs. :func:`fomas.sim.simulate` checks the arguments and the swarm first;
    ``Run`` does not.

    A realization's state vector is laid out as the followers' states (``N * n``),
    the leaders' (``M * n``), then the reference's own states (``yhat`` for a
    distributed estimator) and the law's (``est``), each of order ``q`` unless the part
    gives its own.

    Parameters
    ----------
    sw : fomas.swarm.Swarm
        The swarm, already validated.
    h : float
        The step (s).
    n_steps : int
        The number of steps.
    seeds : list of numpy.random.SeedSequence
        One per realization.
    solver : tuple
        ``(method, history, start, history_tol)`` of the fractional stepper (see
        :func:`fomas.sim.simulate`).

    Attributes
    ----------
    R, N, M, n, m : int
        Realizations, followers, leaders, states and inputs per agent.
    alpha : numpy.ndarray, shape (N, M)
        The containment weights (the swarm's explicit ones, else the graph's).
    rho, bias : numpy.ndarray, shape (R, N, m)
        The drawn actuator effectiveness and bias.
    sl : dict of str to slice
        Where each block (``"v"``, ``"vL"``, ``"yhat"``, ``"est"``, ...) lies in a
        realization's state vector.
    n_est : int
        The number of the law's own states per follower.
    stepper : fomas.fractional.Stepper
        The fractional stepper over the whole state, ``(R, D)``.
    io : fomas.sim.engine.StepIO
        The compiled step's work arrays.
    ro : fomas.sim.engine.RhsIO
        The compiled right-hand side's arrays.

    Raises
    ------
    InputError
        When a part refuses the run (e.g. the input delay), or the leaders' reference
        is not one input for every leader.

    Examples
    --------
    >>> from fomas.scenario import load
    >>> from fomas.seeds import realization_seeds
    >>> from fomas.sim.loop import Run
    >>> run = Run(load("platoon").swarm(), 0.002, 20, realization_seeds(7, 2),
    ...           ("pece", "auto", "auto", 1e-12))
    >>> run.R, run.N, run.M, run.n, run.m, run.n_est
    (2, 6, 2, 3, 1, 3)
    >>> {name: (s.start, s.stop) for name, s in run.sl.items()}
    {'v': (0, 18), 'vL': (18, 24), 'yhat': (24, 42), 'est': (42, 60)}
    >>> res = run.loop(10, None, 0.0)
    >>> res.status, res.x.shape
    ('ok', (3, 2, 6, 3))
    """

    def __init__(self, sw, h: float, n_steps: int, seeds: list, solver: tuple):
        self.sw, self.h, self.n_steps = sw, h, n_steps  # sw: validated by simulate
        self.R, self.N, self.M = len(seeds), sw.N, sw.M
        self.n, self.m = sw.agents.n, sw.agents.m
        self.alpha = (
            check_weights(sw.alpha, n_followers=sw.N, n_leaders=sw.M)
            if sw.alpha is not None
            else sw.topology.containment_weights()
        )
        x0, x0_leaders = self._draw(seeds)
        ctx = sw.context(self.R, h, n_steps, self.rho, self.bias, seeds, solver)
        parts = sw.parts()
        parts["delay"].check(ctx)
        self.law, self.distributed = parts["law"], bool(parts["reference"].distributed)
        self._pack(ctx, parts)
        self._layout(ctx, parts, x0, x0_leaders, seeds, solver)
        self._arrays(ctx, parts)
        self.measure = Measurement(sw, seeds)
        self.dist, self.lref = sw.disturbance, sw.leaders.reference
        if self.lref is not None and np.ndim(self.lref(0.0)) > 1:
            raise InputError("`leaders.reference` must be one input for every leader")

    def _draw(self, seeds: list) -> tuple[np.ndarray, np.ndarray]:
        """Each realization's parameters, from its stream 0: initial states, then faults."""
        sw, N, M, n, m = self.sw, self.N, self.M, self.n, self.m
        rngs = [stream(ss, 0) for ss in seeds]
        x0 = np.stack([draw("x0", sw.x0, g, (N, n)) for g in rngs])
        x0_leaders = np.stack([draw("x0_leaders", sw.x0_leaders, g, (M, n)) for g in rngs])
        faults = [sw.fault.draw(g, N, m) for g in rngs]
        self.rho = np.stack([f[0] for f in faults])
        self.bias = np.stack([f[1] for f in faults])
        return x0, x0_leaders

    def _pack(self, ctx, parts: dict) -> None:
        """The parts' packed parameters, their hooks, and the step composed of their kernels."""
        from fomas.network.links import LinkModel

        law = self.law
        pk = {slot: p.pack(ctx) for slot, p in parts.items() if p is not None}
        if parts["links"] is None:  # typed for the step, never called without a link model
            pk["links"] = LinkModel().pack(ctx)
        pk["gate"] = self.sw.trigger.gate_params()
        delayed = law.needs_delayed_s  # Theorem 1's s(t - tau): the delay's lags, its own ring
        lag = getattr(pk["delay"], "lag", None)
        pk["sdelay"] = parts["delay"].pack(ctx, width=ctx.m, lag=lag) if delayed else pk["delay"]
        self.pk = _Parts(**pk)
        hooks = [p.hook(ctx, pk[slot]) for slot, p in parts.items() if p is not None]
        if delayed:
            hooks.append(parts["delay"].hook(ctx, pk["sdelay"]))
        self.hooks = [hk for hk in hooks if hk is not None]
        bind = kernel_bindings(parts)
        step, rhs = compose(bind)
        self._step, self._rhs = Bound(step), Bound(rhs)
        self._bind = bind

    def _layout(self, ctx, parts, x0, x0_leaders, seeds, solver) -> None:
        """The state: followers, leaders, then the parts' own states; the stepper over it."""
        sw, R, N, M = self.sw, self.R, self.N, self.M
        q = float(sw.q)
        layout = [("v", N * self.n, q), ("vL", M * self.n, q)]
        for p in (parts["reference"], self.law):
            layout += [
                (s.name, N * s.size, q if s.order is None else s.order) for s in p.states(ctx)
            ]
        self.sl, off, qs = {}, 0, []
        for name, size, qq in layout:
            self.sl[name] = slice(off, off + size)
            qs.append(np.full(size, qq))
            off += size
        y0 = np.zeros((R, off))
        y0[:, self.sl["v"]] = x0.reshape(R, -1)
        y0[:, self.sl["vL"]] = x0_leaders.reshape(R, -1)
        if "yhat" in self.sl:
            y0[:, self.sl["yhat"]] = x0.reshape(R, -1)  # start from the own state
        self.n_est = sum(s.size for s in self.law.states(ctx))
        if self.n_est:
            y0[:, self.sl["est"]] = np.tile(self.law.initial(ctx), (R, N))
        sigma = np.zeros(off)
        sigma[self.sl["v"]] = np.broadcast_to(np.asarray(sw.sigma, float), (N, self.n)).ravel()
        method, history, start, tol = solver
        self.stepper = Stepper(
            method, q=np.concatenate(qs), h=self.h, n_steps=self.n_steps, history=history,
            start=start, tol=tol, sigma=sigma, check=False,
        )  # fmt: skip
        noisy = bool(np.any(sigma > 0))
        self.stepper.init(y0, rng=[stream(ss, 1) for ss in seeds] if noisy else None)

    def _arrays(self, ctx, parts: dict) -> None:
        """The work arrays of the compiled step and right-hand side."""
        from fomas.sim.engine import RhsIO, StepIO

        R, N, M, n, m, E, n_est = self.R, self.N, self.M, self.n, self.m, ctx.E, self.n_est
        edges = ctx.edges
        indptr, eidx, data, deg = _incoming(edges, N)
        z3 = lambda k: np.zeros((R, N, k))  # noqa: E731
        adapt = np.zeros((R, N * n_est))
        yh_off = self.sl["yhat"].start if "yhat" in self.sl else -1
        est_off = self.sl["est"].start if n_est else 0
        self.io = StepIO(
            C=ctx.C, B=ctx.B, s=z3(m), e=np.zeros(n), fire=np.zeros((R, N), dtype=bool),
            last_event=np.full((R, N), -np.inf), v_last=z3(n), broadcast=z3(n),
            bcast_estimate=self.distributed, need_z=self.distributed or self.law.needs_z,
            links_on=parts["links"] is not None, recv=np.zeros((E, n)),
            indptr=indptr, eidx=eidx,
            data=data, src=edges[:, 0].astype(np.int64),
            deg=deg, z=z3(n), rate=z3(n),
            u_held=z3(m), u_del=np.zeros(m), u_sat=z3(m), saturated=np.zeros(m),
            w=np.zeros(m), Bw=z3(n), adapt=adapt, sdel=z3(m),
            need_sdel=bool(self.law.needs_delayed_s), M=M, leaders_off=self.sl["vL"].start,
            yh_off=yh_off, est_off=est_off, n_est=n_est,
        )  # fmt: skip
        dist = self.sw.disturbance
        self.ro = RhsIO(
            A=ctx.A, B=ctx.B, AL=ctx.AL, BL=ctx.BL if ctx.BL is not None else np.zeros((n, 0)),
            has_lin=ctx.BL is not None, M=M, Bw=self.io.Bw, rate=self.io.rate, adapt=adapt,
            zeta_state=dist is not None and dist.channel == "state",
            zeta_input=dist is not None and dist.channel == "input",
            v_off=0, leaders_off=self.sl["vL"].start, yh_off=yh_off, est_off=est_off, n_est=n_est,
        )  # fmt: skip

    # -- per step, in Python ------------------------------------------------------------
    def leader_input(self, t: float) -> np.ndarray:
        """The leaders' known input ``r_L(t)``, or an empty vector.

        Parameters
        ----------
        t : float
            The time (s).

        Returns
        -------
        numpy.ndarray, shape (k,)
            The leaders' reference signal at ``t``, broadcast to the ``k`` columns of
            the leaders' input matrix; shape ``(0,)`` when the leaders have no
            reference.
        """
        if self.lref is None:
            return _EMPTY
        k = self.ro.BL.shape[1]
        return np.ascontiguousarray(np.broadcast_to(self.lref(t), (k,)), dtype=float)

    def rhs_function(self):
        """``f(t, y)`` for the stepper: the compiled right-hand side at ``t``.

        The disturbance and the leaders' input are evaluated once per distinct ``t``
        (the predictor and corrector of a step share them). The followers' input
        ``B w`` and the law's state rates are those the last step wrote.

        Returns
        -------
        callable
            ``f(t, y)``: ``y`` the state ``(R, D)``, returns ``D^q y`` as a new array of
            the same shape.
        """
        zero = np.zeros((1, 1))
        cache: list[Any] = [None, None, None]  # t, zeta(t), r_L(t): the corrector's t_{n+1}
        dist, rhs, ro, pk = self.dist, self._rhs, self.ro, self.pk

        def f(t, y):
            out = np.empty_like(y)
            if t != cache[0]:
                cache[0] = t
                cache[1] = np.ascontiguousarray(dist.at(t)) if dist is not None else zero
                cache[2] = self.leader_input(t)
            rhs.call(y, out, t, cache[1], cache[2], ro, pk.fault, pk.reference)
            return out

        return f

    def loop(self, save_every: int, progress, t_wall: float):
        """Step to the end (or the divergence); the :class:`~fomas.results.SimResult`.

        At each step: the divergence check, the measurement, the references in use,
        the parts' hooks, the compiled step (events, communication, actuation), the
        recording, then the fractional step.

        Parameters
        ----------
        save_every : int
            Record every ``save_every``-th step (and the last).
        progress : callable or None
            Called as ``progress(done_steps, n_steps)`` about every 0.5 s of wall
            time, and once at the end.
        t_wall : float
            The :func:`time.perf_counter` value the run started at (its
            ``wall_time`` is measured from it).

        Returns
        -------
        fomas.results.SimResult
            What was recorded; ``status = "diverged"`` and the message when a state
            left ``divergence_limit`` or the finite numbers.

        Raises
        ------
        InputError
            When the initial state is already beyond ``divergence_limit``.
        """
        from fomas.results import Recorder
        from fomas.sim.blocks import Blocks

        R, N, M, n, h, n_steps = self.R, self.N, self.M, self.n, self.h, self.n_steps
        st = self.stepper
        rec = Recorder(n_steps, save_every, (R, N, M, n, self.m, self.n_est))
        if Blocks.usable(self) and not _STEPWISE:
            status, message, nstep = self._loop_blocks(rec, progress)
        else:
            status, message, nstep = self._loop_steps(rec, progress)
        if progress is not None:
            progress(n_steps if status == "ok" else nstep, n_steps)
        return rec.result(
            h=h, alpha=self.alpha, rho=self.rho, bias=self.bias, estimates=self.law.estimates,
            status=status, message=message, wall_time=_time.perf_counter() - t_wall,
            info={
                "state_size": st.yflat.size // R,
                "n_realizations": R,
                "method": st.method.name,
                "history": st.hist.strategy,
                "start": "lubich" if st.corr is not None else "none",
                "history_tol": st.tol,
            },
        )  # fmt: skip

    def _loop_blocks(self, rec, progress) -> tuple[str, str, int]:
        """The loop in compiled blocks (:mod:`fomas.sim.blocks`): same steps, same bits."""
        from fomas.compose import compose_block
        from fomas.sim.blocks import Blocks

        blocks = Blocks(self, Bound(compose_block(self._bind)), rec)
        nstep, n_steps = 0, self.n_steps
        next_progress = _time.perf_counter() + 0.5
        try:
            blocks.start()
            while True:
                nstep, code = blocks.run_to(nstep, rec)
                if code == 2:
                    v = self.stepper.y[:, self.sl["v"]].reshape(self.R, self.N, self.n)
                    status, message = self._diverged(nstep, nstep * self.h, v)
                    return status, message, nstep
                if code == 1:
                    return "ok", "", nstep
                if progress is not None and _time.perf_counter() >= next_progress:
                    progress(nstep, n_steps)
                    next_progress = _time.perf_counter() + 0.5
        finally:
            blocks.stop()

    def _loop_steps(self, rec, progress) -> tuple[str, str, int]:
        """The loop step by step in Python, around the compiled step."""
        from fomas.sim.step import beyond

        R, N, M, n, h, n_steps = self.R, self.N, self.M, self.n, self.h, self.n_steps
        st, sl, io = self.stepper, self.sl, self.io
        f = self.rhs_function()
        status, message, nstep = "ok", "", 0
        limit = self.sw.divergence_limit
        next_progress = _time.perf_counter() + 0.5
        for nstep in range(n_steps + 1):
            t = nstep * h
            y = st.y
            v = y[:, sl["v"]].reshape(R, N, n)
            vL = y[:, sl["vL"]].reshape(R, M, n)
            if beyond(y, limit):  # also catches NaN
                status, message = self._diverged(nstep, t, v)
                break
            vm = self.measure(t, v)
            if self.distributed:
                yh = y[:, sl["yhat"]].reshape(R, N, n)
            else:
                yh = np.einsum("ij,rjk->rik", self.alpha, vL)
            for hook in self.hooks:
                hook(t, nstep)
            lin = self.leader_input(t)
            if self._step.call(y, vm, yh, lin, t, nstep, nstep == 0, io, self.pk):
                rec.fired(nstep, io.fire)
            if rec.due(nstep):
                est = y[:, sl["est"]].reshape(R, N, self.n_est) if self.n_est else None
                rec.save(v, vL, yh, io.s, io.u_held, io.u_sat, est)
            if nstep == n_steps:
                break
            st.step(f)
            if progress is not None and _time.perf_counter() >= next_progress:
                progress(nstep + 1, n_steps)
                next_progress = _time.perf_counter() + 0.5
        return status, message, nstep

    def _diverged(self, nstep: int, t: float, v: np.ndarray) -> tuple[str, str]:
        lim = self.sw.divergence_limit
        bad = np.argwhere(~np.isfinite(v) | (np.abs(v) > lim))
        r_, i_, j_ = (int(b) for b in bad[0]) if bad.size else (0, 0, 0)
        if nstep == 0:
            raise InputError(
                f"the initial state is already beyond `divergence_limit` = {lim:g}: "
                f"follower {i_} (realization {r_}), state {j_} = {v[r_, i_, j_]:.3g}"
            )
        return "diverged", (
            f"follower {i_} (realization {r_}) diverged at t = {t:.4g} s: state {j_} = "
            f"{v[r_, i_, j_]:.3g} (limit {lim:g})"
        )
