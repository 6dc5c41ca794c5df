"""The figures a designer puts in a report: each is written, and the scales that make it
readable are the data's own (no model solve: the inputs are built by hand)."""

from __future__ import annotations

import numpy as np
import pytest

from jaxvib.analysis.sweep import SweepResult
from jaxvib.analysis.updating import Target, UpdateResult
from jaxvib.estimators.sobol import sobol_indices
from jaxvib.report.fig4 import _default_axis, draw_panel
from jaxvib.report.figure import pyplot
from jaxvib.report.sobol_chart import sobol_png
from jaxvib.report.summary import histogram_png
from jaxvib.report.sweep import sweep_png
from jaxvib.report.updating import figure as update_png

PNG = b"\x89PNG\r\n\x1a\n"


def test_sobol_bar_chart(tmp_path):
    rng = np.random.default_rng(1)
    fa, fb = rng.normal(size=64), rng.normal(size=64)
    res = sobol_indices(fa, fb, rng.normal(size=(64, 3)), names=["a", "b", "c"], n_boot=20)
    assert sobol_png(res, tmp_path / "s.png").read_bytes()[:8] == PNG


def test_sweep_curve_marks_points_that_are_not_ok(tmp_path):
    values = np.linspace(1.0, 2.0, 5)
    res = SweepResult(
        name="K_t", formulation="absolute", rule="lowest", targets={"K_t": 0.0}, values=values,
        mlrf_hz=values * 2, mlrf_mode=np.zeros(5, int), mlrf_label=("x",) * 5,
        status=np.array([0, 0, 2, 0, 0], dtype=np.int8), frequencies_hz=np.ones((5, 2)),
    )  # fmt: skip
    assert sweep_png([res], tmp_path / "w.png").read_bytes()[:8] == PNG


def test_histogram_with_threshold_and_quantiles(tmp_path):
    values = np.random.default_rng(2).normal(10.0, 1.0, 500)
    path = histogram_png(values, tmp_path / "h.png", below=9.0, left_out={"unstable": 3})
    assert path.read_bytes()[:8] == PNG


def test_update_figure_with_an_undetermined_parameter(tmp_path):
    p = ("K_t", "m_t")
    res = UpdateResult(
        parameters=p, targets=(Target("mode:18", "mode:18", 10.86),),
        nominal={"K_t": 2e5, "m_t": 500.0}, estimate={"K_t": 2.4e5, "m_t": 450.0},
        bounds={k: (1.0, 1e9) for k in p}, active_bounds={}, se_log={"K_t": 0.05, "m_t": np.inf},
        correlation=np.eye(2), singular_values=np.array([0.5, 0.0]), right_vectors=np.eye(2),
        undetermined=("m_t",), nominal_hz=np.array([10.0]), fitted_hz=np.array([10.86]),
        residuals=np.zeros(1), mac=np.ones(1), mac_margin=np.ones(1), fitted_mode=np.array([17]),
        s2=1e-4, s2_source="assumed sigma", success=True, message="", n_evaluations=3,
    )  # fmt: skip
    update_png(res, tmp_path / "u.png")
    assert (tmp_path / "u.png").read_bytes()[:8] == PNG


@pytest.mark.parametrize("low, high", [(0.6, 0.72), (5.0, 5.2), (0.0, 3.0)])
def test_the_default_curve_gets_an_axis_of_its_own_range(low, high):
    """Fig. 4's right axis spans the default curve with margins of 10 % of its range (of 5 % of
    its top where it is flatter than that, so round-off is not magnified), not the panel's
    0..14 Hz: the curve fills most of the height, so its trend is visible."""
    plt = pyplot()
    fig, ax = plt.subplots()
    _default_axis(ax, np.linspace(low, high, 7), "tab:blue")
    bottom, top = ax.get_ylim()
    assert bottom <= low and top >= high
    span = max(high - low, 0.05 * high)
    assert top - bottom <= 1.2 * span * (1 + 1e-12) or (bottom == 0.0 and top <= high + span)
    plt.close(fig)


def test_fig4_draws_the_default_rule_in_a_strip_of_its_own():
    """Issue 26.4: the default curve on a second y-axis of the same plot read as if it were on
    the first. Now it is alone in the strip below (its own axis, labelled as its own scale),
    and the plot above holds the paper and the other rules on one axis: no twinned axes."""
    from types import SimpleNamespace

    import pandas as pd

    values = np.array([1.0, 2.0, 3.0])
    curves = {"default": np.array([0.6, 0.65, 0.7]), "best": np.array([9.0, 10.0, 11.0])}
    run = SimpleNamespace(
        summary=pd.DataFrame({"sweep": ["k"], "best_rule": ["best"], "best_reading": ["r"],
                              "best_formulation": ["f"], "best_mean_rel_err": [0.1]}),
        default_formulation="f", default_rule="default", rules=("default", "best"),
        curve=lambda sweep, reading, formulation, rule: curves[rule],
    )  # fmt: skip
    sweep = SimpleNamespace(name="k", label="k sweep", unit="N/m x", default_reading="r",
                            values=values, paper_hz=np.array([10.0, 11.0, 12.0]))  # fmt: skip
    model = SimpleNamespace(presets={})
    plt = pyplot()
    fig, (ax, strip) = plt.subplots(2, 1, sharex=True)
    draw_panel(ax, strip, run, model, sweep)
    assert len(fig.axes) == 2  # no twin: each plotted curve has exactly one y axis
    assert [list(line.get_ydata()) for line in strip.get_lines()] == [[0.6, 0.65, 0.7]]
    above = [list(line.get_ydata()) for line in ax.get_lines()]
    assert [0.6, 0.65, 0.7] not in above and [9.0, 10.0, 11.0] in above
    assert "own scale" in strip.get_ylabel() and "other rules" in ax.get_ylabel()
    low, high = strip.get_ylim()
    assert low <= 0.6 and high >= 0.7 and high - low < 0.2  # the strip spans its own curve
    legend = [t.get_text() for t in strip.get_legend().get_texts()]
    assert any("lower strip" in t for t in legend) and any("paper" in t for t in legend)
    plt.close(fig)


def test_summary_statistics_use_ok_and_mixed_rows_by_default():
    """Mixed rows are usable (their number is the rule's choice); keep_mixed=False leaves them
    out, and either way the rows left out are counted by status."""
    from jaxvib.estimators.summary import mlrf_summary

    mlrf = np.array([10.0, 12.0, 20.0, 1.0])
    status = np.array(["ok", "ok", "mixed", "unstable"])
    both = mlrf_summary(mlrf, status)
    assert both.n_used == 3 and both.mlrf_max_hz == 20.0
    assert both.statuses_used == ("ok", "mixed") and both.excluded == {"unstable": 1}
    ok = mlrf_summary(mlrf, status, keep_mixed=False)
    assert ok.n_ok == 2 and ok.mlrf_mean_hz == 11.0
    assert ok.excluded == {"mixed": 1, "unstable": 1}
