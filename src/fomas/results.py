"""What a run gives back: :class:`SimResult` (the engine's arrays) and its dataset.

:func:`to_dataset` is the one writer of the results dataset that ``fomas.analysis``,
``fomas plot`` and the sweeps read, so its contract lives here: the variables
(:data:`VARIABLES`, with their dims) and the attributes (:data:`ATTRIBUTES`), the
scenario's metadata (text, name, kind, seed, save_every, overrides, realization) among
them, so that a dataset fully describes the run that made it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import xarray as xr

from fomas.network import hull_distance

__all__ = ["ATTRIBUTES", "VARIABLES", "Recorder", "SimResult", "to_dataset", "unpack_events"]

#: The dataset's variables and their dims (a single realization drops ``realization``).
VARIABLES = {
    "x": ("realization", "time", "follower", "state"),
    "xL": ("realization", "time", "leader", "state"),
    "ref": ("realization", "time", "follower", "state"),
    "e": ("realization", "time", "follower", "state"),
    "yhat": ("realization", "time", "follower", "state"),
    "s": ("realization", "time", "follower", "input"),
    "u_raw": ("realization", "time", "follower", "input"),
    "u_sat": ("realization", "time", "follower", "input"),
    "hull_distance": ("realization", "time", "follower"),
    "rho": ("realization", "follower", "input"),
    "bias": ("realization", "follower", "input"),
    "rho_hat": ("realization", "time", "follower", "input"),  # adaptive laws only
    "f_hat": ("realization", "time", "follower", "input"),
    "d_hat": ("realization", "time", "follower", "input"),
    "event_time": ("event",),
    "event_follower": ("event",),
    "event_realization": ("event",),  # several realizations only
    "alpha": ("follower", "leader"),
    "adjacency": ("follower", "follower_src"),
    "pinning": ("follower", "leader"),
}
#: The dataset's attributes: the run's settings and outcome, and (from the scenario)
#: what made it.
ATTRIBUTES = (
    "q", "h", "t_end", "position_index", "u_min", "u_max", "status", "message",
    "n_steps_periodic", "controller", "wall_time", "method", "history", "start", "history_tol",
    "scenario", "scenario_name", "kind", "seed", "save_every", "overrides", "realization",
)  # fmt: skip


@dataclass
class SimResult:
    """What a run records (every ``save_every`` steps, and the last one), realization first.

    Arrays: ``t`` (T,) s, ``x`` (T, R, N, n), ``x_leaders`` (T, R, M, n), ``ref`` (T, R, N,
    n) the true target ``alpha v_L``, ``yhat`` (T, R, N, n) the reference each follower
    used, ``s`` (T, R, N, m), ``u_raw`` (T, R, N, m) the control sample in force,
    ``u_sat`` (T, R, N, m) the saturated delayed input, ``est`` (T, R, N, 3, m) rho_hat,
    f_hat, d_hat (adaptive laws only). Events: ``event_step``, ``event_realization``,
    ``event_follower`` (exact, not subsampled). ``rho``, ``bias`` (R, N, m) drawn faults.
    """

    t: np.ndarray
    x: np.ndarray
    x_leaders: np.ndarray
    ref: np.ndarray
    yhat: np.ndarray
    s: np.ndarray
    u_raw: np.ndarray
    u_sat: np.ndarray
    est: np.ndarray | None
    event_step: np.ndarray
    event_realization: np.ndarray
    event_follower: np.ndarray
    alpha: np.ndarray
    rho: np.ndarray
    bias: np.ndarray
    h: float
    n_steps: int
    status: str = "ok"
    message: str = ""
    wall_time: float = 0.0
    info: dict = field(default_factory=dict)

    @property
    def e(self) -> np.ndarray:
        """Containment error ``v - alpha v_L`` (true states)."""
        return self.x - self.ref

    @property
    def event_time(self) -> np.ndarray:
        return self.event_step * self.h

    def events_per_follower(self) -> np.ndarray:
        """``(R, N)`` event counts."""
        R, N = self.x.shape[1], self.x.shape[2]
        out = np.zeros((R, N), dtype=np.int64)
        np.add.at(out, (self.event_realization, self.event_follower), 1)
        return out


class Recorder:
    """What a run records as it steps: every ``save_every``-th step (and the last) of
    the series, and who fired at every step (packed flags, listed at the end).

    ``sizes``: ``(R, N, M, n, m, n_est)``, realizations, followers, leaders, states,
    inputs and the law's own states per follower.
    """

    def __init__(self, n_steps: int, save_every: int, sizes: tuple[int, ...]) -> None:
        R, N, M, n, m, n_est = sizes
        idx = np.arange(0, n_steps + 1, save_every)
        self.idx = idx if idx[-1] == n_steps else np.append(idx, n_steps)
        T = self.idx.size
        self.n_steps, self.R, self.N, self.k = n_steps, R, N, 0
        self.rec = {key: np.empty((T, R, N, n)) for key in ("x", "yhat")}
        self.rec.update({key: np.empty((T, R, N, m)) for key in ("s", "u_raw", "u_sat")})
        self.rec["x_leaders"] = np.empty((T, R, M, n))
        self.est = np.empty((T, R, N, n_est)) if n_est else None
        self.steps: list[int] = []
        self.bits: list[np.ndarray] = []

    def due(self, nstep: int) -> bool:
        """Whether step ``nstep`` is recorded."""
        return self.k < self.idx.size and self.idx[self.k] == nstep

    def save(self, x, x_leaders, yhat, s, u_raw, u_sat, est) -> None:
        """Record the current step's series (``est``: the law's states, or None)."""
        k, r = self.k, self.rec
        r["x"][k], r["x_leaders"][k], r["yhat"][k] = x, x_leaders, yhat
        r["s"][k], r["u_raw"][k], r["u_sat"][k] = s, u_raw, u_sat
        if self.est is not None:
            self.est[k] = est
        self.k += 1

    def fired(self, nstep: int, fire: np.ndarray) -> None:
        """Who fired at step ``nstep`` (``fire`` (R, N) bool)."""
        self.steps.append(nstep)
        self.bits.append(np.packbits(fire))

    def result(self, *, h: float, alpha, rho, bias, estimates, **outcome) -> SimResult:
        """The :class:`SimResult` of what was recorded (``estimates``: the law's map of
        its states to ``rho_hat, f_hat, d_hat``; ``outcome``: status, message, ...)."""
        T, r = self.k, self.rec
        ev = unpack_events(self.steps, self.bits, self.R, self.N)
        xL = r["x_leaders"][:T]
        return SimResult(
            t=self.idx[:T] * h,
            x=r["x"][:T],
            x_leaders=xL,
            ref=np.einsum("ij,trjk->trik", alpha, xL),
            yhat=r["yhat"][:T],
            s=r["s"][:T],
            u_raw=r["u_raw"][:T],
            u_sat=r["u_sat"][:T],
            est=None if self.est is None else estimates(self.est[:T]),
            event_step=ev[0],
            event_realization=ev[1],
            event_follower=ev[2],
            alpha=alpha,
            rho=rho,
            bias=bias,
            h=h,
            n_steps=self.n_steps,
            **outcome,
        )


def to_dataset(
    result: SimResult,
    swarm: Any,
    attrs: dict[str, Any] | None = None,
    *,
    scenario: Any = None,
    realization: int | None = None,
) -> xr.Dataset:
    """``result`` as an :class:`xarray.Dataset` (:data:`VARIABLES`, :data:`ATTRIBUTES`);
    one realization drops the realization dim.

    ``swarm``: the :class:`~fomas.swarm.Swarm` that ran; ``scenario``: the
    :class:`~fomas.scenario.Scenario` it came from (its text, name, kind, seed,
    save_every and overrides are written), ``realization``: which one it is; ``attrs``:
    more attributes (a sweep's grid point, a comparison's row).
    """
    R = result.x.shape[1]
    pos = list(swarm.agents.position_index)
    hd = hull_distance(result.x[..., pos], result.x_leaders[..., pos])
    dims_f = ("time", "realization", "follower")
    data = {
        "x": ((*dims_f, "state"), result.x),
        "xL": (("time", "realization", "leader", "state"), result.x_leaders),
        "ref": ((*dims_f, "state"), result.ref),
        "e": ((*dims_f, "state"), result.e),
        "yhat": ((*dims_f, "state"), result.yhat),
        "s": ((*dims_f, "input"), result.s),
        "u_raw": ((*dims_f, "input"), result.u_raw),
        "u_sat": ((*dims_f, "input"), result.u_sat),
        "hull_distance": (dims_f, hd),
        "rho": (("realization", "follower", "input"), result.rho),
        "bias": (("realization", "follower", "input"), result.bias),
    }
    if result.est is not None:
        for k, name in enumerate(("rho_hat", "f_hat", "d_hat")):
            data[name] = ((*dims_f, "input"), result.est[:, :, :, k])
    ds = xr.Dataset(
        data,
        coords={
            "time": result.t,
            "realization": np.arange(R),
            "follower": np.arange(swarm.N),
            "leader": np.arange(swarm.M),
            "state": np.arange(swarm.agents.n),
            "input": np.arange(swarm.agents.m),
        },
    )
    ds = ds.transpose("realization", "time", ...)
    ds["event_time"] = ("event", result.event_time)
    ds["event_follower"] = ("event", result.event_follower)
    ds["event_realization"] = ("event", result.event_realization)
    ds["alpha"] = (("follower", "leader"), result.alpha)
    ds["adjacency"] = (("follower", "follower_src"), np.asarray(swarm.topology.adjacency))
    ds["pinning"] = (("follower", "leader"), np.asarray(swarm.topology.pinning))
    sat = swarm.saturation
    m = swarm.agents.m
    ds.attrs.update(
        {
            "q": float(swarm.q),
            "h": float(result.h),
            "t_end": float(result.n_steps * result.h),
            "position_index": pos,
            "u_min": np.broadcast_to(sat.u_min, (m,)).astype(float).tolist(),
            "u_max": np.broadcast_to(sat.u_max, (m,)).astype(float).tolist(),
            "status": result.status,
            "message": result.message,
            "n_steps_periodic": int(result.n_steps + 1),
            "controller": getattr(swarm.controller, "name", type(swarm.controller).__name__),
            "wall_time": float(result.wall_time),
            # the stepper as it ran ("auto" resolved)
            **{
                k: result.info[k]
                for k in ("method", "history", "start", "history_tol")
                if k in result.info
            },
        }
    )
    if scenario is not None:
        sim = scenario.data["simulation"]
        ds.attrs.update(
            {
                "scenario": scenario.text,
                "scenario_name": scenario.name,
                "kind": scenario.kind,
                "seed": int(sim["seed"]),
                "save_every": int(sim["save_every"]),
                "overrides": json.dumps(list(scenario.overrides)),
            }
        )
    if realization is not None:
        ds.attrs["realization"] = int(realization)
    ds.attrs.update(attrs or {})
    if R == 1:
        ds = ds.isel(realization=0, drop=True)
        ds = ds.drop_vars("event_realization")
    ds["time"].attrs["units"] = "s"
    return ds


def unpack_events(steps: list, bits: list, R: int, N: int, chunk: int = 1024):
    """Event lists (step, realization, follower) from packed per-step flags, in the order
    by step, then realization, then follower."""
    out_s, out_r, out_f = [], [], []
    for k in range(0, len(steps), chunk):
        flags = np.unpackbits(np.stack(bits[k : k + chunk]), axis=1, count=R * N)
        j, rf = np.nonzero(flags.reshape(-1, R * N))
        out_s.append(np.asarray(steps[k : k + chunk], dtype=np.int64)[j])
        out_r.append((rf // N).astype(np.int64, copy=False))
        out_f.append((rf % N).astype(np.int64, copy=False))
    if not out_s:
        z = np.zeros(0, dtype=np.int64)
        return z, z.copy(), z.copy()
    return np.concatenate(out_s), np.concatenate(out_r), np.concatenate(out_f)
