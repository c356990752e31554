"""A run of the closed loop: the state layout, the packed parts, the Python time loop.

:class:`Run` draws each realization's parameters (stream 0: initial states, faults),
asks the parts for their states and parameters, builds the fractional stepper over the
whole state and the work arrays of the compiled step, and :meth:`Run.loop` advances it
(see :mod:`fomas.sim.engine` for what happens in a step).
"""

from __future__ import annotations

import time as _time
from typing import Any, NamedTuple

import numpy as np
import scipy.sparse as sp

from fomas.agents.signals import draw
from fomas.errors import InputError
from fomas.fractional import Stepper
from fomas.fractional.noise import BrownianIncrements
from fomas.network import check_weights
from fomas.seeds import stream
from fomas.sim.compose import SLOTS, Bound, compose

__all__ = ["Run"]

_EMPTY = np.zeros(0)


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
    """Everything one call of :func:`fomas.sim.simulate` holds (internal)."""

    def __init__(self, sw, h: float, n_steps: int, seeds: list, method: str, history: str):
        from fomas.sim.engine import RhsIO, StepIO

        sw.validate()
        self.sw, self.h, self.n_steps = sw, h, n_steps
        ag, N, M, n, m, R = sw.agents, sw.N, sw.M, sw.agents.n, sw.agents.m, len(seeds)
        self.R, self.N, self.M, self.n, self.m = R, N, M, n, m
        top = sw.topology
        self.alpha = (
            check_weights(sw.alpha, n_followers=N, n_leaders=M)
            if sw.alpha is not None
            else top.containment_weights()
        )
        # -- per-realization draws (stream 0), then every part checked and packed -------
        rngs = [stream(ss, 0) for ss in seeds]
        x0 = np.stack([draw("x0", sw.x0, g, (N, n)) for g in rngs])
        x0_leaders = np.stack([draw("x0_leaders", sw.x0_leaders, g, (M, n)) for g in rngs])
        faults = [sw.fault.draw(g, N, m) for g in rngs]
        self.rho = np.stack([f[0] for f in faults])
        self.bias = np.stack([f[1] for f in faults])
        ctx = sw.context(R, h, n_steps, self.rho, self.bias, seeds)
        parts = sw.parts()
        parts["delay"].check(ctx)
        law, ref = parts["law"], parts["reference"]
        self.law, self.distributed = law, bool(ref.distributed)
        if parts["links"] is None:  # typed for the step, never called without a link model
            from fomas.network import LinkModel

            pk_links = LinkModel().pack(ctx)
        pk = {slot: p.pack(ctx) for slot, p in parts.items() if p is not None}
        pk.setdefault("links", pk_links if parts["links"] is None else None)
        pk["gate"] = sw.trigger.gate_params()
        pk["sdelay"] = (
            parts["delay"].pack(ctx, width=m, lag=getattr(pk["delay"], "lag", None))
            if law.needs_delayed_s
            else pk["delay"]
        )
        self.pk = _Parts(**pk)
        self.hooks = [
            hk for slot, p in parts.items() if p is not None
            for hk in [p.hook(ctx, pk[slot])] + ([p.hook(ctx, pk["sdelay"])] if slot == "delay"
                                                  and law.needs_delayed_s else [])
            if hk is not None
        ]  # fmt: skip
        bind = {
            SLOTS[(slot, k)]: fn
            for slot, p in parts.items()
            if p is not None
            for k, fn in p.kernel_map().items()
        }
        if parts["links"] is None:
            from fomas.network.links import links_stage

            bind["links"] = links_stage
        step, rhs = compose(bind)
        self._step, self._rhs = Bound(step), Bound(rhs)
        # -- the state: followers, leaders, then the parts' own states ----------------
        q = float(sw.q)
        layout = [("v", N * n, q), ("vL", M * n, q)]
        for p in (ref, law):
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
        n_est = sum(s.size for s in law.states(ctx))
        if n_est:
            y0[:, self.sl["est"]] = np.tile(law.initial(ctx), (R, N))
        sigma = np.zeros(off)
        sig = np.broadcast_to(np.asarray(sw.sigma, dtype=float), (N, n))
        sigma[self.sl["v"]] = sig.reshape(-1)
        self.stepper = Stepper(
            method, q=np.concatenate(qs), h=h, n_steps=n_steps, history=history,
            sigma=sigma, check=False,
        )  # fmt: skip
        noisy = bool(np.any(sigma > 0))
        self.stepper.init(y0, rng=[stream(ss, 1) for ss in seeds] if noisy else None)
        # -- sensors (stream 2) ----------------------------------------------------------
        self.sensor_std = None
        if sw.sensor_noise is not None and np.any(sw.sensor_noise.std > 0):
            self.sensor_std = np.broadcast_to(sw.sensor_noise.std, (N, n))
            self.sensor_draw = BrownianIncrements([stream(ss, 2) for ss in seeds], (R, N, n))
        self.pos = np.asarray(ag.position_index)
        # -- the compiled step's arrays ----------------------------------------------------
        edges = ctx.edges
        E = ctx.E
        dst = edges[:, 1].astype(np.int64)
        S = sp.csr_matrix((edges[:, 2], (dst, np.arange(E))), shape=(N, E))
        z3 = lambda k: np.zeros((R, N, k))  # noqa: E731
        adapt = np.zeros((R, N * n_est))
        need_z = self.distributed or law.needs_z
        self.io = StepIO(
            C=ctx.C, B=ctx.B, s=z3(m), e=np.zeros(n), fire=np.zeros((R, N), dtype=bool),
            last_event=np.full((R, N), -np.inf), v_last=z3(n), broadcast=z3(n),
            bcast_estimate=self.distributed, need_z=need_z, links_on=parts["links"] is not None,
            recv=np.zeros((E, n)), indptr=S.indptr.astype(np.int64),
            eidx=S.indices.astype(np.int64), data=S.data.astype(float),
            src=edges[:, 0].astype(np.int64), deg=np.asarray(S.sum(axis=1), float).reshape(N),
            z=z3(n), rate=z3(n), u_held=z3(m), u_del=np.zeros(m), u_sat=z3(m),
            saturated=np.zeros(m), w=np.zeros(m), Bw=z3(n), adapt=adapt, sdel=z3(m),
            need_sdel=bool(law.needs_delayed_s), M=M, leaders_off=self.sl["vL"].start,
            yh_off=self.sl["yhat"].start if "yhat" in self.sl else -1,
            est_off=self.sl["est"].start if n_est else 0, n_est=n_est,
        )  # fmt: skip
        dist = sw.disturbance
        self.dist = dist
        self.lref = sw.leaders.reference
        self.ro = RhsIO(
            A=ctx.A, B=ctx.B, AL=ctx.AL, BL=ctx.BL if ctx.BL is not None else np.zeros((n, 0)),
            has_lin=ctx.BL is not None, M=M, Bw=self.io.Bw, rate=self.io.rate, adapt=adapt,
            zeta_state=dist is not None and dist.channel == "state",
            zeta_input=dist is not None and dist.channel == "input", acc=np.zeros(n),
            v_off=0, leaders_off=self.io.leaders_off, yh_off=self.io.yh_off,
            est_off=self.io.est_off, n_est=n_est,
        )  # fmt: skip
        if self.lref is not None and np.ndim(self.lref(0.0)) > 1:
            raise InputError("`leaders.reference` must be one input for every leader")

    # -- per step, in Python ------------------------------------------------------------
    def measure(self, t: float, v: np.ndarray) -> np.ndarray:
        """The followers' measured states: GPS spoofing on positions, sensor noise."""
        sw = self.sw
        if not sw.gps_spoofing and self.sensor_std is None:
            return v
        vm = v.copy()
        for g in sw.gps_spoofing:
            off = g.offset(t)
            for a in g.agents:
                vm[:, a, self.pos] += off
        if self.sensor_std is not None:
            vm = vm + self.sensor_std * self.sensor_draw.next().reshape(self.R, self.N, self.n)
        return vm

    def leader_input(self, t: float) -> np.ndarray:
        """The leaders' known input ``r_L(t)`` (k,), or an empty vector."""
        if self.lref is None:
            return _EMPTY
        k = self.ro.BL.shape[1]
        return np.ascontiguousarray(np.broadcast_to(self.lref(t), (k,)), dtype=float)

    def rhs_function(self):
        """``f(t, y)`` for the stepper: the compiled right-hand side at ``t``."""
        zero = np.zeros((1, 1))
        cache: list[Any] = [None, None, None]  # t, zeta(t), r_L(t): the corrector's t_{n+1}
        dist, rhs, ro, pk = self.dist, self._rhs, self.ro, self.pk

        def f(t, y):
            out = np.empty_like(y)
            if t != cache[0]:
                cache[0] = t
                cache[1] = np.ascontiguousarray(dist.at(t)) if dist is not None else zero
                cache[2] = self.leader_input(t)
            rhs.call(y, out, t, cache[1], cache[2], ro, pk)
            return out

        return f

    def loop(self, save_every: int, progress, t_wall: float):
        from fomas.results import SimResult, unpack_events
        from fomas.sim.engine import _any_beyond

        sw, R, N, M, n, m, h = self.sw, self.R, self.N, self.M, self.n, self.m, self.h
        n_steps, st, sl, io = self.n_steps, self.stepper, self.sl, self.io
        idx = np.arange(0, n_steps + 1, save_every)
        if idx[-1] != n_steps:
            idx = np.append(idx, n_steps)
        T = idx.size
        rec = {k: np.empty((T, R, N, n)) for k in ("x", "yhat")}
        rec.update({k: np.empty((T, R, N, m)) for k in ("s", "u_raw", "u_sat")})
        rec["x_leaders"] = np.empty((T, R, M, n))
        n_est = io.n_est
        rec_est = np.empty((T, R, N, n_est)) if n_est else None
        fired_steps, fired_bits = [], []
        f = self.rhs_function()
        status, message, k_rec, nstep = "ok", "", 0, 0
        limit = sw.divergence_limit
        next_progress = _time.perf_counter() + 0.5
        for nstep in range(n_steps + 1):
            t = nstep * h
            y = st.y
            v = y[:, sl["v"]].reshape(R, N, n)
            vL = y[:, sl["vL"]].reshape(R, M, n)
            if _any_beyond(y, limit):  # also catches NaN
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
            nfire = self._step.call(y, vm, yh, lin, t, nstep, nstep == 0, io, self.pk)
            if nfire:  # who fired, as packed flags: the event lists are made at the end
                fired_steps.append(nstep)
                fired_bits.append(np.packbits(io.fire))
            if k_rec < T and idx[k_rec] == nstep:
                rec["x"][k_rec], rec["x_leaders"][k_rec], rec["yhat"][k_rec] = v, vL, yh
                rec["s"][k_rec], rec["u_raw"][k_rec] = io.s, io.u_held
                rec["u_sat"][k_rec] = io.u_sat
                if rec_est is not None:
                    rec_est[k_rec] = y[:, sl["est"]].reshape(R, N, n_est)
                k_rec += 1
            if nstep == n_steps:
                break
            st.step(f)
            if progress is not None and _time.perf_counter() >= next_progress:
                progress(nstep + 1, n_steps)
                next_progress = _time.perf_counter() + 0.5
        if progress is not None:
            progress(n_steps if status == "ok" else nstep, n_steps)
        T_done = k_rec
        ev = unpack_events(fired_steps, fired_bits, R, N)
        xL = rec["x_leaders"][:T_done]
        est = None
        if rec_est is not None:
            est = self.law.estimates(rec_est[:T_done])
        return SimResult(
            t=idx[:T_done] * h,
            x=rec["x"][:T_done],
            x_leaders=xL,
            ref=np.einsum("ij,trjk->trik", self.alpha, xL),
            yhat=rec["yhat"][:T_done],
            s=rec["s"][:T_done],
            u_raw=rec["u_raw"][:T_done],
            u_sat=rec["u_sat"][:T_done],
            est=est,
            event_step=ev[0],
            event_realization=ev[1],
            event_follower=ev[2],
            alpha=self.alpha,
            rho=self.rho,
            bias=self.bias,
            h=h,
            n_steps=n_steps,
            status=status,
            message=message,
            wall_time=_time.perf_counter() - t_wall,
            info={"state_size": st.yflat.size // R, "n_realizations": R},
        )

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
