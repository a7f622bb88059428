"""Smoke tests of projmag.plotting.verdict: a Figure at book width with labelled, log axes."""

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from projmag.plotting import BOOK_WIDTH_IN  # noqa: E402
from projmag.plotting import verdict as pv  # noqa: E402


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def long_data(n=20):
    rng = np.random.default_rng(1)
    rows = []
    for panel in ("turntable, held out", "flight"):
        for pipeline, scale in (("paper's method", 1.5), ("best", 0.01)):
            for q in ("pitch", "roll"):
                rows += [{"panel": panel, "quantity": q, "pipeline": pipeline, "value": v}
                         for v in scale * rng.uniform(0.5, 1.5, n)]
    return pd.DataFrame(rows)


def test_error_spread_draws_panels_boxes_and_markers():
    fig = pv.error_spread(long_data(), markers={"flight": {"pitch": 1.9, "roll": 0.93}})
    assert isinstance(fig, Figure)
    assert fig.get_size_inches()[0] == pytest.approx(BOOK_WIDTH_IN)
    assert len(fig.axes) == 2
    assert "(deg)" in fig.axes[0].get_ylabel()
    for ax in fig.axes:
        assert ax.get_yscale() == "log"
        assert [t.get_text() for t in ax.get_xticklabels()] == ["pitch", "roll"]
    assert "(" in fig.get_supxlabel()
    # 2 pipelines x 2 quantities boxes per panel
    assert all(len(ax.patches) == 4 for ax in fig.axes)
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert labels == ["paper's method", "best", "paper (printed)"]
    # the markers sit on the flight panel only
    crosses = [ln for ln in fig.axes[1].get_lines() if ln.get_marker() == "x"]
    assert [ln.get_ydata()[0] for ln in crosses] == [1.9, 0.93]
    assert not [ln for ln in fig.axes[0].get_lines() if ln.get_marker() == "x"]


def test_error_spread_refuses_bad_data():
    with pytest.raises(ValueError, match="missing"):
        pv.error_spread(long_data().drop(columns="panel"))
    bad = long_data()
    bad.loc[0, "value"] = 0.0
    with pytest.raises(ValueError, match="positive"):
        pv.error_spread(bad)
