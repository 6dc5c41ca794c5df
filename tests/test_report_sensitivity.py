"""The sensitivity report's text: rule, flagged counts and a broken DGSM bound are said."""

from __future__ import annotations

import numpy as np
from studies import K_T_NEAR

from jaxvib.analysis.study_sensitivity import study_sensitivity
from jaxvib.evaluate import EvaluatedRows
from jaxvib.report.sensitivity import study_json, study_lines

STUDY = (
    """
[study]
model = "howitzer"
design = "sobol"
n_samples = 256
seed = 3
rule = "paper-number"
"""
    + K_T_NEAR
    + """\
[vary.m_t]
distribution = "uniform"
low = 90.0
high = 100.0
"""
)


class StepEvaluator:
    """f jumps by 1 Hz at K_t = 2.5e5 and is smooth in m_t; its gradients miss the jump."""

    def __call__(self, inputs):
        k, m = inputs["K_t"], inputs["m_t"]
        n = k.size
        columns = {
            "mlrf_hz": 10.0 + (k > 2.5e5) + 0.01 * m,
            "status": np.zeros(n, dtype=np.int8),
            "mlrf_label": np.full(n, "hop"),
            "mlrf_cluster": np.ones(n, dtype=np.int8),
        }
        gradient = np.column_stack([np.zeros(n), np.full(n, 0.01)])
        return EvaluatedRows(columns, gradient, ("K_t", "m_t"))


def test_report_says_rule_counts_and_a_broken_dgsm_bound():
    from jaxvib.study import parse_study_text

    study = parse_study_text(STUDY, source="step.toml")
    res = study_sensitivity(study, n=512, n_boot=100, evaluator=StepEvaluator())
    text = "\n".join(study_lines(res, None))
    assert "MLRF = rule paper-number (share:" in text
    assert "0 flagged at a repeated eigenvalue" in text
    # Sobol sees the jump (ST of K_t near 1); the gradient-based bound is 0: said, not hidden
    assert res.sobol.st[0] > 0.5 and res.dgsm.bound[0] == 0.0
    assert "DGSM bound below the ST interval for K_t:" in text and "m_t:" not in text
    obj = study_json(res, None)
    assert obj["rule_name"] == "paper-number" and obj["n_gradient_rows"] == 512


class MixedEvaluator(StepEvaluator):
    """As StepEvaluator, with status mixed (6) where m_t > 98 (its number is still valid)."""

    def __call__(self, inputs):
        out = super().__call__(inputs)
        status = np.where(inputs["m_t"] > 98.0, 6, 0).astype(np.int8)
        return EvaluatedRows({**out, "status": status}, out.gradient, out.gradient_names)


def test_second_order_convergence_and_mixed_rows(tmp_path):
    from jaxvib.report.convergence import convergence_png, write_convergence
    from jaxvib.study import parse_study_text

    study = parse_study_text(STUDY, source="step.toml")
    kw = dict(n=128, target_halfwidth=1e-9, max_n=512, n_boot=100, evaluator=MixedEvaluator())
    res = study_sensitivity(study, second_order=True, **kw)
    assert [s.n for s in res.steps] == [128, 256, 512] and not res.converged
    assert res.n_evaluations == 512 * (2 * 2 + 2) and res.sobol.n_dropped == 0
    assert res.n_mixed > 0 and res.keep_mixed
    # f is additive: the pair's S2 interval covers 0
    lo, hi = res.sobol.s2_ci[0, 1]
    assert lo <= 0.0 <= hi
    dropped = study_sensitivity(study, second_order=True, keep_mixed=False, **kw)
    assert dropped.sobol.n_dropped > 0 and dropped.n_mixed == res.n_mixed
    text = "\n".join(study_lines(res, None))
    assert "second order (Saltelli 2002)" in text and "K_t x m_t" in text
    assert "convergence (target half-width 1e-09):" in text
    assert f"{res.n_mixed} evaluations with status mixed: kept" in text
    obj = study_json(res, None)
    assert obj["second_order"][0]["parameters"] == ["K_t", "m_t"]
    assert {r["n"] for r in obj["convergence"]} == {128, 256, 512}
    table = write_convergence(res.steps, tmp_path / "c.parquet", res.metadata())
    png = convergence_png(res.steps, 1e-9, tmp_path / "c.png")
    assert table.stat().st_size > 0 and png.read_bytes()[:4] == b"\x89PNG"
