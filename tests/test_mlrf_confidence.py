"""The compliance rule's confidence (docs/mlrf.md, issue 27): every change of the picked mode
lies inside a band of ``mixed`` designs, on every registered model; low-participation picks
are flagged; the rule's threshold reads as a lead over the runner-up.

The long sweep (100 lines per model, the band's width measured) is
``experiments/mlrf/bands.py``; here a few seeded lines per model.
"""

from __future__ import annotations

import numpy as np
import pytest

from jaxvib.analysis.pick_bands import find_changes, random_line, status_at
from jaxvib.analysis.sweep import run_sweep
from jaxvib.core.mlrf import LEAD_MIN, PARTICIPATION_MIN, RuleError, parse_rule
from jaxvib.evaluate import BatchEvaluator
from jaxvib.models import MODELS, get_model
from jaxvib.status import Status
from jaxvib.study import default_study

LINES = 3
# Rows this far from a change (in units of the chord's length) must still be mixed: below the
# smallest half-band experiments/mlrf/bands.txt measured on 40 lines per model (7.2e-4 of the
# chord, howitzer; half-car 3.1e-2). Under 0.5.0's share-of-the-total confidence the half-car
# had no mixed row at all, so this test fails there at the change itself.
BAND = 5e-4
# the seeded lines cross changes of the pick on the models the suite was written on (4 on the
# howitzer's, 1 on the half-car's); a later model's three lines may cross none
CROSSES = {"howitzer": 4, "halfcar": 1}
# Rows do not depend on the batch they are computed in (tests/test_driver.py's chunk-size
# invariance); the lines' calls are a 129-point grid and bisections of a few points, which a
# default batch (1024 rows on two cores) would pad to 8x the work.
LINE_BATCH = 128


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(MODELS))
def test_every_pick_change_along_random_lines_is_inside_mixed_rows(name):
    study = default_study(name).replace(gradients=False)
    model = get_model(name)
    evaluate = BatchEvaluator(study, batch_size=LINE_BATCH)
    rng = np.random.default_rng(2027)
    found = 0
    for _ in range(LINES):
        line = random_line(study, rng)
        lo, hi = line.t_range
        h = BAND * (hi - lo)
        for change in find_changes(evaluate, line):
            around = [
                max(change.t_before - h, lo), change.t_before,
                change.t_after, min(change.t_after + h, hi),
            ]  # fmt: skip
            status = status_at(evaluate, line, around)
            assert np.all(status == Status.MIXED), (model.name, change, status)
            found += 1
    assert found >= CROSSES.get(name, 0)


# The three half-car switches of issue 27 (at the model's reference design, the sweeps it
# names): +21 %, +8 %, +8 % in the MLRF between two rows the 0.5 rule called ok.
HALFCAR_SWITCHES = [
    ("k_f", np.linspace(30640.0, 30690.0, 11)),
    ("a", np.linspace(1.150, 1.166, 9)),
    ("k_r", np.linspace(26600.0, 26720.0, 9)),
]


@pytest.mark.parametrize(("param", "values"), HALFCAR_SWITCHES)
def test_the_halfcar_switches_of_issue_27_are_mixed(param, values):
    car = get_model("halfcar")
    result = run_sweep(car, car.reference_parameters(), param, values, n_frequencies=4)
    assert len(set(result.mlrf_mode)) == 2, result.mlrf_mode  # the pick changes in the range
    jump = np.max(result.mlrf_hz) / np.min(result.mlrf_hz)
    assert jump > 1.07
    assert np.all(result.status == Status.MIXED), result.status


def test_a_pick_with_a_tenth_of_its_energy_in_pitch_is_mixed():
    """Row 6644 of the default study: an "oil tank hop + Tg bounce" mode holding about 0.1 of
    its kinetic energy in Tg pitch, with 0.52 of the pitch compliance, was ok under 0.5."""
    study = default_study()
    out = BatchEvaluator(study.replace(gradients=False))(study.sample_inputs(6644, 6645))
    assert out["mlrf_participation"][0] < PARTICIPATION_MIN
    assert out["mlrf_dominance"][0] > 0.5
    assert out["status"][0] == Status.MIXED


def test_the_compliance_threshold_is_a_lead_over_the_runner_up(model):
    rule = parse_rule("longitudinal", model)
    assert (rule.threshold, rule.participation) == (LEAD_MIN, PARTICIPATION_MIN)
    assert parse_rule("compliance:ph_Tg>3", model).threshold == 3.0
    assert parse_rule("compliance:ph_Tg>2", model).text == "compliance:ph_Tg"
    for bad in ("0.5", "1", "inf", "x"):
        with pytest.raises(RuleError, match="compliance:ph_Tg>" + bad):
            parse_rule("compliance:ph_Tg>" + bad, model)


def test_the_participation_minimum_is_part_of_the_rule():
    """``compliance:DOF@P`` sets the least kinetic-energy share in DOF (``@0`` turns it off, as
    the flexible frame's bending preset does); the canonical name keeps a non-default P, and
    a P outside [0, 1) is refused in one line."""
    model = get_model("howitzer")
    assert parse_rule("compliance:ph_Tg", model).participation == PARTICIPATION_MIN
    rule = parse_rule("compliance:ph_Tg>3@0", model)
    assert (rule.text, rule.threshold, rule.participation) == ("compliance:ph_Tg>3@0", 3.0, 0.0)
    with pytest.raises(RuleError, match=r"compliance:DOF@P .* \[0, 1\); got 2"):
        parse_rule("compliance:ph_Tg@2", model)
