"""Statistics on a subset of a study's rows say so (issue 27.3): the label, the counts and the
shift of each input's mean the subset causes, in the typed results, their JSON and text."""

from __future__ import annotations

import numpy as np
import pytest

from jaxvib.estimators.subset import SubsetMeans, conditional_of
from jaxvib.estimators.summary import mlrf_summary


def test_the_label_and_the_mean_shifts_are_those_of_the_rows_used():
    rng = np.random.default_rng(5)
    x = {"a": rng.uniform(1e5, 5e5, 1000), "b": rng.normal(2.0, 0.5, 1000)}
    used = x["a"] < 3e5  # a subset tilted in a, not in b
    c = conditional_of(x, used, ("ok",), "base rows")
    assert c.label == f"conditional on status ok: {used.sum()} of 1000 base rows"
    for name, v in x.items():
        assert c.mean_shift[name] == pytest.approx(v[used].mean() - v.mean(), rel=1e-9, abs=1e-12)
        assert c.mean_shift_sd[name] == pytest.approx(c.mean_shift[name] / v.std(), rel=1e-9)
    assert c.mean_shift_sd["a"] < -0.5 and abs(c.mean_shift_sd["b"]) < 0.2
    assert c.to_dict()["input_mean_shift"]["a"] == c.mean_shift["a"]
    # fed in parts: the same sums
    parts = SubsetMeans()
    for k in range(0, 1000, 300):
        parts.add({n: v[k : k + 300] for n, v in x.items()}, used[k : k + 300])
    assert parts.conditional(("ok",), "base rows").mean_shift["a"] == pytest.approx(
        c.mean_shift["a"], rel=1e-12
    )
    assert conditional_of(x, np.ones(1000, bool), ("ok",), "rows") is None


def test_a_summary_on_all_rows_is_not_conditional_and_one_without_mixed_is():
    hz = np.linspace(0.2, 1.0, 10)
    status = np.array(["ok"] * 7 + ["mixed"] * 3)
    inputs = {"k": np.arange(10.0)}
    whole = mlrf_summary(hz, status, below=0.5, inputs=inputs)
    assert whole.conditional is None and whole.to_dict()["conditional"] is None
    ok = mlrf_summary(hz, status, below=0.5, inputs=inputs, keep_mixed=False)
    assert ok.conditional.label == "conditional on status ok: 7 of 10 rows"
    assert ok.to_dict()["below"]["conditional"] == ok.conditional.label
    assert ok.conditional.mean_shift["k"] == pytest.approx(3.0 - 4.5)


@pytest.mark.slow
def test_sobol_indices_without_the_mixed_rows_are_labelled_conditional():
    from jaxvib.analysis.study_sensitivity import study_sensitivity
    from jaxvib.report.sensitivity import study_lines
    from jaxvib.study import default_study

    study = default_study("halfcar")
    res = study_sensitivity(study, n=64, n_boot=50, keep_mixed=False)
    c = res.conditional
    assert c.n == 64 and c.n_used == res.sobol.n < 64 and c.statuses == ("ok",)
    assert c.label == f"conditional on status ok: {res.sobol.n} of 64 base rows"
    assert res.metadata()["conditional"] == c.label
    assert any(c.label in line for line in study_lines(res, None))
    assert study_sensitivity(study, n=64, n_boot=50).conditional is None  # every row usable


def test_a_monte_carlo_probability_with_rows_left_out_says_so():
    from jaxvib.analysis.reliability import mc_estimate

    every = mc_estimate(np.linspace(0.1, 1.0, 10), 10, 10, 0.5, "below")
    assert every.conditional is None
    some = mc_estimate(np.linspace(0.1, 1.0, 8), 10, 10, 0.5, "below")
    assert some.conditional == "conditional on status ok or mixed: 8 of 10 rows"
