"""Results store and reports, built from run directories alone (docs/analysis.md).

    store    run directories -> one tidy table of evaluation returns (+ a table of runs)
    scores   per-task IQM, the paper's best/last protocols, rliable aggregates
    tables   the paper's Tables 1/2 and appendix per-task tables (Markdown, LaTeX, CSV)
    figures  aggregate IQM, performance profiles, probability of improvement, learning curves,
             M/Q distributions (PNG and PDF)
    html_page  report.html: all of it on one self-contained page (inline CSS, base64 figures)
    report   ``build_report``: all of the above under <results_root>/reports/<grid>/

``from analysis import build_report`` imports the report lazily (matplotlib only when used).
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {"build_report": "analysis.report", "check_poolable": "analysis.store",
            "collect_runs": "analysis.store", "load_store": "analysis.store",
            "read_store": "analysis.store", "save_store": "analysis.store"}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'analysis' has no attribute {name!r}")
