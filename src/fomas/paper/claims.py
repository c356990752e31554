"""The paper's claims, judged on what was measured: the abstract's average error, section
5's containment, table 2's settling and table 1's saving (see :func:`claims`)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from fomas._checks import positive_float
from fomas.analysis.data import _check_dataset, _num, _Run, _run
from fomas.analysis.metrics import settling_time, summary
from fomas.errors import InputError

if TYPE_CHECKING:
    import xarray as xr

__all__ = ["claims"]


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
    ds : xarray.Dataset
        A run's dataset (see :mod:`fomas.analysis.metrics`).
    metrics : mapping or None, optional
        Its :func:`~fomas.analysis.summary` (computed when None); containment, settling
        and events are read from it, the error curve from ``ds``.
    threshold : float, optional
        The abstract's claim: the swarm-average error norm stays at or below
        ``threshold`` (> 0) for every saved ``t >= within`` (0.02 in the paper).
    within : float, optional
        The time of the abstract's claim, in seconds (5 s in the paper).
    realization : int or None, optional
        Which realization, as in :func:`~fomas.analysis.summary`.

    Returns
    -------
    list of dict
        ``{"claim", "source", "holds", "measured"}`` for the abstract's error claim
        (source ``"abstract"``), containment in the hull (``"section 5"``), every
        follower settled into the summary's band by 5.2 s (``"table 2"``) and the
        saving against periodic communication (``"table 1"``, holds when > 0). A run
        that did not end ``"ok"`` fails the first three. ``measured`` says, in words,
        what the verdict rests on.

    Raises
    ------
    fomas.errors.InputError
        When ``ds`` is not a dataset or lacks what is measured, ``threshold`` is not
        positive, ``within`` is not a number, or ``metrics`` is not a summary dict.

    Examples
    --------
    Two followers whose errors decay as ``exp(-t)`` and ``exp(-2 t)``:

    >>> import numpy as np
    >>> import xarray as xr
    >>> from fomas.analysis import claims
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
    >>> [(c["source"], c["holds"]) for c in claims(ds)]
    [('abstract', True), ('section 5', True), ('table 2', True), ('table 1', True)]
    >>> abstract = claims(ds, within=1.0)[0]
    >>> abstract["holds"], abstract["measured"]
    (False, 'mean error at most 0.252 for t >= 1 s, below 0.02 from t = 3.26 s')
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
