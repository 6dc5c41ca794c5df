"""The compliance rules' spectral solve (``modal.dof_spectrum``, ``one.solve_spectral``):
every eigenvalue, the rule DOF's entry of every mode and one mode's shape, without the other
eigenvectors; checked against numpy's ``eigh`` and against the full solve's rows.

Error estimate: both solves are backward stable (backward error ~ n eps ||A||), so an
eigenvalue agrees to ~ n eps lambda_max absolutely, and a unit eigenvector's entry (its
square, a compliance fraction, an energy share) to ~ n eps lambda_max / gap, gap its distance
to the nearest other eigenvalue (Davis-Kahan); the tolerances below are 4 x that (two
implementations, a square), as in test_mlrf_reference.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxvib.core import modal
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
    spec = jax.jit(jax.vmap(lambda m: modal.dof_spectrum(m, dof)))(jnp.asarray(a))
    def one(m, i):
        return modal.dof_spectrum_vector(modal.dof_spectrum(m, dof), i)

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
    assert np.all(np.abs(spec.excess) <= 1e4 * 23 * EPS)  # the check passes where it holds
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
    assert np.all(np.abs(spec.excess[wrong]) > 1e4 * 23 * EPS)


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


@pytest.mark.parametrize("name", [n for n in sorted(MODELS) if MODELS[n].diagonal_mass])
def test_batch_rows_match_the_full_solve(name):
    """The default study's compiled batch (spectral) against the evaluator with the full
    solve, row by row, gradients included."""
    study = default_study(name).replace(n_samples=256)
    model = get_model(study.model)
    rule = parse_rule(study.rule, model)
    inputs = {v.name: dict(v.targets) for v in study.varied}
    batch = compiled_batch(model, formulation=study.formulation, rule=rule, inputs=inputs,
                           n_frequencies=study.n_frequencies, gradients=True,
                           nominal=study.parameters)  # fmt: skip
    assert batch.spectral
    x = study.sample_inputs(0, 256)
    rows = batch(x, study.parameters)
    full = make_evaluator(model, formulation=study.formulation, rule=rule, inputs=inputs,
                          n_frequencies=model.n_dof, gradients=True)  # fmt: skip
    p = {k: jnp.float64(v) for k, v in study.parameters.items()}
    ref = jax.device_get(jax.jit(jax.vmap(lambda xi: full(xi, p, -1)))(x))
    _compare(rows, ref, model.n_dof)


def _compare(rows, ref, n):
    out = rows
    np.testing.assert_array_equal(out["status"], ref["status"])
    good = np.isfinite(ref["mlrf_hz"])
    np.testing.assert_array_equal(out["mlrf_mode"][good], ref["mlrf_mode"][good])
    f = np.asarray(ref["frequencies_hz"])  # every mode's
    k = out["frequencies_hz"].shape[1]
    # f = sqrt(lambda) / 2 pi: relative error half of lambda's, n eps lambda_max / lambda
    tol = 4 * n * EPS * (f.max(axis=1, keepdims=True) / f[:, :k]) ** 2
    _less(np.abs(out["frequencies_hz"] - f[:, :k]), tol * f[:, :k] + 1e-300, "frequencies")
    if np.isfinite(ref["mlrf_dominance"]).any():
        lam = (2 * np.pi * f) ** 2
        gap = np.min(np.abs(np.diff(lam, axis=1)), axis=1)
        bound = 4 * n * EPS * lam.max(axis=1) / gap
        for key in ("mlrf_dominance", "mlrf_participation", "mlrf_runner_up_share"):
            err = np.abs(out[key][good] - ref[key][good])
            _less(err, bound[good], err_msg=key)
    for i, name in enumerate(rows.gradient_names):
        g, h = rows.gradient[good, i], ref["grad"][name][good]
        scale = np.abs(h).max()
        np.testing.assert_allclose(g, h, rtol=0, atol=1e-9 * scale, err_msg=name)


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
    plan_args = dict(formulation=study.formulation, rule=parse_rule(study.rule, model),
                     inputs=inputs, n_frequencies=study.n_frequencies)  # fmt: skip
    assert not make_plan(model, **plan_args).spectral  # the default: the full solve
    full = make_evaluator(model, **plan_args, gradients=True)
    p = {k: jnp.float64(v) for k, v in study.parameters.items()}
    ref = jax.device_get(jax.jit(jax.vmap(lambda xi: full(xi, p, -1)))(x))
    for key in ("status", "mlrf_mode"):
        np.testing.assert_array_equal(redone[key], ref[key], err_msg=key)
    # the same full solve, in the batch's exported program and in a plain jit: XLA may fuse
    # the two differently in a last bit
    for key in ("mlrf_hz", "mlrf_dominance", "frequencies_hz"):
        np.testing.assert_allclose(redone[key], ref[key], rtol=1e-13, err_msg=key)
