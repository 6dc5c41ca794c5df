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
