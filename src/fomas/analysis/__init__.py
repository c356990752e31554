"""What a run gives back, measured and drawn (SPEC §7).

:mod:`~fomas.analysis.data` reads a run's dataset; :mod:`~fomas.analysis.metrics`
turns it into per-follower and swarm metrics (with the paper's claims, judged in
:mod:`fomas.paper.claims`); :mod:`~fomas.analysis.tables` builds the comparison table
of several controllers (Markdown, LaTeX, CSV) and the terminal table;
:mod:`~fomas.analysis.figures` draws the paper-style figures as PNG files.
"""

from fomas.analysis.data import select_realization
from fomas.analysis.metrics import (
    FOLLOWER_METRICS,
    SWARM_METRICS,
    follower_metrics,
    per_realization_metrics,
    settling_time,
    summary,
    swarm_metrics,
)
from fomas.analysis.tables import (
    TABLE_COLUMNS,
    compare_table,
    format_table,
    to_csv,
    to_latex,
    to_markdown,
)


def __getattr__(name: str):
    # the figures import matplotlib (a third of a second): only when asked for
    if name in ("FIGURES", "make_figures"):
        from fomas.analysis import figures

        return getattr(figures, name)
    # fomas.paper.claims reads runs through fomas.analysis.data: imported here eagerly, a
    # fresh `import fomas.paper.claims` would find this package half-initialised
    if name == "claims":
        from fomas.paper.claims import claims

        return claims
    raise AttributeError(f"module 'fomas.analysis' has no attribute {name!r}")


__all__ = [
    "FIGURES",
    "FOLLOWER_METRICS",
    "SWARM_METRICS",
    "TABLE_COLUMNS",
    "claims",
    "compare_table",
    "follower_metrics",
    "format_table",
    "make_figures",
    "per_realization_metrics",
    "select_realization",
    "settling_time",
    "summary",
    "swarm_metrics",
    "to_csv",
    "to_latex",
    "to_markdown",
]
