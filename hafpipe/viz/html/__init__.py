"""Self-contained HTML pages: the run report and the batch report.

* :mod:`.page` — escaping, numbers, tables, the page frame (inline CSS);
* :mod:`.run_page` — :func:`run_page`, the page of one run (``report.html``);
* :mod:`.batch_page` — :func:`batch_page`, the page of a batch (``OUT/report.html``);
* :mod:`.viewer` — an inline canvas viewer of 3D points (no JS library);
* :mod:`.svg` — small inline SVG bar charts.

Nothing here reads files or fetches anything: the callers
(:mod:`hafpipe.stages.report`, :mod:`hafpipe.eval.batch_report`) gather
the data; the pages hold no external URL.
"""
from .batch_page import batch_page
from .page import DASH, esc, url
from .run_page import run_page

__all__ = ["run_page", "batch_page", "esc", "url", "DASH"]
