"""The band of ``mixed`` designs around every change of the picked MLRF mode, along random
straight lines through each registered model's default study box (docs/mlrf.md).

For each model: LINES random chords of the box (uniform point, uniform direction), a
129-point grid on each, every change of the pick bisected to 2^-40 of a grid step
(jaxvib.analysis.pick_bands), the statuses on both sides of it, and the distance from it to
the nearest ok design on each side (in units of the chord's length, and relative to the box
for the input that moves most). A change with an ok row on either side fails the property.

    nice -n 10 python experiments/mlrf/bands.py [LINES] > experiments/mlrf/bands.txt
"""

from __future__ import annotations

import sys

import numpy as np

from jaxvib.analysis.pick_bands import band, find_changes, random_line
from jaxvib.evaluate import BatchEvaluator
from jaxvib.models import MODELS
from jaxvib.status import Status
from jaxvib.study import default_study


def main(lines: int) -> int:
    failures = 0
    for name in MODELS:
        study = default_study(name).replace(gradients=False)
        evaluate = BatchEvaluator(study)
        rng = np.random.default_rng(27)
        widths, n_changes, bad = [], 0, []
        for k in range(lines):
            line = random_line(study, rng)
            length = line.t_range[1] - line.t_range[0]
            for change in find_changes(evaluate, line):
                n_changes += 1
                if Status.OK in change.statuses:
                    bad.append((k, change))
                    continue
                before, after = band(evaluate, line, change)
                widths.append(min(before, after) / length)
        failures += len(bad)
        w = np.asarray(widths)
        print(
            f"== {name}: {lines} lines, {n_changes} changes of the pick, "
            f"{len(bad)} with an ok row beside it"
        )
        if w.size:
            print(
                "  half-band (nearest ok row, the nearer side) / chord length: "
                f"min {w.min():.2e}, 5 % {np.quantile(w, 0.05):.2e}, "
                f"median {np.median(w):.2e}"
            )
        for k, change in bad[:10]:
            print(f"  line {k}: {change}")
    return failures


if __name__ == "__main__":
    sys.exit(1 if main(int(sys.argv[1]) if len(sys.argv) > 1 else 40) else 0)
