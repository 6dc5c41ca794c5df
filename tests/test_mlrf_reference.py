"""The default MLRF computed exactly as defined, checked by an independent implementation.

The definition (docs/mlrf.md, "Which mode is the MLRF"): the mode carrying the largest part of
the DOF's static compliance (K^-1)_dd, d = ph_Tg on the howitzer, ph_b on the half-car;
repeated eigenvalues (relative gap <= 1e-6) count as one; the row is mixed unless that part
exceeds ``LEAD`` times the runner-up's and the mode holds at least ``PARTICIPATION`` of its
kinetic energy in d. The numbers are written here from the docs, not imported. The reference
shares no code with the evaluator: M and K from ``reference_matrices`` (written from
docs/model.md and the half-car's energies), ``scipy.linalg.eigh`` one design at a time, the
compliance total from ``numpy.linalg.solve``. Only the designs (inputs and fixed parameters)
come from the study. A registered model without matrices written here (``REFERENCES``) is not
checked by this file.

Error estimate: a computed M-normalised eigenvector of a symmetric-definite pair is within an
angle of about n eps lambda_max / gap of the exact one (Davis-Kahan with the solve's backward
error n eps ||A||), so a mode's compliance fraction, a square of one entry over the total, is
known to ``FRACTION_TOL`` = 4 n eps lambda_max / gap relative to its size (two factors of 2:
the square and the two implementations); its energy share x_d (M x)_d, a product of two
entries, likewise. Rows whose reference lead or participation lies closer than that to its
threshold, or whose top two fractions tie within it, are ones no float64 implementation
decides; any other disagreement fails.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla
from reference_matrices import DOFS, halfcar_matrices, mass, stiffness

from jaxvib.analysis.table3 import load_table3, table3_inputs
from jaxvib.evaluate import BatchEvaluator, compiled_batch
from jaxvib.models import get_model, input_value
from jaxvib.status import Status
from jaxvib.study import default_study

PITCH = DOFS.index("ph_Tg")
EPS = np.finfo(np.float64).eps
LEAD = 2.0  # docs/mlrf.md: ok needs the pick's part > 2 x the runner-up's
PARTICIPATION = 0.2  # ... and >= 0.2 of the pick's kinetic energy in the DOF
# rows of each default study checked here (a power of two: a balanced Sobol prefix); the
# whole studies are experiments/mlrf/reference_rows.py
SUITE_ROWS = 2048

# model -> (M, K builder of one design and formulation, the compliance DOF's index)
REFERENCES = {
    "howitzer": (lambda p, formulation: (mass(p, formulation), stiffness(p)), PITCH),
    "halfcar": (lambda p, formulation: halfcar_matrices(p), 1),  # ph_b
}


def reference_choice(p: dict, formulation: str, model: str = "howitzer") -> dict:
    """The definition, computed directly for one design (see module doc)."""
    build, dof = REFERENCES[model]
    m, k = build(p, formulation)
    n = len(k)
    lam, x = sla.eigh(k, m)
    total = np.linalg.solve(k, np.eye(n)[dof])[dof]
    part = x[dof] ** 2 / lam
    f = np.sqrt(lam) / (2 * np.pi)
    same = np.abs(f[:, None] - f[None, :]) <= 1e-6 * f[None, :]
    fraction = (same * part[:, None]).sum(axis=0) / total
    order = np.argsort(-fraction, kind="stable")
    best = order[0]
    runner = next((j for j in order if not same[j, best]), None)
    runner_fraction = 0.0 if runner is None else float(fraction[runner])
    energy = x[dof] * (m @ x)[dof]  # each mode's kinetic-energy share in the DOF
    participation = float(energy[same[:, best]].mean())
    gaps = np.abs(lam[:, None] - lam[None, :]) + np.diag(np.full(len(lam), np.inf))
    tol = 4 * n * EPS * lam[-1] / gaps.min(axis=0)
    tol_runner = 0.0 if runner is None else tol[runner]
    lead_gap = fraction[best] - LEAD * runner_fraction
    return {
        "index": int(best),
        "hz": float(f[best]),
        "fraction": float(fraction[best]),
        "runner_fraction": runner_fraction,
        "participation": participation,
        "mixed": not (lead_gap > 0) or participation < PARTICIPATION,
        # the status is decided in float64 unless a test sits within round-off of its level
        "decided": abs(lead_gap) > 2 * (tol[best] + LEAD * tol_runner)
        and abs(participation - PARTICIPATION) > 2 * tol[best],
        "tie": fraction[best] - runner_fraction <= tol[best] + tol_runner,
        "tol": float(tol[best]),
        "sum_check": abs(part.sum() - total) / total,
        # both sides carry the solves' relative error n eps lambda_max / lambda_min at most
        "sum_tol": 4 * n * EPS * lam[-1] / lam[0],
        "lam_max": float(lam[-1]),
        "n": n,
    }


def design(study, x: dict, i: int) -> dict:
    p = dict(study.parameters)
    for v in study.varied:
        for target, offset in v.targets.items():
            p[target] = float(x[v.name][i]) + offset
    return p


def compare(out: dict, refs: list[dict]) -> None:
    """Every usable row agrees with the reference, or is a float64 tie and not ok."""
    n = len(refs)
    status = np.asarray(out["status"])
    assert np.all((status == Status.OK) | (status == Status.MIXED)), "unexpected statuses"
    agree = np.array([out["mlrf_mode"][i] == r["index"] for i, r in enumerate(refs)])
    assert agree.mean() >= 0.999, f"agreement {agree.mean():.5f} on {n} rows"
    for i in np.flatnonzero(~agree):
        assert refs[i]["tie"], f"row {i}: evaluator mode {out['mlrf_mode'][i]}, reference {refs[i]}"
        assert status[i] != Status.OK
    for i in np.flatnonzero(agree):
        r = refs[i]
        assert r["sum_check"] <= r["sum_tol"]  # sum_j x_j[d]^2 / lambda_j = (K^-1)_dd
        assert out["mlrf_dominance"][i] == pytest.approx(r["fraction"], abs=2 * r["tol"] + 1e-12)
        assert out["mlrf_participation"][i] == pytest.approx(
            r["participation"], abs=2 * r["tol"] + 1e-12
        )
        # frequency round-off: eps lambda_max in the eigenvalue, d f = d lambda / (8 pi^2 f)
        hz_tol = 4 * r["n"] * EPS * r["lam_max"] / (8 * np.pi**2 * r["hz"])
        assert abs(out["mlrf_hz"][i] - r["hz"]) <= hz_tol
        if r["decided"]:
            assert (status[i] == Status.MIXED) == r["mixed"], (i, r)


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(REFERENCES))
def test_default_study_is_computed_as_defined(name):
    """The first ``SUITE_ROWS`` rows of each model's default study (a balanced Sobol prefix,
    ok and mixed rows both), row by row. Every row of both studies (16384 howitzer, 4096
    half-car designs) is ``experiments/mlrf/reference_rows.py``, with the counts below.

    The mixed share may differ only by rows the reference leaves undecided in float64 (a
    decided row's verdict must match exactly, in ``compare``): at most their share, and
    never more than the 1e-3 the whole studies were held to."""
    study = default_study(name)
    model = get_model(name)
    assert study.rule == model.default_preset
    n = min(SUITE_ROWS, study.n_samples)
    x = study.sample_inputs(0, n)
    out = BatchEvaluator(study)(x)
    refs = [reference_choice(design(study, x, i), study.formulation, name) for i in range(n)]
    compare(out, refs)
    mixed = np.asarray(out["status"]) == Status.MIXED
    assert 0 < mixed.sum() < n, "the prefix holds ok and mixed rows"
    undecided = np.mean([not r["decided"] for r in refs])
    difference = abs(mixed.mean() - np.mean([r["mixed"] for r in refs]))
    assert difference <= min(undecided, 1e-3), (difference, undecided)


def _table3_evaluator(formulation):
    """One compiled batch over every Table III input (the others held at the base design),
    the sweeps and the base design: one compile per formulation for all sweeps."""
    model = get_model("howitzer")
    base = model.reference_parameters()
    sweeps = load_table3(model.reference_data_path("table3"))
    inputs = table3_inputs(sweeps)
    evaluate = compiled_batch(
        model, formulation=formulation, rule="longitudinal", inputs=inputs, n_frequencies=23,
        gradients=False, nominal=base.values,
    )  # fmt: skip
    anchor = {n: input_value(t, base.values) for n, t in inputs.items()}

    def at(name, values):
        x = {n: np.full(len(values), v) for n, v in anchor.items()}
        x[name] = np.asarray(values, dtype=np.float64)
        return evaluate(x, base.values)

    return base, sweeps, at


@pytest.mark.slow
@pytest.mark.parametrize("formulation", ["absolute", "paper"])
def test_table3_points_are_computed_as_defined(formulation):
    """Every printed point of every Table III sweep, in every reading, both formulations."""
    base, sweeps, at = _table3_evaluator(formulation)
    for sweep in sweeps.values():
        for reading in sweep.readings.values():
            values = sweep.values_si()
            out = at(reading.input, values)
            refs = []
            for v in values:
                p = dict(base.values)
                p.update({t: float(v) + o for t, o in reading.targets.items()})
                refs.append(reference_choice(p, formulation))
            compare(out, refs)


def _bisect_for_mixed(at, name, a, b, depth=40):
    """A mixed design between two ok designs whose selected modes differ, by bisection."""
    for _ in range(depth):
        mid = 0.5 * (a[0] + b[0])
        out = at(name, [mid])
        if out["status"][0] != Status.OK:
            return mid
        point = (mid, int(out["mlrf_mode"][0]))
        a, b = (point, b) if point[1] == a[1] else (a, point)
    return None


# Rayleigh: raising one spring's stiffness from k1 to k2 raises every sorted frequency by a
# factor in [1, sqrt(k2/k1)]; raising one mass from m1 to m2 lowers each by one in
# [sqrt(m1/m2), 1]. The sweeps' stiffness and mass inputs, by the kind of their targets.
MONOTONE = {"stiffness": 1.0, "mass": -1.0}


@pytest.mark.slow
@pytest.mark.parametrize("formulation", ["absolute", "paper"])
def test_table3_fine_sweeps_are_continuous_where_one_mode_dominates(formulation):
    """Along each Table III sweep (121 points over its printed range, default reading),
    neighbouring ok points that select the same mode move by no more than Rayleigh's bounds
    allow (stiffness and mass sweeps; a sorted eigenvalue is continuous in the design), and
    where neighbouring ok points select different modes a mixed design lies between them:
    the MLRF never jumps between two ok rows without a row that says so."""
    base, sweeps, at = _table3_evaluator(formulation)
    for sweep in sweeps.values():
        reading = sweep.readings[sweep.default_reading]
        kinds = {base.specs[t].kind for t in reading.targets}
        sign = MONOTONE.get(kinds.pop()) if len(kinds) == 1 else None
        v = np.linspace(sweep.values_si().min(), sweep.values_si().max(), 121)
        out = at(reading.input, v)
        ok, mode, f = out["status"] == Status.OK, out["mlrf_mode"], out["mlrf_hz"]
        for i in np.flatnonzero(ok[:-1] & ok[1:]):
            if mode[i] == mode[i + 1]:
                if sign is not None:
                    ratio, limit = f[i + 1] / f[i], np.sqrt(v[i + 1] / v[i]) ** sign
                    low, high = sorted((1.0, limit))
                    # each frequency carries a relative round-off of n eps lambda_max /
                    # (2 lambda) (the solve's backward error), so their ratio twice that
                    top = out["frequencies_hz"][i : i + 2, -1]
                    slack = len(DOFS) * EPS * float(np.max((top / f[i : i + 2]) ** 2))
                    assert low * (1 - slack) <= ratio <= high * (1 + slack), (sweep.name, v[i])
                continue
            between = _bisect_for_mixed(at, reading.input, (v[i], mode[i]), (v[i + 1], mode[i + 1]))
            assert between is not None, (sweep.name, v[i], v[i + 1])
