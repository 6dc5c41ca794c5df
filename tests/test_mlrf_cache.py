"""One evaluate path, compiled once per process: ``compiled_batch`` and ``analyse``."""

from __future__ import annotations

import numpy as np
import pytest
import reference_matrices as ref

from jaxvib.evaluate import BatchEvaluator, analyse, cache_size, compiled_batch
from jaxvib.study import default_study


@pytest.mark.slow
def test_second_identical_analyse_does_not_recompile(model, nominal):
    rule = model.presets[model.default_preset].rule
    first = analyse(model, nominal, formulation=model.formulation, rule=rule)
    size = cache_size()
    changed = dict(nominal, K_SF=nominal["K_SF"] * 1.1)
    second = analyse(model, changed, formulation=model.formulation, rule=rule)
    third = analyse(model, nominal, formulation=model.formulation, rule=rule)
    assert cache_size() == size
    key = dict(inputs={n: {n: 0.0} for n in nominal}, n_frequencies=model.n_dof)
    fn = compiled_batch(
        model, formulation=model.formulation, rule=rule, gradients=False, nominal=nominal,
        details=True, **key,
    )  # fmt: skip
    assert fn.compilations == 1 and cache_size() == size
    assert third.mlrf_hz == first.mlrf_hz and second.mlrf_hz != first.mlrf_hz


@pytest.mark.slow
def test_batch_evaluator_and_analyse_are_one_path(model, nominal):
    study = default_study().replace(n_samples=4, chunk_size=4, gradients=True)
    ev = BatchEvaluator(study)
    x = {v.name: v.ppf(np.array([0.2, 0.4, 0.6, 0.8])) for v in study.varied}
    out = ev(x)
    again = BatchEvaluator(study)
    assert again._compiled is ev._compiled  # the cache hands out the same compiled function
    for i in range(4):
        params = dict(study.parameters)
        for v in study.varied:
            for target, offset in dict(v.targets).items():
                params[target] = x[v.name][i] + offset
        report = analyse(
            model, params, formulation=study.formulation, rule=study.rule, gradient=False
        )
        # same algorithm, different batch shapes: equal up to the solve's round-off
        rounding = ref.roundoff_hz(params, study.formulation, report.mlrf_hz)
        assert abs(report.mlrf_hz - out["mlrf_hz"][i]) <= 2 * rounding
        assert report.mlrf_label == out["mlrf_label"][i]
        assert report.mlrf_mode == out["mlrf_mode"][i]
    assert ev.compilations == 1
