"""Metrics of a containment run, the paper's claims checked, and comparison tables.

Everything here reads the dataset a run gives back (SPEC §7): coordinates ``time``,
``follower``, ``state``, ``input`` (and optionally a leading ``realization``), the
variables ``e`` (or ``x`` and ``ref``), ``u_raw``, ``u_sat``, ``hull_distance`` (or
``x``, ``xL`` and the attribute ``position_index``), the events ``event_time``,
``event_follower`` (and ``event_realization``), and the attributes ``scenario_name``,
``seed``, ``q``, ``h``, ``t_end``, ``status``, ``u_min``, ``u_max`` and
``n_steps_periodic``.

The error norm of follower ``i`` is ``|e_i(t)|``, the Euclidean norm over the state
dimension. A run that diverged is measured on its saved samples before the first
non-finite error.

Examples
--------
>>> import numpy as np
>>> import xarray as xr
>>> from fomas.analysis import summary
>>> t = np.linspace(0.0, 10.0, 1001)
>>> e = np.exp(-t)[:, None, None] * np.ones((1, 2, 1))  # two followers, one state
>>> u = np.zeros((t.size, 2, 1))
>>> ds = xr.Dataset(
...     {"e": (("time", "follower", "state"), e),
...      "u_raw": (("time", "follower", "input"), u),
...      "u_sat": (("time", "follower", "input"), u),
...      "hull_distance": (("time", "follower"), np.zeros((t.size, 2))),
...      "event_time": ("event", [0.0, 1.0, 0.0]),
...      "event_follower": ("event", [0, 0, 1])},
...     coords={"time": t},
...     attrs={"scenario_name": "demo", "seed": 0, "q": 0.9, "h": 0.01, "t_end": 10.0,
...            "status": "ok", "n_steps_periodic": 1000, "u_min": -1.0, "u_max": 1.0})
>>> s = summary(ds)
>>> round(s["followers"][0]["settling_time"], 3)  # exp(-t) = 0.02 at t = ln 50
3.912
>>> s["swarm"]["events_total"], s["swarm"]["events_periodic"]
(3, 2000)
>>> [c["holds"] for c in s["claims"]]
[True, True, True, True]
"""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from fomas._checks import positive_float
from fomas.errors import InputError
from fomas.network import hull_distance as _hull_distance

__all__ = [
    "FOLLOWER_METRICS",
    "SWARM_METRICS",
    "TABLE_COLUMNS",
    "claims",
    "compare_table",
    "follower_metrics",
    "format_table",
    "per_realization_metrics",
    "select_realization",
    "settling_time",
    "summary",
    "swarm_metrics",
    "to_csv",
    "to_latex",
    "to_markdown",
]

#: Keys of each entry of ``summary(ds)["followers"]`` (besides ``"id"``).
FOLLOWER_METRICS = (
    "settling_time",
    "settling_time_2pct",
    "settling_time_5pct",
    "initial_error",
    "max_error",
    "late_max_error",
    "final_error",
    "iae",
    "events",
    "saturated_fraction",
    "final_hull_distance",
    "control_effort",
    "min_inter_event_time",
)

#: Keys of ``summary(ds)["swarm"]``.
SWARM_METRICS = (
    "mean_final_error",
    "max_final_error",
    "max_error",
    "late_max_error",
    "mean_iae",
    "mean_settling_time",
    "settling_time_all_2pct",
    "settling_time_all_5pct",
    "events_total",
    "events_periodic",
    "communication_saving",
    "min_inter_event_time",
    "median_inter_event_time",
    "mean_saturated_fraction",
    "total_control_effort",
    "all_contained_final",
    "max_final_hull_distance",
    "mean_error_curve_below_band_at",
)

#: Columns of :func:`compare_table`: (key, header).
TABLE_COLUMNS = (
    ("controller", "Controller"),
    ("max_error_norm", "Max error norm"),
    ("late_max_error", "Max error, 2nd half"),
    ("settling_time", "Settling time [s]"),
    ("settling_time_5pct", "Settling, all 5 % [s]"),
    ("final_error", "Final error"),
    ("events", "Events"),
    ("communication_saving_pct", "Communication saving [%]"),
)

_TABLE_FORMATS = {
    "max_error_norm": ".4g",
    "late_max_error": ".3g",
    "settling_time": ".2f",
    "settling_time_5pct": ".2f",
    "final_error": ".3g",
    "events": "d",
    "communication_saving_pct": ".1f",
}

_SAT_SLACK = 1e-12
_NULL = "—"


# ---------------------------------------------------------------------- numeric helpers


def settling_time(t: Any, values: Any, band: Any) -> np.ndarray:
    """First time after which ``values`` stay at or below ``band`` until the end.

    The crossing is interpolated linearly between the last saved sample above the band
    and the next one; NaN where the last sample is above the band.

    Parameters
    ----------
    t
        ``(T,)`` increasing sample times.
    values
        ``(T, ...)`` non-negative values (error norms), time first.
    band
        Absolute band, a scalar or broadcasting against ``values[0]``.

    Returns
    -------
    numpy.ndarray
        Settling times of shape ``values.shape[1:]`` (NaN where not settled).

    Examples
    --------
    >>> t = np.linspace(0.0, 10.0, 10001)
    >>> round(float(settling_time(t, np.exp(-t), 0.02)), 4), float(np.log(50.0))
    (3.912, 3.912023005428146)
    >>> settling_time(t, np.stack([np.exp(-t), np.ones_like(t)], axis=1), 0.5).round(6)
    array([0.693147,      nan])
    """
    t = np.asarray(t, dtype=float)
    v = np.asarray(values, dtype=float)
    if t.ndim != 1 or v.shape[:1] != t.shape or t.size == 0:
        raise InputError(
            f"`values` must have the times first, shape ({t.size}, ...), got {v.shape}"
        )
    flat = v.reshape(t.size, -1)
    b = np.broadcast_to(np.asarray(band, dtype=float), v.shape[1:]).reshape(-1)
    below = flat <= b  # NaN counts as above
    out = np.full(flat.shape[1], np.nan)
    settled = below[-1]
    # index of the last sample above the band (-1 if none)
    above = ~below
    last_above = np.where(above.any(axis=0), t.size - 1 - np.argmax(above[::-1], axis=0), -1)
    always = settled & (last_above < 0)
    out[always] = t[0]
    cross = settled & (last_above >= 0)
    k = last_above[cross]
    cols = np.flatnonzero(cross)
    v0, v1, bb = flat[k, cols], flat[k + 1, cols], b[cols]
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = np.where(np.isfinite(v0) & (v0 > v1), (v0 - bb) / (v0 - v1), 1.0)
    out[cols] = t[k] + np.clip(frac, 0.0, 1.0) * (t[k + 1] - t[k])
    return out.reshape(v.shape[1:])


def _trapezoid(y: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Trapezoid integral over the first axis (0 for a single sample)."""
    if t.size < 2:
        return np.zeros(y.shape[1:])
    return np.trapezoid(y, t, axis=0)


# ---------------------------------------------------------------------- dataset access


def _check_dataset(ds: Any) -> xr.Dataset:
    if not isinstance(ds, xr.Dataset):
        raise InputError(f"`ds` must be an xarray.Dataset, got {type(ds).__name__}")
    return ds


def _missing(ds: xr.Dataset, names: Sequence[str], purpose: str) -> InputError:
    have = ", ".join(sorted(str(v) for v in ds.data_vars)) or "none"
    lacks = ", ".join(f"`{n}`" for n in names)
    return InputError(f"the dataset lacks {lacks}, needed for {purpose}; it has: {have}")


def _var(ds: xr.Dataset, name: str, dims: tuple[str, ...], purpose: str) -> np.ndarray:
    if name not in ds.variables:
        raise _missing(ds, [name], purpose)
    da = ds[name]
    if set(da.dims) != set(dims):
        raise InputError(f"`{name}` must have dims {dims}, got {da.dims}")
    return np.asarray(da.transpose(*dims).values, dtype=float)


def _attr(ds: xr.Dataset, name: str, purpose: str) -> Any:
    if name not in ds.attrs:
        have = ", ".join(sorted(ds.attrs)) or "none"
        raise InputError(
            f"the dataset lacks the attribute `{name}`, needed for {purpose}; it has: {have}"
        )
    return ds.attrs[name]


def _scalar(value: Any) -> Any:
    """A JSON-able Python scalar from a numpy scalar or 0-d array."""
    if isinstance(value, np.ndarray) and value.ndim == 0:
        value = value.item()
    if isinstance(value, np.generic):
        value = value.item()
    return value


def _float_or_list(value: Any) -> float | list[float]:
    arr = np.asarray(value, dtype=float)
    return float(arr) if arr.ndim == 0 else arr.tolist()


def _num(value: Any) -> float | None:
    """A float, or None for NaN/missing (JSON null)."""
    if value is None:
        return None
    x = float(value)
    return x if math.isfinite(x) else None


def select_realization(ds: xr.Dataset, realization: int | None) -> xr.Dataset:
    """One realization of ``ds`` (by position) with its own events; ``ds`` if it has none.

    With a ``realization`` dim, ``realization`` is required; ``event_realization``
    holds the realization's coordinate value (its position when there is no coordinate).
    """
    ds = _check_dataset(ds)
    if "realization" not in ds.dims:
        if realization not in (None, 0):
            raise InputError(
                f"`realization` must be None or 0 for a dataset without a `realization` "
                f"dim, got {realization!r}"
            )
        return ds
    n_r = ds.sizes["realization"]
    if realization is None:
        raise InputError(
            f"the dataset has a `realization` dim of size {n_r}: pass `realization=` "
            f"(0 to {n_r - 1}) or use per_realization_metrics(ds)"
        )
    if isinstance(realization, bool) or not isinstance(realization, int | np.integer):
        raise InputError(f"`realization` must be an integer, got {realization!r}")
    if not 0 <= realization < n_r:
        raise InputError(f"`realization` must be in [0, {n_r - 1}], got {realization}")
    label = ds["realization"].values[realization] if "realization" in ds.coords else realization
    sub = ds.isel(realization=int(realization))
    if "event" in ds.dims:
        if "event_realization" not in ds.variables:
            raise _missing(ds, ["event_realization"], "the events of each realization")
        keep = np.flatnonzero(np.asarray(ds["event_realization"].values) == label)
        sub = sub.isel(event=keep)
    return sub


@dataclass(frozen=True)
class _Run:
    """One realization as validated numpy arrays, cut before the first non-finite error."""

    t: np.ndarray  # (T,)
    ids: np.ndarray  # (N,)
    err: np.ndarray  # (T, N) error norms
    u_raw: np.ndarray  # (T, N, m)
    u_sat: np.ndarray  # (T, N, m)
    u_min: np.ndarray  # (m,)
    u_max: np.ndarray  # (m,)
    hull_final: np.ndarray  # (N,)
    event_time: np.ndarray  # (K,)
    event_index: np.ndarray  # (K,) follower positions 0..N-1
    n_steps_periodic: int
    status: str
    t_last_saved: float


def _limits(ds: xr.Dataset, name: str, m: int) -> np.ndarray:
    raw = _attr(ds, name, "the saturated fraction")
    try:
        arr = np.asarray(raw, dtype=float)
        return np.broadcast_to(arr, (m,)).copy()
    except (TypeError, ValueError):
        raise InputError(
            f"attribute `{name}` must be a number or one number per input ({m}), got {raw!r}"
        ) from None


def _status(ds: xr.Dataset) -> str:
    if "status" in ds.data_vars:
        return str(_scalar(ds["status"].values))
    return str(_attr(ds, "status", "the run's outcome"))


def _error(ds: xr.Dataset) -> np.ndarray:
    dims = ("time", "follower", "state")
    if "e" in ds.variables:
        return _var(ds, "e", dims, "the containment error")
    if "x" in ds.variables and "ref" in ds.variables:
        return _var(ds, "x", dims, "the error") - _var(ds, "ref", dims, "the error")
    raise _missing(ds, ["e"], "the containment error (or both `x` and `ref`)")


def _positions(ds: xr.Dataset, name: str, who: str) -> np.ndarray:
    pos = [int(i) for i in np.atleast_1d(_attr(ds, "position_index", "hull distances"))]
    arr = _var(ds, name, ("time", who, "state"), "hull distances")
    return arr[..., pos]


def _hull_at(ds: xr.Dataset, k: int) -> np.ndarray:
    """Each follower's distance to the leaders' hull at time index ``k``."""
    if "hull_distance" in ds.variables:
        return _var(ds, "hull_distance", ("time", "follower"), "the hull distance")[k]
    if "x" not in ds.variables or "xL" not in ds.variables:
        raise _missing(ds, ["hull_distance"], "the hull distance (or `x`, `xL`)")
    pts, verts = _positions(ds, "x", "follower")[k], _positions(ds, "xL", "leader")[k]
    if not (np.all(np.isfinite(pts)) and np.all(np.isfinite(verts))):
        return np.full(pts.shape[0], np.nan)
    return _hull_distance(pts, verts)


def _run(ds: xr.Dataset, realization: int | None) -> _Run:
    ds = select_realization(ds, realization)
    if "time" not in ds.coords:
        raise InputError("the dataset lacks the `time` coordinate")
    t_all = np.asarray(ds["time"].values, dtype=float)
    if t_all.ndim != 1 or t_all.size == 0 or np.any(np.diff(t_all) <= 0):
        raise InputError(f"`time` must be a non-empty increasing 1-d coordinate, got {t_all!r}")
    e = _error(ds)
    err_all = np.sqrt(np.sum(e * e, axis=-1))
    bad = ~np.all(np.isfinite(err_all), axis=1)
    n_ok = int(np.argmax(bad)) if bad.any() else t_all.size
    if n_ok == 0:
        raise InputError("`e` is not finite at the first saved time: nothing to measure")
    n_f = err_all.shape[1]
    ids = np.asarray(ds["follower"].values) if "follower" in ds.coords else np.arange(n_f)
    u_raw = _var(ds, "u_raw", ("time", "follower", "input"), "the saturated fraction")
    u_sat = _var(ds, "u_sat", ("time", "follower", "input"), "the control effort")
    m = u_raw.shape[-1]
    for name in ("event_time", "event_follower"):
        if name not in ds.variables:
            raise _missing(ds, [name], "the event counts")
    ev_t = np.asarray(ds["event_time"].values, dtype=float).reshape(-1)
    ev_f = np.asarray(ds["event_follower"].values).reshape(-1)
    if ev_t.shape != ev_f.shape:
        raise InputError(
            f"`event_time` and `event_follower` must have the same length, "
            f"got {ev_t.size} and {ev_f.size}"
        )
    order = np.argsort(ids)
    pos = np.searchsorted(ids[order], ev_f)
    pos = np.clip(pos, 0, n_f - 1)
    unknown = ids[order][pos] != ev_f
    if unknown.any():
        raise InputError(
            f"`event_follower` holds ids that are not followers: {np.unique(ev_f[unknown])}"
        )
    n_steps = _scalar(_attr(ds, "n_steps_periodic", "the communication saving"))
    return _Run(
        t=t_all[:n_ok],
        ids=ids,
        err=err_all[:n_ok],
        u_raw=u_raw[:n_ok],
        u_sat=u_sat[:n_ok],
        u_min=_limits(ds, "u_min", m),
        u_max=_limits(ds, "u_max", m),
        hull_final=_hull_at(ds, n_ok - 1),
        event_time=ev_t,
        event_index=order[pos],
        n_steps_periodic=int(n_steps),
        status=_status(ds),
        t_last_saved=float(t_all[-1]),
    )


# ---------------------------------------------------------------------- metrics


def _check_band(band: Any) -> float:
    return positive_float("band", band)


def _check_tol(hull_tol: Any) -> float:
    try:
        tol = float(hull_tol)
    except (TypeError, ValueError):
        tol = float("nan")
    if not (math.isfinite(tol) and tol >= 0):
        raise InputError(f"`hull_tol` must be a finite number >= 0, got {hull_tol!r}")
    return tol


def _follower_metrics(run: _Run, band: float) -> list[dict[str, Any]]:
    t, err = run.t, run.err
    e0 = err[0]
    st_abs = settling_time(t, err, band)
    st_2 = settling_time(t, err, 0.02 * e0)
    st_5 = settling_time(t, err, 0.05 * e0)
    iae = _trapezoid(err, t)
    late = t >= 0.5 * (t[0] + t[-1])
    lo, hi = run.u_min - _SAT_SLACK, run.u_max + _SAT_SLACK
    sat = np.any((run.u_raw < lo) | (run.u_raw > hi), axis=-1).mean(axis=0)
    effort = _trapezoid(np.sum(run.u_sat * run.u_sat, axis=-1), t)
    n_f = run.ids.size
    counts = np.bincount(run.event_index, minlength=n_f)
    out = []
    for i in range(n_f):
        times = np.sort(run.event_time[run.event_index == i])
        gaps = np.diff(times)
        out.append(
            {
                "id": int(_scalar(run.ids[i])),
                "settling_time": _num(st_abs[i]),
                "settling_time_2pct": _num(st_2[i]),
                "settling_time_5pct": _num(st_5[i]),
                "initial_error": float(e0[i]),
                "max_error": float(err[:, i].max()),
                "late_max_error": float(err[late, i].max()),
                "final_error": float(err[-1, i]),
                "iae": float(iae[i]),
                "events": int(counts[i]),
                "saturated_fraction": float(sat[i]),
                "final_hull_distance": _num(run.hull_final[i]),
                "control_effort": float(effort[i]),
                "min_inter_event_time": _num(gaps.min()) if gaps.size else None,
            }
        )
    return out


def _latest(times: list[float | None]) -> float | None:
    """When every follower has settled (None when one never does)."""
    return None if any(v is None for v in times) else float(max(times, default=0.0))


def _swarm_metrics(
    run: _Run, followers: list[dict[str, Any]], band: float, hull_tol: float
) -> dict[str, Any]:
    final = np.array([f["final_error"] for f in followers])
    settle = [f["settling_time"] for f in followers]
    total = int(sum(f["events"] for f in followers))
    periodic = int(run.n_steps_periodic * len(followers))
    gaps = [np.diff(np.sort(run.event_time[run.event_index == i])) for i in range(len(followers))]
    all_gaps = np.concatenate(gaps) if gaps else np.zeros(0)
    hull = np.array(
        [
            np.nan if f["final_hull_distance"] is None else f["final_hull_distance"]
            for f in followers
        ]
    )
    mean_curve = run.err.mean(axis=1)
    return {
        "mean_final_error": float(final.mean()),
        "max_final_error": float(final.max()),
        "max_error": float(max(f["max_error"] for f in followers)),
        "late_max_error": float(max(f["late_max_error"] for f in followers)),
        "mean_iae": float(np.mean([f["iae"] for f in followers])),
        "mean_settling_time": (
            float(np.mean(settle)) if all(s is not None for s in settle) else None
        ),
        "settling_time_all_2pct": _latest([f["settling_time_2pct"] for f in followers]),
        "settling_time_all_5pct": _latest([f["settling_time_5pct"] for f in followers]),
        "events_total": total,
        "events_periodic": periodic,
        "communication_saving": (1.0 - total / periodic) if periodic > 0 else None,
        "min_inter_event_time": _num(all_gaps.min()) if all_gaps.size else None,
        "median_inter_event_time": _num(np.median(all_gaps)) if all_gaps.size else None,
        "mean_saturated_fraction": float(np.mean([f["saturated_fraction"] for f in followers])),
        "total_control_effort": float(sum(f["control_effort"] for f in followers)),
        "all_contained_final": bool(np.all(hull <= hull_tol)),  # NaN counts as outside
        "max_final_hull_distance": _num(np.max(hull)),
        "mean_error_curve_below_band_at": _num(settling_time(run.t, mean_curve, band)),
    }


def follower_metrics(
    ds: xr.Dataset, band: float = 0.02, *, realization: int | None = None
) -> list[dict[str, Any]]:
    """Per-follower metrics: settling times, errors, events, saturation, effort.

    Parameters
    ----------
    ds
        A run's dataset (see :mod:`fomas.analysis.metrics`).
    band
        Absolute band of ``settling_time`` (``|e_i|`` stays at or below it).
    realization
        Which realization (position along ``realization``); required when ``ds`` has
        that dim.

    Returns
    -------
    list of dict
        One dict per follower with ``"id"`` and the keys of :data:`FOLLOWER_METRICS`:
        ``settling_time`` (absolute band), ``settling_time_2pct`` and
        ``settling_time_5pct`` (bands of 2 % and 5 % of ``|e_i(0)|``), each None when
        the error is above its band at the end; ``max_error``, ``final_error``;
        ``iae`` (trapezoid integral of ``|e_i|``); ``events``; ``saturated_fraction``
        (share of saved samples with some channel of ``u_raw`` beyond
        ``[u_min, u_max]`` by more than 1e-12); ``final_hull_distance``;
        ``control_effort`` (trapezoid integral of ``|u_sat|^2``);
        ``min_inter_event_time`` (None with fewer than two events).

    Examples
    --------
    See :mod:`fomas.analysis.metrics`.
    """
    return _follower_metrics(_run(_check_dataset(ds), realization), _check_band(band))


def swarm_metrics(
    ds: xr.Dataset,
    band: float = 0.02,
    *,
    hull_tol: float = 1e-6,
    realization: int | None = None,
) -> dict[str, Any]:
    """Swarm metrics: averages over followers, events against periodic, containment.

    Parameters
    ----------
    ds, band, realization
        As in :func:`follower_metrics`.
    hull_tol
        A follower counts as contained when its final hull distance is ``<= hull_tol``.

    Returns
    -------
    dict
        The keys of :data:`SWARM_METRICS`: ``mean_final_error``, ``max_final_error``,
        ``mean_settling_time`` (None unless every follower settled),
        ``events_total``, ``events_periodic`` (``n_steps_periodic`` times the number of
        followers), ``communication_saving`` (``1 - events_total / events_periodic``),
        ``min_inter_event_time`` (None when no follower has two events),
        ``all_contained_final``, ``mean_error_curve_below_band_at`` (settling time of
        the swarm-average error norm), and a few more.
    """
    band = _check_band(band)
    run = _run(_check_dataset(ds), realization)
    return _swarm_metrics(run, _follower_metrics(run, band), band, _check_tol(hull_tol))


def summary(
    ds: xr.Dataset,
    band: float = 0.02,
    *,
    hull_tol: float = 1e-6,
    realization: int | None = None,
) -> dict[str, Any]:
    """Everything measured on one run, as a JSON-able dict.

    Parameters
    ----------
    ds, band, hull_tol, realization
        As in :func:`swarm_metrics`. A dataset with a ``realization`` dim needs
        ``realization=`` (or use :func:`per_realization_metrics`).

    Returns
    -------
    dict
        ``scenario`` (the scenario's name), ``seed``, ``q`` (a list when the attribute
        holds one order per state), ``h``, ``t_end``, ``status``,
        ``t_final`` (the last time measured), ``controller``, ``kind`` and
        ``realization`` (None when absent), ``band``, ``followers``
        (:func:`follower_metrics`), ``swarm`` (:func:`swarm_metrics`) and ``claims``
        (:func:`claims`). Nulls are None, never NaN.

    Examples
    --------
    See :mod:`fomas.analysis.metrics`.
    """
    ds = _check_dataset(ds)
    band = _check_band(band)
    hull_tol = _check_tol(hull_tol)
    run = _run(ds, realization)
    followers = _follower_metrics(run, band)
    swarm = _swarm_metrics(run, followers, band, hull_tol)

    def attr(name: str) -> Any:
        return _scalar(_attr(ds, name, "the summary"))

    out: dict[str, Any] = {
        "scenario": str(attr("scenario_name")),
        "seed": int(attr("seed")),
        "q": _float_or_list(attr("q")),
        "t_end": float(attr("t_end")),
        "h": float(attr("h")),
        "status": run.status,
        "t_final": float(run.t[-1]),
        "controller": str(_scalar(ds.attrs["controller"])) if "controller" in ds.attrs else None,
        "kind": str(_scalar(ds.attrs["kind"])) if "kind" in ds.attrs else None,
        "realization": None if realization is None else int(realization),
        "band": band,
        "hull_tol": hull_tol,
        "followers": followers,
        "swarm": swarm,
    }
    out["claims"] = _claims(run, out)
    return out


# ---------------------------------------------------------------------- claims


def _claims(
    run: _Run, metrics: Mapping[str, Any], threshold: float = 0.02, within: float = 5.0
) -> list[dict[str, Any]]:
    swarm = metrics["swarm"]
    diverged = run.status != "ok"
    t, mean_curve = run.t, run.err.mean(axis=1)

    # the abstract: swarm-average error norm below `threshold` for every t >= `within`
    text = f"average follower tracking error below {threshold:g} within {within:g} s"
    after = t >= within - 1e-9 * max(1.0, abs(within))
    below_from = _num(settling_time(t, mean_curve, threshold))
    since = (
        f"below {threshold:g} from t = {below_from:.3g} s"
        if below_from is not None
        else f"not below {threshold:g} at the end"
    )
    if not after.any():
        holds = False
        measured = f"the run ends at t = {t[-1]:.3g} s, before {within:g} s"
    else:
        peak = float(mean_curve[after].max())
        holds = bool(peak <= threshold) and not diverged
        measured = f"mean error at most {peak:.3g} for t >= {within:g} s, {since}"
    if diverged:
        measured += f"; the run {run.status} (measured up to t = {t[-1]:.3g} s)"
    out = [{"claim": text, "source": "abstract", "holds": holds, "measured": measured}]

    # section 5: containment
    hull = [f["final_hull_distance"] for f in metrics["followers"]]
    tol = metrics.get("hull_tol", 1e-6)
    inside = sum(1 for d in hull if d is not None and d <= tol)
    worst = max((np.inf if d is None else d) for d in hull)
    out.append(
        {
            "claim": "every follower ends inside the leaders' convex hull",
            "source": "section 5",
            "holds": bool(swarm["all_contained_final"]) and not diverged,
            "measured": (
                f"{inside} of {len(hull)} followers within {tol:g} of the hull at "
                f"t = {t[-1]:.3g} s; largest distance {worst:.3g}"
            ),
        }
    )

    # table 2: every follower settled into the band by about 5 s
    st = [f["settling_time"] for f in metrics["followers"]]
    done = [v for v in st if v is not None]
    latest = max(done) if done else None
    out.append(
        {
            "claim": f"every follower settles into the {metrics.get('band', 0.02):g} band by 5.2 s "
            "(table 2: settling times 4.8-5.2 s, max tracking errors 0.017-0.020)",
            "source": "table 2",
            "holds": bool(len(done) == len(st) and latest <= 5.2 + 1e-9) and not diverged,
            "measured": f"{len(done)} of {len(st)} followers settle into the band"
            + (f", the last at t = {latest:.3g} s" if latest is not None else ""),
        }
    )

    # table 1: communication saving
    saving = swarm["communication_saving"]
    out.append(
        {
            "claim": "event triggering saves communication against periodic",
            "source": "table 1",
            "holds": bool(saving is not None and saving > 0),
            "measured": (
                f"{swarm['events_total']} events against {swarm['events_periodic']} periodic: "
                + (f"saving {100 * saving:.1f} %" if saving is not None else "no periodic count")
            ),
        }
    )
    return out


def claims(
    ds: xr.Dataset,
    metrics: Mapping[str, Any] | None = None,
    *,
    threshold: float = 0.02,
    within: float = 5.0,
    realization: int | None = None,
) -> list[dict[str, Any]]:
    """The paper's claims checked on a run, true or false as measured.

    Parameters
    ----------
    ds
        A run's dataset.
    metrics
        Its :func:`summary` (computed when None); containment and events are read from
        it, the error curve from ``ds``.
    threshold, within
        The abstract's claim: the swarm-average error norm stays at or below
        ``threshold`` for every saved ``t >= within`` (0.02 and 5 s in the paper).
    realization
        As in :func:`summary`.

    Returns
    -------
    list of dict
        ``{"claim", "source", "holds", "measured"}`` for the abstract's error claim
        (source ``"abstract"``), containment in the hull (``"section 5"``), every
        follower settled into the summary's band by 5.2 s (``"table 2"``) and the
        saving against periodic communication (``"table 1"``, holds when > 0). A run
        that did not end ``"ok"`` fails the first three.
    """
    ds = _check_dataset(ds)
    threshold = positive_float("threshold", threshold)
    try:
        within = float(within)
    except (TypeError, ValueError):
        raise InputError(f"`within` must be a number of seconds, got {within!r}") from None
    if metrics is None:
        metrics = summary(ds, realization=realization)
    for key in ("followers", "swarm"):
        if key not in metrics:
            raise InputError(f"`metrics` must be a summary(ds) dict with key {key!r}")
    return _claims(_run(ds, realization), metrics, threshold, within)


# ---------------------------------------------------------------------- realizations


def per_realization_metrics(
    ds: xr.Dataset, band: float = 0.02, *, hull_tol: float = 1e-6
) -> xr.Dataset:
    """Every metric for every realization, as a dataset ready for ``.mean("realization")``.

    Parameters
    ----------
    ds
        A dataset with or without a ``realization`` dim (without: one realization, 0).
    band, hull_tol
        As in :func:`summary`.

    Returns
    -------
    xarray.Dataset
        Per-follower metrics (:data:`FOLLOWER_METRICS`) with dims
        ``(realization, follower)``; swarm metrics (:data:`SWARM_METRICS`) with dim
        ``(realization,)``, named with a ``swarm_`` prefix; ``diverged`` and
        ``claim_abstract``, ``claim_section_5``, ``claim_table_2``, ``claim_table_1`` (bool, per
        realization). Nulls are NaN.
    """
    ds = _check_dataset(ds)
    band = _check_band(band)
    hull_tol = _check_tol(hull_tol)
    if "realization" in ds.dims:
        n_r = ds.sizes["realization"]
        labels = ds["realization"].values if "realization" in ds.coords else np.arange(n_r)
        picks: list[int | None] = list(range(n_r))
    else:
        labels, picks = np.arange(1), [None]
    per_f: dict[str, list[list[float]]] = {k: [] for k in FOLLOWER_METRICS}
    per_s: dict[str, list[float]] = {k: [] for k in SWARM_METRICS}
    extra: dict[str, list[bool]] = {
        "diverged": [],
        "claim_abstract": [],
        "claim_section_5": [],
        "claim_table_2": [],
        "claim_table_1": [],
    }
    ids = None
    for r in picks:
        s = summary(ds, band, hull_tol=hull_tol, realization=r)
        ids = [f["id"] for f in s["followers"]]
        for k in FOLLOWER_METRICS:
            per_f[k].append([np.nan if f[k] is None else f[k] for f in s["followers"]])
        for k in SWARM_METRICS:
            v = s["swarm"][k]
            per_s[k].append(np.nan if v is None else v)
        extra["diverged"].append(s["status"] != "ok")
        for c, key in zip(
            s["claims"],
            ("claim_abstract", "claim_section_5", "claim_table_2", "claim_table_1"),
            strict=True,
        ):
            extra[key].append(c["holds"])
    data: dict[str, Any] = {}
    for k, rows in per_f.items():
        dtype = int if k == "events" else float
        data[k] = (("realization", "follower"), np.asarray(rows, dtype=dtype))
    for k, vals in per_s.items():
        if k == "all_contained_final":
            dtype: Any = bool
        elif k in ("events_total", "events_periodic"):
            dtype = int
        else:
            dtype = float
        data[f"swarm_{k}"] = (("realization",), np.asarray(vals, dtype=dtype))
    for k, vals in extra.items():
        data[k] = (("realization",), np.asarray(vals, dtype=bool))
    return xr.Dataset(
        data,
        coords={"realization": labels, "follower": ids},
        attrs={"band": band, "hull_tol": hull_tol},
    )


# ---------------------------------------------------------------------- tables


def compare_table(rows: Mapping[str, Mapping[str, Any]]) -> list[dict[str, Any]]:
    """The comparison table of several controllers (table 1), one dict per controller.

    Parameters
    ----------
    rows
        ``{controller name: summary(ds)}``, in the order of the table.

    Returns
    -------
    list of dict
        Keys of :data:`TABLE_COLUMNS`: ``controller``, ``max_error_norm`` (max over
        followers of ``max_error``), ``late_max_error`` (the same over the second half
        of the run), ``settling_time`` (``mean_settling_time``, absolute band),
        ``settling_time_5pct`` (``settling_time_all_5pct``: when every follower is within
        5 % of its initial error for good, table 1's criterion),
        ``final_error`` (``mean_final_error``), ``events`` (``events_total``),
        ``communication_saving_pct`` (percent); None where null.

    Examples
    --------
    >>> s = {"followers": [{"max_error": 1.5}], "swarm": {"mean_settling_time": 3.2,
    ...      "mean_final_error": 0.001, "events_total": 120, "communication_saving": 0.88}}
    >>> compare_table({"ET-SMC": s})[0]["communication_saving_pct"]
    88.0
    >>> print(to_markdown({"ET-SMC": s}))
    | Controller | Max error norm | Max error, 2nd half | Settling time [s] | Settling, all 5 % [s] | Final error | Events | Communication saving [%] |
    |:---|---:|---:|---:|---:|---:|---:|---:|
    | ET-SMC | 1.5 | — | 3.20 | — | 0.001 | 120 | 88.0 |
    """  # noqa: E501
    if not isinstance(rows, Mapping):
        raise InputError(
            f"`rows` must be a dict {{controller name: summary}}, got {type(rows).__name__}"
        )
    table = []
    for name, s in rows.items():
        if not isinstance(s, Mapping) or "swarm" not in s or "followers" not in s:
            raise InputError(f"`rows[{name!r}]` must be a summary(ds) dict")
        sw = s["swarm"]
        max_err = max((f["max_error"] for f in s["followers"]), default=None)
        late = max((f.get("late_max_error", np.nan) for f in s["followers"]), default=None)
        saving = sw.get("communication_saving")
        table.append(
            {
                "controller": str(name),
                "max_error_norm": _num(max_err),
                "late_max_error": _num(late),
                "settling_time": _num(sw.get("mean_settling_time")),
                "settling_time_5pct": _num(sw.get("settling_time_all_5pct")),
                "final_error": _num(sw.get("mean_final_error")),
                "events": None if sw.get("events_total") is None else int(sw["events_total"]),
                "communication_saving_pct": None if saving is None else _num(100.0 * saving),
            }
        )
    return table


def _table(rows: Any) -> list[dict[str, Any]]:
    if isinstance(rows, Mapping):
        return compare_table(rows)
    if isinstance(rows, Sequence) and all(isinstance(r, Mapping) for r in rows):
        return [dict(r) for r in rows]
    raise InputError(
        "`rows` must be {controller name: summary} or the list from compare_table, "
        f"got {type(rows).__name__}"
    )


def _cell(key: str, value: Any) -> str:
    if value is None:
        return _NULL
    if key == "controller":
        return str(value)
    return format(value, _TABLE_FORMATS[key])


def to_markdown(rows: Any) -> str:
    """The comparison table as GitHub Markdown (null as "—").

    ``rows`` is ``{controller name: summary}`` or the list from :func:`compare_table`.
    """
    table = _table(rows)
    head = "| " + " | ".join(h for _, h in TABLE_COLUMNS) + " |"
    align = "|:---|" + "---:|" * (len(TABLE_COLUMNS) - 1)
    lines = [head, align]
    for r in table:
        cells = [_cell(k, r.get(k)).replace("|", r"\|") for k, _ in TABLE_COLUMNS]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


_LATEX_ESCAPES = {
    "\\": r"\textbackslash{}",
    "&": r"\&",
    "%": r"\%",
    "$": r"\$",
    "#": r"\#",
    "_": r"\_",
    "{": r"\{",
    "}": r"\}",
    "~": r"\textasciitilde{}",
    "^": r"\textasciicircum{}",
}


def _latex_escape(text: str) -> str:
    return "".join(_LATEX_ESCAPES.get(c, c) for c in text)


def to_latex(rows: Any, *, booktabs: bool = True) -> str:
    r"""The comparison table as a LaTeX ``tabular`` (null as "—").

    ``rows`` as in :func:`to_markdown`; ``booktabs`` uses ``\toprule``/``\midrule``/
    ``\bottomrule`` (the ``booktabs`` package), else ``\hline``.

    Examples
    --------
    >>> print(to_latex([{"controller": "PID_1", "max_error_norm": 2.0, "settling_time": None,
    ...                  "final_error": 0.5, "events": 10, "communication_saving_pct": 0.0}]))
    \begin{tabular}{lrrrrrrr}
    \toprule
    Controller & Max error norm & Max error, 2nd half & Settling time [s] & Settling, all 5 \% [s] & Final error & Events & Communication saving [\%] \\
    \midrule
    PID\_1 & 2 & — & — & — & 0.5 & 10 & 0.0 \\
    \bottomrule
    \end{tabular}
    """  # noqa: E501
    table = _table(rows)
    top, mid, bottom = (r"\toprule", r"\midrule", r"\bottomrule") if booktabs else (r"\hline",) * 3
    lines = [r"\begin{tabular}{l" + "r" * (len(TABLE_COLUMNS) - 1) + "}", top]
    lines.append(" & ".join(_latex_escape(h) for _, h in TABLE_COLUMNS) + r" \\")
    lines.append(mid)
    for r in table:
        cells = [_latex_escape(_cell(k, r.get(k))) for k, _ in TABLE_COLUMNS]
        lines.append(" & ".join(cells) + r" \\")
    lines += [bottom, r"\end{tabular}"]
    return "\n".join(lines)


def _atomic_write_text(path: Path, text: str) -> None:
    from fomas.files import atomic_write

    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, lambda p: p.write_text(text, encoding="utf-8", newline=""))


def to_csv(rows: Any, path: str | os.PathLike[str]) -> Path:
    """Write the comparison table as CSV (header = the keys of :data:`TABLE_COLUMNS`).

    Numbers are written at full precision, nulls as empty cells; the file is written
    atomically. ``rows`` as in :func:`to_markdown`. Returns the path.
    """
    table = _table(rows)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    keys = [k for k, _ in TABLE_COLUMNS]
    writer.writerow(keys)
    for r in table:
        writer.writerow(["" if r.get(k) is None else r[k] for k in keys])
    out = Path(path)
    _atomic_write_text(out, buf.getvalue())
    return out


def format_table(summary: Mapping[str, Any]) -> str:
    """A plain-text table of a :func:`summary` for the terminal (fixed width).

    Examples
    --------
    >>> s = {"scenario": "demo", "seed": 1, "q": 0.9, "h": 0.01, "t_end": 10.0,
    ...      "status": "ok", "followers": [{"id": 0, "settling_time": 3.9,
    ...      "settling_time_2pct": 3.9, "settling_time_5pct": 3.0, "max_error": 1.0,
    ...      "final_error": 4.5e-5, "iae": 1.0, "events": 12, "saturated_fraction": 0.1,
    ...      "final_hull_distance": 0.0, "control_effort": 2.5,
    ...      "min_inter_event_time": None}], "swarm": {}, "claims": []}
    >>> print(format_table(s))  # doctest: +NORMALIZE_WHITESPACE
    scenario demo, seed 1, q = 0.9, h = 0.01 s, t_end = 10 s, status ok
      id  settle[s]  2%[s]  5%[s]   max|e|  final|e|      IAE  events  sat[%]   hull_d   effort  min_iet[s]
       0       3.90   3.90   3.00        1   4.5e-05        1      12    10.0        0      2.5           —
    """  # noqa: E501
    if not isinstance(summary, Mapping) or "followers" not in summary:
        raise InputError("`summary` must be a summary(ds) dict")

    def g(v: Any, spec: str = ".3g") -> str:
        return _NULL if v is None else format(v, spec)

    s = summary
    lines = [
        f"scenario {s.get('scenario')}, seed {s.get('seed')}, q = {g(s.get('q'))}, "
        f"h = {g(s.get('h'))} s, t_end = {g(s.get('t_end'))} s, status {s.get('status')}"
    ]
    cols = [
        ("id", 4, "d"),
        ("settling_time", 11, ".2f"),
        ("settling_time_2pct", 7, ".2f"),
        ("settling_time_5pct", 7, ".2f"),
        ("max_error", 9, ".3g"),
        ("final_error", 10, ".3g"),
        ("iae", 9, ".3g"),
        ("events", 8, "d"),
        ("saturated_fraction", 8, ".1f"),
        ("final_hull_distance", 9, ".3g"),
        ("control_effort", 9, ".3g"),
        ("min_inter_event_time", 12, ".3g"),
    ]
    heads = [
        "id",
        "settle[s]",
        "2%[s]",
        "5%[s]",
        "max|e|",
        "final|e|",
        "IAE",
        "events",
        "sat[%]",
        "hull_d",
        "effort",
        "min_iet[s]",
    ]
    lines.append("".join(h.rjust(w) for h, (_, w, _) in zip(heads, cols, strict=True)))
    for f in s["followers"]:
        cells = []
        for key, w, spec in cols:
            v = f.get(key)
            if key == "saturated_fraction" and v is not None:
                v = 100.0 * v
            cells.append(g(v, spec).rjust(w))
        lines.append("".join(cells))
    sw = s.get("swarm", {})
    if sw:
        saving = sw.get("communication_saving")
        lines.append(
            f"swarm: mean final |e| {g(sw.get('mean_final_error'))}, "
            f"max final |e| {g(sw.get('max_final_error'))}, "
            f"mean settling {g(sw.get('mean_settling_time'), '.2f')} s, "
            f"mean |e| below band from {g(sw.get('mean_error_curve_below_band_at'), '.2f')} s"
        )
        lines.append(
            f"       events {sw.get('events_total')} / {sw.get('events_periodic')} periodic "
            f"(saving {g(None if saving is None else 100 * saving, '.1f')} %), "
            f"min inter-event {g(sw.get('min_inter_event_time'))} s, "
            f"all contained at the end: {sw.get('all_contained_final')}"
        )
    for c in s.get("claims", []):
        mark = "holds" if c["holds"] else "FAILS"
        lines.append(f"[{mark}] {c['claim']} ({c['source']}): {c['measured']}")
    return "\n".join(lines)
