"""MLRF presets: names resolve to rules, the layout-sensitive ``longitudinal`` reading."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import qmc

from jaxvib.core import mlrf
from jaxvib.core.mlrf import MlrfRule, RuleError, parse_rule
from jaxvib.evaluate import BatchEvaluator, analyse
from jaxvib.status import usable
from jaxvib.study import default_study


def test_the_rule_grammar_holds_no_rule_of_its_own():
    """A default rule is its model's (``model.default_preset``): the grammar module binds no
    rule to a model at import."""
    assert not [name for name, value in vars(mlrf).items() if isinstance(value, MlrfRule)]


def test_preset_names_resolve(model):
    for name, preset in model.presets.items():
        rule = parse_rule(name, model)
        assert rule.name == name and rule.text == parse_rule(preset.rule, model).text
    raw = parse_rule("share:Tg>=0.4", model)
    assert raw.name == raw.text == "share:Tg>=0.4"
    assert parse_rule("mac:paper-number", model).text == "mac:share:rear_tyres>=0.5"
    with pytest.raises(RuleError, match="preset"):
        parse_rule("no-such-preset", model)


@pytest.mark.slow
@pytest.mark.parametrize("formulation", ["paper", "absolute"])
def test_longitudinal_picks_the_frame_pitch_mode(model, nominal, formulation):
    report = analyse(model, nominal, formulation=formulation, rule="longitudinal")
    assert report.rule == "compliance:ph_Tg" and report.mlrf_label == "Tg pitch"
    assert report.dominance > 0.5 and report.status == "ok"
    assert report.runner_up_share < 1.0 - report.dominance + 1e-12
    # at the nominal design the 0.2 rule (lowest mode with >= 30 % pitch energy) agrees
    old = analyse(model, nominal, formulation=formulation, rule="longitudinal-mac")
    assert old.mlrf_mode == report.mlrf_mode
    pitch = report.dof_shares[model.dof_names.index("ph_Tg"), : report.mlrf_mode + 1]
    assert pitch[-1] >= 0.3 and np.all(pitch[:-1] < 0.3)


def _jansen_totals(ev, study, n):
    d = len(study.varied)
    u = qmc.Sobol(2 * d, seed=3).random(n)
    a, b = u[:, :d], u[:, d:]

    def f(units):
        out = ev({v.name: v.ppf(units[:, i]) for i, v in enumerate(study.varied)})
        return np.where(usable(out["status"]), out["mlrf_hz"], np.nan)

    fa, fb = f(a), f(b)
    var = np.nanvar(np.concatenate([fa, fb]))
    totals = {}
    for i, v in enumerate(study.varied):
        ab = a.copy()
        ab[:, i] = b[:, i]
        fab = f(ab)
        ok = np.isfinite(fa) & np.isfinite(fab)
        totals[v.name] = 0.5 * np.mean((fa[ok] - fab[ok]) ** 2) / var
    return totals


@pytest.mark.slow
def test_longitudinal_is_layout_sensitive():
    """Issue 9.1: at least four of the six Table III inputs carry a total index > 0.01."""
    study = default_study().replace(
        rule="longitudinal", formulation="absolute", gradients=False, chunk_size=512
    )
    totals = _jansen_totals(BatchEvaluator(study), study, 512)
    assert sum(t > 0.01 for t in totals.values()) >= 4, totals
