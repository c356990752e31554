"""Reading a run's dataset: the variables and attributes the metrics, the claims and
the tables need, with errors that name what is missing (the dataset contract is
:mod:`fomas.results`)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from fomas._checks import positive_float
from fomas.analysis._frame import Frame
from fomas.errors import InputError
from fomas.network import hull_distance as _hull_distance

if TYPE_CHECKING:  # (xarray is imported where a dataset is checked: a frame needs none)
    import xarray as xr

#: Saturation counts a channel saturated within this of its bound.
_SAT_SLACK = 1e-12
#: The printed value of a metric that does not exist (no settling, no events, ...).
_NULL = "—"


def _trapezoid(y: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Trapezoid integral over the first axis (0 for a single sample)."""
    if t.size < 2:
        return np.zeros(y.shape[1:])
    return np.trapezoid(y, t, axis=0)


# ---------------------------------------------------------------------- dataset access


def _check_dataset(ds: Any) -> xr.Dataset:
    import xarray as xr

    if not isinstance(ds, xr.Dataset):
        raise InputError(f"`ds` must be an xarray.Dataset, got {type(ds).__name__}")
    return ds


def _data_vars(ds) -> list[str]:
    """The data variables' names of a dataset or of a :class:`~fomas.analysis._frame.Frame`."""
    if isinstance(ds, Frame):
        return [v for v in ds.variables if v not in ds.coords]
    return [str(v) for v in ds.data_vars]


def _values(ds, name: str) -> np.ndarray:
    """``ds[name].values`` of a dataset or a frame."""
    return ds.values(name) if isinstance(ds, Frame) else ds[name].values


def _missing(ds: xr.Dataset, names: Sequence[str], purpose: str) -> InputError:
    have = ", ".join(sorted(_data_vars(ds))) or "none"
    lacks = ", ".join(f"`{n}`" for n in names)
    return InputError(f"the dataset lacks {lacks}, needed for {purpose}; it has: {have}")


def _var(ds: xr.Dataset, name: str, dims: tuple[str, ...], purpose: str) -> np.ndarray:
    if name not in ds.variables:
        raise _missing(ds, [name], purpose)
    have = ds.dims(name) if isinstance(ds, Frame) else ds[name].dims
    if set(have) != set(dims):
        raise InputError(f"`{name}` must have dims {dims}, got {have}")
    if isinstance(ds, Frame):
        return np.asarray(ds.values(name, dims), dtype=float)
    return np.asarray(ds[name].transpose(*dims).values, dtype=float)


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

    Parameters
    ----------
    ds : xarray.Dataset
        A run's dataset, with or without a leading ``realization`` dim.
    realization : int or None
        The realization's position along ``realization``, in ``[0, R - 1]``; None or
        0 for a dataset without that dim.

    Returns
    -------
    xarray.Dataset
        ``ds`` without its ``realization`` dim, keeping the events whose
        ``event_realization`` is the realization's label; ``ds`` itself when it has no
        ``realization`` dim.

    Raises
    ------
    fomas.errors.InputError
        When ``realization`` is missing, not an integer or out of range, or the
        events of a dataset with a ``realization`` dim lack ``event_realization``.

    Examples
    --------
    >>> import numpy as np
    >>> import xarray as xr
    >>> from fomas.analysis import select_realization
    >>> ds = xr.Dataset(
    ...     {"e": (("realization", "time"), np.arange(6.0).reshape(2, 3)),
    ...      "event_time": ("event", [0.1, 0.2, 0.3]),
    ...      "event_realization": ("event", [10, 11, 11])},
    ...     coords={"realization": [10, 11]})
    >>> one = select_realization(ds, 1)  # position 1: the realization labelled 11
    >>> one["e"].values.tolist(), one["event_time"].values.tolist()
    ([3.0, 4.0, 5.0], [0.2, 0.3])
    """
    if isinstance(ds, Frame):  # (internal) one realization's arrays
        if realization not in (None, 0):
            raise InputError(f"a frame holds one realization, got realization={realization!r}")
        return ds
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
    if "status" in _data_vars(ds):
        return str(_scalar(_values(ds, "status")))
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
    t_all = np.asarray(_values(ds, "time"), dtype=float)
    if t_all.ndim != 1 or t_all.size == 0 or np.any(np.diff(t_all) <= 0):
        raise InputError(f"`time` must be a non-empty increasing 1-d coordinate, got {t_all!r}")
    e = _error(ds)
    err_all = np.sqrt(np.sum(e * e, axis=-1))
    bad = ~np.all(np.isfinite(err_all), axis=1)
    n_ok = int(np.argmax(bad)) if bad.any() else t_all.size
    if n_ok == 0:
        raise InputError("`e` is not finite at the first saved time: nothing to measure")
    n_f = err_all.shape[1]
    ids = np.asarray(_values(ds, "follower")) if "follower" in ds.coords else np.arange(n_f)
    u_raw = _var(ds, "u_raw", ("time", "follower", "input"), "the saturated fraction")
    u_sat = _var(ds, "u_sat", ("time", "follower", "input"), "the control effort")
    m = u_raw.shape[-1]
    for name in ("event_time", "event_follower"):
        if name not in ds.variables:
            raise _missing(ds, [name], "the event counts")
    ev_t = np.asarray(_values(ds, "event_time"), dtype=float).reshape(-1)
    ev_f = np.asarray(_values(ds, "event_follower")).reshape(-1)
    if ev_t.shape != ev_f.shape:
        raise InputError(
            f"`event_time` and `event_follower` must have the same length, "
            f"got {ev_t.size} and {ev_f.size}"
        )
    order = np.argsort(ids)
    if ids.dtype.kind in "iu" and ev_f.dtype.kind in "iu" and np.array_equal(ids, np.arange(n_f)):
        # the usual ids 0 .. N-1: an event's follower is its own position
        unknown = (ev_f < 0) | (ev_f >= n_f)
        pos = np.where(unknown, 0, ev_f)
    else:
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
