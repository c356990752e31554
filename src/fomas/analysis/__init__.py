"""What a run gives back, measured and drawn (SPEC §7).

:mod:`~fomas.analysis.data` reads a run's dataset; :mod:`~fomas.analysis.metrics`
turns it into per-follower and swarm metrics (with the paper's claims, judged in
:mod:`fomas.paper.claims`); :mod:`~fomas.analysis.tables` builds the comparison table
of several controllers (Markdown, LaTeX, CSV) and the terminal table;
:mod:`~fomas.analysis.figures` draws the paper-style figures as PNG files.
"""

# Every name is imported at its first use (PEP 562), so that a submodule imports only
# what it needs: the figure process imports the figures (matplotlib) without the metrics'
# xarray and numba.
from fomas._lazy import exports

_WHERE = {
    "select_realization": "fomas.analysis.data",
    **dict.fromkeys(
        (
            "FOLLOWER_METRICS",
            "SWARM_METRICS",
            "follower_metrics",
            "per_realization_metrics",
            "settling_time",
            "summary",
            "swarm_metrics",
        ),
        "fomas.analysis.metrics",
    ),
    **dict.fromkeys(
        (
            "TABLE_COLUMNS",
            "compare_table",
            "format_table",
            "to_csv",
            "to_latex",
            "to_markdown",
        ),
        "fomas.analysis.tables",
    ),
    "FIGURES": "fomas.analysis.figures",
    "make_figures": "fomas.analysis.figures",
    "claims": "fomas.paper.claims",
}
__getattr__, __dir__ = exports(__name__, _WHERE, globals())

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
