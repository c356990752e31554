"""A run as a labelled xarray dataset (the contract ``fomas.analysis`` and ``fomas plot`` read)."""

from __future__ import annotations

from typing import Any

import numpy as np
import xarray as xr

from fomas.network import hull_distance
from fomas.sim.engine import SimResult, Swarm

__all__ = ["to_dataset"]


def to_dataset(result: SimResult, swarm: Swarm, attrs: dict[str, Any] | None = None) -> xr.Dataset:
    """``result`` as an :class:`xarray.Dataset`; one realization drops the realization dim.

    Variables: ``x``, ``xL``, ``ref``, ``e``, ``yhat``, ``s``, ``u_raw``, ``u_sat``,
    ``hull_distance``, adaptive estimates ``rho_hat``, ``f_hat``, ``d_hat`` (when used),
    events ``event_time``, ``event_follower``, ``event_realization``, and the graph
    ``alpha``, ``adjacency``, ``pinning``. ``attrs`` are added (the scenario text, ...).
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
        }
    )
    ds.attrs.update(attrs or {})
    if R == 1:
        ds = ds.isel(realization=0, drop=True)
        ds = ds.drop_vars("event_realization")
    ds["time"].attrs["units"] = "s"
    return ds
