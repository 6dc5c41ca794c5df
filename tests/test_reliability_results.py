"""What a reliability result says about itself: streams keyed by the threshold, failures in
``warnings`` (result, JSON and text) with their rows kept, and bounds apart from intervals.
On the two-region stub of tests/test_reliability.py (exactly known, no solves)."""

from __future__ import annotations

import json

import numpy as np
from test_reliability import TwoRegionStub, _two_region_problem

from jaxvib.analysis.reliability.problem import ReliabilityProblem
from jaxvib.analysis.reliability.study import (
    NAIS_SEED_OFFSET,
    SUBSET_SEED_OFFSET,
    reliability,
    threshold_seed,
)
from jaxvib.cli.common import strict_json
from jaxvib.report.reliability import method_rows, reliability_lines
from jaxvib.report.reliability.to_json import reliability_json

FAST = {"n_mc": 2000, "n_is": 500, "n_subset": 500, "n_nais": 500, "n_nais_final": 1000}


def _same(a, b):
    for name in ("importance", "subset", "nais"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.p == y.p and x.ci == y.ci and x.solver_calls == y.solver_calls, name
    assert a.multi_form.p == b.multi_form.p and a.mc.count == b.mc.count


def test_a_threshold_alone_and_in_a_list_give_the_same_line():
    study, prob = _two_region_problem()
    alone = reliability(study, thresholds=[0.0], with_sorm=False, problem=prob, **FAST)
    listed = reliability(study, thresholds=[0.4, 0.2, 0.0], with_sorm=False, problem=prob, **FAST)
    _same(alone.rows[0], listed.rows[2])
    # the key is the threshold (and direction and seed), not its place: others get other streams
    seeds = {threshold_seed(7, SUBSET_SEED_OFFSET, f, "below") for f in (0.0, 0.2, 0.4)}
    assert len(seeds) == 3
    assert threshold_seed(7, NAIS_SEED_OFFSET, 0.0, "below") != threshold_seed(
        7, NAIS_SEED_OFFSET, 0.0, "above"
    )
    assert threshold_seed(7, NAIS_SEED_OFFSET, 0.0, "below") != threshold_seed(
        8, NAIS_SEED_OFFSET, 0.0, "below"
    )


class FailingFarStub(TwoRegionStub):
    """The two-region stub whose solves fail (status 1) wherever MLRF < 1.5: the failure set
    {MLRF < 0} lies inside a band that no solve returns from, so every FORM start, subset
    simulation and NAIS fail there."""

    def __call__(self, x):
        out = super().__call__(x)
        status = np.where(out["mlrf_hz"] < 1.5, 1, 0).astype(np.int8)
        cols = {**out, "status": status}
        return type(out)(cols, gradient=out.gradient, gradient_names=out.gradient_names)


def test_every_failed_method_is_in_warnings_and_keeps_its_row():
    study, _ = _two_region_problem()
    prob = ReliabilityProblem(study, evaluator=FailingFarStub(study))
    res = reliability(study, thresholds=[0.0], problem=prob, **FAST)
    (r,) = res.rows
    assert not r.form.converged and not r.multi_form.points
    warned = {w.split(":")[0] for w in r.warnings}
    assert {"FORM", "FORM-multi", "SORM"} <= warned
    assert any("all" in w and "starts failed" in w for w in r.warnings)
    assert any(w.startswith("SORM: not computed") for w in r.warnings)
    assert res.warnings and all(w.startswith("below 0 Hz: ") for w in res.warnings)
    rows = {row["method"]: row for row in method_rows(res)}
    assert rows["SORM"]["note"].startswith("not computed") and not rows["SORM"]["converged"]
    assert not rows["FORM-multi"]["converged"] and "starts failed" in rows["FORM-multi"]["note"]
    data = json.loads(json.dumps(strict_json(reliability_json(res)), allow_nan=False))
    assert data["warnings"] == list(res.warnings) and data["thresholds"][0]["warnings"]
    assert data["thresholds"][0]["sorm"]["skipped"]
    # neither sampler converged: the estimate to quote falls back to MC, and says why
    assert r.recommended is r.mc and data["thresholds"][0]["recommended"] == "mc"
    text = "\n".join(reliability_lines(res))
    assert "recommended: mc (nais did not converge)" in text
    assert "SORM" in text and "warning: SORM: not computed" in text
    assert f"warnings: {len(res.warnings)}" in text


def test_series_bounds_are_no_interval_and_have_their_own_columns():
    study, prob = _two_region_problem()
    res = reliability(study, thresholds=[0.0], with_sorm=False, problem=prob, **FAST)
    rows = {row["method"]: row for row in method_rows(res)}
    multi = rows["FORM-multi"]
    assert np.isnan(multi["ci_lo"]) and np.isnan(multi["ci_hi"])
    lo, hi = res.rows[0].multi_form.bounds
    assert (multi["bounds_lo"], multi["bounds_hi"], multi["bounds_kind"]) == (lo, hi, "ditlevsen")
    assert all(np.isnan(r["bounds_lo"]) for m, r in rows.items() if m != "FORM-multi")
    assert "Ditlevsen bounds" in reliability_lines(res)[1]
    # every method converged on the stub: nothing to warn about
    assert res.warnings == ()
