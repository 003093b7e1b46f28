"""The PDF's table pages: a wide table (the trials, 15 columns) fits the page's width, its
long cells wrapped and its pages filled by lines, not cut at the page's right edge."""

from __future__ import annotations

import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg

from fesapp.report.export import load_report
from fesapp.report.pdffile import ROWS_PER_PAGE, _table_pages
from fesapp.report.tables import Table, controller_table, trials_table


@pytest.fixture(scope="module")
def report(fixed):
    return load_report(fixed.store, fixed.actor, fixed.session_id)


def _extent(fig):
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    (table,) = fig.axes[0].tables
    return table.get_window_extent(canvas.get_renderer()), fig.bbox


def test_the_trials_table_fits_the_page_width(report) -> None:
    for table in (trials_table(report), controller_table(report)):
        (make,) = _table_pages(table)
        drawn, page = _extent(make())
        assert page.x0 <= drawn.x0 and drawn.x1 <= page.x1, (table.title, drawn, page)
        assert page.y0 <= drawn.y0, (table.title, drawn, page)


def test_wrapped_rows_fill_pages_by_lines() -> None:
    reason = "the elbow-angle sensor stopped sending, so stimulation was stopped at once"
    rows = tuple((str(i), "aborted", reason) for i in range(ROWS_PER_PAGE))
    table = Table("Trials", ("trial", "status", "why it stopped"), rows, wide=True)
    pages = _table_pages(table)
    assert len(pages) > 1  # 30 rows of 3 lines each: more than one page of 30 lines
    drawn, page = _extent(pages[0]())
    assert page.y0 <= drawn.y0 and drawn.x1 <= page.x1
    narrow = Table("Safety events", ("kind", "what happened"), (("note", reason),) * 30)
    assert len(_table_pages(narrow)) == 1  # a narrow table keeps one line a row
