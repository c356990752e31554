"""The paper's table 1: every baseline and the proposed scheme on one scenario and seed.

Each row is the scenario with a few ``--set`` overrides, so every row can be rerun on
its own with ``fomas run NAME --set ...`` and gives the same numbers. All rows keep the
scenario's plant, faults, saturation, delay, disturbances, noise, network and seed;
they differ only in the controller and the trigger (SPEC §4, "Baselines"):

==================================  ========================================================
row                                 controller and trigger
==================================  ========================================================
``no fault tolerance``              sliding-mode law without adaptation (rho_hat = 1,
                                    f_hat = d_hat = 0), periodic (every step)
``fault tolerance only``            adaptive sliding-mode law (rho, bias, disturbance
                                    estimated), no anti-windup, periodic
``fault tolerance + saturation``    the adaptive law with anti-windup (conditional
                                    integration), periodic: time-triggered
``proposed (event-triggered)``      the adaptive law with anti-windup and Theorem 1's delay
                                    term ``H`` (when set), with the scenario's event trigger
``scenario law``                    only when the scenario's own law is not the sliding-mode
                                    law (the paper's examples use ``u = -K C e``): that law
                                    with the scenario's trigger, as written in the file
``memory-aware MPC``                fomas's receding-horizon law (``controller.law = "mpc"``,
                                    its defaults, the scenario's saturation and delay),
                                    measuring and sending at its own updates only (a
                                    periodic trigger at its ``every``, 0.02 s); only where
                                    the law applies (one shared follower and leader model,
                                    no leader reference)
==================================  ========================================================

The sliding-mode rows need ``C B`` invertible. The surface, gains and adaptation rates
come from the scenario's ``[compare]`` table, else from its controller when that is the
sliding-mode law, else ``C = C_file + B^T`` (the file's surface with the velocity added:
``C = [1 0]`` with ``B = [0; 1]`` becomes ``[1 1]``), the file's ``K`` and ``eta = 0.1``.
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np

from fomas.control.laws import surface_matrix
from fomas.control.mpc import MPCLaw
from fomas.errors import ConfigError, InputError

__all__ = ["BASELINES", "baseline_overrides", "table1_claims"]

BASELINES = (
    "no fault tolerance",
    "fault tolerance only",
    "fault tolerance + saturation",
    "proposed (event-triggered)",
)
SCENARIO_LAW = "scenario law"
MPC_ROW = "memory-aware MPC"

_SMC_KEYS = ("eta", "gamma_rho", "gamma_f", "gamma_d", "rho_min", "boundary_layer", "H")


def _toml(v: Any) -> str:
    """A value in TOML syntax for ``--set``."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, np.ndarray):
        v = v.tolist()
    return json.dumps(v)


def _surface(sc) -> tuple[list, Any]:
    """The sliding-mode surface and gain of the fault-tolerant rows."""
    d = sc.data
    cmp, ctrl = d["compare"], d["controller"]
    ag = sc.agents()
    n, m = ag.n, ag.m
    # the file's K is the sliding-mode gain only for the plain and sliding-mode laws
    K = cmp.get("K", ctrl.get("K", 2.0) if ctrl["law"] in ("plain", "smc") else 2.0)
    if "C" in cmp:
        C = cmp["C"]
    elif ctrl["law"] == "smc" and "C" in ctrl:
        C = ctrl["C"]
    else:
        if "C" in ctrl:
            base = surface_matrix(ctrl["C"], n, m)
        else:
            base = np.zeros((m, n))
            base[:, list(ag.position_index)[:m]] = np.eye(m)[:, : min(m, len(ag.position_index))]
        if ag.B.ndim != 2:
            raise ConfigError(
                f"{sc.source}: the comparison needs one shared `B`; give `compare.C` explicitly"
            )
        C = (base + ag.B.T).tolist()
    try:
        Cm = surface_matrix(C, n, m)
    except InputError as exc:
        raise ConfigError(f"{sc.source}: [compare]: {exc}") from None
    if ag.B.ndim == 2 and abs(np.linalg.det(Cm @ ag.B)) < 1e-12:
        raise ConfigError(
            f"{sc.source}: `compare.C` = {Cm.tolist()} gives C B = {(Cm @ ag.B).tolist()}, "
            "not invertible; the sliding-mode rows need an invertible C B"
        )
    return Cm.tolist(), K


def _inline(table: dict) -> str:
    """A dict as a TOML inline table."""
    return "{ " + ", ".join(f"{k} = {_toml(v)}" for k, v in table.items()) + " }"


def baseline_overrides(sc) -> dict[str, list[str]]:
    """``{row name: --set overrides}`` for table 1 on the scenario ``sc``.

    Each row replaces the ``[controller]`` table (and, for the time-triggered rows, the
    ``[trigger]`` table) whole. The sliding-mode surface ``C``, gain ``K`` and the
    adaptation settings come from ``[compare]``, else from the scenario's controller
    when it is the sliding-mode law, else from the defaults in the module docstring.

    Parameters
    ----------
    sc : fomas.scenario.Scenario
        The scenario every row starts from.

    Returns
    -------
    dict of str to list of str
        ``{row name: overrides}`` for the rows of :data:`BASELINES`, in that order,
        each a list of ``key=value`` items for
        :meth:`fomas.scenario.Scenario.with_overrides` (or ``--set``); plus
        ``"scenario law"`` with no overrides when the scenario's law is not the
        sliding-mode law, and ``"memory-aware MPC"`` (the ``"mpc"`` law
        with its defaults, sampled at its updates) where that law applies.

    Raises
    ------
    fomas.errors.ConfigError
        When the rows' surface cannot be built: no shared ``B`` to derive it from, a
        malformed ``compare.C``, or ``C B`` not invertible.

    Examples
    --------
    >>> from fomas.scenario import load
    >>> rows = baseline_overrides(load("example2"))
    >>> list(rows)  # doctest: +NORMALIZE_WHITESPACE
    ['no fault tolerance', 'fault tolerance only', 'fault tolerance + saturation',
     'proposed (event-triggered)', 'scenario law', 'memory-aware MPC']
    >>> print(rows["proposed (event-triggered)"][0])
    controller={ law = "smc", C = [[1.0, 1.0]], K = 2.5, eta = 0.1, adaptive = true, anti_windup = true }
    >>> rows["no fault tolerance"][1]
    'trigger={ kind = "periodic", period = 0.0 }'
    """  # noqa: E501
    d = sc.data
    cmp, ctrl = d["compare"], d["controller"]
    C, K = _surface(sc)
    smc: dict[str, Any] = {"law": "smc", "C": C, "K": K}
    for k in _SMC_KEYS:
        if k in cmp:
            smc[k] = cmp[k]
        elif ctrl["law"] == "smc" and k in ctrl:
            smc[k] = ctrl[k]
    smc.setdefault("eta", 0.1)
    no_h = {k: v for k, v in smc.items() if k != "H"}
    periodic = 'trigger={ kind = "periodic", period = 0.0 }'
    rows = {
        BASELINES[0]: [f"controller={_inline({**no_h, 'adaptive': False})}", periodic],
        BASELINES[1]: [
            f"controller={_inline({**no_h, 'adaptive': True, 'anti_windup': False})}",
            periodic,
        ],
        BASELINES[2]: [
            f"controller={_inline({**no_h, 'adaptive': True, 'anti_windup': True})}",
            periodic,
        ],
        BASELINES[3]: [f"controller={_inline({**smc, 'adaptive': True, 'anti_windup': True})}"],
    }
    if ctrl["law"] != "smc":
        rows[SCENARIO_LAW] = []
    if _mpc_applies(sc):
        every = _toml(MPCLaw.every)
        rows[MPC_ROW] = [
            'controller={ law = "mpc" }',
            f'trigger={{ kind = "periodic", period = {every} }}',
        ]
    return rows


def _mpc_applies(sc) -> bool:
    """Whether the ``"mpc"`` law can predict the scenario's followers (its ``check``)."""
    import warnings

    try:
        with warnings.catch_warnings():  # the rows' own build reports the scenario's warnings
            warnings.simplefilter("ignore")
            MPCLaw().check(sc.swarm().context())
    except InputError:
        return False
    return True


def _settle(row: dict) -> float:
    v = row.get("settling_time_5pct")
    return np.inf if v is None else float(v)


def table1_claims(table: list[dict], summaries: dict[str, dict]) -> list[dict]:
    """Table 1's ordering claims, judged on the measured rows (``compare_table`` output).

    Four claims, each ``{"claim", "source": "table 1", "holds", "measured"}``: the
    proposed scheme settles fastest (every follower within 5 % of its initial error),
    then fault tolerance + saturation, then fault tolerance only; the proposed scheme
    has the smallest error over the second half of the run; it has fewer events than
    the two time-triggered fault-tolerant rows; and without fault tolerance the swarm
    does not settle (the run did not end ``"ok"``, or never all within 5 %).

    Parameters
    ----------
    table : list of dict
        The rows of :func:`fomas.analysis.compare_table`, found by their
        ``controller``; read are ``settling_time_5pct``, ``late_max_error`` and
        ``events``, and ``final_error`` of the first row.
    summaries : dict of str to dict
        ``{row name: summary(ds)}``; only the ``status`` of the
        ``"no fault tolerance"`` row is read.

    Returns
    -------
    list of dict
        The four claims in the order above, or ``[]`` when a row of
        :data:`BASELINES` is missing from ``table``. A null settling time or late
        error counts as infinite.

    Examples
    --------
    >>> from fomas.paper.baselines import BASELINES, table1_claims
    >>> def row(name, settle, late, events, final=0.0):
    ...     return {"controller": name, "settling_time_5pct": settle, "late_max_error": late,
    ...             "events": events, "final_error": final}
    >>> table = [row(BASELINES[0], None, 3.0, 6000, final=2.5), row(BASELINES[1], 40.0, 0.2, 6000),
    ...          row(BASELINES[2], 25.0, 0.05, 6000), row(BASELINES[3], 18.0, 0.01, 900)]
    >>> out = table1_claims(table, {BASELINES[0]: {"status": "ok"}})
    >>> [c["holds"] for c in out]
    [True, True, True, True]
    >>> print(out[0]["measured"])
    proposed (event-triggered): all within 5 % from 18 s; fault tolerance + saturation: all within 5 % from 25 s; fault tolerance only: all within 5 % from 40 s
    >>> table1_claims(table[:3], {})
    []
    """  # noqa: E501
    by = {r["controller"]: r for r in table}
    if not all(b in by for b in BASELINES):
        return []
    rows4 = [by[b] for b in BASELINES]
    none, ft, fts, prop = rows4

    def fmt(r):
        st = r["settling_time_5pct"]
        return f"{r['controller']}: all within 5 % {'never' if st is None else f'from {st:.3g} s'}"

    out = []
    ordered = _settle(prop) <= _settle(fts) <= _settle(ft) and np.isfinite(_settle(prop))
    out.append(
        {
            "claim": "the proposed scheme settles fastest (every follower within 5 % of its "
            "initial error), then fault tolerance + saturation, then fault tolerance only "
            "(≈18 s < ≈25 s < >40 s)",
            "source": "table 1",
            "holds": bool(ordered),
            "measured": "; ".join(fmt(r) for r in (prop, fts, ft)),
        }
    )
    late = [np.inf if r["late_max_error"] is None else r["late_max_error"] for r in rows4]
    out.append(
        {
            "claim": "the proposed scheme has the smallest error norm once past the transient "
            "(max over the second half of the run; table 1: very low < low < moderate < high)",
            "source": "table 1",
            "holds": bool(late[3] <= min(late[:3])),
            "measured": ", ".join(
                f"{r['controller']} {v:.3g}" for r, v in zip(rows4, late, strict=True)
            ),
        }
    )
    out.append(
        {
            "claim": "the proposed scheme triggers sparsely: fewer events than the "
            "time-triggered rows",
            "source": "table 1",
            "holds": bool(prop["events"] < min(ft["events"], fts["events"])),
            "measured": f"{prop['events']} events against {fts['events']} time-triggered",
        }
    )
    s0 = summaries[BASELINES[0]]
    unstable = s0["status"] != "ok" or none["settling_time_5pct"] is None
    out.append(
        {
            "claim": "without fault tolerance the swarm does not settle (table 1: unstable)",
            "source": "table 1",
            "holds": bool(unstable),
            "measured": (
                f"status {s0['status']}, "
                + (
                    "never all within 5 %"
                    if none["settling_time_5pct"] is None
                    else f"all within 5 % from {none['settling_time_5pct']:.3g} s"
                )
                + f", final error {none['final_error']:.3g}"
            ),
        }
    )
    return out
