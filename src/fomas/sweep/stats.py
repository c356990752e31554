"""Statistics of a sweep over its realizations: the summary table and the figures.

For every metric and grid point, over the realizations where the metric is finite
(a settling time is NaN where the error never settled): ``n`` (how many), ``mean``,
``std`` (sample standard deviation, ``ddof=1``), the 95 % confidence interval of the
mean ``mean -+ t_{0.975, n-1} std / sqrt(n)`` (Student's t; ``ci95_low``,
``ci95_high``), and the 2.5 % and 97.5 % quantiles of the realizations (``q025``,
``q975``: the 95 % range of a single realization). Flags (``diverged``, the claims,
``swarm_all_contained_final``) are averaged as 0/1: their mean is the share of
realizations where they hold.

Examples
--------
>>> import numpy as np
>>> import xarray as xr
>>> from fomas.sweep.stats import stats
>>> m = xr.Dataset({"swarm_x": (("simulation.q", "realization"), [[1.0, 2.0, 3.0], [4.0, 4.0, np.nan]])},
...                coords={"simulation.q": [0.8, 0.9], "realization": [0, 1, 2]})
>>> s = stats(m)
>>> s["swarm_x"].sel(stat="mean").values.tolist(), s["swarm_x"].sel(stat="n").values.tolist()
([2.0, 4.0], [3.0, 2.0])
>>> round(float(s["swarm_x"].sel(stat="ci95_high")[0]), 4)  # 2 + 4.303 * 1 / sqrt(3)
4.4841
"""  # noqa: E501

from __future__ import annotations

import csv
import io
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator
from scipy import stats as _st

__all__ = [
    "STATS",
    "figures",
    "format_summary",
    "realization_metrics",
    "stats",
    "summary_rows",
    "to_csv",
    "to_markdown",
]

#: The statistics of :func:`stats`, in order (the ``stat`` coordinate).
STATS = ("n", "mean", "std", "ci95_low", "ci95_high", "q025", "q975")

# the per-realization metrics the table and figures show, in this order
_HEADLINE = (
    "swarm_mean_final_error",
    "swarm_max_final_error",
    "swarm_max_error",
    "swarm_mean_iae",
    "swarm_mean_settling_time",
    "swarm_mean_error_curve_below_band_at",
    "swarm_events_total",
    "swarm_communication_saving",
    "swarm_min_inter_event_time",
    "swarm_mean_saturated_fraction",
    "swarm_total_control_effort",
    "swarm_max_final_hull_distance",
    "swarm_all_contained_final",
    "claim_abstract",
    "claim_section_5",
    "claim_table_2",
    "claim_table_1",
    "diverged",
)


def _grid_keys(ds: xr.Dataset) -> list[str]:
    return [d for d in ds.dims if d not in ("realization", "follower", "stat")]


def realization_metrics(ds: xr.Dataset, dim: str = "realization") -> list[str]:
    """The variables with one value per realization (no follower dim), headline first.

    These are the rows of the summary table and the panels of the figures.

    Parameters
    ----------
    ds : xarray.Dataset
        A sweep's metrics, or their :func:`stats`.
    dim : str, optional
        The dim a variable must have: ``"realization"`` in the metrics, ``"stat"`` in
        :func:`stats`.

    Returns
    -------
    list of str
        The names of the variables that have ``dim`` and no ``follower`` dim (``done``
        left out): the headline metrics first, in their fixed order, then the others
        sorted.

    Examples
    --------
    >>> import numpy as np
    >>> import xarray as xr
    >>> from fomas.sweep.stats import realization_metrics
    >>> m = xr.Dataset(
    ...     {"zeta": ("realization", [1.0, 2.0]),
    ...      "diverged": ("realization", [False, False]),
    ...      "swarm_max_error": ("realization", [0.5, 0.7]),
    ...      "max_error": (("realization", "follower"), np.ones((2, 3))),
    ...      "done": ("realization", [True, True])})
    >>> realization_metrics(m)
    ['swarm_max_error', 'diverged', 'zeta']
    """
    names = [
        str(n)
        for n, da in ds.data_vars.items()
        if dim in da.dims and "follower" not in da.dims and n != "done"
    ]
    head = [n for n in _HEADLINE if n in names]
    return head + sorted(n for n in names if n not in head)


def _stat_block(x: np.ndarray) -> np.ndarray:
    """The :data:`STATS` of ``x`` over its last axis (NaN ignored), stacked first."""
    x = np.asarray(x, dtype=float)
    ok = np.isfinite(x)
    n = ok.sum(axis=-1).astype(float)
    xs = np.where(ok, x, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(n > 0, xs.sum(axis=-1) / n, np.nan)
        dev = np.where(ok, x - mean[..., None], 0.0)
        var = np.where(n > 1, (dev * dev).sum(axis=-1) / (n - 1), np.nan)
        std = np.sqrt(var)
        tq = np.where(n > 1, _st.t.ppf(0.975, np.maximum(n - 1, 1)), np.nan)
        half = tq * std / np.sqrt(n)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN slices
        q = (
            np.nanquantile(x, [0.025, 0.975], axis=-1)
            if x.shape[-1]
            else np.full((2, *n.shape), np.nan)
        )
    return np.stack([n, mean, std, mean - half, mean + half, q[0], q[1]])


def stats(ds: xr.Dataset) -> xr.Dataset:
    """:data:`STATS` over ``realization`` of every metric, only where ``done`` (if given).

    For each metric and each point of its other dims, over the realizations where it
    is finite (and ``done``; integer counts of ``-1``, padding for a follower a grid
    point lacks, left out): ``n``, ``mean``, ``std`` (``ddof=1``), the 95 % confidence
    interval of the mean ``mean -+ t_{0.975, n-1} std / sqrt(n)`` (``ci95_low``,
    ``ci95_high``), and the 2.5 % and 97.5 % quantiles (``q025``, ``q975``). Booleans
    count as 0/1, so the mean of a flag is the share of realizations where it holds.
    A statistic that needs more values than there are is NaN (``std`` and the interval
    with ``n = 1``; everything but ``n`` with ``n = 0``).

    Parameters
    ----------
    ds : xarray.Dataset
        A sweep's metrics (``metrics`` of a :class:`~fomas.sweep.runner.SweepResult`,
        or :func:`fomas.analysis.per_realization_metrics`): variables with a
        ``realization`` dim, optionally ``done`` (bool) of the same dims. Variables
        without that dim are left out.

    Returns
    -------
    xarray.Dataset
        One float variable per metric, dims ``(stat, ...)``: a leading ``stat`` dim
        labelled :data:`STATS`, then the metric's dims other than ``realization``
        (grid keys, ``follower``). The coordinates and attributes of ``ds`` are kept.

    Examples
    --------
    >>> import numpy as np
    >>> import xarray as xr
    >>> from fomas.sweep.stats import stats
    >>> dims = ("simulation.q", "realization")
    >>> m = xr.Dataset(
    ...     {"swarm_max_error": (dims, [[1.0, 2.0, 3.0], [4.0, 5.0, 9.0]]),
    ...      "diverged": (dims, [[False, False, True], [False] * 3]),
    ...      "done": (dims, [[True] * 3, [True, True, False]])},
    ...     coords={"simulation.q": [0.8, 0.9], "realization": [0, 1, 2]})
    >>> s = stats(m)
    >>> dict(s["swarm_max_error"].sizes)
    {'stat': 7, 'simulation.q': 2}
    >>> s["swarm_max_error"].sel(stat=["n", "mean", "std"]).values.round(4).tolist()
    [[3.0, 2.0], [2.0, 4.5], [1.0, 0.7071]]
    >>> s["diverged"].sel(stat="mean").values.round(4).tolist()  # share diverged
    [0.3333, 0.0]
    """
    done = ds.get("done")
    out = {}
    for name, da in ds.data_vars.items():
        if name == "done" or "realization" not in da.dims:
            continue
        vals = da.astype(float)
        if done is not None:
            vals = vals.where(done)
        if np.issubdtype(da.dtype, np.integer):
            vals = vals.where(da != -1)  # -1: a count padded in (a follower this point lacks)
        vals = vals.transpose(..., "realization")
        block = _stat_block(vals.values)
        out[name] = (("stat", *vals.dims[:-1]), block)
    coords = {k: v for k, v in ds.coords.items() if k != "realization"}
    coords["stat"] = list(STATS)
    return xr.Dataset(out, coords=coords, attrs=dict(ds.attrs))


def _point_labels(st: xr.Dataset) -> list[tuple[int, dict[str, Any]]]:
    keys = _grid_keys(st)
    shape = [st.sizes[k] for k in keys]
    out = []
    for g, idx in enumerate(np.ndindex(*shape)):
        out.append((g, {k: st[k].values[i].item() for k, i in zip(keys, idx, strict=True)}))
    return out


def summary_rows(st: xr.Dataset) -> list[dict[str, Any]]:
    """One row per grid point and per-realization metric: grid values, metric, stats.

    Parameters
    ----------
    st : xarray.Dataset
        The statistics of a sweep's metrics (:func:`stats`).

    Returns
    -------
    list of dict
        In grid-point order, then in the order of :func:`realization_metrics`: each row
        holds ``grid_point`` (int), the grid point's value of every grid key, ``metric``
        (the variable's name), and the :data:`STATS` as floats (``n`` as an int; NaN
        where a statistic does not exist).

    Examples
    --------
    >>> import numpy as np
    >>> import xarray as xr
    >>> from fomas.sweep.stats import stats, summary_rows
    >>> m = xr.Dataset(
    ...     {"swarm_max_error": (("simulation.q", "realization"), [[1.0, 2.0, 3.0], [4.0] * 3])},
    ...     coords={"simulation.q": [0.8, 0.9], "realization": [0, 1, 2]})
    >>> rows = summary_rows(stats(m))
    >>> [(r["grid_point"], r["simulation.q"], r["metric"], r["n"], r["mean"]) for r in rows]
    [(0, 0.8, 'swarm_max_error', 3, 2.0), (1, 0.9, 'swarm_max_error', 3, 4.0)]
    """
    keys = _grid_keys(st)
    rows = []
    names = realization_metrics(st, "stat")
    for g, labels in _point_labels(st):
        sel = dict(zip(keys, np.unravel_index(g, [st.sizes[k] for k in keys]), strict=True))
        for name in names:
            vals = st[name].isel(sel).values
            row = {"grid_point": g, **labels, "metric": name}
            row.update({s: float(v) for s, v in zip(STATS, vals, strict=True)})
            row["n"] = int(row["n"])
            rows.append(row)
    return rows


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return "—" if not np.isfinite(v) else f"{v:.4g}"
    return str(v)


def format_summary(st: xr.Dataset, runs: int | None = None) -> str:
    """The summary table for the terminal: one block per grid point.

    Each block is headed by the grid point's values, then one line per metric of
    :func:`summary_rows`: ``n``, mean, standard deviation, the 95 % confidence interval
    of the mean and the 2.5-97.5 % range of the realizations, with four significant
    digits ("—" where a statistic does not exist).

    Parameters
    ----------
    st : xarray.Dataset
        The statistics of a sweep's metrics (:func:`stats`).
    runs : int or None, optional
        Realizations per grid point, added to each block's heading when given.

    Returns
    -------
    str
        The table, lines joined by newlines (no final newline).

    Examples
    --------
    >>> import xarray as xr
    >>> from fomas.sweep.stats import format_summary, stats
    >>> m = xr.Dataset({"swarm_max_error": ("realization", [1.0, 2.0, 3.0])},
    ...                coords={"realization": [0, 1, 2]})
    >>> print(format_summary(stats(m), runs=3))  # doctest: +NORMALIZE_WHITESPACE
    grid point 0: the scenario (3 runs)
      metric              n        mean         std           95% CI of mean          2.5-97.5% range
      swarm_max_error     3           2           1         [-0.4841, 4.484]             [1.05, 2.95]
    """  # noqa: E501
    rows = summary_rows(st)
    keys = _grid_keys(st)
    heads = ("metric", "n", "mean", "std", "95% CI of mean", "2.5-97.5% range")
    width = max([len(h) for h in heads[:1]] + [len(r["metric"]) for r in rows] or [6])
    lines = []
    last = None
    for r in rows:
        if r["grid_point"] != last:
            last = r["grid_point"]
            where = ", ".join(f"{k} = {r[k]}" for k in keys) or "the scenario"
            lines.append(f"grid point {last}: {where}" + (f" ({runs} runs)" if runs else ""))
            lines.append(
                f"  {heads[0]:<{width}} {heads[1]:>5} {heads[2]:>11} {heads[3]:>11}"
                f"  {heads[4]:>23}  {heads[5]:>23}"
            )
        ci = f"[{_fmt(r['ci95_low'])}, {_fmt(r['ci95_high'])}]"
        qr = f"[{_fmt(r['q025'])}, {_fmt(r['q975'])}]"
        lines.append(
            f"  {r['metric']:<{width}} {r['n']:>5} {_fmt(r['mean']):>11} {_fmt(r['std']):>11}"
            f"  {ci:>23}  {qr:>23}"
        )
    return "\n".join(lines)


def to_csv(st: xr.Dataset) -> str:
    """The rows of :func:`summary_rows` as CSV text (full precision, empty for NaN).

    What the sweep writes as ``summary.csv``.

    Parameters
    ----------
    st : xarray.Dataset
        The statistics of a sweep's metrics (:func:`stats`).

    Returns
    -------
    str
        A header (``grid_point``, the grid keys, ``metric`` and the :data:`STATS`), then
        one line per row, each line ended by a newline.

    Examples
    --------
    >>> import numpy as np
    >>> import xarray as xr
    >>> from fomas.sweep.stats import stats, to_csv
    >>> m = xr.Dataset(
    ...     {"swarm_max_error": (("simulation.q", "realization"), [[1.0, 3.0], [2.0, np.nan]])},
    ...     coords={"simulation.q": [0.8, 0.9], "realization": [0, 1]})
    >>> lines = to_csv(stats(m)).splitlines()
    >>> print(lines[0])
    grid_point,simulation.q,metric,n,mean,std,ci95_low,ci95_high,q025,q975
    >>> lines[1].split(",")[:6]
    ['0', '0.8', 'swarm_max_error', '2', '2.0', '1.4142135623730951']
    >>> print(lines[2])
    1,0.9,swarm_max_error,1,2.0,,,,2.0,2.0
    """
    rows = summary_rows(st)
    cols = ["grid_point", *_grid_keys(st), "metric", *STATS]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in rows:
        w.writerow(
            ["" if isinstance(r[c], float) and not np.isfinite(r[c]) else r[c] for c in cols]
        )
    return buf.getvalue()


def to_markdown(st: xr.Dataset) -> str:
    """The rows of :func:`summary_rows` as a Markdown table ("—" for NaN).

    What the sweep writes as ``summary.md``; numbers have four significant digits.

    Parameters
    ----------
    st : xarray.Dataset
        The statistics of a sweep's metrics (:func:`stats`).

    Returns
    -------
    str
        The table: a header (the grid keys, ``metric`` and the :data:`STATS`), the
        separator line, one line per row, and a final newline.

    Examples
    --------
    >>> import numpy as np
    >>> import xarray as xr
    >>> from fomas.sweep.stats import stats, to_markdown
    >>> m = xr.Dataset(
    ...     {"swarm_max_error": (("simulation.q", "realization"), [[1.0, 3.0], [2.0, np.nan]])},
    ...     coords={"simulation.q": [0.8, 0.9], "realization": [0, 1]})
    >>> print(to_markdown(stats(m)), end="")
    | simulation.q | metric | n | mean | std | ci95_low | ci95_high | q025 | q975 |
    |---|---|---|---|---|---|---|---|---|
    | 0.8 | swarm_max_error | 2 | 2 | 1.414 | -10.71 | 14.71 | 1.05 | 2.95 |
    | 0.9 | swarm_max_error | 1 | 2 | — | — | — | 2 | 2 |
    """
    rows = summary_rows(st)
    keys = _grid_keys(st)
    cols = [*keys, "metric", "n", "mean", "std", "ci95_low", "ci95_high", "q025", "q975"]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        lines.append("| " + " | ".join(_fmt(r[c]) for c in cols) + " |")
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------- figures

_LABELS = {
    "swarm_mean_final_error": "mean final |e|",
    "swarm_max_final_error": "max final |e|",
    "swarm_max_error": "max |e|",
    "swarm_mean_iae": "mean IAE [s]",
    "swarm_mean_settling_time": "mean settling [s]",
    "swarm_mean_error_curve_below_band_at": "mean |e| in band from [s]",
    "swarm_events_total": "events",
    "swarm_communication_saving": "comm. saving",
    "swarm_min_inter_event_time": "min inter-event [s]",
    "swarm_median_inter_event_time": "median inter-event [s]",
    "swarm_mean_saturated_fraction": "saturated fraction",
    "swarm_total_control_effort": "control effort",
    "swarm_max_final_hull_distance": "max final hull dist.",
    "swarm_all_contained_final": "share all contained",
    "claim_abstract": "share: abstract claim",
    "claim_section_5": "share: contained claim",
    "claim_table_2": "share: settled claim",
    "claim_table_1": "share: saving claim",
    "swarm_late_max_error": "max |e|, 2nd half",
    "swarm_settling_time_all_2pct": "all in 2 % from [s]",
    "swarm_settling_time_all_5pct": "all in 5 % from [s]",
    "diverged": "share diverged",
}
_MAX_LINES = 8


def _label(name: str) -> str:
    return _LABELS.get(name, name.removeprefix("swarm_").replace("_", " "))


def _save(fig: Figure, path: Path) -> Path:
    from fomas.files import atomic_write as _atomic_write

    _atomic_write(path, lambda p: fig.savefig(p, format="png", dpi=150))
    return path


def _style(ax: Axes, xlabel: str, ylabel: str) -> None:
    ax.set_xlabel(xlabel, fontsize=8)
    ax.set_ylabel(ylabel, fontsize=8)
    ax.tick_params(labelsize=7)
    ax.grid(True, alpha=0.3, linewidth=0.5)


def _vs_key(st: xr.Dataset, key: str, names: list[str]) -> Figure:
    """Each metric's mean against ``key`` with its 95 % CI band, a line per other point."""
    others = [k for k in _grid_keys(st) if k != key]
    n_lines = int(np.prod([st.sizes[k] for k in others])) if others else 1
    coord = st[key].values
    numeric = coord.dtype.kind in "iuf"
    x = coord.astype(float) if numeric else np.arange(coord.size)
    ncol = 4 if len(names) > 6 else min(3, len(names))
    nrow = -(-len(names) // ncol)
    fig = Figure(figsize=(1.9 * ncol + 0.4, 1.55 * nrow + 0.6), layout="constrained")
    axes = fig.subplots(nrow, ncol, squeeze=False)
    cmap = [f"C{i}" for i in range(10)]
    for ax, name in zip(axes.flat, names, strict=False):
        da = st[name].transpose("stat", key, *others)
        mean, lo, hi = (
            da.sel(stat=s).values.reshape(coord.size, -1) for s in ("mean", "ci95_low", "ci95_high")
        )
        if n_lines > _MAX_LINES:
            mean, lo, hi = (np.nanmean(a, axis=1, keepdims=True) for a in (mean, lo, hi))
        for j in range(mean.shape[1]):
            c = cmap[j % 10]
            ax.plot(x, mean[:, j], "o-", color=c, markersize=3, linewidth=1)
            ax.fill_between(x, lo[:, j], hi[:, j], color=c, alpha=0.2, linewidth=0)
        if not numeric:
            ax.set_xticks(x, [str(v) for v in coord], rotation=30, fontsize=6)
        elif x.size <= 8:
            ax.set_xticks(x)
        if not np.isfinite(mean).any():
            ax.text(
                0.5,
                0.5,
                "no finite value",
                ha="center",
                va="center",
                fontsize=7,
                transform=ax.transAxes,
                color="0.4",
            )
            ax.set_yticks([])
        if x.size > 1:
            pad = 0.05 * (x.max() - x.min())
            ax.set_xlim(x.min() - pad, x.max() + pad)
        _style(ax, key, _label(name))
    for ax in list(axes.flat)[len(names) :]:
        ax.set_visible(False)
    title = f"mean and 95 % CI of the mean against {key}"
    if others and n_lines <= _MAX_LINES:
        shape = [st.sizes[k] for k in others]
        labels = [
            ", ".join(f"{k}={st[k].values[i]}" for k, i in zip(others, idx, strict=True))
            for idx in np.ndindex(*shape)
        ]
        handles = [
            fig.axes[0].plot([], [], "o-", color=cmap[j % 10], markersize=3)[0]
            for j in range(len(labels))
        ]
        fig.legend(
            handles, labels, loc="outside lower center", ncol=min(4, len(labels)), fontsize=7
        )
    elif others:
        title += f" (averaged over {', '.join(others)})"
    fig.suptitle(title, fontsize=9)
    return fig


def _hist(m: xr.Dataset, name: str, xlabel: str, per_follower: bool) -> Figure | None:
    if name not in m:
        return None
    keys = _grid_keys(m)
    da = m[name].astype(float)
    present = xr.ones_like(da, dtype=bool)
    if "done" in m:
        present = present & m["done"]
    if per_follower and "max_error" in m:
        present = present & np.isfinite(m["max_error"])  # padded followers are NaN
    shape = [m.sizes[k] for k in keys]
    G = int(np.prod(shape)) if keys else 1
    vals = np.asarray(da.transpose(*keys, ...).values).reshape(G, -1)
    keep = np.asarray(present.transpose(*keys, ...).values).reshape(G, -1)
    never = int(np.sum(keep & ~np.isfinite(vals)))
    vals = np.where(keep & np.isfinite(vals), vals, np.nan)
    finite = vals[np.isfinite(vals)]
    who = "follower-realizations" if per_follower else "realizations"
    fig = Figure(figsize=(3.5, 2.6), layout="constrained")
    ax = fig.subplots()
    _style(ax, xlabel, who)
    if never:
        what = "never settled" if per_follower else "without a value"
        ax.set_title(f"{never} {who} {what} (not shown)", fontsize=7)
    if finite.size == 0:
        ax.text(0.5, 0.5, "no finite values", ha="center", va="center", transform=ax.transAxes)
        return fig
    lo, hi = float(finite.min()), float(finite.max())
    if hi <= lo:
        edges = np.array([lo - 0.5, lo + 0.5]) if lo == 0 else np.array([lo * 0.99, lo * 1.01])
    elif name == "swarm_events_total":
        edges = np.histogram_bin_edges(finite, bins=min(30, int(hi - lo) + 1))
    else:
        edges = np.histogram_bin_edges(finite, bins=30)
    groups: list[int | None] = list(range(G)) if 1 < G <= 6 else [None]
    for j, g in enumerate(groups):
        v = vals[g] if g is not None else vals.reshape(-1)
        label = None
        if g is not None:
            idx = np.unravel_index(g, shape)
            label = ", ".join(f"{k}={m[k].values[i]}" for k, i in zip(keys, idx, strict=True))
        ax.hist(v[np.isfinite(v)], bins=edges, histtype="step", color=f"C{j}", label=label)
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    if groups != [None]:
        ax.legend(fontsize=6)
    return fig


def figures(m: xr.Dataset, st: xr.Dataset, out: str | Path) -> list[Path]:
    """Write the sweep's figures to ``out``; returns the paths.

    ``vs_{key}.png`` per grid key, dots replaced by ``_`` (each per-realization
    metric's mean against the key with the 95 % CI band of the mean, a line per
    combination of the other keys, or their average beyond eight),
    ``settling_time_distribution.png`` (per-follower settling times of every
    realization, where ``m`` has ``settling_time``) and ``events_distribution.png``
    (events per realization, where ``m`` has ``swarm_events_total``), a histogram per
    grid point up to six, else pooled. Files are PNG at 150 dpi, written atomically.

    Parameters
    ----------
    m : xarray.Dataset
        A sweep's metrics (their ``done`` respected where present).
    st : xarray.Dataset
        Their statistics (:func:`stats`).
    out : str or pathlib.Path
        The folder to write to (created if needed).

    Returns
    -------
    list of pathlib.Path
        The files written, in the order above.

    Examples
    --------
    >>> import tempfile
    >>> import xarray as xr
    >>> from fomas.sweep.stats import figures, stats
    >>> m = xr.Dataset(
    ...     {"swarm_events_total": (("simulation.q", "realization"), [[3, 5], [4, 4]])},
    ...     coords={"simulation.q": [0.8, 0.9], "realization": [0, 1]})
    >>> with tempfile.TemporaryDirectory() as out:
    ...     [p.name for p in figures(m, stats(m), out)]
    ['vs_simulation_q.png', 'events_distribution.png']
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    names = realization_metrics(st, "stat")
    for key in _grid_keys(st):
        fig = _vs_key(st, key, names)
        safe = key.replace(".", "_")
        paths.append(_save(fig, out / f"vs_{safe}.png"))
    for name, label, pf, fname in (
        ("settling_time", "settling time [s]", True, "settling_time_distribution.png"),
        ("swarm_events_total", "events per realization", False, "events_distribution.png"),
    ):
        fig = _hist(m, name, label, pf)
        if fig is not None:
            paths.append(_save(fig, out / fname))
    return paths
