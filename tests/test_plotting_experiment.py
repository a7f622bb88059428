"""Smoke tests of projmag.plotting.experiment: each function returns a Figure with labelled axes."""

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from projmag.plotting import experiment as pe  # noqa: E402

QUANTITIES = ["x_field", "y_field", "z_field", "pitch", "roll"]


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def _trace_data(n=720):
    index = np.arange(n)
    heading = np.repeat([0.0, 45.0], n // 2)
    reference = np.mod(index, 360).astype(float)
    solved = np.mod(reference + 2.0, 360.0)
    return index, solved, reference, heading


def _assert_labelled(fig):
    assert isinstance(fig, Figure)
    axes = fig.get_axes()
    assert axes
    for ax in axes:
        assert ax.get_ylabel()
    assert any(ax.get_xlabel() for ax in axes)


def test_heading_changes_are_found():
    np.testing.assert_array_equal(pe._heading_changes([0, 0, 1, 1, 1, 2]), [2, 5])


def test_wrapped_difference():
    np.testing.assert_allclose(pe._wrapped_deg([358.0, -358.0, 10.0]), [-2.0, 2.0, 10.0])


@pytest.mark.parametrize("show_error", [False, True])
def test_attitude_trace(show_error):
    index, solved, reference, heading = _trace_data()
    fig = pe.attitude_trace(index, solved, reference, heading, "roll", show_error=show_error,
                            title="roll")
    _assert_labelled(fig)
    assert len(fig.get_axes()) == (2 if show_error else 1)
    assert "deg" in fig.get_axes()[0].get_ylabel()
    # one dashed line per heading change on the angle panel
    dashed = [ln for ln in fig.get_axes()[0].get_lines() if ln.get_linestyle() == "--"]
    assert len(dashed) == 1
    if show_error:
        err_line = fig.get_axes()[1].get_lines()[0]
        np.testing.assert_allclose(err_line.get_ydata(), 2.0, atol=1e-9)


def test_attitude_trace_overlay_pitch():
    index, _, _, heading = _trace_data()
    ref = np.zeros(index.size)
    fig = pe.attitude_trace(index, {"raw": ref + 5.0, "compensated": ref + 0.1}, ref, heading,
                            "pitch", show_error=True)
    _assert_labelled(fig)
    labels = [t.get_text() for t in fig.get_axes()[0].get_legend().get_texts()]
    assert "raw" in labels and "compensated" in labels


def _table():
    rng = np.random.default_rng(1)
    return pd.DataFrame(
        {"paper before %": rng.uniform(15, 30, 5), "ours before %": rng.uniform(15, 30, 5),
         "paper after %": rng.uniform(1, 3, 5), "ours after %": rng.uniform(1, 3, 5)},
        index=QUANTITIES,
    )


def test_table3_bars():
    fig = pe.table3_bars(_table())
    _assert_labelled(fig)
    axes = fig.get_axes()
    assert len(axes) == 2
    for ax in axes:
        assert "%" in ax.get_ylabel() and ax.get_xlabel()
        assert len(ax.patches) == 10  # 5 quantities x (paper, ours)
        assert [t.get_text() for t in ax.get_xticklabels()][0] == "X field"


def test_table3_bars_needs_before_and_after():
    with pytest.raises(ValueError, match="before"):
        pe.table3_bars(_table()[["paper before %"]])


def test_grouped_bars_log():
    fig = pe.grouped_bars(_table(), "error (%)", log=True)
    _assert_labelled(fig)
    ax = fig.get_axes()[0]
    assert ax.get_yscale() == "log"
    assert ax.get_ylabel() == "error (%)"
    assert len(ax.patches) == 20


def test_monte_carlo_spread():
    rng = np.random.default_rng(2)
    samples = pd.DataFrame(rng.normal(2.5, 0.01, (20, 5)), columns=QUANTITIES)
    paper = dict(zip(QUANTITIES, [2.57, 2.06, 1.89, 2.11, 1.03], strict=True))
    fig = pe.monte_carlo_spread(samples, paper=paper)
    _assert_labelled(fig)
    ax = fig.get_axes()[0]
    assert "%" in ax.get_ylabel()
    assert len(ax.get_xticklabels()) == 5
