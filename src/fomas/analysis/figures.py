"""Figures of a containment run, like the paper's: trajectories and hull, errors, control.

:func:`make_figures` writes one PNG per figure of :data:`FIGURES` whose data the
dataset holds (see :mod:`fomas.analysis.metrics` for the dataset) and returns the
paths. Figures are drawn with matplotlib's object-oriented :class:`~matplotlib.figure.Figure`
API (no pyplot state), so they can be made from several threads and leak nothing.
Sizes suit a journal column: 3.5 in wide.

Examples
--------
>>> import tempfile
>>> import numpy as np
>>> import xarray as xr
>>> from fomas.analysis import make_figures
>>> t = np.linspace(0.0, 5.0, 101)
>>> e = np.exp(-t)[:, None, None] * np.ones((1, 3, 1))
>>> ds = xr.Dataset({"e": (("time", "follower", "state"), e)}, coords={"time": t})
>>> with tempfile.TemporaryDirectory() as out:
...     [p.name for p in make_figures(ds, out)]
['containment_error.png']
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import FancyArrowPatch, Patch, Polygon
from matplotlib.ticker import MaxNLocator

from fomas._checks import positive_float
from fomas._figure_process import figure_workers
from fomas.analysis._frame import Frame
from fomas.errors import InputError
from fomas.network.hull import hull_distance as _distance_to_hull

if TYPE_CHECKING:  # (xarray stays out of the figure process: it draws from a Frame)
    import xarray as xr

__all__ = ["FIGURES", "compare_errors", "make_figures"]

#: The figures :func:`make_figures` can draw, in order (file name without ``.png``).
FIGURES = (
    "trajectories_2d",
    "trajectories_3d",
    "containment_error",
    "sliding_surface",
    "control",
    "graph",
    "events",
    "spacing",
    "hull_distance",
)

WIDTH = 3.5  # in, one journal column
HEIGHT = 2.6
FS_LABEL = 8
FS_TICK = 7
FS_LEGEND = 7
HULL_COLOR = "tab:blue"
LEADER_COLOR = "0.15"
BAND_COLOR = "tab:red"
GRAPH_MAX_ARROWS = 400  # more edges: drawn as plain lines
RASTER_MAX_EVENTS = 20_000  # more events: the raster is drawn as an event-rate image


# ---------------------------------------------------------------------- data access


class _Data:
    """One realization of a run, with the variables a figure may need (None if absent)."""

    def __init__(self, ds: xr.Dataset | Frame, band: float) -> None:
        self.ds = ds if isinstance(ds, Frame) else Frame.of(ds)
        self.band = band
        self.t = np.asarray(self.ds.values("time"), dtype=float)
        self.attrs = self.ds.attrs
        pos = self.attrs.get("position_index")
        self.pos = None if pos is None else [int(i) for i in np.atleast_1d(pos)]

    def get(self, name: str, dims: tuple[str, ...]) -> np.ndarray | None:
        if name not in self.ds:
            return None
        have = self.ds.dims(name)
        if set(have) != set(dims):
            raise InputError(f"`{name}` must have dims {dims}, got {have}")
        return np.asarray(self.ds.values(name, dims), dtype=float)

    def ids(self, dim: str, n: int) -> np.ndarray:
        return np.asarray(self.ds.values(dim)) if dim in self.ds.coords else np.arange(n)

    def error_norms(self) -> np.ndarray | None:
        dims = ("time", "follower", "state")
        e = self.get("e", dims)
        if e is None:
            x, ref = self.get("x", dims), self.get("ref", dims)
            if x is None or ref is None:
                return None
            e = x - ref
        return np.sqrt(np.sum(e * e, axis=-1))

    def limits(self, name: str, m: int) -> np.ndarray | None:
        if name not in self.attrs:
            return None
        try:
            return np.broadcast_to(np.asarray(self.attrs[name], dtype=float), (m,))
        except (TypeError, ValueError):
            raise InputError(
                f"attribute `{name}` must be a number or one number per input ({m}), "
                f"got {self.attrs[name]!r}"
            ) from None


# ---------------------------------------------------------------------- style helpers


def _figure(width: float = WIDTH, height: float = HEIGHT) -> Figure:
    fig = Figure(figsize=(width, height), layout="constrained")
    fig.get_layout_engine().set(w_pad=0.06, h_pad=0.04)  # room for the last tick label
    return fig


def _style(ax: Axes, xlabel: str | None = None, ylabel: str | None = None) -> None:
    ax.tick_params(labelsize=FS_TICK, width=0.6, length=2.5)
    for side in ax.spines.values():
        side.set_linewidth(0.6)
    ax.grid(True, linewidth=0.3, alpha=0.4)
    if xlabel:
        ax.set_xlabel(xlabel, fontsize=FS_LABEL)
    if ylabel:
        ax.set_ylabel(ylabel, fontsize=FS_LABEL)


def _legend_top(
    fig: Figure, handles: list[Any], ncols: int | None = None, title: str | None = None
) -> None:
    fig.legend(
        handles=handles,
        title=title,
        title_fontsize=FS_LEGEND,
        loc="outside upper center",
        ncols=ncols or min(len(handles), 4),
        fontsize=FS_LEGEND,
        frameon=False,
        handlelength=1.8,
        columnspacing=1.2,
        borderaxespad=0.2,
    )


def _colors(n: int) -> list[Any]:
    if n <= 10:
        cmap = colormaps["tab10"]
        return [cmap(i) for i in range(n)]
    cmap = colormaps["viridis"]
    return [cmap(v) for v in np.linspace(0.0, 0.92, n)]


def _last_finite(arr: np.ndarray) -> int | None:
    """Index of the last time (axis 0) at which ``arr`` is finite everywhere."""
    ok = np.all(np.isfinite(arr.reshape(arr.shape[0], -1)), axis=1)
    idx = np.flatnonzero(ok)
    return int(idx[-1]) if idx.size else None


def _time_axis(ax: Axes, t: np.ndarray) -> None:
    if t.size > 1:
        ax.set_xlim(t[0], t[-1])


# ---------------------------------------------------------------------- hulls


def _rank(P: np.ndarray) -> tuple[int, np.ndarray, np.ndarray]:
    """Affine rank of points ``P``, their centre and principal directions."""
    c = P.mean(axis=0)
    _, sv, vt = np.linalg.svd(P - c, full_matrices=False)
    scale = max(float(sv[0]) if sv.size else 0.0, 1e-300)
    rank = int(np.sum(sv > 1e-9 * scale)) if sv.size and sv[0] > 0 else 0
    return rank, c, vt


def _segment(P: np.ndarray, c: np.ndarray, direction: np.ndarray) -> np.ndarray:
    s = (P - c) @ direction
    return np.stack([P[np.argmin(s)], P[np.argmax(s)]])


def _hull_2d(P: np.ndarray) -> np.ndarray:
    """The vertices of the convex hull of distinct 2-D points ``P`` of affine rank 2
    (indices into ``P``), counterclockwise, points on an edge left out: qhull's
    ``ConvexHull(P).vertices`` up to where the cycle starts (which draws the same
    polygon), by Andrew's monotone chain, without scipy.spatial's import (a third of a
    second of the figure process's start)."""
    x, y = P[:, 0], P[:, 1]

    def chain(order: np.ndarray) -> list[int]:
        out: list[int] = []
        for k in order:
            while len(out) >= 2:
                a, b = out[-2], out[-1]
                ux, uy, vx, vy = x[b] - x[a], y[b] - y[a], x[k] - x[a], y[k] - y[a]
                # a left turn, beyond rounding (qhull's points on an edge are not vertices)
                if ux * vy - uy * vx > 1e-12 * math.hypot(ux, uy) * math.hypot(vx, vy):
                    break
                out.pop()  # b is inside, or on the edge from a to k
            out.append(int(k))
        return out

    order = np.lexsort((y, x))
    return np.array(chain(order)[:-1] + chain(order[::-1])[:-1])


def _draw_hull_2d(ax: Axes, P: np.ndarray) -> Any:
    """Shade the convex hull of 2-D points (a polygon, segment or marker); return a handle."""
    P = np.unique(P, axis=0)
    rank, c, vt = _rank(P)
    if rank == 0:
        ax.plot(*P[0], "s", ms=9, color=HULL_COLOR, alpha=0.3, zorder=0)
    elif rank == 1:
        seg = _segment(P, c, vt[0])
        ax.plot(
            seg[:, 0],
            seg[:, 1],
            "-",
            lw=5,
            color=HULL_COLOR,
            alpha=0.25,
            solid_capstyle="round",
            zorder=0,
        )
    else:
        ax.add_patch(
            Polygon(
                P[_hull_2d(P)],
                closed=True,
                facecolor=HULL_COLOR,
                alpha=0.15,
                edgecolor=HULL_COLOR,
                linewidth=0.8,
                zorder=0,
            )
        )
    return Patch(facecolor=HULL_COLOR, alpha=0.25, edgecolor=HULL_COLOR, label="final hull")


def _draw_hull_3d(ax: Any, P: np.ndarray) -> Any:
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    P = np.unique(P, axis=0)
    rank, c, vt = _rank(P)
    style = {"facecolor": HULL_COLOR, "alpha": 0.12, "edgecolor": HULL_COLOR, "linewidth": 0.4}
    if rank == 0:
        ax.plot(*P[0][:, None], "s", ms=9, color=HULL_COLOR, alpha=0.3)
    elif rank == 1:
        seg = _segment(P, c, vt[0])
        ax.plot(seg[:, 0], seg[:, 1], seg[:, 2], "-", lw=5, color=HULL_COLOR, alpha=0.25)
    elif rank == 2:  # flat: the 2-D hull in its plane
        uv = (P - c) @ vt[:2].T
        ax.add_collection3d(Poly3DCollection([P[_hull_2d(uv)]], **style))
    else:
        from scipy.spatial import ConvexHull

        hull = ConvexHull(P)
        ax.add_collection3d(Poly3DCollection(list(P[hull.simplices]), **style))
    return Patch(facecolor=HULL_COLOR, alpha=0.25, edgecolor=HULL_COLOR, label="final hull")


def _trajectory_handles(hull_handle: Any, with_leaders: bool) -> list[Any]:
    handles = [Line2D([], [], color="0.45", lw=1.0, label="followers")]
    if with_leaders:
        handles.append(Line2D([], [], color=LEADER_COLOR, lw=0.9, ls="--", label="leaders"))
    handles += [
        Line2D([], [], ls="none", marker="o", mfc="none", mec="0.3", ms=4, label="start"),
        Line2D([], [], ls="none", marker="*", color="0.3", ms=6, label="end"),
    ]
    if hull_handle is not None:
        handles.append(hull_handle)
    return handles


# ---------------------------------------------------------------------- the figures


def _trajectories_2d(d: _Data) -> Figure | None:
    x = d.get("x", ("time", "follower", "state"))
    if x is None or d.pos is None:
        return None
    xL = d.get("xL", ("time", "leader", "state"))
    n = x.shape[-1]
    fig = _figure(WIDTH, 3.0)
    ax = fig.add_subplot()
    if len(d.pos) >= 2:
        cols, labels, equal = d.pos[:2], ("x [m]", "y [m]"), True
    elif n >= 2:
        other = next(i for i in range(n) if i != d.pos[0])
        vel = "velocity [m/s]" if n == 2 else f"state {other}"
        cols, labels, equal = [d.pos[0], other], ("position [m]", vel), False
    else:  # one state: position against time, the hull an interval
        return _positions_1d(d, x, xL)
    colors = _colors(x.shape[1])
    if xL is not None:
        for j in range(xL.shape[1]):
            ax.plot(xL[:, j, cols[0]], xL[:, j, cols[1]], "--", color=LEADER_COLOR, lw=0.8)
            ax.plot(*xL[0, j, cols], "s", mfc="none", mec=LEADER_COLOR, ms=4, mew=0.7)
        k = _last_finite(xL)
        hull = None
        if k is not None:
            ax.plot(xL[k, :, cols[0]], xL[k, :, cols[1]], "s", color=LEADER_COLOR, ms=4)
            hull = _draw_hull_2d(ax, xL[k][:, cols])
    for i, c in enumerate(colors):
        ax.plot(x[:, i, cols[0]], x[:, i, cols[1]], "-", color=c, lw=0.9)
        ax.plot(*x[0, i, cols], "o", mfc="none", mec=c, ms=4, mew=0.8)
        k = _last_finite(x[:, i])
        if k is not None:
            ax.plot(*x[k, i, cols], "*", color=c, ms=6)
    _style(ax, *labels)
    if equal:
        ax.set_aspect("equal", adjustable="datalim")
    _legend_top(fig, _trajectory_handles(hull if xL is not None else None, xL is not None), 3)
    return fig


def _positions_1d(d: _Data, x: np.ndarray, xL: np.ndarray | None) -> Figure:
    fig = _figure(WIDTH, 3.0)
    ax = fig.add_subplot()
    p = d.pos[0] if d.pos else 0
    handles = []
    if xL is not None:
        ax.fill_between(
            d.t,
            np.min(xL[:, :, p], axis=1),
            np.max(xL[:, :, p], axis=1),
            color=HULL_COLOR,
            alpha=0.15,
            lw=0,
        )
        for j in range(xL.shape[1]):
            ax.plot(d.t, xL[:, j, p], "--", color=LEADER_COLOR, lw=0.8)
        handles = [
            Line2D([], [], color=LEADER_COLOR, lw=0.9, ls="--", label="leaders"),
            Patch(facecolor=HULL_COLOR, alpha=0.25, label="hull"),
        ]
    for i, c in enumerate(_colors(x.shape[1])):
        ax.plot(d.t, x[:, i, p], "-", color=c, lw=0.9)
    _style(ax, "time [s]", "position [m]")
    _time_axis(ax, d.t)
    _legend_top(fig, [Line2D([], [], color="0.45", lw=1.0, label="followers"), *handles], 3)
    return fig


def _trajectories_3d(d: _Data) -> Figure | None:
    x = d.get("x", ("time", "follower", "state"))
    if x is None or d.pos is None or len(d.pos) != 3:
        return None
    xL = d.get("xL", ("time", "leader", "state"))
    cols = d.pos
    fig = _figure(WIDTH, 3.4)
    ax = fig.add_subplot(projection="3d")
    hull = None
    if xL is not None:
        for j in range(xL.shape[1]):
            ax.plot(*(xL[:, j, c] for c in cols), "--", color=LEADER_COLOR, lw=0.7)
        k = _last_finite(xL)
        if k is not None:
            ax.plot(*(xL[k, :, c] for c in cols), "s", color=LEADER_COLOR, ms=3.5, ls="none")
            hull = _draw_hull_3d(ax, xL[k][:, cols])
    for i, c in enumerate(_colors(x.shape[1])):
        ax.plot(*(x[:, i, s] for s in cols), "-", color=c, lw=0.8)
        ax.plot(*(x[:1, i, s] for s in cols), "o", mfc="none", mec=c, ms=3.5, mew=0.7)
        k = _last_finite(x[:, i])
        if k is not None:
            ax.plot(*(x[k : k + 1, i, s] for s in cols), "*", color=c, ms=5)
    ax.tick_params(labelsize=FS_TICK - 1, pad=0)
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.set_major_locator(MaxNLocator(nbins=4))
    for name, setter in zip("xyz", (ax.set_xlabel, ax.set_ylabel, ax.set_zlabel), strict=True):
        setter(f"{name} [m]", fontsize=FS_LABEL, labelpad=-3)
    ax.set_box_aspect(None, zoom=0.92)
    _legend_top(fig, _trajectory_handles(hull, xL is not None), 3)
    return fig


def _containment_error(d: _Data) -> Figure | None:
    norms = d.error_norms()
    if norms is None:
        return None
    fig = _figure()
    ax = fig.add_subplot()
    for i, c in enumerate(_colors(norms.shape[1])):
        ax.plot(d.t, norms[:, i], color=c, lw=0.6, alpha=0.75)
    mean = norms.mean(axis=1)
    ax.plot(d.t, mean, color="black", lw=1.6)
    ax.axhline(d.band, color=BAND_COLOR, ls="--", lw=0.9)
    pos = norms[np.isfinite(norms) & (norms > 0)]
    if pos.size and pos.max() / pos.min() > 100.0:
        ax.set_yscale("log")
        ax.set_ylim(max(pos.min(), pos.max() * 1e-9) / 2, pos.max() * 2)
    _style(ax, "time [s]", r"containment error $\|e_i(t)\|$")
    _time_axis(ax, d.t)
    _legend_top(
        fig,
        [
            Line2D([], [], color="0.45", lw=0.7, label="followers"),
            Line2D([], [], color="black", lw=1.6, label="swarm mean"),
            Line2D([], [], color=BAND_COLOR, ls="--", lw=0.9, label=f"band {d.band:g}"),
        ],
    )
    return fig


def _sliding_surface(d: _Data) -> Figure | None:
    s = d.get("s", ("time", "follower", "input"))
    if s is None:
        return None
    fig = _figure()
    ax = fig.add_subplot()
    ax.axhline(0.0, color="0.5", lw=0.5)
    for i, c in enumerate(_colors(s.shape[1])):
        ax.plot(d.t, s[:, i, 0], color=c, lw=0.7)
    channel = "" if s.shape[-1] == 1 else " (input 0)"
    _style(ax, "time [s]", f"sliding surface $s_i(t)${channel}")
    _time_axis(ax, d.t)
    return fig


def _control(d: _Data, n_show: int = 3) -> Figure | None:
    u_raw = d.get("u_raw", ("time", "follower", "input"))
    u_sat = d.get("u_sat", ("time", "follower", "input"))
    if u_raw is None and u_sat is None:
        return None
    ref = u_raw if u_raw is not None else u_sat
    n_f, m = ref.shape[1], ref.shape[2]
    ids = d.ids("follower", n_f)
    show = list(range(min(n_show, n_f)))
    lo, hi = d.limits("u_min", m), d.limits("u_max", m)
    fig = _figure(WIDTH, 0.95 * len(show) + 0.9)
    axes = fig.subplots(len(show), 1, sharex=True, squeeze=False)[:, 0]
    for ax, i in zip(axes, show, strict=True):
        if u_raw is not None:
            ax.plot(d.t, u_raw[:, i, 0], color="0.55", lw=0.7)
        if u_sat is not None:
            ax.plot(d.t, u_sat[:, i, 0], color="tab:blue", lw=1.0)
        for lim in (lo, hi):
            if lim is not None and np.isfinite(lim[0]):
                ax.axhline(lim[0], color=BAND_COLOR, ls="--", lw=0.8)
        _style(ax, None, f"$u$, follower {ids[i]}")
        ax.yaxis.label.set_size(FS_LABEL - 1)
        _time_axis(ax, d.t)
    axes[-1].set_xlabel("time [s]", fontsize=FS_LABEL)
    fig.align_ylabels(axes)
    handles = []
    if u_raw is not None:
        handles.append(Line2D([], [], color="0.55", lw=0.8, label="raw $u$"))
    if u_sat is not None:
        handles.append(Line2D([], [], color="tab:blue", lw=1.0, label="saturated, delayed"))
    if lo is not None or hi is not None:
        handles.append(Line2D([], [], color=BAND_COLOR, ls="--", lw=0.8, label="limits"))
    _legend_top(fig, handles, 3, title=None if m == 1 else "input channel 0")
    return fig


def _graph_edges(ax, ff, lf, pf, pl, size_f: float, size_l: float) -> None:
    """The follower links ``ff`` and pinning links ``lf`` (pairs ``(j, i)``: ``j -> i``)."""
    if len(ff) + len(lf) > GRAPH_MAX_ARROWS:
        # too many arrows to draw one by one: straight lines, direction omitted
        for pairs, src, color in ((ff, pf, "0.35"), (lf, pl, "tab:orange")):
            segs = [(src[j], pf[i]) for j, i in pairs]
            ax.add_collection(LineCollection(segs, colors=color, lw=0.3, alpha=0.5, zorder=1))
        ax.set_title(
            f"{len(ff) + len(lf)} edges, directions omitted", fontsize=FS_LEGEND, color="0.3"
        )
        return
    arrow = {"arrowstyle": "-|>", "mutation_scale": 6, "lw": 0.6, "zorder": 1}
    for pairs, src, rad, shrink, color in (
        (ff, pf, 0.15, size_f, "0.35"),
        (lf, pl, 0.08, size_l, "tab:orange"),
    ):
        for j, i in pairs:  # edge j -> i
            ax.add_patch(
                FancyArrowPatch(
                    src[j],
                    pf[i],
                    connectionstyle=f"arc3,rad={rad}",
                    shrinkA=shrink / 2 + 0.5,
                    shrinkB=size_f / 2 + 0.5,
                    color=color,
                    **arrow,
                )
            )


def _graph_nodes(ax, pf, pl, size_f: float, size_l: float, f_ids, l_ids) -> None:
    """Followers as circles, leaders as squares, labelled when there is room."""
    style = {"ls": "none", "zorder": 2}
    ax.plot(pf[:, 0], pf[:, 1], "o", ms=size_f, mfc="white", mec="tab:blue", mew=0.9, **style)
    if len(pl):
        ax.plot(
            pl[:, 0], pl[:, 1], "s", ms=size_l, mfc="tab:orange", mec=LEADER_COLOR, mew=0.7,
            **style,
        )  # fmt: skip
    if size_f >= 7:
        fs = 5.5 if max(len(str(i)) for i in f_ids) > 1 else 6.5
        for p, name in zip(pf, f_ids, strict=True):
            ax.text(*p, str(name), ha="center", va="center", fontsize=fs, zorder=3)
    if len(pl) and size_l >= 8:
        for p, name in zip(pl, l_ids, strict=True):
            ax.text(*p, f"L{name}", ha="center", va="center", fontsize=5.5, zorder=3)


def _graph_legend(fig, leaders: bool) -> None:
    handles = [
        Line2D([], [], ls="none", marker="o", ms=6, mfc="white", mec="tab:blue", label="follower"),
        Line2D([], [], color="0.35", lw=0.8, label=r"follower link $j\to i$"),
    ]
    if leaders:
        leader = {"ls": "none", "marker": "s", "ms": 6, "mfc": "tab:orange", "mec": LEADER_COLOR}
        handles[1:1] = [Line2D([], [], label="leader", **leader)]
        handles.append(Line2D([], [], color="tab:orange", lw=0.8, label="pinning link"))
    _legend_top(fig, handles, 2)


def _graph(d: _Data) -> Figure | None:
    A = d.get("adjacency", ("follower", "follower_src"))
    if A is None:
        return None
    B = d.get("pinning", ("follower", "leader"))
    n_f = A.shape[0]
    n_l = 0 if B is None else B.shape[1]
    f_ids, l_ids = d.ids("follower", n_f), d.ids("leader", n_l)

    def ring(n: int, r: float, offset: float) -> np.ndarray:
        a = np.pi / 2 + offset + 2 * np.pi * np.arange(n) / max(n, 1)
        return r * np.stack([np.cos(a), np.sin(a)], axis=1)

    r_f, r_l = (0.58, 1.0) if n_l else (1.0, 1.0)
    pf = ring(n_f, r_f, np.pi / max(n_f, 1))
    pl = ring(n_l, r_l, 0.0)
    # node size (diameter in points) from the spacing on the crowded ring
    pts_per_unit = 0.9 * WIDTH * 72 / 2.5
    gap_f = 2 * np.pi * r_f / max(n_f, 1) * pts_per_unit
    gap_l = 2 * np.pi * r_l / max(n_l, 1) * pts_per_unit
    size_f = float(np.clip(0.75 * gap_f, 4.0, 13.0))
    size_l = float(np.clip(0.75 * gap_l, 4.0, 14.0))
    fig = _figure(WIDTH, 3.6)
    ax = fig.add_subplot()
    ff = [(j, i) for i in range(n_f) for j in range(n_f) if i != j and A[i, j] != 0]
    lf = [] if B is None else [(j, i) for i in range(n_f) for j in range(n_l) if B[i, j] != 0]
    _graph_edges(ax, ff, lf, pf, pl, size_f, size_l)
    _graph_nodes(ax, pf, pl, size_f, size_l, f_ids, l_ids)
    ax.set_xlim(-1.15, 1.15)
    ax.set_ylim(-1.15, 1.15)
    ax.set_aspect("equal")
    ax.axis("off")
    _graph_legend(fig, bool(n_l))
    return fig


def _events(d: _Data) -> Figure | None:
    if "event_time" not in d.ds or "event_follower" not in d.ds:
        return None
    ev_t = np.asarray(d.ds.values("event_time"), dtype=float).reshape(-1)
    ev_f = np.asarray(d.ds.values("event_follower")).reshape(-1)
    if ev_t.size == 0:
        return None
    ids = np.asarray(d.ds.values("follower")) if "follower" in d.ds.coords else np.unique(ev_f)
    fig = _figure(WIDTH, 3.8)
    top, bottom = fig.subplots(2, 1, height_ratios=[3, 2])
    colors = _colors(ids.size)
    order = np.argsort(ev_f, kind="stable")  # one sort, then a slice per follower
    f_sorted = ev_f[order]
    spans = [
        (np.searchsorted(f_sorted, i, "left"), np.searchsorted(f_sorted, i, "right")) for i in ids
    ]
    per = [np.sort(ev_t[order[lo:hi]]) for lo, hi in spans]
    t0 = min(d.t[0], ev_t.min()) if d.t.size else ev_t.min()
    t1 = max(d.t[-1], ev_t.max()) if d.t.size else ev_t.max()
    if ev_t.size > RASTER_MAX_EVENTS:
        # too many ticks to draw one by one: the event rate per follower as an image
        edges = np.linspace(t0, t1 if t1 > t0 else t0 + 1.0, 201)
        row = np.full(ev_f.shape, -1.0)
        for k, (lo, hi) in enumerate(spans):
            row[order[lo:hi]] = k
        counts, _, _ = np.histogram2d(row, ev_t, bins=[np.arange(ids.size + 1) - 0.5, edges])
        img = top.imshow(
            counts / np.diff(edges)[None, :],
            aspect="auto",
            origin="lower",
            interpolation="nearest",
            extent=(edges[0], edges[-1], -0.5, ids.size - 0.5),
            cmap="Greys",
        )
        bar = fig.colorbar(img, ax=top, pad=0.02)
        bar.set_label("events / s", fontsize=FS_LEGEND)
        bar.ax.tick_params(labelsize=FS_TICK)
    else:
        top.eventplot(
            per, lineoffsets=np.arange(ids.size), linelengths=0.7, linewidths=0.5, colors=colors
        )
    step = max(1, int(np.ceil(ids.size / 12)))
    top.set_yticks(np.arange(0, ids.size, step), [str(i) for i in ids[::step]])
    top.set_ylim(-0.7, ids.size - 0.3)
    _style(top, "time [s]", "follower")
    top.grid(False)
    if d.t.size > 1:
        top.set_xlim(t0, t1)
    gaps = np.concatenate([np.diff(p) for p in per]) if per else np.zeros(0)
    _inter_event_histogram(bottom, gaps[gaps > 0], d.attrs.get("h"))
    return fig


def _inter_event_histogram(bottom, gaps: np.ndarray, h) -> None:
    """The distribution of the inter-event times, the step ``h`` marked."""
    if gaps.size:
        lo, hi = float(gaps.min()), float(gaps.max())
        if hi / lo > 100.0:
            bins = np.geomspace(lo, hi, 31)
            bottom.set_xscale("log")
        elif hi - lo <= 1e-6 * hi:
            # (nearly) one value, e.g. every event a step apart: 30 bins would be narrower
            # than the floating-point spacing there
            bins = np.linspace(0.9 * lo, 1.1 * hi, 11)
        else:
            bins = 30
        bottom.hist(gaps, bins=bins, color="tab:blue", alpha=0.8, edgecolor="white", linewidth=0.3)
        if h is not None and np.isfinite(float(h)):
            bottom.axvline(float(h), color=BAND_COLOR, ls="--", lw=0.9)
            bottom.annotate(
                " step $h$",
                (float(h), 1.0),
                xycoords=("data", "axes fraction"),
                va="top",
                ha="left",
                fontsize=FS_LEGEND,
                color=BAND_COLOR,
            )
        _style(bottom, "inter-event time [s]", "count")
    else:
        bottom.text(
            0.5,
            0.5,
            "no follower has two events",
            ha="center",
            va="center",
            transform=bottom.transAxes,
            fontsize=FS_LABEL,
        )
        bottom.set_axis_off()


def _spacing(d: _Data) -> Figure | None:
    if str(d.attrs.get("kind", "")) != "platoon" or d.pos is None:
        return None
    x = d.get("x", ("time", "follower", "state"))
    if x is None:
        return None
    xL = d.get("xL", ("time", "leader", "state"))
    p = d.pos[0]
    names = [f"F{i}" for i in d.ids("follower", x.shape[1])]
    pos = x[:, :, p]
    if xL is not None:
        names = [f"L{j}" for j in d.ids("leader", xL.shape[1])] + names
        pos = np.concatenate([xL[:, :, p], pos], axis=1)
    if pos.shape[1] < 2:
        return None
    order = np.argsort(-pos[0], kind="stable")  # front vehicle first, at t = 0
    pos, names = pos[:, order], [names[k] for k in order]
    gaps = pos[:, :-1] - pos[:, 1:]
    fig = _figure(WIDTH, 3.0 if gaps.shape[1] <= 12 else HEIGHT)
    ax = fig.add_subplot()
    ax.axhline(0.0, color="0.5", lw=0.5)
    handles = []
    for k, c in enumerate(_colors(gaps.shape[1])):
        label = f"{names[k]}–{names[k + 1]}"
        ax.plot(d.t, gaps[:, k], color=c, lw=0.9, label=label)
        handles.append(Line2D([], [], color=c, lw=1.0, label=label))
    _style(ax, "time [s]", "spacing [m]")
    _time_axis(ax, d.t)
    if len(handles) <= 12:
        _legend_top(fig, handles, 4)
    return fig


def _hull_distance(d: _Data) -> Figure | None:
    dist = d.get("hull_distance", ("time", "follower"))
    if dist is None:
        x = d.get("x", ("time", "follower", "state"))
        xL = d.get("xL", ("time", "leader", "state"))
        if x is None or xL is None or d.pos is None:
            return None
        pts, verts = x[..., d.pos], xL[..., d.pos]
        dist = np.full(pts.shape[:2], np.nan)
        ok = np.all(np.isfinite(pts), axis=(1, 2)) & np.all(np.isfinite(verts), axis=(1, 2))
        if ok.any():
            dist[ok] = _distance_to_hull(pts[ok], verts[ok])
    fig = _figure()
    ax = fig.add_subplot()
    for i, c in enumerate(_colors(dist.shape[1])):
        ax.plot(d.t, dist[:, i], color=c, lw=0.8)
    _style(ax, "time [s]", "distance to hull [m]")
    peak = float(np.nanmax(dist)) if np.any(np.isfinite(dist)) else 0.0
    top = 1.05 * peak if peak > 0 else 1e-3
    ax.set_ylim(-0.03 * top, top)  # lines at 0 stay visible above the axis
    if peak == 0:
        ax.set_yticks([0.0])
        ax.text(
            0.5,
            0.5,
            "every follower inside the hull\nat every saved time",
            ha="center",
            va="center",
            transform=ax.transAxes,
            fontsize=FS_LABEL,
            color="0.3",
        )
    _time_axis(ax, d.t)
    return fig


_DRAW: dict[str, Callable[[_Data], Figure | None]] = {
    "trajectories_2d": _trajectories_2d,
    "trajectories_3d": _trajectories_3d,
    "containment_error": _containment_error,
    "sliding_surface": _sliding_surface,
    "control": _control,
    "graph": _graph,
    "events": _events,
    "spacing": _spacing,
    "hull_distance": _hull_distance,
}


def _save(fig: Figure, path: Path, dpi: float) -> None:
    """Write ``fig`` as PNG atomically (:func:`fomas.files.atomic_write`)."""
    from fomas.files import atomic_write

    atomic_write(path, lambda p: fig.savefig(p, format="png", dpi=dpi))


def make_figures(
    ds: xr.Dataset,
    out_dir: str | os.PathLike[str],
    *,
    realization: int = 0,
    band: float = 0.02,
    dpi: float = 150,
    figures: Iterable[str] | None = None,
) -> list[Path]:
    """Draw the run's figures as PNG files in ``out_dir`` and return their paths.

    Parameters
    ----------
    ds : xarray.Dataset
        A run's dataset (see :mod:`fomas.analysis.metrics`); figures whose data it
        lacks are skipped.
    out_dir : str or os.PathLike
        Folder to write to (created if needed); files are named ``<figure>.png``.
    realization : int, optional
        Which realization to draw (its position) when ``ds`` has a ``realization`` dim.
    band : float, optional
        The absolute error band drawn on ``containment_error`` (> 0).
    dpi : float, optional
        Resolution of the PNG files, in dots per inch (> 0).
    figures : iterable of str, str or None, optional
        Names from :data:`FIGURES` to draw (all by default):

        - ``trajectories_2d``: the first two position components (or, with one
          position component, the phase plane state 0 against state 1), leaders
          dashed, the leaders' final convex hull shaded;
        - ``trajectories_3d``: the same in 3-D, with three position components;
        - ``containment_error``: ``|e_i(t)|`` per follower, the swarm mean, the band
          (log scale when the values span more than two decades);
        - ``sliding_surface``: ``s_i(t)`` (first input channel);
        - ``control``: raw against saturated control of the first three followers;
        - ``graph``: the communication graph, leaders as squares, followers as
          circles, arrows along the directed edges;
        - ``events``: event raster and inter-event-time histogram;
        - ``spacing``: spacing between consecutive vehicles (``kind = "platoon"``),
          ordered front to back by their initial position;
        - ``hull_distance``: each follower's distance to the leaders' hull.

    Returns
    -------
    list of pathlib.Path
        The files written, in the order of :data:`FIGURES`.

    Raises
    ------
    fomas.errors.InputError
        When ``ds`` is not a dataset or lacks ``time``, ``band`` or ``dpi`` is not
        positive, ``figures`` names an unknown figure, or ``realization`` is out of
        range.

    Examples
    --------
    Only the figures asked for, and only where the dataset holds their data (here
    no events, so no ``events`` figure):

    >>> import tempfile
    >>> import numpy as np
    >>> import xarray as xr
    >>> from fomas.analysis import make_figures
    >>> t = np.linspace(0.0, 5.0, 51)
    >>> ds = xr.Dataset(
    ...     {"e": (("time", "follower", "state"), np.exp(-t)[:, None, None] * np.ones((1, 2, 1))),
    ...      "hull_distance": (("time", "follower"), np.zeros((t.size, 2)))},
    ...     coords={"time": t})
    >>> with tempfile.TemporaryDirectory() as out:
    ...     [p.name for p in make_figures(ds, out, figures=["hull_distance", "events"], dpi=72)]
    ['hull_distance.png']
    """
    data, jobs = _plan(ds, out_dir, realization=realization, band=band, dpi=dpi, figures=figures)
    workers = figure_workers(len(jobs))
    if workers <= 1:
        done = [_draw_one(data, job) for job in jobs]
    else:
        done = _draw_forked(data, jobs, workers)
    return [p for p in done if p is not None]


def _plan(
    ds: xr.Dataset | Frame,
    out_dir: str | os.PathLike[str],
    *,
    realization: int = 0,
    band: float = 0.02,
    dpi: float = 150,
    figures: Iterable[str] | None = None,
    make: bool = True,
) -> tuple[_Data, list[tuple[str, Path, float]]]:
    """:func:`make_figures`'s checks, its data and its jobs ``(name, path, dpi)``; creates
    ``out_dir`` (unless ``make`` is False: for figures drawn into memory). A
    ``Frame`` (:mod:`fomas.analysis._frame`) is one realization's already (``realization``
    is not read)."""
    if not isinstance(ds, Frame):
        import xarray as xr

        if not isinstance(ds, xr.Dataset):
            raise InputError(f"`ds` must be an xarray.Dataset, got {type(ds).__name__}")
    band = positive_float("band", band)
    dpi = positive_float("dpi", dpi)
    if figures is None:
        names = list(FIGURES)
    else:
        names = [figures] if isinstance(figures, str) else list(figures)
        unknown = [n for n in names if n not in _DRAW]
        if unknown:
            raise InputError(
                f"`figures` must name figures among {', '.join(FIGURES)}; got {unknown}"
            )
    if isinstance(ds, Frame):
        sub = ds
    else:
        from fomas.analysis.data import select_realization

        sub = select_realization(ds, realization)
    if "time" not in sub.coords:
        raise InputError("the dataset lacks the `time` coordinate")
    data = _Data(sub, band)
    out = Path(out_dir)
    if make:
        out.mkdir(parents=True, exist_ok=True)
    return data, [(name, out / f"{name}.png", float(dpi)) for name in FIGURES if name in names]


def _warm_up() -> None:
    """Draw a small figure into memory: the font cache and the text layout are loaded
    (for the figure process, before its job arrives)."""
    import io

    fig = _figure(1.0, 1.0)
    ax = fig.subplots()
    _style(ax, "t", "$e$")  # mathtext's parser is built at its first use (40 ms)
    ax.semilogy([0.0, 1.0], [1e-3, 1.0])  # log ticks: mathtext too
    fig.savefig(io.BytesIO(), format="png", dpi=150)


def _draw_one(data: _Data, job: tuple[str, Path, float]) -> Path | None:
    name, path, dpi = job
    fig = _DRAW[name](data)
    if fig is None:
        return None
    _save(fig, path, dpi)
    return path


def _render(data: _Data, job: tuple[str, Path, float]) -> bytes | None:
    """:func:`_draw_one`'s PNG file, in memory (the same bytes)."""
    import io

    name, _, dpi = job
    fig = _DRAW[name](data)
    if fig is None:
        return None
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def _write_png(png: bytes, path: Path) -> Path:
    """``png`` written as ``path``, atomically (as :func:`_save` writes)."""
    from fomas.files import atomic_write

    atomic_write(path, lambda p: p.write_bytes(png))
    return path


#: The run a forked figure worker draws from (set in the parent just before the fork).
_FORK_DATA: _Data | None = None


def _forked(job: tuple[str, Path, float]) -> Path | None:
    assert _FORK_DATA is not None
    return _draw_one(_FORK_DATA, job)


def _ignore_sigint() -> None:
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and stops us


def _draw_forked(data: _Data, jobs: list, workers: int) -> list[Path | None]:
    """The figures drawn by ``workers`` forked processes, the slowest first.

    A worker that dies (killed, out of memory) breaks the pool: the figures are then
    drawn in this process, so the command never waits on a lost worker.
    """
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures.process import BrokenProcessPool

    global _FORK_DATA
    order = sorted(range(len(jobs)), key=lambda k: _COST.get(jobs[k][0], 1.0), reverse=True)
    _FORK_DATA = data
    try:
        with ProcessPoolExecutor(
            workers, mp_context=mp.get_context("fork"), initializer=_ignore_sigint
        ) as pool:
            res = list(pool.map(_forked, [jobs[k] for k in order]))
    except BrokenProcessPool:
        return [_draw_one(data, job) for job in jobs]
    finally:
        _FORK_DATA = None
    out: list[Path | None] = [None] * len(jobs)
    for k, r in zip(order, res, strict=True):
        out[k] = r
    return out


#: Relative drawing time of each figure (measured on Example 2), to balance the workers.
_COST = {
    "containment_error": 3.0,
    "events": 3.0,
    "control": 2.8,
    "graph": 2.5,
    "trajectories_2d": 2.0,
    "trajectories_3d": 2.5,
    "sliding_surface": 1.3,
    "hull_distance": 1.3,
    "spacing": 1.3,
}


def compare_errors(
    runs: Mapping[str, xr.Dataset],
    out_dir: str | os.PathLike[str],
    *,
    band: float = 0.02,
    dpi: float = 150,
) -> list[Path]:
    """The comparison figures of ``fomas compare`` (table 1), one line per controller.

    Writes ``compare_error.png`` (the swarm-mean containment error norm against time,
    log scale, with the band) and ``compare_events.png`` (events per follower and
    second, in 40 bins over the run) into ``out_dir``. A run without the error (or
    without events) has no line in the first (or the second) figure. Realization 0 of
    each dataset is drawn.

    Parameters
    ----------
    runs : mapping of str to xarray.Dataset
        ``{controller name: its run's dataset}``, in the order of the legend.
    out_dir : str or os.PathLike
        Folder to write to (created if needed).
    band : float, optional
        The absolute error band drawn on ``compare_error.png`` (> 0).
    dpi : float, optional
        Resolution of the PNG files, in dots per inch.

    Returns
    -------
    list of pathlib.Path
        ``[out_dir / "compare_error.png", out_dir / "compare_events.png"]``.

    Raises
    ------
    fomas.errors.InputError
        When ``runs`` is not a non-empty mapping or ``band`` is not positive.

    Examples
    --------
    >>> import tempfile
    >>> import numpy as np
    >>> import xarray as xr
    >>> from fomas.analysis.figures import compare_errors
    >>> t = np.linspace(0.0, 2.0, 21)
    >>> def run(rate):  # one follower decaying at ``rate`` 1/s, two events
    ...     e = np.exp(-rate * t)[:, None, None]
    ...     return xr.Dataset({"e": (("time", "follower", "state"), e),
    ...                        "event_time": ("event", [0.0, 1.0]),
    ...                        "event_follower": ("event", [0, 0])}, coords={"time": t})
    >>> with tempfile.TemporaryDirectory() as out:
    ...     [p.name for p in compare_errors({"slow": run(1.0), "fast": run(2.0)}, out, dpi=72)]
    ['compare_error.png', 'compare_events.png']
    """
    if not isinstance(runs, Mapping) or not runs:
        raise InputError("`runs` must be a non-empty {name: dataset} mapping")
    band = positive_float("band", band)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    colors = _colors(len(runs))
    fig = _figure(WIDTH, 3.0)
    ax = fig.add_subplot()
    handles = []
    t_all = None
    from fomas.analysis.data import select_realization

    for (name, ds), c in zip(runs.items(), colors, strict=True):
        d = _Data(select_realization(ds, 0), band)
        err = d.error_norms()
        if err is None:
            continue
        mean = np.nanmean(err, axis=1)
        ax.plot(d.t, np.where(mean > 0, mean, np.nan), color=c, lw=1.0)
        handles.append(Line2D([], [], color=c, lw=1.2, label=name))
        t_all = d.t
    ax.axhline(band, color=BAND_COLOR, lw=0.7, ls=":")
    handles.append(Line2D([], [], color=BAND_COLOR, lw=0.7, ls=":", label=f"band {band:g}"))
    ax.set_yscale("log")
    _style(ax, "time [s]", "mean error norm")
    if t_all is not None:
        _time_axis(ax, t_all)
    _legend_top(fig, handles, 2)
    p1 = out / "compare_error.png"
    _save(fig, p1, dpi)

    fig = _figure(WIDTH, 3.0)
    ax = fig.add_subplot()
    handles = []
    for (name, ds), c in zip(runs.items(), colors, strict=True):
        sub = select_realization(ds, 0)
        if "event_time" not in sub.variables or "time" not in sub.coords:
            continue
        t = np.asarray(sub["time"].values, dtype=float)
        n_f = sub.sizes.get("follower", 1)
        edges = np.linspace(t[0], t[-1], 41)
        te = np.asarray(sub["event_time"].values, dtype=float)
        counts, _ = np.histogram(te, bins=edges)
        rate = counts / (np.diff(edges) * n_f)
        ax.stairs(rate, edges, color=c, lw=1.0, baseline=None)
        handles.append(Line2D([], [], color=c, lw=1.2, label=name))
    _style(ax, "time [s]", "events per follower [1/s]")
    ax.set_ylim(bottom=0)
    if t_all is not None:
        _time_axis(ax, t_all)
    _legend_top(fig, handles, 2)
    p2 = out / "compare_events.png"
    _save(fig, p2, dpi)
    return [p1, p2]
