"""The paper's claims, judged on what was measured: the abstract's average error, section
5's containment, table 2's settling and table 1's saving (see :func:`claims`)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import xarray as xr

from fomas._checks import positive_float
from fomas.analysis.data import _check_dataset, _num, _Run, _run
from fomas.analysis.metrics import settling_time, summary
from fomas.errors import InputError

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
