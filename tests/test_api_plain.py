"""The problem types of optimise and update built from plain arguments."""

from __future__ import annotations

import pytest

from jaxvib.analysis.updating import Target, as_targets, make_target
from jaxvib.models import get_model


def test_update_targets_from_pairs_and_a_mapping():
    model = get_model("howitzer")
    preset = model.default_preset
    want = (make_target(model, preset, 10.86), make_target(model, "mode:18", 11.0))
    assert as_targets(model, [(preset, 10.86), ("mode:18", 11)]) == want
    assert as_targets(model, {preset: 10.86, "mode:18": 11.0}) == want
    assert as_targets(model, list(want)) == want
    assert want[0] == Target(preset, model.presets[preset].rule, 10.86)
    with pytest.raises(ValueError, match="expected a Target or a \\(rule, hz\\) pair"):
        as_targets(model, ["mode:18=11"])


def test_optimise_and_update_results_have_to_frame():
    import numpy as np

    from jaxvib.analysis.robust import RobustResult, Statistic
    from jaxvib.analysis.updating import UpdateResult

    robust = RobustResult(
        statistic=Statistic(), design_names=("a",), tolerance_names=(), start={"a": 1.0},
        optimum={"a": 2.0}, bounds={"a": (0.5, 3.0)}, active_bounds={"a": "high"},
        gradient={"a": 0.1}, saa_start=0.0, saa_optimum=0.0, n_saa=8, n_ok=8, n_ok_start=8,
        history=(), converged=True, message="", n_function_evals=1, n_solves=8,
        verification=None, bandwidth=float("nan"),
    )  # fmt: skip
    row = robust.to_frame().loc["a"]
    assert (row["start"], row["optimum"], row["high"], row["active_bound"]) == (1, 2, 3, "high")
    update = UpdateResult(
        parameters=("k",), targets=(), nominal={"k": 2.0}, estimate={"k": 3.0},
        bounds={"k": (1.0, 9.0)}, active_bounds={}, se_log={"k": np.inf},
        correlation=np.eye(1), singular_values=np.zeros(1), right_vectors=np.eye(1),
        undetermined=("k",), nominal_hz=np.ones(1), fitted_hz=np.ones(1), residuals=np.zeros(1),
        mac=np.ones(1), mac_margin=np.ones(1), fitted_mode=np.zeros(1, int), s2=1.0,
        s2_source="assumed sigma", success=True, message="", n_evaluations=1,
    )  # fmt: skip
    row = update.to_frame().loc["k"]
    assert row["ratio"] == 1.5 and not row["determined"] and np.isinf(row["se_log"])
