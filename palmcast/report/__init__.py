"""The study's Markdown report: the paper's tables filled from the trials, figures, provenance."""

from palmcast.report.errors import ReportError
from palmcast.report.render import ReportInputs, build, load_paper, markdown_table
from palmcast.report.tables import Table, count_cell, count_outcome, table1, table2, table3

__all__ = [
    "ReportError",
    "ReportInputs",
    "Table",
    "build",
    "count_cell",
    "count_outcome",
    "load_paper",
    "markdown_table",
    "table1",
    "table2",
    "table3",
]
