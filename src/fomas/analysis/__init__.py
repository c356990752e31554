"""What a run gives back, measured and drawn (SPEC §7).

:mod:`~fomas.analysis.metrics` turns a run's dataset into per-follower and swarm
metrics, checks the paper's claims, and builds the comparison table of several
controllers (Markdown, LaTeX, CSV); :mod:`~fomas.analysis.figures` draws the
paper-style figures as PNG files.
"""

from fomas.analysis.figures import FIGURES, make_figures
from fomas.analysis.metrics import (
    FOLLOWER_METRICS,
    SWARM_METRICS,
    TABLE_COLUMNS,
    claims,
    compare_table,
    follower_metrics,
    format_table,
    per_realization_metrics,
    select_realization,
    settling_time,
    summary,
    swarm_metrics,
    to_csv,
    to_latex,
    to_markdown,
)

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
