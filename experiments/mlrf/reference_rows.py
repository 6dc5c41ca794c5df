"""Every row of each model's default study against the independent definition of the MLRF:
the whole sweep of which ``tests/test_mlrf_reference.py::test_default_study_is_computed_as_
defined`` checks the first ``SUITE_ROWS`` rows (the suite's share of the time).

For each model with reference matrices (the test module's ``REFERENCES``): every design of its
default study (16384 howitzer, 4096 half-car) through the study's batch evaluator and through
the test module's reference (scipy one design at a time), compared row by row as the test
does (``compare``), then the counts the test's aggregate check rests on, for the whole study
and for the suite's prefix: mixed rows by each implementation, rows the reference leaves
undecided in float64, ties.

    nice -n 10 python experiments/mlrf/reference_rows.py > experiments/mlrf/reference_rows.txt
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tests"))

from test_mlrf_reference import (  # noqa: E402 - the test module's reference, not a copy
    REFERENCES,
    SUITE_ROWS,
    compare,
    design,
    reference_choice,
)

from jaxvib.evaluate import BatchEvaluator  # noqa: E402
from jaxvib.status import Status  # noqa: E402
from jaxvib.study import default_study  # noqa: E402


def counts(out: dict, refs: list[dict], n: int) -> str:
    mixed = np.asarray(out["status"])[:n] == Status.MIXED
    ref_mixed = np.array([r["mixed"] for r in refs[:n]])
    undecided = sum(not r["decided"] for r in refs[:n])
    ties = sum(r["tie"] for r in refs[:n])
    differ = int(np.sum(mixed != ref_mixed))
    return (
        f"{n} rows: mixed {int(mixed.sum())} (reference {int(ref_mixed.sum())}), "
        f"rows whose mixed verdicts differ {differ}, undecided {undecided}, ties {ties}, "
        f"|mixed share difference| {abs(mixed.mean() - ref_mixed.mean()):.2e}"
    )


def main() -> int:
    failures = 0
    for name in sorted(REFERENCES):
        study = default_study(name)
        x = study.sample_inputs(0, study.n_samples)
        out = BatchEvaluator(study)(x)
        refs = [
            reference_choice(design(study, x, i), study.formulation, name)
            for i in range(study.n_samples)
        ]
        try:
            compare(out, refs)
            verdict = "every row as defined"
        except AssertionError as exc:
            failures += 1
            verdict = f"FAILED: {exc}"
        print(f"== {name}: {verdict}")
        print(f"  whole study: {counts(out, refs, study.n_samples)}")
        print(f"  the suite's prefix: {counts(out, refs, min(SUITE_ROWS, study.n_samples))}")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
