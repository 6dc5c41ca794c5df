"""Why Sobol indices move when the mixed rows are dropped (docs/mlrf.md, "Mixed rows in
statistics"): which base rows ``--drop-mixed`` removes, by quintile of each input, and how
much of each input's Jansen total-index numerator, sum (f(A) - f(AB_i))^2, those rows carry.

A base row leaves when any of its d + 2 evaluations is mixed. The AB_i evaluation moves only
input i, so where that move crosses a change of the picked mode (always inside a band of mixed
rows) the row is likely to be dropped: dropping selects against the rows that see the MLRF's
jumps. The default study's Saltelli design (N base rows, sobol, its seed), no gradients:

    nice -n 10 python experiments/mlrf/drop_mixed.py [N] > experiments/mlrf/drop_mixed.txt
"""

from __future__ import annotations

import sys

import numpy as np

from jaxvib.analysis.saltelli import saltelli_unit
from jaxvib.evaluate import BatchEvaluator
from jaxvib.status import Status
from jaxvib.study import default_study


def main(n: int) -> None:
    study = default_study().replace(gradients=False)
    names, d = study.varied_names, len(study.varied)
    u = saltelli_unit(d, 0, n, seed=study.seed, sequence="sobol")
    a, b = u[:, :d], u[:, d:]
    blocks = [a, b] + [np.where(np.arange(d) == i, b, a) for i in range(d)]
    x = np.concatenate(blocks)
    evaluate = BatchEvaluator(study)
    out = evaluate({v.name: v.ppf(x[:, i]) for i, v in enumerate(study.varied)})
    f = np.asarray(out["mlrf_hz"]).reshape(d + 2, n)
    mixed = (np.asarray(out["status"]) == Status.MIXED).reshape(d + 2, n)
    dropped = mixed.any(axis=0)
    print(f"default study, N = {n} base rows ({(d + 2) * n} evaluations), rule {study.rule}")
    print(f"--drop-mixed drops {dropped.sum()} base rows ({100 * dropped.mean():.1f} %)")
    print("dropped base rows (%) by quintile of each input at A:")
    for i, name in enumerate(names):
        q = np.minimum((a[:, i] * 5).astype(int), 4)  # the unit column's quintiles
        print(f"  {name:<8} " + " ".join(f"{100 * dropped[q == k].mean():5.1f}" for k in range(5)))
    print("share of sum (f(A) - f(AB_i))^2 carried by the dropped base rows, and the rows'")
    print("mean square move kept / dropped:")
    for i, name in enumerate(names):
        sq = (f[0] - f[2 + i]) ** 2
        share = sq[dropped].sum() / sq.sum()
        print(
            f"  {name:<8} {100 * share:5.1f} %   kept {sq[~dropped].mean():.3e} "
            f"dropped {sq[dropped].mean():.3e} Hz^2"
        )


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 4096)
