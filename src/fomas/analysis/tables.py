"""Tables of metrics: the comparison of several controllers (table 1) as Markdown,
LaTeX and CSV, and the terminal table of one run's summary."""

from __future__ import annotations

import csv
import io
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from fomas.analysis.data import _NULL, _num
from fomas.errors import InputError

__all__ = ["TABLE_COLUMNS", "compare_table", "format_table", "to_csv", "to_latex", "to_markdown"]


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

#: Columns added where a bound was computed (``fomas compare``): the max-norm error on
#: the bound's window, its ratio to the bound (mean over followers; 1.0 is optimal) and
#: the improvement of that error against the baseline row (table 2's last column).
BOUND_COLUMNS = (
    ("window_max_error", "Max inf-norm error, window"),
    ("gap_to_bound", "Gap to bound"),
    ("improvement_pct", "Improvement vs baseline [%]"),
)

_TABLE_FORMATS = {
    "window_max_error": ".3g",
    "gap_to_bound": ".2f",
    "improvement_pct": ".1f",
    "max_error_norm": ".4g",
    "late_max_error": ".3g",
    "settling_time": ".2f",
    "settling_time_5pct": ".2f",
    "final_error": ".3g",
    "events": "d",
    "communication_saving_pct": ".1f",
}


def compare_table(rows: Mapping[str, Mapping[str, Any]]) -> list[dict[str, Any]]:
    """The comparison table of several controllers (table 1), one dict per controller.

    Parameters
    ----------
    rows : mapping of str to dict
        ``{controller name: summary(ds)}`` (:func:`fomas.analysis.summary`), in the
        order of the table.

    Returns
    -------
    list of dict
        Keys of :data:`TABLE_COLUMNS`: ``controller``, ``max_error_norm`` (max over
        followers of ``max_error``), ``late_max_error`` (the same over the second half
        of the run), ``settling_time`` (``mean_settling_time``, absolute band),
        ``settling_time_5pct`` (``settling_time_all_5pct``: when every follower is within
        5 % of its initial error for good, table 1's criterion),
        ``final_error`` (``mean_final_error``), ``events`` (``events_total``),
        ``communication_saving_pct`` (percent); None where null. Times are in
        seconds.

    Raises
    ------
    fomas.errors.InputError
        When ``rows`` is not a mapping, or one of its values is not a summary dict.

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


def _columns(table: list[dict[str, Any]]) -> tuple[tuple[str, str], ...]:
    """:data:`TABLE_COLUMNS`, and :data:`BOUND_COLUMNS` where the rows carry them."""
    extra = any("gap_to_bound" in r for r in table)
    return TABLE_COLUMNS + BOUND_COLUMNS if extra else TABLE_COLUMNS


def _cell(key: str, value: Any) -> str:
    if value is None:
        return _NULL
    if key == "controller":
        return str(value)
    return format(value, _TABLE_FORMATS[key])


def to_markdown(rows: Any) -> str:
    """The comparison table as GitHub Markdown (null as "—").

    The columns are those of :data:`TABLE_COLUMNS`, and the bound's columns too where
    a row has ``gap_to_bound``; every column but the first is right-aligned.

    Parameters
    ----------
    rows : mapping or list of dict
        ``{controller name: summary}`` or the list from :func:`compare_table`.

    Returns
    -------
    str
        The table: header, alignment row and one line per controller, without a final
        newline (``|`` in a cell is escaped).

    Raises
    ------
    fomas.errors.InputError
        When ``rows`` is neither form.

    Examples
    --------
    >>> from fomas.analysis import to_markdown
    >>> rows = [{"controller": "ET-SMC", "max_error_norm": 1.5, "settling_time": 3.2,
    ...          "final_error": 0.001, "events": 120, "communication_saving_pct": 88.0}]
    >>> print(to_markdown(rows).splitlines()[-1])
    | ET-SMC | 1.5 | — | 3.20 | — | 0.001 | 120 | 88.0 |
    """
    table = _table(rows)
    cols = _columns(table)
    head = "| " + " | ".join(h for _, h in cols) + " |"
    align = "|:---|" + "---:|" * (len(cols) - 1)
    lines = [head, align]
    for r in table:
        cells = [_cell(k, r.get(k)).replace("|", r"\|") for k, _ in cols]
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

    The columns are those of :func:`to_markdown`; LaTeX's special characters in the
    cells and headers are escaped.

    Parameters
    ----------
    rows : mapping or list of dict
        ``{controller name: summary}`` or the list from :func:`compare_table`.
    booktabs : bool, optional
        Use ``\toprule``/``\midrule``/``\bottomrule`` (the ``booktabs`` package),
        else ``\hline``.

    Returns
    -------
    str
        The ``tabular`` environment, without a final newline.

    Raises
    ------
    fomas.errors.InputError
        When ``rows`` is neither form.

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
    cols = _columns(table)
    top, mid, bottom = (r"\toprule", r"\midrule", r"\bottomrule") if booktabs else (r"\hline",) * 3
    lines = [r"\begin{tabular}{l" + "r" * (len(cols) - 1) + "}", top]
    lines.append(" & ".join(_latex_escape(h) for _, h in cols) + r" \\")
    lines.append(mid)
    for r in table:
        cells = [_latex_escape(_cell(k, r.get(k))) for k, _ in cols]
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
    atomically, its folder created if needed. Where a row has ``gap_to_bound``, the
    keys of the bound's columns follow.

    Parameters
    ----------
    rows : mapping or list of dict
        ``{controller name: summary}`` or the list from :func:`compare_table`.
    path : str or os.PathLike
        The file to write.

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    fomas.errors.InputError
        When ``rows`` is neither form.

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> from fomas.analysis import to_csv
    >>> rows = [{"controller": "PID", "max_error_norm": 2.0, "settling_time": None,
    ...          "final_error": 0.5, "events": 10, "communication_saving_pct": 0.0}]
    >>> with tempfile.TemporaryDirectory() as d:
    ...     print(to_csv(rows, Path(d) / "table1.csv").read_text(), end="")
    controller,max_error_norm,late_max_error,settling_time,settling_time_5pct,final_error,events,communication_saving_pct
    PID,2.0,,,,0.5,10,0.0
    """
    table = _table(rows)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    keys = [k for k, _ in _columns(table)]
    writer.writerow(keys)
    for r in table:
        writer.writerow(["" if r.get(k) is None else r[k] for k in keys])
    out = Path(path)
    _atomic_write_text(out, buf.getvalue())
    return out


def format_table(summary: Mapping[str, Any]) -> str:
    """A plain-text table of a :func:`~fomas.analysis.summary` for the terminal (fixed width).

    A heading line (scenario, seed, ``q``, ``h`` and ``t_end`` in seconds, status), one
    line per follower, two lines of swarm metrics where ``summary["swarm"]`` is not
    empty, and one line per claim (with its bound, where ``fomas bound`` computed one).

    Parameters
    ----------
    summary : mapping
        A :func:`fomas.analysis.summary` dict (at least ``followers``; missing
        metrics print as "—").

    Returns
    -------
    str
        The table, lines joined by newlines (no final newline).

    Raises
    ------
    fomas.errors.InputError
        When ``summary`` is not a mapping with ``followers``.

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
        line = f"[{mark}] {c['claim']} ({c['source']}): {c['measured']}"
        if "bound" in c:  # what any controller can reach (fomas bound), where computed
            line += f"\n        {_bound_note(c)}"
        lines.append(line)
    return "\n".join(lines)


def _bound_note(c: Mapping[str, Any]) -> str:
    """A claim's bound in words: whose failure it is, or whether it could hold."""
    verdict, why = c["bound"]["verdict"], c["bound"]["measured"]
    if c["holds"]:
        return f"bound: {why}"
    if verdict == "no controller's":
        return f"no controller's failure: {why}"
    if verdict == "the controller's":
        return f"the controller's failure: {why}"
    return f"the bound does not decide whose failure it is: {why}"
