"""Smoke tests of projmag.plotting.beyond_attitude: each returns a book-width Figure with
labelled axes and draws what it was given."""

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402

from projmag.plotting import BOOK_WIDTH_IN  # noqa: E402
from projmag.plotting import beyond_attitude as pb  # noqa: E402


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def labelled(fig):
    assert fig.get_size_inches()[0] == pytest.approx(BOOK_WIDTH_IN)
    axes = [ax for ax in fig.axes if ax.get_label() != "<colorbar>"]
    assert all(ax.get_xlabel() or ax.get_title(loc="left") or ax.get_title() for ax in axes)
    return axes


def test_error_bars_one_bar_per_value():
    errors = pd.DataFrame({"pitch (deg)": [2.0, 0.01], "roll (deg)": [1.1, 0.012]},
                          index=["paper", "aligned"])
    (ax,) = labelled(pb.error_bars(errors))
    assert len(ax.patches) == 4 and ax.get_xscale() == "log"


def test_error_traces_one_panel_per_trace_with_heading_bands():
    t = np.arange(100) / 10.0
    fig = pb.error_traces(t, {"pitch": np.sin(t), "roll": np.cos(t)}, "error (deg)",
                          heading=np.repeat(np.arange(4), 25))
    axes = labelled(fig)
    assert len(axes) == 2 and axes[-1].get_xlabel() == "time (s)"
    assert all(ax.get_ylabel() == "error (deg)" for ax in axes)


def test_failure_heatmap_annotates_every_cell():
    fractions = pd.DataFrame([[0.0, 0.5], [1.0, np.nan]], index=["rule a", "rule b"],
                             columns=["flight", "crossing"])
    fig = pb.failure_heatmap(fractions)
    texts = [t.get_text() for t in fig.axes[0].texts]
    assert texts == ["0 %", "50 %", "100 %", "n/a"]


def test_pitch_traces_and_sensitivity_and_temperature_order():
    t = np.linspace(0, 1, 50)
    fig = pb.pitch_traces(t, 40 - 10 * t, {"previous": 40 - 10 * t, "nearest 0": 10 * t},
                          merge_deg=35.0, title="crossing")
    assert len(labelled(fig)) == 2
    x = np.array([1.0, 10.0, 100.0])
    fig = pb.sensitivity([{"x": x, "curves": {"pitch": x / 100}, "predicted": {"pitch": x / 90},
                           "xlabel": "σ (nT)", "ylabel": "error (deg)", "log": True}])
    (ax,) = labelled(fig)
    assert ax.get_xscale() == "log" and len(ax.get_lines()) == 2
    temps = np.array([-40.0, 20.0, 60.0, 85.0])
    fig = pb.temperature_order(temps, np.array([[300.0, 4.0], [1.0, 1.0], [300.0, 5.0],
                                                [1500.0, 8.0]]), [1, 2], calibrated_range=(-40, 60))
    (ax,) = labelled(fig)
    assert ax.get_yscale() == "log" and len(ax.get_lines()) == 2
