"""The report of a lens folder (``report.html``), its plots and the parameter sweep.

* :func:`write_report` writes a self-contained ``report.html`` (:mod:`.html`);
* :mod:`.plots` holds the figures, each function returning ``(fig, ax)``;
* :func:`run_sweep` is the S × ω^l parameter study of the paper's Fig. 14 (:mod:`.sweep`).
"""

from __future__ import annotations

__all__ = ["write_report", "build_report_html", "run_sweep"]


def __getattr__(name):
    if name in ("write_report", "build_report_html"):
        from . import html

        return getattr(html, name)
    if name == "run_sweep":
        from . import sweep

        return sweep.run_sweep
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
