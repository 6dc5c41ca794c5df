"""A batch evaluated in steps for the progress callback (jaxvib.analysis.steps) gives the rows
one call gives, and reports a compiling step, then counts that end at the total."""

from __future__ import annotations

import numpy as np

from jaxvib.analysis.steps import evaluate_in_steps
from jaxvib.evaluate import BatchEvaluator
from jaxvib.study import default_study


def test_steps_give_the_rows_of_one_call_and_count_to_the_total():
    study = default_study("halfcar").replace(chunk_size=32)
    evaluator = BatchEvaluator(study)
    n = 32 * 7 + 5  # 8 compiled pieces, the last one padded
    inputs = study.sample_inputs(0, n)
    heard = []
    stepped = evaluate_in_steps(evaluator, inputs, progress=lambda *a: heard.append(a))
    whole = evaluator(inputs)
    assert set(stepped) == set(whole)
    for key in whole:
        np.testing.assert_array_equal(stepped[key], whole[key], err_msg=key)
    np.testing.assert_array_equal(stepped.gradient, whole.gradient)
    assert stepped.gradient_names == whole.gradient_names
    assert heard[0] == ("compiling and evaluating the first step", 0, n)
    counts = [done for _, done, _ in heard]
    assert counts == sorted(counts) and heard[-1] == ("evaluating", n, n) and len(heard) > 2
    assert all(total == n for *_, total in heard)
    per = []
    evaluate_in_steps(evaluator, inputs, progress=lambda *a: per.append(a), per_unit=7)
    assert per[-1] == ("evaluating", n // 7, n // 7)
