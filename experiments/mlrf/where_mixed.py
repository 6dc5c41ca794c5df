"""Where the mixed rows of each registered model's default study lie, and what the
thresholds of the ``compliance`` confidence do (docs/mlrf.md).

Evaluates every row of each model's default study once (its preset, its formulation) and
prints: the share of rows that would be mixed for several lead thresholds R (pick's part over
the runner-up's) and participation minima P; the chosen thresholds' mixed share by quintile
of each input; the picks a low participation flags. Run:

    nice -n 10 python experiments/mlrf/where_mixed.py > experiments/mlrf/where_mixed.txt
"""

from __future__ import annotations

import numpy as np

from jaxvib.core.mlrf import LEAD_MIN, PARTICIPATION_MIN, parse_rule
from jaxvib.evaluate import BatchEvaluator
from jaxvib.models import MODELS
from jaxvib.status import Status
from jaxvib.study import default_study

LEADS = (1.0, 1.25, 1.5, 2.0, 3.0, 5.0)
PARTICIPATIONS = (0.0, 0.1, 0.2, 0.3)
QS = (0.01, 0.05, 0.5)


def evaluate(name: str):
    study = default_study(name).replace(gradients=False)
    x = study.sample_inputs(0, study.n_samples)
    out = BatchEvaluator(study)(x)
    return study, x, out


def mixed_of(out, lead: float, participation: float) -> np.ndarray:
    """The status a compliance rule with these thresholds gives each numbered row."""
    c1, c2 = out["mlrf_dominance"], out["mlrf_runner_up_share"]
    return ~(c1 > lead * c2) | ~(out["mlrf_participation"] >= participation)


def threshold_table(out) -> None:
    print("mixed share (% of rows) by lead threshold R (rows) and participation minimum P")
    print("      R " + "".join(f"   P={p:<4g}" for p in PARTICIPATIONS))
    for lead in LEADS:
        cells = "".join(f"  {100 * mixed_of(out, lead, p).mean():7.2f}" for p in PARTICIPATIONS)
        print(f"  {lead:5.2f} {cells}")


def quintile_table(study, x, mixed, title: str) -> None:
    print(f"mixed share (%) by quintile of each input, {title}")
    print("  input      " + "".join(f"     Q{q + 1}" for q in range(5)))
    for v in study.varied:
        values = np.asarray(x[v.name])
        edges = np.quantile(values, np.linspace(0, 1, 6))
        q = np.clip(np.searchsorted(edges, values, side="right") - 1, 0, 4)
        cells = "".join(f" {100 * mixed[q == i].mean():6.1f}" for i in range(5))
        print(f"  {v.name:<10} {cells}")


def participation_table(out, x, study) -> None:
    low = out["mlrf_participation"] < PARTICIPATION_MIN
    lead = out["mlrf_dominance"] > LEAD_MIN * out["mlrf_runner_up_share"]
    print(
        f"picks with participation < {PARTICIPATION_MIN:g}: {low.sum()} rows "
        f"({100 * low.mean():.2f} %), of which {np.sum(low & lead)} lead by > {LEAD_MIN:g}; "
        "participation quantiles 1/5/50 %: "
        + " / ".join(f"{np.nanquantile(out['mlrf_participation'], q):.3f}" for q in QS)
    )
    if low.any():
        labels, counts = np.unique(out["mlrf_label"][low], return_counts=True)
        top = np.argsort(-counts)[:4]
        print("  their labels: " + ", ".join(f"{labels[i]} {counts[i]}" for i in top))


BELOW_HZ = 0.2256  # the threshold docs/mlrf.md quotes P(MLRF < X) at


def distribution(hz: np.ndarray) -> str:
    q = np.quantile(hz, (0.01, 0.05, 0.5, 0.95))
    return (
        f"mean {hz.mean():.4f} Hz, sd {hz.std(ddof=1):.4f}, 1/5/50/95 % "
        + " / ".join(f"{v:.4f}" for v in q)
        + f"; P(MLRF < {BELOW_HZ} Hz) {100 * np.mean(hz < BELOW_HZ):.2f} %"
    )


def label_table(model, out) -> None:
    """How often a pick's label (its two largest DOF energies) names the rule's DOF, by the
    pick's participation: where a pick stops being a mode of that DOF."""
    dof = model.dof_names[parse_rule(model.default_preset, model).mode]
    name = model.dof_labels[model.dof_names.index(dof)]
    p, labels = out["mlrf_participation"], out["mlrf_label"].astype(str)
    print(f"picks whose label names {name!r}, by participation:")
    edges = (0.0, 0.1, 0.15, 0.2, 0.25, 0.3, 0.4, 0.5, 1.01)
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        rows = (p >= lo) & (p < hi)
        if rows.any():
            named = np.mean([name in label for label in labels[rows]])
            print(f"  {lo:4.2f}-{hi:4.2f}: {rows.sum():5d} picks, {100 * named:5.1f} % named")


def corner(study, x, mixed) -> None:
    """The howitzer's soft corner (K_S and K_t below 100 kN/m), where that model has it."""
    if not {"K_S", "K_t"} <= set(study.varied_names):
        return
    soft = (np.asarray(x["K_S"]) < 1e5) & (np.asarray(x["K_t"]) < 1e5)
    print(
        f"soft corner (K_S and K_t < 100 kN/m): {soft.sum()} rows, "
        f"{100 * mixed[soft].mean():.1f} % mixed; elsewhere {100 * mixed[~soft].mean():.1f} %"
    )


def main() -> None:
    for name in MODELS:
        study, x, out = evaluate(name)
        status = np.asarray(out["status"])
        numbered = status != Status.SOLVE_FAILED
        n = len(status)
        print(f"== {name}: default study, {n} rows, rule {study.rule}, {study.formulation}")
        print(
            f"status: ok {np.sum(status == Status.OK)}, mixed {np.sum(status == Status.MIXED)} "
            f"({100 * np.mean(status == Status.MIXED):.2f} %), other {np.sum(~numbered)}"
        )
        threshold_table(out)
        participation_table(out, x, study)
        label_table(MODELS[name], out)
        mixed = status == Status.MIXED
        quintile_table(study, x, mixed, f"R = {LEAD_MIN:g}, P = {PARTICIPATION_MIN:g}")
        quintile_table(study, x, ~(out["mlrf_dominance"] > 0.5), "0.5's rule: dominance <= 1/2")
        corner(study, x, mixed)
        hz = out["mlrf_hz"]
        for rows, subset in (
            ("all rows", np.isfinite(hz)),
            ("ok rows", status == Status.OK),
            ("ok rows without the participation flag", ~mixed_of(out, LEAD_MIN, 0.0)),
        ):
            print(f"MLRF, {rows} ({subset.sum()}): {distribution(hz[subset])}")
        print()


if __name__ == "__main__":
    main()
