"""The compliance rules' spectral solve (``spectral.dof_spectrum``, ``one.solve_spectral``):
every eigenvalue, the rule DOF's entry of every mode and one mode's shape, without the other
eigenvectors; checked against numpy's ``eigh`` and against the full solve's rows.

Error estimate: both solves are backward stable (backward error ~ n eps ||A||), so an
eigenvalue agrees to ~ n eps lambda_max absolutely, and a unit eigenvector's entry (its
square, a compliance fraction, an energy share) to ~ n eps lambda_max / gap, gap its distance
to the nearest other eigenvalue (Davis-Kahan); the tolerances below are 4 x that (two
implementations, a square), as in test_mlrf_reference.
"""

from __future__ import annotations

from dataclasses import replace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxvib.core import spectral
from jaxvib.core.mlrf import parse_rule
from jaxvib.evaluate import compiled_batch, make_evaluator
from jaxvib.evaluate.one import make_plan
from jaxvib.jaxsetup import configure
from jaxvib.models import MODELS, get_model
from jaxvib.status import Status
from jaxvib.study import default_study

EPS = np.finfo(np.float64).eps


def _matrices(rng, count, n, coupled):
    """Symmetric positive definite matrices with a spread of 1e4; ``coupled=False``: DOF 0
    lies in a block that does not couple to the rest (a mirror-symmetric design's pitch and
    its antisymmetric modes), hidden by a permutation."""
    out = []
    for _ in range(count):
        b = rng.standard_normal((n, n))
        a = b @ b.T * 10 ** rng.uniform(0, 4) + np.eye(n)
        if not coupled:
            a[: n // 2, n // 2 :] = a[n // 2 :, : n // 2] = 0.0
        p = np.concatenate([[0], 1 + rng.permutation(n - 1)])
        out.append(a[p][:, p])
    return np.array(out)


def _less(err, bound, err_msg=""):
    err, bound = np.broadcast_arrays(err, bound)
    assert np.all(err < bound), f"{err_msg}: error / bound up to {np.max(err / bound):.3g}"


def _spectrum(a, dof):
    configure()
    spec = jax.jit(jax.vmap(lambda m: spectral.dof_spectrum(m, dof)))(jnp.asarray(a))

    def one(m, i):
        return spectral.dof_spectrum_vector(spectral.dof_spectrum(m, dof), i)

    vector = jax.jit(jax.vmap(one))
    return jax.device_get(spec), vector


def test_spectrum_row_and_vector_match_numpy_eigh():
    rng = np.random.default_rng(29)
    a = _matrices(rng, 64, 23, coupled=True)
    spec, vector = _spectrum(a, 0)
    lam, vec = np.linalg.eigh(a)
    scale = 23 * EPS * np.abs(lam).max(axis=1, keepdims=True)
    _less(np.abs(spec.eigenvalues - lam), 4 * scale)
    gaps = np.diff(lam, axis=1)
    gap = np.minimum(np.pad(gaps, ((0, 0), (1, 0)), constant_values=np.inf),
                     np.pad(gaps, ((0, 0), (0, 1)), constant_values=np.inf))  # fmt: skip
    _less(np.abs(spec.row_squared - vec[:, 0, :] ** 2), 4 * scale / gap)
    assert np.all(
        np.abs(spec.excess) <= spectral.SPECTRAL_EXCESS * 23 * EPS
    )  # the check passes where it holds
    index = rng.integers(0, 23, len(a))
    got = np.asarray(vector(jnp.asarray(a), jnp.asarray(index)))
    want = vec[np.arange(len(a)), :, index]
    err = np.minimum(np.abs(got - want).max(axis=1), np.abs(got + want).max(axis=1))
    bound = 4 * scale[:, 0] / gap[np.arange(len(a)), index]
    _less(err, bound)


def test_a_dof_decoupled_from_some_modes_fails_the_check():
    """There the residue formula is not exact (O(1) for an O(eps) entry); the sum check must
    see it, so that the evaluator hands the row to the full solve."""
    a = _matrices(np.random.default_rng(3), 16, 23, coupled=False)
    spec, _ = _spectrum(a, 0)
    _, vec = np.linalg.eigh(a)
    wrong = np.abs(spec.row_squared - vec[:, 0, :] ** 2).max(axis=1) > 1e-8
    assert wrong.any()  # the case this test is about occurs
    assert np.all(np.abs(spec.excess[wrong]) > spectral.SPECTRAL_EXCESS * 23 * EPS)


@pytest.mark.parametrize("name", sorted(MODELS))
def test_the_spectral_solve_serves_compliance_rules_on_a_diagonal_mass(name):
    """Which plans take it: a compliance rule, a diagonal mass, a gradient window, no
    one-design details; every other rule kind and the flexible frame's Cholesky-reduced
    mass keep the full solve."""
    model = get_model(name)
    for form in model.formulations:
        for preset in model.presets.values():
            rule = parse_rule(preset.rule, model)
            if rule.kind == "mac":
                continue  # bound first; a mac rule reads every shape (not spectral below)
            plan = make_plan(model, formulation=form, rule=rule, spectral=True)
            expect = rule.kind == "compliance" and form in model.diagonal_mass
            assert plan.spectral == expect, (name, form, preset.rule)
            assert not make_plan(model, formulation=form, rule=rule).spectral
            assert not make_plan(model, formulation=form, rule=rule, spectral=True,
                                 details=True).spectral  # fmt: skip


def _batch(name, n, rule=None, nominal=None):
    """The default study's first ``n`` designs and its compiled batch (gradients on)."""
    study = default_study(name).replace(n_samples=n)
    model = get_model(study.model)
    rule = parse_rule(rule or study.rule, model)
    inputs = {v.name: dict(v.targets) for v in study.varied}
    nominal = dict(study.parameters, **(nominal or {}))
    batch = compiled_batch(model, formulation=study.formulation, rule=rule, inputs=inputs,
                           n_frequencies=study.n_frequencies, gradients=True,
                           nominal=nominal)  # fmt: skip
    return study, model, rule, inputs, nominal, batch


def _full_rows(model, study, rule, inputs, nominal, x):
    """Every row by the full solve, in a plain jit (every mode's frequency: n_frequencies =
    n_dof), the reference the spectral rows are held to."""
    full = make_evaluator(model, formulation=study.formulation, rule=rule, inputs=inputs,
                          n_frequencies=model.n_dof, gradients=True)  # fmt: skip
    p = {k: jnp.float64(v) for k, v in nominal.items()}
    return jax.device_get(jax.jit(jax.vmap(lambda xi: full(xi, p, -1)))(x))


@pytest.mark.parametrize("name", sorted(MODELS))
def test_batch_rows_match_the_full_solve(name):
    """The default study's compiled batch (spectral where the model's mass is diagonal)
    against the evaluator with the full solve, row by row, gradients included; a model
    without a diagonal mass (the flexible frame) keeps the full solve in its batch."""
    study, model, rule, inputs, nominal, batch = _batch(name, 256)
    assert batch.spectral == (study.formulation in model.diagonal_mass)
    if not batch.spectral:
        return  # its pass is the evaluator it always was (test_driver and others hold it)
    x = study.sample_inputs(0, 256)
    rows = batch(x, study.parameters)
    _compare(rows, _full_rows(model, study, rule, inputs, nominal, x), model.n_dof)


def _compare(rows, ref, n):
    """Spectral rows against the full solve's, each number within 4 x its error estimate."""
    np.testing.assert_array_equal(rows["status"], ref["status"])
    good = np.isfinite(ref["mlrf_hz"])
    np.testing.assert_array_equal(rows["mlrf_mode"][good], ref["mlrf_mode"][good])
    np.testing.assert_array_equal(rows["mlrf_cluster"], ref["mlrf_cluster"])
    f = np.asarray(ref["frequencies_hz"])  # every mode's
    k = rows["frequencies_hz"].shape[1]
    # f = sqrt(lambda) / 2 pi: relative error half of lambda's, n eps lambda_max / lambda
    tol = 4 * n * EPS * (f.max(axis=1, keepdims=True) / f[:, :k]) ** 2
    _less(np.abs(rows["frequencies_hz"] - f[:, :k]), tol * f[:, :k] + 1e-300, "frequencies")
    lam = (2 * np.pi * f) ** 2
    bound = 4 * n * EPS * lam.max(axis=1) / np.min(np.abs(np.diff(lam, axis=1)), axis=1)
    # fractions and shares: squares of unit-vector entries (and their sums)
    for key in ("mlrf_dominance", "mlrf_participation", "mlrf_runner_up_share",
                "mlrf_frame_share"):  # fmt: skip
        _less(np.abs(rows[key][good] - ref[key][good]), bound[good], err_msg=key)
    # a gradient is a quadratic form in the selected shape: twice its relative error (a
    # clustered row's is the full pass's own)
    for i, name in enumerate(rows.gradient_names):
        g, h = rows.gradient[good, i], ref["grad"][name][good]
        _less(np.abs(g - h), 2 * bound[good] * np.abs(h).max() + 1e-300, err_msg=name)


def test_rows_failing_the_check_are_redone_by_the_full_solve():
    """The host stage's fallback: rows the spectral pass marks SOLVE_FAILED come back as the
    full solve gives them, whole (here every row of a piece is marked)."""
    study = default_study().replace(n_samples=64)
    model = get_model(study.model)
    inputs = {v.name: dict(v.targets) for v in study.varied}
    batch = compiled_batch(model, formulation=study.formulation, rule=study.rule,
                           inputs=inputs, n_frequencies=study.n_frequencies, gradients=True,
                           nominal=study.parameters)  # fmt: skip
    assert batch.spectral
    x = study.sample_inputs(0, 64)
    x, pj, size, pending = batch.submit(x, study.parameters)
    from jaxvib.evaluate.pieces import collect

    raw = collect(pending)
    marked = dict(raw, status=np.full_like(raw["status"], int(Status.SOLVE_FAILED)))
    redone = batch._unresolved(marked, x, pj, size)
    rule = parse_rule(study.rule, model)
    plan_args = dict(formulation=study.formulation, rule=rule, inputs=inputs,
                     n_frequencies=study.n_frequencies)  # fmt: skip
    assert not make_plan(model, **plan_args).spectral  # the default: the full solve
    ref = _full_rows(model, study, rule, inputs, study.parameters, x)
    for key in ("status", "mlrf_mode"):
        np.testing.assert_array_equal(redone[key], ref[key], err_msg=key)
    # the same full solve, in the batch's exported program and in a plain jit: XLA may fuse
    # the two differently, so each number is held to the module's error estimate
    f = np.asarray(ref["frequencies_hz"])  # every mode's
    k = redone["frequencies_hz"].shape[1]
    n = model.n_dof
    tol = 4 * n * EPS * (f.max(axis=1, keepdims=True) / f[:, :k]) ** 2
    _less(np.abs(redone["frequencies_hz"] - f[:, :k]), tol * f[:, :k] + 1e-300, "frequencies")
    good = np.isfinite(ref["mlrf_hz"])  # a row without a number has none to compare
    assert good.any()
    picked = f[good, ref["mlrf_mode"][good]]
    mlrf_tol = 4 * n * EPS * (f[good].max(axis=1) / picked) ** 2 * picked
    _less(np.abs(redone["mlrf_hz"][good] - ref["mlrf_hz"][good]), mlrf_tol + 1e-300, "mlrf_hz")
    lam = (2 * np.pi * f[good]) ** 2
    bound = 4 * n * EPS * lam.max(axis=1) / np.min(np.abs(np.diff(lam, axis=1)), axis=1)
    dominance = np.abs(redone["mlrf_dominance"][good] - ref["mlrf_dominance"][good])
    _less(dominance, bound, "mlrf_dominance")


# a mirror-symmetric half-car (a = b, k_f = k_r, equal wheels and tyres): bounce and pitch
# decouple exactly, so the body pitch DOF has an O(eps) entry in the bounce modes
SYMMETRIC = {"k_f": 40000.0, "k_r": 40000.0, "k_t": 4.0e5, "m_b": 1200.0, "a": 1.5}


def test_a_decoupled_design_is_caught_and_redone_in_full():
    """The uncoupled-block case in a model: the spectral pass marks the symmetric design
    SOLVE_FAILED (its pitch row's squares sum to about 2), the host stage redoes it by the
    full solve, and its bits do not depend on the batch it came in (between default-study
    designs, at two batch sizes)."""
    study, model, rule, inputs, nominal, batch = _batch("halfcar", 16, nominal={"b": 1.5})
    assert batch.spectral and rule.text == "compliance:ph_b"
    x = study.sample_inputs(0, 16)
    x = {k: np.insert(v, 5, SYMMETRIC[k]) for k, v in x.items()}
    from jaxvib.evaluate.pieces import collect

    raw = collect(batch.submit(x, nominal, batch_size=32)[3])
    assert raw["status"][5] == Status.SOLVE_FAILED  # caught by the sum check
    assert np.sum(raw["status"] == Status.SOLVE_FAILED) == 1  # and only it
    rows = batch(x, nominal, batch_size=32)
    ref = _full_rows(model, study, rule, inputs, nominal, x)
    assert ref["status"][5] == Status.OK
    _compare(rows, ref, model.n_dof)
    small = batch(x, nominal, batch_size=4)
    for key in ("status", "mlrf_mode", "mlrf_hz", "mlrf_dominance", "frequencies_hz"):
        np.testing.assert_array_equal(small[key], rows[key], err_msg=key)
    np.testing.assert_array_equal(small.gradient, rows.gradient)


def test_a_pick_whose_shape_was_not_formed_is_solve_failed():
    """The spectral solve forms the shape of the mode it picks; were the select stage to
    pick another (it reads the same bits, so it does not), the row would read a zero shape:
    it is SOLVE_FAILED instead, and redone in full."""
    from jaxvib.evaluate import one

    model = get_model("halfcar")
    plan = make_plan(model, formulation="absolute", rule=parse_rule("compliance:ph_b", model),
                     spectral=True)  # fmt: skip
    assert plan.spectral
    p = {k: jnp.float64(v) for k, v in default_study("halfcar").parameters.items()}
    full, m, k = one.assemble(plan, {}, p)
    modes = one.solve_spectral(plan, m, k, -1)
    pick = one.select(plan, modes, m, -1)
    assert bool(one.shape_formed(plan, modes, pick.index))
    mass_ok = jnp.bool_(True)
    assert one.status_of(plan, modes, mass_ok, pick, -1) == one.status_of(
        replace(plan, spectral=False), modes, mass_ok, pick, -1
    )  # the check changes nothing where the shape is formed
    other = pick._replace(index=(pick.index + 1) % model.n_dof)
    assert not bool(one.shape_formed(plan, modes, other.index))
    assert one.status_of(plan, modes, mass_ok, other, -1) == Status.SOLVE_FAILED


def test_spectral_solve_runs_only_where_its_kernel_does(monkeypatch):
    """``spectral.spectral_supported``: jaxlib's CPU LAPACK syevd called with jobz = N through
    its internals (present in the installed jaxlib, which the message names); on another
    backend, or a jaxlib without them, plans fall back to the full solve without an error."""
    import jaxlib
    from jaxlib import lapack

    model = get_model("howitzer")
    rule = parse_rule("compliance:ph_Tg", model)

    def planned():
        spectral.spectral_supported.cache_clear()
        return make_plan(model, formulation="absolute", rule=rule, spectral=True).spectral

    assert spectral.spectral_supported("cpu"), f"jaxlib {jaxlib.__version__}"
    assert planned()
    assert not spectral.spectral_supported("gpu") and not spectral.spectral_supported("tpu")
    monkeypatch.delattr(lapack, "prepare_lapack_call")
    assert not planned()
    monkeypatch.undo()
    monkeypatch.setattr(lapack, "registrations", lambda: {"cpu": []})
    assert not planned()
    monkeypatch.undo()
    assert planned()
