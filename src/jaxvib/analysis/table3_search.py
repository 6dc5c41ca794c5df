"""The whole Table III search: every fixed mode index and every share rule, per sweep.

:func:`search_table3` solves every Table III point once per formulation (one vmapped compile:
all frequencies, body and DOF kinetic-energy shares) and scores, against the paper's points,
every candidate reading a rule can make of one solved spectrum:

- ``mode:N`` for every N in 1..n_dof (a fixed mode index);
- ``share:T>=X`` for every body, DOF and body group ``T`` of the model at the thresholds
  :data:`SHARE_THRESHOLDS` (the lowest mode whose share in T is at least X).

Those are selected here, in numpy, from the same :class:`jaxvib.core.modal.Modes` arrays
:func:`jaxvib.core.selection.select_mode` reads (``share = mask @ shares``; the lowest passing
mode); the tests compare both on every family. The model's presets and their MAC-tracked forms
(``mac:RULE``) go through the evaluator itself (:func:`jaxvib.analysis.table3.run_table3`),
so tracking has one implementation. Candidate names come from the model (bodies, DOF
names, groups, presets); nothing is fitted: every candidate is a rule a user could write
before seeing the table, and all of them are reported, not only the winner.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from jaxvib.analysis.steps import ProgressCallback, report
from jaxvib.analysis.table3 import (
    Table3Sweep,
    pearson,
    run_table3,
    table3_metrics,
    table3_points,
)
from jaxvib.jaxsetup import configure
from jaxvib.models import Model, apply_inputs

if TYPE_CHECKING:
    import pandas as pd

SHARE_THRESHOLDS = (0.3, 0.5, 0.7)


def candidate_rules(model: Model) -> list[tuple[str, str, np.ndarray | None, float]]:
    """``(rule text, family, mask, threshold)`` of every spectrum-only candidate.

    ``family`` is ``"mode"`` (mask None; threshold is the 0-based index) or ``"share body"`` /
    ``"share dof"`` (mask over ``model.bodies`` or ``model.dof_names``).
    """
    out: list[tuple[str, str, np.ndarray | None, float]] = [
        (f"mode:{n}", "mode", None, float(n - 1)) for n in range(1, model.n_dof + 1)
    ]
    targets: list[tuple[str, str, np.ndarray]] = []
    for name, members in model.groups.items():
        targets.append((name, "share body", np.array([b in members for b in model.bodies], float)))
    for body in model.bodies:
        targets.append((body, "share body", np.array([b == body for b in model.bodies], float)))
    for dof in model.dof_names:
        targets.append((dof, "share dof", np.array([d == dof for d in model.dof_names], float)))
    for name, family, mask in targets:
        for x in SHARE_THRESHOLDS:
            out.append((f"share:{name}>={x:g}", family, mask, x))
    return out


def solve_table3(model: Model, base: Mapping[str, float], sweeps, *, formulation: str):
    """All Table III points in one batch: ``(blocks, frequencies (P, n), body_shares (P,
    n_body, n), dof_shares (P, n_dof, n), ok (P,))`` as numpy arrays."""
    import jax
    import jax.numpy as jnp

    from jaxvib.core.modal import assemble_and_solve

    inputs, blocks, x = table3_points(sweeps, base)

    def solve(xi, p):
        full = apply_inputs(inputs, xi, p)
        modes = assemble_and_solve(model, full, formulation=formulation)[2]
        return modes.frequencies_hz, modes.body_shares, modes.dof_shares, modes.ok

    p = {k: jnp.asarray(float(v), dtype=jnp.float64) for k, v in base.items()}
    xj = {k: jnp.asarray(v, dtype=jnp.float64) for k, v in x.items()}
    # assembled and solved in one program, as the evaluator does
    solved = jax.jit(jax.vmap(solve, in_axes=(0, None)))(xj, p)
    f, bs, ds, ok = (np.asarray(v) for v in solved)
    return blocks, f, bs, ds, ok


def select(family: str, mask, threshold: float, f, body_shares, dof_shares, ok) -> np.ndarray:
    """The candidate's frequency at every point (P,), NaN where no mode passes (or not ok)."""
    if family == "mode":
        hz = f[:, int(threshold)].copy()
    else:
        shares = body_shares if family == "share body" else dof_shares
        share = np.einsum("t,ptn->pn", mask, shares)
        passing = share >= threshold
        index = np.argmax(passing, axis=1)
        hz = np.where(passing.any(axis=1), f[np.arange(f.shape[0]), index], np.nan)
    return np.where(ok, hz, np.nan)


def score(paper_hz: np.ndarray, hz: np.ndarray) -> dict:
    """Mean and max |relative error| (NaN unless every point has a mode) and Pearson r."""
    rel = np.abs(hz / paper_hz - 1.0)
    complete = bool(np.all(np.isfinite(hz)))
    return {
        "mean_rel_err": float(rel.mean()) if complete else float("nan"),
        "max_rel_err": float(rel.max()) if complete else float("nan"),
        "pearson": pearson(paper_hz, hz),
        "n_missing": int(np.count_nonzero(~np.isfinite(hz))),
    }


def search_table3(
    model: Model,
    base: Mapping[str, float],
    sweeps: Mapping[str, Table3Sweep],
    *,
    formulations: Sequence[str],
):
    """Every spectrum-only candidate (:func:`candidate_rules`) on every (sweep, reading,
    formulation): a DataFrame with ``sweep, reading, input, formulation, rule, family,
    mean_rel_err, max_rel_err, pearson, n_missing, nearest_mean_rel_err`` (the floor: the mode
    closest to each paper point, a different one per point allowed), and the per-point
    frequencies as a dict ``{(sweep, reading, formulation, rule): (n,) Hz}``."""
    import pandas as pd

    rows, curves = [], {}
    candidates = candidate_rules(model)
    for formulation in formulations:
        blocks, f, bs, ds, ok = solve_table3(model, base, sweeps, formulation=formulation)
        picks = {text: select(fam, m, x, f, bs, ds, ok) for text, fam, m, x in candidates}
        start = 0
        for sweep, reading in blocks:
            sl = slice(start, start + sweep.values.size)
            start = sl.stop
            fs = np.where(ok[sl, None], f[sl], np.nan)
            near = fs[np.arange(fs.shape[0]), np.nanargmin(np.abs(fs - sweep.paper_hz[:, None]), 1)]
            floor = float(np.mean(np.abs(near / sweep.paper_hz - 1.0)))
            key = (sweep.name, reading.name, reading.input, formulation)
            for text, family, _, _ in candidates:
                hz = picks[text][sl]
                curves[(sweep.name, reading.name, formulation, text)] = hz
                rows.append(
                    dict(
                        zip(("sweep", "reading", "input", "formulation"), key, strict=True),
                        rule=text,
                        family=family.split(" ")[0],
                        **score(sweep.paper_hz, hz),
                        nearest_mean_rel_err=floor,
                    )
                )
    return pd.DataFrame(rows), curves


def summarise_search(search, metrics, sweeps, *, default_rule: str, default_formulation: str):
    """Per sweep: the best reading of all (search and evaluator rules), the best fixed mode
    index, the nearest-mode floor and the default's error (default rule, formulation and the
    sweep's default reading). ``metrics`` is :func:`jaxvib.analysis.table3.table3_metrics` of
    the evaluator's rules (presets and tracked rules)."""
    import pandas as pd

    evaluated = metrics.assign(family="evaluator", n_missing=0)
    cols = ["sweep", "reading", "formulation", "rule", "family", "mean_rel_err", "max_rel_err"]
    cols += ["pearson"]
    every = pd.concat([search[cols], evaluated[cols]], ignore_index=True)
    out = []
    for name, sweep in sweeps.items():
        part = every[(every["sweep"] == name) & every["mean_rel_err"].notna()]
        best = part.loc[part["mean_rel_err"].idxmin()]
        modes = part[part["family"] == "mode"]
        mode = modes.loc[modes["mean_rel_err"].idxmin()]
        default = metrics[
            (metrics["sweep"] == name)
            & (metrics["rule"] == default_rule)
            & (metrics["formulation"] == default_formulation)
            & (metrics["reading"] == sweep.default_reading)
        ]
        floor = search[search["sweep"] == name]["nearest_mean_rel_err"].min()
        out.append(
            {
                "sweep": name,
                "best_rule": best["rule"],
                "best_reading": best["reading"],
                "best_formulation": best["formulation"],
                "best_mean_rel_err": float(best["mean_rel_err"]),
                "best_pearson": float(best["pearson"]),
                "best_mode": mode["rule"],
                "best_mode_reading": mode["reading"],
                "best_mode_formulation": mode["formulation"],
                "best_mode_mean_rel_err": float(mode["mean_rel_err"]),
                "nearest_floor": float(floor),
                "default_mean_rel_err": (
                    float(default["mean_rel_err"].iloc[0]) if len(default) else float("nan")
                ),
            }
        )
    return pd.DataFrame(out)


def table3_rules(model: Model) -> tuple[str, ...]:
    """The rules the evaluator runs on Table III: the default preset first, every other
    preset, and each preset's MAC-tracked form (``mac:RULE``, unless the preset tracks)."""
    names = list(dict.fromkeys([model.default_preset, *model.presets]))
    rules = list(names)
    for name in names:
        text = model.presets[name].rule if name in model.presets else name
        if not text.startswith("mac:"):
            rules.append(f"mac:{text}")
    return tuple(dict.fromkeys(rules))


@dataclass(frozen=True)
class Table3Run:
    """Everything ``jaxvib table3`` reports: the evaluator's rules (``results``, ``metrics``),
    the spectrum search (``search``, ``curves``) and the per-sweep ``summary``."""

    results: pd.DataFrame  # run_table3
    metrics: pd.DataFrame  # table3_metrics(results)
    search: pd.DataFrame  # search_table3
    curves: dict[tuple[str, str, str, str], np.ndarray]  # (sweep, reading, formulation, rule)
    summary: pd.DataFrame  # summarise_search
    rules: tuple[str, ...]
    default_rule: str
    default_formulation: str

    def to_frame(self) -> pd.DataFrame:
        """The per-sweep summary (best rule, best fixed mode, floor, default's error)."""
        return self.summary

    def curve(self, sweep: str, reading: str, formulation: str, rule: str) -> np.ndarray:
        """The frequencies (Hz) of one reading along one sweep, whichever part produced it."""
        if (sweep, reading, formulation, rule) in self.curves:
            return self.curves[(sweep, reading, formulation, rule)]
        r = self.results
        part = r[
            (r["sweep"] == sweep)
            & (r["reading"] == reading)
            & (r["formulation"] == formulation)
            & (r["rule"] == rule)
        ]
        return part["jaxvib_hz"].to_numpy()


def run_table3_search(
    model: Model,
    base: Mapping[str, float],
    sweeps: Mapping[str, Table3Sweep],
    *,
    formulations: Sequence[str],
    rules: Sequence[str] | None = None,
    progress: ProgressCallback | None = None,
) -> Table3Run:
    """The evaluator's rules (default :func:`table3_rules`; the model's default preset is
    always among them, first) and the whole spectrum search; ``progress(phase, done, total)``
    hears of each (formulation, rule) (:mod:`jaxvib.analysis.steps`)."""
    configure()  # float64 before any array: see jaxvib.jaxsetup
    if rules:
        rules = tuple(dict.fromkeys([model.default_preset, *rules]))
    else:
        rules = table3_rules(model)
    default_formulation = model.formulation
    if default_formulation not in formulations:
        default_formulation = formulations[0]
    results = run_table3(
        model, base, sweeps, formulations=formulations, rules=rules, progress=progress
    )
    metrics = table3_metrics(results)
    report(progress, "searching every spectrum-only rule")
    search, curves = search_table3(model, base, sweeps, formulations=formulations)
    summary = summarise_search(
        search, metrics, sweeps, default_rule=rules[0], default_formulation=default_formulation
    )
    return Table3Run(
        results, metrics, search, curves, summary, rules, rules[0], default_formulation
    )
