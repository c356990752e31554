"""Metrics of a containment run (with the paper's claims, from :mod:`fomas.paper.claims`).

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

from typing import TYPE_CHECKING, Any

import numpy as np

from fomas.analysis.data import (
    _SAT_SLACK,
    _attr,
    _check_band,
    _check_dataset,
    _check_tol,
    _float_or_list,
    _num,
    _Run,
    _run,
    _scalar,
    _trapezoid,
)
from fomas.errors import InputError

if TYPE_CHECKING:  # (imported where a dataset is built: a summary of a frame needs none)
    import xarray as xr

__all__ = [
    "FOLLOWER_METRICS",
    "SWARM_METRICS",
    "follower_metrics",
    "per_realization_metrics",
    "settling_time",
    "summary",
    "swarm_metrics",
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


def settling_time(t: Any, values: Any, band: Any) -> np.ndarray:
    """First time after which ``values`` stay at or below ``band`` until the end.

    The crossing is interpolated linearly between the last saved sample above the band
    and the next one; NaN where the last sample is above the band.

    Parameters
    ----------
    t : array_like
        Increasing sample times, shape ``(T,)``, in seconds.
    values : array_like
        Non-negative values (error norms), time first: shape ``(T, ...)``.
    band : float or array_like
        Absolute band, a scalar or broadcasting against ``values[0]``.

    Returns
    -------
    numpy.ndarray
        Settling times in seconds, shape ``values.shape[1:]`` (NaN where not settled;
        ``t[0]`` where the values never leave the band).

    Raises
    ------
    fomas.errors.InputError
        When ``t`` is not 1-d and non-empty, or ``values`` does not have ``T`` rows.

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


def _event_gaps(run: _Run) -> list[np.ndarray]:
    """Each follower's inter-event times (its events' times sorted, differenced).

    The events are grouped by follower with one stable sort (a radix sort of 16-bit
    positions where they fit), not one scan of every event per follower."""
    n_f, idx = run.ids.size, run.event_index
    key = idx.astype(np.int16) if n_f <= np.iinfo(np.int16).max else idx
    times = run.event_time[np.argsort(key, kind="stable")]
    pieces = np.split(times, np.cumsum(np.bincount(idx, minlength=n_f))[:-1])
    return [np.diff(np.sort(p)) for p in pieces]


def _follower_metrics(
    run: _Run, band: float, gaps: list[np.ndarray] | None = None
) -> list[dict[str, Any]]:
    """The metrics of each follower; ``gaps``: :func:`_event_gaps` when already known."""
    gaps = _event_gaps(run) if gaps is None else gaps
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
                "min_inter_event_time": _num(gaps[i].min()) if gaps[i].size else None,
            }
        )
    return out


def _latest(times: list[float | None]) -> float | None:
    """When every follower has settled (None when one never does)."""
    return None if any(v is None for v in times) else float(max(times, default=0.0))


def _swarm_metrics(
    run: _Run,
    followers: list[dict[str, Any]],
    band: float,
    hull_tol: float,
    gaps: list[np.ndarray] | None = None,
) -> dict[str, Any]:
    """The swarm's metrics; ``gaps``: :func:`_event_gaps` when already known."""
    final = np.array([f["final_error"] for f in followers])
    settle = [f["settling_time"] for f in followers]
    total = int(sum(f["events"] for f in followers))
    periodic = int(run.n_steps_periodic * len(followers))
    gaps = _event_gaps(run) if gaps is None else gaps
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
    ds : xarray.Dataset
        A run's dataset (see :mod:`fomas.analysis.metrics`).
    band : float, optional
        Absolute band of ``settling_time`` (``|e_i|`` stays at or below it), in the
        units of the error; > 0.
    realization : int or None, optional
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
        ``min_inter_event_time`` (None with fewer than two events). Times are in
        seconds.

    Raises
    ------
    fomas.errors.InputError
        When ``ds`` lacks what the metrics need, ``band`` is not positive, or
        ``realization`` is missing or out of range.

    Examples
    --------
    >>> import numpy as np
    >>> import xarray as xr
    >>> from fomas.analysis import follower_metrics
    >>> t = np.linspace(0.0, 10.0, 101)  # s
    >>> e = np.exp(-np.outer(t, [1.0, 2.0]))[:, :, None]  # (time, follower, state)
    >>> u = np.zeros((t.size, 2, 1))
    >>> ds = xr.Dataset(
    ...     {"e": (("time", "follower", "state"), e),
    ...      "u_raw": (("time", "follower", "input"), u),
    ...      "u_sat": (("time", "follower", "input"), u),
    ...      "hull_distance": (("time", "follower"), np.zeros((t.size, 2))),
    ...      "event_time": ("event", [0.0, 1.0, 0.0]),
    ...      "event_follower": ("event", [0, 0, 1])},
    ...     coords={"time": t},
    ...     attrs={"scenario_name": "demo", "seed": 0, "q": 0.9, "h": 0.1, "t_end": 10.0,
    ...            "status": "ok", "n_steps_periodic": 100, "u_min": -1.0, "u_max": 1.0})
    >>> f = follower_metrics(ds)
    >>> [(m["id"], round(m["settling_time"], 3), m["events"]) for m in f]
    [(0, 3.913, 2), (1, 1.958, 1)]
    >>> f[1]["min_inter_event_time"] is None  # one event only
    True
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
    ds : xarray.Dataset
        A run's dataset (see :mod:`fomas.analysis.metrics`).
    band : float, optional
        Absolute band of the settling times, as in :func:`follower_metrics`.
    hull_tol : float, optional
        A follower counts as contained when its final hull distance is ``<= hull_tol``
        (finite, >= 0).
    realization : int or None, optional
        Which realization, as in :func:`follower_metrics`.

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

    Raises
    ------
    fomas.errors.InputError
        As :func:`follower_metrics`, and when ``hull_tol`` is not a finite number
        >= 0.

    Examples
    --------
    >>> import numpy as np
    >>> import xarray as xr
    >>> from fomas.analysis import swarm_metrics
    >>> t = np.linspace(0.0, 10.0, 101)  # s
    >>> e = np.exp(-np.outer(t, [1.0, 2.0]))[:, :, None]  # (time, follower, state)
    >>> u = np.zeros((t.size, 2, 1))
    >>> ds = xr.Dataset(
    ...     {"e": (("time", "follower", "state"), e),
    ...      "u_raw": (("time", "follower", "input"), u),
    ...      "u_sat": (("time", "follower", "input"), u),
    ...      "hull_distance": (("time", "follower"), np.zeros((t.size, 2))),
    ...      "event_time": ("event", [0.0, 1.0, 0.0]),
    ...      "event_follower": ("event", [0, 0, 1])},
    ...     coords={"time": t},
    ...     attrs={"scenario_name": "demo", "seed": 0, "q": 0.9, "h": 0.1, "t_end": 10.0,
    ...            "status": "ok", "n_steps_periodic": 100, "u_min": -1.0, "u_max": 1.0})
    >>> sw = swarm_metrics(ds)
    >>> sw["events_total"], sw["events_periodic"], round(sw["communication_saving"], 3)
    (3, 200, 0.985)
    >>> round(sw["mean_settling_time"], 3), sw["all_contained_final"]
    (2.936, True)
    """
    band = _check_band(band)
    run = _run(_check_dataset(ds), realization)
    gaps = _event_gaps(run)
    followers = _follower_metrics(run, band, gaps)
    return _swarm_metrics(run, followers, band, _check_tol(hull_tol), gaps)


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
    ds : xarray.Dataset
        A run's dataset (see :mod:`fomas.analysis.metrics`).
    band : float, optional
        Absolute band of the settling times, as in :func:`follower_metrics`.
    hull_tol : float, optional
        Containment tolerance, as in :func:`swarm_metrics`.
    realization : int or None, optional
        Which realization; a dataset with a ``realization`` dim needs it (or use
        :func:`per_realization_metrics`).

    Returns
    -------
    dict
        ``scenario`` (the scenario's name), ``seed``, ``q`` (a list when the attribute
        holds one order per state), ``h``, ``t_end``, ``status``,
        ``t_final`` (the last time measured), ``controller``, ``kind`` and
        ``realization`` (None when absent), ``band``, ``hull_tol``, ``followers``
        (:func:`follower_metrics`), ``swarm`` (:func:`swarm_metrics`) and ``claims``
        (:func:`~fomas.paper.claims.claims`). Nulls are None, never NaN.

    Raises
    ------
    fomas.errors.InputError
        As :func:`swarm_metrics`, and when ``ds`` lacks an attribute the summary
        reports.

    Examples
    --------
    >>> import numpy as np
    >>> import xarray as xr
    >>> from fomas.analysis import summary
    >>> t = np.linspace(0.0, 10.0, 101)  # s
    >>> e = np.exp(-np.outer(t, [1.0, 2.0]))[:, :, None]  # (time, follower, state)
    >>> u = np.zeros((t.size, 2, 1))
    >>> ds = xr.Dataset(
    ...     {"e": (("time", "follower", "state"), e),
    ...      "u_raw": (("time", "follower", "input"), u),
    ...      "u_sat": (("time", "follower", "input"), u),
    ...      "hull_distance": (("time", "follower"), np.zeros((t.size, 2))),
    ...      "event_time": ("event", [0.0, 1.0, 0.0]),
    ...      "event_follower": ("event", [0, 0, 1])},
    ...     coords={"time": t},
    ...     attrs={"scenario_name": "demo", "seed": 0, "q": 0.9, "h": 0.1, "t_end": 10.0,
    ...            "status": "ok", "n_steps_periodic": 100, "u_min": -1.0, "u_max": 1.0})
    >>> s = summary(ds)
    >>> s["scenario"], s["q"], s["status"], s["t_final"], s["realization"]
    ('demo', 0.9, 'ok', 10.0, None)
    >>> len(s["followers"]), s["swarm"]["events_total"], [c["holds"] for c in s["claims"]]
    (2, 3, [True, True, True, True])
    """
    return _summary(_check_dataset(ds), band, hull_tol, realization)


def _summary(
    ds, band: float = 0.02, hull_tol: float = 1e-6, realization: int | None = None
) -> dict[str, Any]:
    """:func:`summary` of a dataset or of a one-realization
    :class:`~fomas.analysis._frame.Frame` (the same arrays give the same summary:
    ``fomas run`` measures its frame without importing xarray)."""
    band = _check_band(band)
    hull_tol = _check_tol(hull_tol)
    run = _run(ds, realization)
    gaps = _event_gaps(run)
    followers = _follower_metrics(run, band, gaps)
    swarm = _swarm_metrics(run, followers, band, hull_tol, gaps)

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
    from fomas.paper.claims import _claims  # the paper's room

    out["claims"] = _claims(run, out)
    return out


# ---------------------------------------------------------------------- claims


def per_realization_metrics(
    ds: xr.Dataset, band: float = 0.02, *, hull_tol: float = 1e-6
) -> xr.Dataset:
    """Every metric for every realization, as a dataset ready for ``.mean("realization")``.

    Each realization is measured on its own with :func:`summary` (events picked by
    ``event_realization``).

    Parameters
    ----------
    ds : xarray.Dataset
        A dataset with or without a ``realization`` dim (without: one realization, 0).
    band : float, optional
        Absolute band of the settling times, as in :func:`summary`.
    hull_tol : float, optional
        Containment tolerance, as in :func:`summary`.

    Returns
    -------
    xarray.Dataset
        Per-follower metrics (:data:`FOLLOWER_METRICS`) with dims
        ``(realization, follower)``; swarm metrics (:data:`SWARM_METRICS`) with dim
        ``(realization,)``, named with a ``swarm_`` prefix; ``diverged`` and
        ``claim_abstract``, ``claim_section_5``, ``claim_table_2``, ``claim_table_1`` (bool, per
        realization). Nulls are NaN. The ``realization`` coordinate is that of ``ds``
        (positions where it has none), ``follower`` the follower ids; the attributes
        hold ``band`` and ``hull_tol``.

    Examples
    --------
    Two realizations of three followers, the second decaying twice as fast:

    >>> import numpy as np
    >>> import xarray as xr
    >>> from fomas.analysis import per_realization_metrics
    >>> t = np.linspace(0.0, 10.0, 101)  # s
    >>> rate = np.array([1.0, 2.0])[:, None, None, None]  # 1/s, per realization
    >>> e = np.exp(-rate * t[:, None, None]) * np.ones((2, 1, 3, 1))  # (R, T, N, n)
    >>> u = np.zeros((2, t.size, 3, 1))
    >>> dims = ("realization", "time", "follower")
    >>> ds = xr.Dataset(
    ...     {"e": ((*dims, "state"), e),
    ...      "u_raw": ((*dims, "input"), u),
    ...      "u_sat": ((*dims, "input"), u),
    ...      "hull_distance": (dims, np.zeros((2, t.size, 3))),
    ...      "event_time": ("event", [0.0, 1.0, 0.0]),
    ...      "event_follower": ("event", [0, 0, 2]),
    ...      "event_realization": ("event", [0, 0, 1])},
    ...     coords={"time": t},
    ...     attrs={"scenario_name": "demo", "seed": 0, "q": 0.9, "h": 0.1, "t_end": 10.0,
    ...            "status": "ok", "n_steps_periodic": 100, "u_min": -1.0, "u_max": 1.0})
    >>> m = per_realization_metrics(ds)
    >>> dict(m["settling_time"].sizes), dict(m["swarm_mean_settling_time"].sizes)
    ({'realization': 2, 'follower': 3}, {'realization': 2})
    >>> m["swarm_mean_settling_time"].values.round(3).tolist()
    [3.913, 1.958]
    >>> m["events"].values.tolist(), m["diverged"].values.tolist()
    ([[2, 0, 0], [0, 0, 1]], [False, False])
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
    import xarray as xr

    return xr.Dataset(
        data,
        coords={"realization": labels, "follower": ids},
        attrs={"band": band, "hull_tol": hull_tol},
    )


# ---------------------------------------------------------------------- tables
