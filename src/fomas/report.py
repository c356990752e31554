"""The interactive report: one self-contained ``report.html`` of a run, a compare or a sweep.

``fomas report DIR`` (or ``--report`` on ``run``, ``compare`` and ``sweep``) reads what
the command wrote in ``DIR`` and writes ``DIR/report.html``: plotly figures with the
plotly.js library inlined, so the file opens offline and can be mailed as it is.

- A run (``results.nc`` and ``summary.json``): the followers' and leaders' trajectories
  with the leaders' convex hull at a time chosen on a slider, each follower's error
  norm with hover, the distance to the hull, the events raster, the inputs as the law
  asked for them and as the saturated actuator delivered them (the paper's figures
  8-10) and the claims table with the measured values (and the bound's verdict, where
  one was computed).
- A compare (``compare.json``): the table of rows, each row's swarm-mean error over
  time, the per-follower distributions of the window error and of the gap to the
  bound, and the events per row.
- A sweep (``sweep.json`` and ``metrics.nc``): the statistics table and the
  distribution over realizations of each metric, per grid point.

Large runs stay light: a time series keeps at most :data:`MAX_POINTS` samples (an
error keeps each bin's maximum, so no peak is lost), at most :data:`MAX_TRACES`
followers are drawn one by one (the rest as the swarm's envelope), the events raster
shows at most :data:`MAX_EVENTS` events, the slider has at most :data:`MAX_FRAMES`
frames. What was thinned is said under the figure. The file stays below
:data:`MAX_BYTES`; a report that would not is refused, not truncated.
"""

from __future__ import annotations

import html
import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fomas.errors import ConfigError, InputError, OutputError

__all__ = [
    "MAX_BOX_POINTS",
    "MAX_BYTES",
    "MAX_EVENTS",
    "MAX_FRAMES",
    "MAX_MARKERS",
    "MAX_POINTS",
    "MAX_TRACES",
    "Figure",
    "report_kind",
    "write_report",
]

#: The largest report written, in bytes (plotly.js itself is about 4.8 MB of it).
MAX_BYTES = 20 * 2**20
#: Samples kept of a time series.
MAX_POINTS = 1500
#: Followers drawn one by one; beyond it, the swarm's envelope and these first ones.
MAX_TRACES = 40
#: Events shown in the raster (every k-th event beyond it).
MAX_EVENTS = 30_000
#: Frames of the hull's time slider.
MAX_FRAMES = 60
#: Followers shown as markers on the slider (each frame: two numbers a marker).
MAX_MARKERS = 2000
#: Points drawn one by one in a distribution; beyond it, the box and its outliers.
MAX_BOX_POINTS = 2000
#: Followers whose inputs can be chosen in the inputs figure.
MAX_INPUT_FOLLOWERS = 8

_PALETTE = (
    "#1f77b4",
    "#ff7f0e",
    "#2ca02c",
    "#d62728",
    "#9467bd",
    "#8c564b",
    "#e377c2",
    "#7f7f7f",
    "#bcbd22",
    "#17becf",
)


@dataclass
class Figure:
    """One figure of a report: a plotly figure, its title and what was thinned.

    Parameters
    ----------
    key : str
        The figure's id in the page (``fig-KEY``), e.g. ``"error"``.
    title : str
        The heading shown above it.
    figure : plotly.graph_objects.Figure
        The figure itself.
    note : str
        One sentence under it: what it shows and what was decimated ("" for nothing).

    Examples
    --------
    >>> import plotly.graph_objects as go
    >>> f = Figure("demo", "A demo", go.Figure(go.Scatter(x=[0, 1], y=[1, 0])), "")
    >>> f.key, len(f.figure.data)
    ('demo', 1)
    """

    key: str
    title: str
    figure: Any
    note: str = ""


# ---------------------------------------------------------------------------- thinning
def _stride(n: int, limit: int) -> int:
    return max(1, math.ceil(n / limit))


def _thin(t: np.ndarray, y: np.ndarray, limit: int = MAX_POINTS, peak: bool = False):
    """``t`` and ``y`` (time on axis 0) with at most ``limit`` samples.

    ``peak``: each bin of ``k`` samples keeps its maximum (NaN-aware) at the bin's last
    time, so the thinned curve is an upper envelope; otherwise every k-th sample.
    """
    k = _stride(len(t), limit)
    if k == 1:
        return t, y, 1
    if not peak:
        idx = np.unique(np.r_[np.arange(0, len(t), k), len(t) - 1])
        return t[idx], y[idx], k
    n = len(t) // k * k
    head = y[:n].reshape(n // k, k, *y.shape[1:])
    with np.errstate(all="ignore"):
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            yb = np.nanmax(head, axis=1)
            tb = t[k - 1 : n : k]
            if n < len(t):
                yb = np.concatenate([yb, np.nanmax(y[n:], axis=0, keepdims=True)])
                tb = np.r_[tb, t[-1]]
    return tb, yb, k


def _num(a: np.ndarray, digits: int = 6) -> list[Any]:
    """Floats rounded for a light JSON (NaN and inf become None: a gap in plotly)."""
    a = np.asarray(a, dtype=float)
    out = np.round(a, digits).astype(object)
    out[~np.isfinite(a)] = None
    return out.tolist()


def _color(i: int) -> str:
    return _PALETTE[i % len(_PALETTE)]


def _layout(fig: Any, xlabel: str, ylabel: str, **kw: Any) -> Any:
    fig.update_layout(
        template="plotly_white",
        margin={"l": 60, "r": 20, "t": 30, "b": 50},
        height=kw.pop("height", 420),
        hovermode=kw.pop("hovermode", "closest"),
        legend={"itemsizing": "constant"},
        **kw,
    )
    fig.update_xaxes(title_text=xlabel)
    fig.update_yaxes(title_text=ylabel)
    return fig


# ------------------------------------------------------------------------------- a run
def _var(ds: Any, name: str, dims: tuple[str, ...]) -> np.ndarray | None:
    if name not in ds.variables or set(ds[name].dims) != set(dims):
        return None
    return np.asarray(ds[name].transpose(*dims).values, dtype=float)


def _positions(ds: Any, n_states: int) -> tuple[list[int], tuple[str, str], str]:
    """Which two state columns the trajectory plane shows, their labels and a note."""
    pos = ds.attrs.get("position_index")
    pos = [] if pos is None else [int(i) for i in np.atleast_1d(pos)]
    if len(pos) >= 2:
        note = "" if len(pos) == 2 else f"the x-y plane of {len(pos)} position coordinates; "
        return pos[:2], ("x [m]", "y [m]"), note
    first = pos[0] if pos else 0
    other = next(i for i in range(n_states) if i != first)
    vel = "velocity [m/s]" if n_states == 2 else f"state {other}"
    return [first, other], ("position [m]", vel), "the plane of position and velocity; "


def _hull_polygon(P: np.ndarray) -> tuple[list[Any], list[Any]]:
    """The closed outline of the convex hull of the points ``P`` (k, 2)."""
    P = P[np.all(np.isfinite(P), axis=1)]
    if len(P) == 0:
        return [], []
    if len(P) >= 3:
        from scipy.spatial import ConvexHull, QhullError

        try:
            v = ConvexHull(P).vertices
            ring = P[np.r_[v, v[0]]]
            return _num(ring[:, 0]), _num(ring[:, 1])
        except (QhullError, ValueError):
            pass
    # fewer than 3 points, or all on a line: the hull is the segment between the extremes
    c = P.mean(axis=0)
    d = P - c
    _, s, vt = np.linalg.svd(d, full_matrices=False)
    axis = vt[0] if s.size and s[0] > 0 else np.array([1.0, 0.0])
    proj = d @ axis
    seg = np.array([c + proj.min() * axis, c + proj.max() * axis])
    return _num(seg[:, 0]), _num(seg[:, 1])


def _fig_trajectories(ds: Any) -> Figure | None:
    import plotly.graph_objects as go

    x = _var(ds, "x", ("time", "follower", "state"))
    xL = _var(ds, "xL", ("time", "leader", "state"))
    if x is None:
        return None
    t = np.asarray(ds["time"].values, dtype=float)
    nf, n = x.shape[1], x.shape[2]
    if n == 1:
        return _fig_positions_1d(ds, t, x, xL)
    cols, (lx, ly), plane = _positions(ds, n)
    _, xs, k = _thin(t, x, MAX_POINTS)
    fig = go.Figure()
    drawn = min(nf, MAX_TRACES)
    for i in range(drawn):  # faint trails, fixed
        fig.add_trace(
            go.Scatter(
                x=_num(xs[:, i, cols[0]]),
                y=_num(xs[:, i, cols[1]]),
                mode="lines",
                line={"color": _color(i), "width": 1},
                opacity=0.35,
                name=f"follower {i}",
                legendgroup="trails",
                showlegend=False,
                hoverinfo="skip",
            )
        )
    if xL is not None:
        xLs = _thin(t, xL, MAX_POINTS)[1]
        for j in range(xL.shape[1]):
            fig.add_trace(
                go.Scatter(
                    x=_num(xLs[:, j, cols[0]]),
                    y=_num(xLs[:, j, cols[1]]),
                    mode="lines",
                    line={"color": "#333", "width": 1, "dash": "dash"},
                    opacity=0.5,
                    showlegend=False,
                    hoverinfo="skip",
                )
            )
    frames_at = np.unique(np.linspace(0, len(t) - 1, min(MAX_FRAMES, len(t))).round().astype(int))

    shown = min(nf, MAX_MARKERS)

    def moving(m: int, full: bool = False) -> list[Any]:
        """The slider's traces at saved time ``m``: a frame carries only x and y (plotly
        keeps the rest of the first frame's traces), so its size is two numbers a marker."""
        style = [
            {
                "mode": "markers",
                "marker": {"size": 7, "color": [_color(i) for i in range(shown)]},
                "name": "followers",
                "text": [f"follower {i}" for i in range(shown)],
                "hovertemplate": "%{text}<br>(%{x:.4g}, %{y:.4g})<extra></extra>",
            },
            {
                "mode": "lines",
                "fill": "toself",
                "name": "leaders' hull",
                "line": {"color": "rgba(31,119,180,0.8)"},
                "fillcolor": "rgba(31,119,180,0.15)",
                "hoverinfo": "skip",
            },
            {
                "mode": "markers",
                "marker": {"symbol": "square", "size": 9, "color": "#333"},
                "name": "leaders",
                "text": [f"leader {j}" for j in range(xL.shape[1] if xL is not None else 0)],
                "hovertemplate": "%{text}<br>(%{x:.4g}, %{y:.4g})<extra></extra>",
            },
        ]
        xy = [(_num(x[m, :shown, cols[0]]), _num(x[m, :shown, cols[1]]))]
        if xL is not None:
            xy.append(_hull_polygon(xL[m][:, cols]))
            xy.append((_num(xL[m, :, cols[0]]), _num(xL[m, :, cols[1]])))
        return [
            go.Scatter(x=px, y=py, **(style[k] if full else {})) for k, (px, py) in enumerate(xy)
        ]

    fixed = len(fig.data)
    first = moving(frames_at[-1], full=True)
    for tr in first:
        fig.add_trace(tr)
    moving_idx = list(range(fixed, fixed + len(first)))
    fig.frames = [
        go.Frame(data=moving(m), traces=moving_idx, name=f"{t[m]:.6g}") for m in frames_at
    ]
    steps = [
        {
            "method": "animate",
            "label": f"{t[m]:.3g}",
            "args": [
                [f"{t[m]:.6g}"],
                {
                    "mode": "immediate",
                    "frame": {"duration": 0, "redraw": True},
                    "transition": {"duration": 0},
                },
            ],
        }
        for m in frames_at
    ]
    fig.update_layout(
        sliders=[
            {
                "active": len(steps) - 1,
                "steps": steps,
                "x": 0.05,
                "len": 0.9,
                "currentvalue": {"prefix": "t = ", "suffix": " s"},
                "pad": {"t": 40},
            }
        ]
    )
    _layout(fig, lx, ly, height=560)
    if cols and len(cols) == 2 and lx.startswith("x"):
        fig.update_yaxes(scaleanchor="x", scaleratio=1)
    note = (
        f"Shown: {plane}markers and the leaders' convex hull at the time on the slider "
        f"({len(frames_at)} times from 0 to {t[-1]:g} s), trails over the whole run"
    )
    if shown < nf:
        note += f"; markers of the first {shown} of {nf} followers"
    if drawn < nf:
        note += f"; trails of the first {drawn} of {nf} followers"
    if k > 1:
        note += f"; trails keep every {k}th saved sample"
    return Figure("trajectories", "Trajectories and the leaders' convex hull", fig, note + ".")


def _fig_positions_1d(ds: Any, t: np.ndarray, x: np.ndarray, xL: np.ndarray | None) -> Figure:
    import plotly.graph_objects as go

    tt, xs, k = _thin(t, x[:, :, 0], MAX_POINTS)
    fig = go.Figure()
    if xL is not None:
        _, xLs, _ = _thin(t, xL[:, :, 0], MAX_POINTS)
        lo, hi = np.nanmin(xLs, axis=1), np.nanmax(xLs, axis=1)
        fig.add_trace(
            go.Scatter(
                x=_num(tt),
                y=_num(hi),
                mode="lines",
                line={"width": 0},
                showlegend=False,
                hoverinfo="skip",
            )
        )
        fig.add_trace(
            go.Scatter(
                x=_num(tt),
                y=_num(lo),
                mode="lines",
                fill="tonexty",
                line={"width": 0},
                fillcolor="rgba(31,119,180,0.2)",
                name="leaders' hull",
            )
        )
    drawn = min(xs.shape[1], MAX_TRACES)
    _follower_lines(fig, tt, xs, drawn)
    _layout(fig, "time [s]", "position [m]")
    note = "The hull of one-dimensional leaders is the band between the lowest and highest."
    if k > 1:
        note += f" Every {k}th saved sample."
    return Figure("trajectories", "Positions and the leaders' hull", fig, note)


def _fig_error(ds: Any, band: float) -> Figure | None:
    import plotly.graph_objects as go

    e = _var(ds, "e", ("time", "follower", "state"))
    if e is None:
        return None
    t = np.asarray(ds["time"].values, dtype=float)
    norms = np.sqrt(np.sum(e * e, axis=-1))
    tt, ns, k = _thin(t, norms, MAX_POINTS, peak=True)
    fig = go.Figure()
    nf = norms.shape[1]
    drawn = min(nf, MAX_TRACES)
    if drawn < nf:
        fig.add_trace(
            go.Scatter(
                x=_num(tt),
                y=_num(np.nanmax(ns, axis=1)),
                mode="lines",
                line={"color": "#d62728", "width": 2},
                name="max over followers",
            )
        )
    _follower_lines(fig, tt, ns, drawn, quantity="|e|")
    fig.add_trace(
        go.Scatter(
            x=_num(tt),
            y=_num(np.nanmean(ns, axis=1)),
            mode="lines",
            line={"color": "black", "width": 2.5},
            name="swarm mean",
        )
    )
    if band:
        fig.add_hline(
            y=band, line={"color": "#d62728", "dash": "dash"}, annotation_text=f"band {band:g}"
        )
    _layout(fig, "time [s]", "tracking error ||e_i(t)||", yaxis_type="log")
    note = _thinned("Euclidean norm of each follower's tracking error (log scale)", drawn, nf, k)
    return Figure("error", "Tracking error per follower", fig, note)


def _follower_lines(fig: Any, tt: np.ndarray, ys: np.ndarray, drawn: int, quantity: str = ""):
    """One line per follower for the first ``drawn`` columns of ``ys`` (time, follower),
    hovering the follower, the time and ``quantity`` when it is given."""
    import plotly.graph_objects as go

    for i in range(drawn):
        hover = {}
        if quantity:
            hover["hovertemplate"] = (
                f"follower {i}<br>t = %{{x:.4g}} s<br>{quantity} = %{{y:.4g}}<extra></extra>"
            )
        fig.add_trace(
            go.Scatter(
                x=_num(tt),
                y=_num(ys[:, i]),
                mode="lines",
                name=f"follower {i}",
                line={"color": _color(i), "width": 1},
                **hover,
            )
        )


def _thinned(what: str, drawn: int, nf: int, k: int) -> str:
    """A per-follower figure's note: what it shows, then what was thinned."""
    if drawn < nf:
        what += f"; the first {drawn} of {nf} followers one by one, and the max over all"
    if k > 1:
        what += f"; each point is the maximum of {k} saved samples"
    return what + "."


def _fig_hull_distance(ds: Any) -> Figure | None:
    import plotly.graph_objects as go

    d = _var(ds, "hull_distance", ("time", "follower"))
    if d is None:
        return None
    t = np.asarray(ds["time"].values, dtype=float)
    tt, ds_, k = _thin(t, d, MAX_POINTS, peak=True)
    fig = go.Figure()
    nf = d.shape[1]
    drawn = min(nf, MAX_TRACES)
    _follower_lines(fig, tt, ds_, drawn, quantity="distance")
    fig.add_trace(
        go.Scatter(
            x=_num(tt),
            y=_num(np.nanmax(ds_, axis=1)),
            mode="lines",
            line={"color": "black", "width": 2},
            name="max over followers",
        )
    )
    _layout(fig, "time [s]", "distance to the leaders' hull")
    what = "Distance of each follower's state to the convex hull of the leaders' states"
    return Figure("hull-distance", "Distance to the convex hull", fig, _thinned(what, drawn, nf, k))


def _fig_events(ds: Any) -> Figure | None:
    import plotly.graph_objects as go

    if "event_time" not in ds.variables or "event_follower" not in ds.variables:
        return None
    et = np.asarray(ds["event_time"].values, dtype=float)
    ef = np.asarray(ds["event_follower"].values, dtype=np.int64)
    k = _stride(len(et), MAX_EVENTS)
    fig = go.Figure(
        go.Scattergl(
            x=_num(et[::k]),
            y=ef[::k].tolist(),
            mode="markers",
            marker={"symbol": "line-ns-open", "size": 8, "color": "#1f77b4"},
            name="events",
            hovertemplate="follower %{y}<br>t = %{x:.4g} s<extra></extra>",
        )
    )
    _layout(fig, "time [s]", "follower", height=380)
    counts = np.bincount(ef, minlength=int(ds.sizes.get("follower", 0)))
    note = f"{len(et)} events in all, {counts.min() if counts.size else 0} to "
    note += f"{counts.max() if counts.size else 0} per follower"
    if k > 1:
        note += f"; every {k}th event shown"
    return Figure("events", "Events (when each follower broadcasts)", fig, note + ".")


def _fig_inputs(ds: Any) -> Figure | None:
    import plotly.graph_objects as go

    raw = _var(ds, "u_raw", ("time", "follower", "input"))
    sat = _var(ds, "u_sat", ("time", "follower", "input"))
    if raw is None or sat is None:
        return None
    t = np.asarray(ds["time"].values, dtype=float)
    tt, rs, k = _thin(t, raw, MAX_POINTS)
    _, ss, _ = _thin(t, sat, MAX_POINTS)
    nf, m = raw.shape[1], raw.shape[2]
    shown = min(nf, MAX_INPUT_FOLLOWERS)
    fig = go.Figure()
    per = 2 * m
    for i in range(shown):
        for c in range(m):
            lab = f" input {c}" if m > 1 else ""
            fig.add_trace(
                go.Scatter(
                    x=_num(tt),
                    y=_num(rs[:, i, c]),
                    mode="lines",
                    name=f"u_raw{lab} (law)",
                    visible=i == 0,
                    line={"color": _color(2 * c), "width": 1},
                )
            )
            fig.add_trace(
                go.Scatter(
                    x=_num(tt),
                    y=_num(ss[:, i, c]),
                    mode="lines",
                    name=f"u_sat{lab} (actuator)",
                    visible=i == 0,
                    line={"color": _color(2 * c + 1), "width": 1.5},
                )
            )
    for name in ("u_min", "u_max"):
        if name in ds.attrs:
            v = np.atleast_1d(np.asarray(ds.attrs[name], dtype=float))
            if v.size and np.isfinite(v[0]):
                fig.add_hline(y=float(v[0]), line={"color": "#7f7f7f", "dash": "dot"})
    buttons = []
    for i in range(shown):
        vis = [False] * (shown * per)
        vis[i * per : (i + 1) * per] = [True] * per
        buttons.append({"label": f"follower {i}", "method": "update", "args": [{"visible": vis}]})
    fig.update_layout(
        updatemenus=[
            {"buttons": buttons, "direction": "down", "x": 1.0, "y": 1.15, "xanchor": "right"}
        ]
    )
    _layout(fig, "time [s]", "input")
    note = "The law's input before saturation (u_raw) and what the actuator delivered (u_sat)"
    note += f"; choose one of the first {shown} followers in the menu"
    if k > 1:
        note += f"; every {k}th saved sample"
    return Figure("inputs", "Inputs: raw and saturated", fig, note + ".")


def _claims_html(claims: list[dict[str, Any]]) -> str:
    if not claims:
        return ""
    has_bound = any("reachable" in c or "verdict" in c for c in claims)
    head = "<tr><th>source</th><th>claim</th><th>holds</th><th>measured</th>"
    head += "<th>any controller?</th></tr>" if has_bound else "</tr>"
    rows = []
    for c in claims:
        holds = c.get("holds")
        badge = {True: "holds", False: "fails"}.get(holds, "not judged")
        cls = {True: "ok", False: "bad"}.get(holds, "na")
        cells = [
            html.escape(str(c.get("source", ""))),
            html.escape(str(c.get("claim", ""))),
            f'<span class="badge {cls}">{badge}</span>',
            html.escape(str(c.get("measured", ""))),
        ]
        if has_bound:
            cells.append(html.escape(str(c.get("verdict", c.get("reachable", "")))))
        rows.append("<tr>" + "".join(f"<td>{x}</td>" for x in cells) + "</tr>")
    return f'<table class="claims">{head}{"".join(rows)}</table>'


def _run_report(root: Path) -> tuple[str, str, list[Figure]]:
    from fomas.cli import open_results

    ds = open_results(root / "results.nc")
    summ = _read_json(root / "summary.json")
    band = float(summ.get("band", 0.02) or 0.0)
    figs = [
        f
        for f in (
            _fig_trajectories(ds),
            _fig_error(ds, band),
            _fig_hull_distance(ds),
            _fig_events(ds),
            _fig_inputs(ds),
        )
        if f is not None
    ]
    name = str(summ.get("scenario", ds.attrs.get("scenario_name", root.name)))
    facts = {
        "scenario": name,
        "controller": summ.get("controller", ds.attrs.get("controller", "")),
        "q": summ.get("q"),
        "t_end [s]": summ.get("t_end"),
        "h [s]": summ.get("h"),
        "seed": summ.get("seed"),
        "realization": summ.get("realization"),
        "followers": ds.sizes.get("follower"),
        "leaders": ds.sizes.get("leader"),
        "status": summ.get("status"),
    }
    top = _facts_html(facts)
    top += "<h2>Claims, as measured</h2>" + _claims_html(summ.get("claims") or [])
    return f"fomas run: {name}", top, figs


# --------------------------------------------------------------------------- a compare
def _compare_report(root: Path) -> tuple[str, str, list[Figure]]:
    import plotly.graph_objects as go

    doc = _read_json(root / "compare.json")
    rows = doc.get("rows") or []
    if not rows:
        raise InputError(f"{root / 'compare.json'}: no rows")
    cols = [
        ("controller", "controller"),
        ("final_error", "final error"),
        ("late_max_error", "late max error"),
        ("window_max_error", "window max error"),
        ("gap_to_bound", "gap to bound"),
        ("improvement_pct", "improvement (%)"),
        ("settling_time", "settling time [s]"),
        ("events", "events"),
        ("communication_saving_pct", "saving (%)"),
        ("status", "status"),
    ]
    cols = [c for c in cols if any(c[0] in r for r in rows)]
    table = '<table class="compare"><tr>' + "".join(f"<th>{html.escape(h)}</th>" for _, h in cols)
    table += "</tr>"
    for r in rows:
        table += "<tr>" + "".join(f"<td>{html.escape(_fmt(r.get(k)))}</td>" for k, _ in cols)
        table += "</tr>"
    table += "</table>"
    figs: list[Figure] = []
    # each row's swarm-mean error over time, from its own results.nc
    fig = go.Figure()
    k_used = 1
    for i, r in enumerate(rows):
        d = r.get("dir")
        p = root / d / "results.nc" if d else None
        if p is None or not p.exists():
            continue
        from fomas.cli import open_results

        ds = open_results(p)
        e = _var(ds, "e", ("time", "follower", "state"))
        if e is None:
            continue
        t = np.asarray(ds["time"].values, dtype=float)
        mean = np.nanmean(np.sqrt(np.sum(e * e, axis=-1)), axis=1)
        tt, ms, k_used = _thin(t, mean, MAX_POINTS, peak=True)
        fig.add_trace(
            go.Scatter(
                x=_num(tt),
                y=_num(ms),
                mode="lines",
                name=r["controller"],
                line={"color": _color(i)},
            )
        )
    if fig.data:
        _layout(fig, "time [s]", "swarm-mean tracking error", yaxis_type="log")
        note = "The mean over followers of ||e_i(t)|| for each row"
        if k_used > 1:
            note += f"; each point is the maximum of {k_used} saved samples"
        figs.append(Figure("compare-error", "Swarm-mean error of each row", fig, note + "."))
    for key, label, title in (
        ("max_error", "max error on the window", "Per-follower max error on the window"),
        ("gap", "gap to bound (1 is optimal)", "Per-follower gap to the bound"),
    ):
        fig = go.Figure()
        for i, r in enumerate(rows):
            vals = (r.get("followers") or {}).get(key)
            if vals:
                fig.add_trace(
                    go.Box(
                        y=_num(np.asarray(vals, dtype=float)),
                        name=r["controller"],
                        boxpoints="all",
                        marker={"color": _color(i)},
                    )
                )
        if fig.data:
            _layout(fig, "", label, showlegend=False)
            t0 = (doc.get("bound") or {}).get("t0")
            where = f" on [{t0:g}, {doc.get('t_end', '')}] s" if isinstance(t0, int | float) else ""
            figs.append(Figure(f"compare-{key}", title, fig, f"One point per follower{where}."))
    fig = go.Figure(
        go.Bar(
            x=[r["controller"] for r in rows],
            y=[r.get("events") for r in rows],
            marker={"color": [_color(i) for i in range(len(rows))]},
        )
    )
    _layout(fig, "", "events (broadcasts)", showlegend=False, height=360)
    figs.append(Figure("compare-events", "Communication: events per row", fig, ""))
    facts = {k: doc.get(k) for k in ("scenario", "seed", "q", "t_end", "h", "baseline")}
    top = _facts_html(facts) + "<h2>Rows</h2>" + table
    claims = doc.get("claims")
    if isinstance(claims, list) and claims and isinstance(claims[0], dict):
        top += "<h2>Claims, as measured</h2>" + _claims_html(claims)
    return f"fomas compare: {doc.get('scenario', root.name)}", top, figs


# ----------------------------------------------------------------------------- a sweep
def _sweep_report(root: Path) -> tuple[str, str, list[Figure]]:
    import plotly.graph_objects as go
    import xarray as xr

    from fomas.files import netcdf_engine

    man = _read_json(root / "sweep.json")
    path = root / "metrics.nc"  # present: write_report checked it
    with xr.open_dataset(path, engine=netcdf_engine(path)) as ds:
        ds = ds.load()
    keys = [d for d in ds.dims if d not in ("realization", "follower")]
    done = ds["done"].values if "done" in ds else None
    figs: list[Figure] = []
    scalar = [
        v
        for v, da in ds.data_vars.items()
        if v != "done" and "follower" not in da.dims and da.dtype.kind in "fiu"
    ]
    stacked = ds.stack(point=keys) if keys else ds.expand_dims(point=[0])
    n_points = stacked.sizes["point"]
    labels = []
    for g in range(n_points):
        if keys:
            vals = [stacked[k].values[g] for k in keys]
            labels.append(", ".join(f"{k}={_fmt(v)}" for k, v in zip(keys, vals, strict=True)))
        else:
            labels.append("all")
    many = ds.sizes.get("realization", 0) > MAX_BOX_POINTS
    for v in scalar:
        fig = go.Figure()
        for g in range(n_points):
            a = np.asarray(stacked[v].isel(point=g).values, dtype=float)
            if done is not None:
                ok = np.asarray(stacked["done"].isel(point=g).values, dtype=bool)
                a = a[ok]
            a = a[np.isfinite(a)]
            if a.size:
                fig.add_trace(
                    go.Box(
                        y=_num(a),
                        name=labels[g],
                        boxpoints="all" if a.size <= MAX_BOX_POINTS else "outliers",
                        marker={"color": _color(g)},
                    )
                )
        if fig.data:
            _layout(fig, "grid point" if keys else "", v, showlegend=False, height=340)
            figs.append(
                Figure(
                    f"metric-{v}",
                    v.replace("_", " "),
                    fig,
                    "One point per realization"
                    + (
                        f" (only the outliers where a grid point has more than {MAX_BOX_POINTS})."
                        if many
                        else "."
                    ),
                )
            )
    table = ""
    csv = root / "summary.csv"
    if csv.exists():
        import csv as _csv
        import io

        lines = [r for r in _csv.reader(io.StringIO(csv.read_text(encoding="utf-8"))) if r]
        if lines:
            table = '<table class="compare"><tr>'
            table += "".join(f"<th>{html.escape(c)}</th>" for c in lines[0]) + "</tr>"
            for ln in lines[1:]:
                table += "<tr>" + "".join(f"<td>{html.escape(_fmt(c))}</td>" for c in ln)
                table += "</tr>"
            table += "</table>"
    n_done = int(done.sum()) if done is not None else ds.sizes.get("realization", 0)
    facts = {
        "scenario": man.get("scenario_name"),
        "--set": " ".join(man.get("sets") or []) or "none",
        "grid": ", ".join(keys) or "none",
        "grid points": man.get("grid_size"),
        "realizations per point": man.get("runs"),
        "realizations done": n_done,
        "seeds": man.get("seeds"),
    }
    top = _facts_html(facts) + ("<h2>Statistics</h2>" + table if table else "")
    return f"fomas sweep: {man.get('scenario_name', root.name)}", top, figs


# ---------------------------------------------------------------------------- the page
def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, str):
        try:
            f = float(v)
        except ValueError:
            return v
        return v if not math.isfinite(f) or (f == int(f) and "." not in v) else f"{f:.4g}"
    if isinstance(v, bool | np.bool_):
        return str(bool(v))
    if isinstance(v, int | np.integer):
        return str(int(v))
    if isinstance(v, float | np.floating):
        return f"{float(v):.4g}" if math.isfinite(v) else "-"
    return str(v)


def _facts_html(facts: dict[str, Any]) -> str:
    cells = "".join(
        f"<tr><th>{html.escape(k)}</th><td>{html.escape(_fmt(v))}</td></tr>"
        for k, v in facts.items()
        if v is not None
    )
    return f'<table class="facts">{cells}</table>'


def _read_json(path: Path) -> dict[str, Any]:
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: unreadable JSON ({exc})") from None
    if not isinstance(doc, dict):
        raise InputError(f"{path}: not a JSON object")
    return doc


_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:2em auto;
max-width:1100px;color:#222;padding:0 1em}
h1{font-size:1.5em}h2{font-size:1.2em;margin-top:1.6em}
table{border-collapse:collapse;margin:.5em 0;font-size:.9em}
th,td{border:1px solid #ddd;padding:4px 8px;text-align:left;vertical-align:top}
th{background:#f6f6f6}
.badge{padding:1px 6px;border-radius:3px;font-weight:600}
.badge.ok{background:#d4edda;color:#155724}.badge.bad{background:#f8d7da;color:#721c24}
.badge.na{background:#eee;color:#555}
.note{color:#555;font-size:.88em;margin:.2em 0 1.5em}
footer{color:#777;font-size:.8em;margin-top:3em}
"""


def render(title: str, top: str, figures: list[Figure]) -> str:
    """The report's HTML page: the tables on top, then each figure; plotly.js inlined.

    Parameters
    ----------
    title : str
        The page's title and first heading.
    top : str
        HTML (tables) shown above the figures.
    figures : list of Figure
        The figures, in order; each is drawn in a ``div`` with id ``fig-KEY`` and class
        ``fomas-figure``.

    Returns
    -------
    str
        A complete HTML document that needs nothing from the network.

    Examples
    --------
    >>> import plotly.graph_objects as go
    >>> page = render("t", "<p>hi</p>", [Figure("a", "A", go.Figure(go.Bar(y=[1])))])
    >>> page.startswith("<!DOCTYPE html>"), 'id="fig-a"' in page, "<script src" in page
    (True, True, False)
    """
    import plotly.io as pio
    import plotly.offline as po

    from fomas import __version__

    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{html.escape(title)}</title>",
        f"<style>{_CSS}</style>",
        f'<script type="text/javascript">{po.get_plotlyjs()}</script>',
        "</head><body>",
        f"<h1>{html.escape(title)}</h1>",
        top,
    ]
    for f in figures:
        div = pio.to_html(
            f.figure,
            full_html=False,
            include_plotlyjs=False,
            div_id=f"fig-{f.key}",
            auto_play=False,
            config={"responsive": True, "displaylogo": False},
        )
        div = div.replace('class="plotly-graph-div"', 'class="plotly-graph-div fomas-figure"', 1)
        parts.append(f"<h2>{html.escape(f.title)}</h2>{div}")
        if f.note:
            parts.append(f'<p class="note">{html.escape(f.note)}</p>')
    parts.append(
        f"<footer>Written by fomas {html.escape(__version__)}; figures by plotly.js, "
        "inlined: this file opens offline.</footer></body></html>"
    )
    return "\n".join(parts)


def report_kind(root: str | Path) -> str:
    """What ``root`` holds: ``"run"``, ``"compare"`` or ``"sweep"``.

    Parameters
    ----------
    root : str or path-like
        A directory that ``fomas run``, ``fomas compare`` or ``fomas sweep`` wrote.

    Returns
    -------
    str
        ``"sweep"`` (a ``sweep.json``), ``"compare"`` (a ``compare.json``) or ``"run"``
        (a ``results.nc``).

    Raises
    ------
    ConfigError
        When ``root`` is none of these.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> with tempfile.TemporaryDirectory() as d:
    ...     _ = (pathlib.Path(d) / "compare.json").write_text("{}")
    ...     report_kind(d)
    'compare'
    """
    root = Path(root)
    if not root.is_dir():
        raise ConfigError(f"DIR {root}: not a directory; give what fomas run/compare/sweep wrote")
    if (root / "sweep.json").exists():
        return "sweep"
    if (root / "compare.json").exists():
        return "compare"
    if (root / "results.nc").exists():
        return "run"
    raise ConfigError(
        f"DIR {root}: holds no results.nc, compare.json or sweep.json; give a directory "
        "that fomas run, fomas compare or fomas sweep wrote"
    )


_BUILDERS: dict[str, Callable[[Path], tuple[str, str, list[Figure]]]] = {
    "run": _run_report,
    "compare": _compare_report,
    "sweep": _sweep_report,
}


def write_report(root: str | Path, max_bytes: int = MAX_BYTES) -> Path:
    """Write ``root/report.html`` for the run, compare or sweep that ``root`` holds.

    The file is written atomically (complete or absent) and recorded in the directory's
    marker as fomas's own, so ``--force`` may later remove it. A ``report.html`` that
    fomas did not write is never replaced.

    Parameters
    ----------
    root : str or path-like
        The output directory of ``fomas run``, ``fomas compare`` or ``fomas sweep``.
    max_bytes : int, optional
        The largest report written (default :data:`MAX_BYTES`, 20 MiB).

    Returns
    -------
    pathlib.Path
        The report's path, ``root / "report.html"``.

    Raises
    ------
    ConfigError
        ``root`` is not a fomas output, or its ``report.html`` is not fomas's.
    OutputError
        The report would exceed ``max_bytes``, or could not be written.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from fomas.cli import main
    >>> with tempfile.TemporaryDirectory() as d:
    ...     out = pathlib.Path(d) / "r"
    ...     main(["run", "example2", "--out", str(out), "--quiet",
    ...           "--set", "simulation.t_end=0.05", "--set", "network.followers=3"])
    ...     p = write_report(out)
    ...     p.name, p.stat().st_size < MAX_BYTES
    0
    ('report.html', True)
    """
    from fomas.files import adopt, atomic_write, owned

    root = Path(root)
    kind = report_kind(root)
    target = root / "report.html"
    if kind == "sweep" and not (root / "metrics.nc").exists():
        raise ConfigError(
            f"DIR {root}: the sweep has not finished (no metrics.nc); run the same "
            "fomas sweep command again to complete it, then write its report"
        )
    mine = owned(root)
    parent = owned(root.parent) if mine is None else None
    if parent is not None and root.name in parent:
        raise ConfigError(
            f"DIR {root}: one part of the output in {root.parent}; write the report of "
            f"the whole: fomas report {root.parent}"
        )
    if mine is None:
        raise ConfigError(
            f"DIR {root}: not an output fomas wrote (no {'.fomas-output'} marker); "
            "fomas writes a report only into its own output"
        )
    if target.exists() and "report.html" not in mine:
        raise ConfigError(
            f"{target}: exists and fomas did not write it; move it away to write the report"
        )
    title, top, figs = _BUILDERS[kind](root)
    page = render(title, top, figs)
    data = page.encode("utf-8")
    if len(data) > max_bytes:
        raise OutputError(
            f"{target}: the report would take {len(data) / 2**20:.1f} MiB, above the "
            f"{max_bytes / 2**20:.0f} MiB limit; nothing was written"
        )
    # listed first: an interrupt between the two steps leaves fomas's own name in the
    # marker (a listed file that is missing is harmless), never a report it disowns
    adopt(root, [target])
    try:
        atomic_write(target, lambda p: p.write_bytes(data))
    except OSError as exc:
        raise OutputError(f"could not write {target}: {exc}") from None
    return target
