"""Fractions and intervals in the figures (slosh.plots), without a server: which runs are
below a closest-approach threshold, and what a crowded heatmap prints in its cells."""

from __future__ import annotations

import re

import pytest

from slosh import plots
from slosh.store.reports import TallyCounts
from slosh.sweeps.intervals import retrograde_interval


@pytest.mark.parametrize(
    ("threshold", "expected"),
    [
        (5.0, (0, 8, 2)),  # nothing below; the 2 runs that ended early (one came back at 14) unknown
        (12.0, (2, 6, 2)),  # 10 and 11; 12 is not below 12
        (14.5, (4, 5, 1)),  # 14 ended early but came that close: below for good
        (100.0, (5, 4, 1)),  # every retrograde run; the unflagged run that ended early unknown
    ],
)
def test_threshold_fraction_counts_runs_as_the_tally_does(threshold, expected):
    """10 runs: retrograde with closest approach 10, 11, 12, 14 (ended early) and 30; one
    retrograde without a value; 3 complete unflagged; 1 ended early unflagged."""
    values = [10.0, 11.0, 12.0, 14.0, 30.0, None]
    counts, fraction, interval = plots.threshold_fraction(
        values, [14.0], runs=10, incomplete=2, threshold=threshold
    )
    assert counts == expected
    k, not_below, unknown = expected
    assert fraction == pytest.approx(k / (k + not_below))
    assert interval == retrograde_interval(k, not_below, unknown)


def test_threshold_fraction_of_no_runs_has_no_interval():
    counts, fraction, interval = plots.threshold_fraction([], [], runs=0, incomplete=0, threshold=1.0)
    assert counts == (0, 0, 0) and fraction is None and interval is None


def _heatmap(nx: int, ny: int, cell: TallyCounts, incomplete_at=None) -> str:
    cells = {(i, j): cell for i in range(nx) for j in range(ny)}
    if incomplete_at is not None:
        cells[incomplete_at] = TallyCounts(cell.runs, cell.retrograde, 1, cell.not_retrograde - 1)
    return plots.retrograde_heatmap("a", list(range(nx)), "b", list(range(ny)), cells, fmt="svg").decode()


def _cell_texts(svg: str) -> list[str]:
    """Every text of the SVG that looks like a cell's (a count or a fraction)."""
    return [t.strip() for t in re.findall(r"<text[^>]*>([^<]*)<", svg)]


def test_a_few_cells_print_counts_fraction_and_interval():
    svg = _heatmap(3, 2, TallyCounts(35, 12, 0, 23))
    i = retrograde_interval(12, 23)
    assert svg.count("12/35") == 6
    assert svg.count(f"0.34 [{i.low:.2f},{i.high:.2f}]") == 6  # 12 of 35: 0.343


@pytest.mark.parametrize(("nx", "ny"), [(11, 11), (120, 1)])
def test_a_crowded_map_prints_fractions_only(nx, ny):
    """More than 120 cells, or cells too narrow for the whole text: the fraction alone, an
    asterisk where runs ended early."""
    svg = _heatmap(nx, ny, TallyCounts(4, 1, 0, 3), incomplete_at=(0, 0))
    texts = _cell_texts(svg)
    assert "1/4" not in texts and not any(re.search(r"\[\d", t) for t in texts)  # no interval
    assert texts.count("0.25") == nx * ny - 1
    assert texts.count("0.33*") == 1  # 1 of the 3 known; the fourth run ended early unflagged
    assert "cell: retrograde fraction of the runs whose answer is known" in svg


def test_a_cell_with_failed_runs_is_quoted_as_the_tally_quotes_it():
    """8 succeeded (3 came back, 5 did not) and 2 failed: the tally's interval, 3 to 5 of 10."""
    from slosh.plots.heatmap import _heatmap_text
    from slosh.sweeps.intervals import proportion_interval

    text, _size = _heatmap_text(TallyCounts(8, 3, 0, 5, 2), (400.0, 400.0))
    low, high = proportion_interval(3, 10)[0], proportion_interval(5, 10)[1]
    assert "+2 failed" in text and f"[{low:.2f},{high:.2f}]" in text
