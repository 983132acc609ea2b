"""``taxons report``: figures, tables and statistics from run stores and campaigns.

The package: :mod:`.make` (what a report is made of and where it goes: :func:`write_report`),
:mod:`.statistics` (the numbers: final coverage, uniformity, the tests, the paper's figures)
and :mod:`.rendering` (their markdown and CSV); the run digests it reads and writes are
:mod:`taxons.io.digest`, its figures :mod:`taxons.io.figures`.
"""

from taxons.tools.report.make import ReportError, find_stores, remake_command, write_report
from taxons.tools.report.statistics import (
    PAPER_BUDGET,
    PAPER_COMPARISONS,
    PAPER_FINAL_COVERAGE,
    holm,
)

__all__ = [
    "PAPER_BUDGET",
    "PAPER_COMPARISONS",
    "PAPER_FINAL_COVERAGE",
    "ReportError",
    "find_stores",
    "holm",
    "remake_command",
    "write_report",
]
