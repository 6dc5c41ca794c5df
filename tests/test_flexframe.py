"""The flexible-frame model against closed forms (the free-free beam) and the rigid howitzer."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg as sla
from scipy.optimize import brentq

from jaxvib import mass_stiffness
from jaxvib.core.mlrf import parse_rule
from jaxvib.core.modal import NotPositiveDefiniteError, assemble_and_solve, mass_resolved
from jaxvib.core.selection import select_mode
from jaxvib.evaluate import BatchEvaluator, analyse
from jaxvib.models import HOWITZER, get_model
from jaxvib.models.flexframe import (
    Layout,
    beam_matrices,
    flexframe_model,
    frame_mass,
    rear_elements,
)
from jaxvib.status import Status, usable
from jaxvib.study import default_study

QUOTED = (4.7300, 7.8532, 10.9956)  # beta_n L of the free-free beam as the issue quotes them


@pytest.fixture(scope="module")
def flex():
    return get_model("flexframe")


@pytest.fixture(scope="module")
def values(flex):
    return dict(flex.reference_parameters().values)


@pytest.fixture(scope="module")
def solved(flex):
    """(M, K, Modes) of one design of the flexible model, one compiled solve for all."""
    return jax.jit(lambda p: assemble_and_solve(flex, p, formulation="absolute"))


@pytest.fixture(scope="module")
def matrices(solved):
    """(M, K) of the flexible model as numpy arrays, from the one compiled solve."""
    return lambda p: tuple(np.asarray(a) for a in solved(p)[:2])


def _roots():
    """beta_n L: the roots of cos x cosh x = 1 (free-free beam), one in each ((n+1/2) pi +- 1)."""
    return np.array([brentq(lambda x: np.cos(x) * np.cosh(x) - 1.0, (k + 0.5) * np.pi - 1.0,
                            (k + 0.5) * np.pi + 1.0, xtol=1e-15) for k in (1, 2, 3)])  # fmt: skip


_BEAM = jax.jit(beam_matrices)


def _beam_beta(n: int) -> np.ndarray:
    """beta_n L of the first three elastic modes of a uniform free-free beam (L = EI = mu = 1)
    of n elements: lambda = omega^2 = beta^4 EI / mu."""
    m, k = (np.asarray(a) for a in _BEAM(jnp.linspace(0.0, 1.0, n + 1), 1.0, 1.0))
    lam = sla.eigh(k, m, eigvals_only=True)
    return lam[2:5] ** 0.25


def test_free_free_beam_gives_the_closed_form_beta_l():
    """At 64 elements the error estimate C (beta h)^4 (C ~ 1/2880 in frequency, measured
    below) is 3e-7 for the third mode; the quoted four decimals are the roots rounded."""
    exact = _roots()
    np.testing.assert_allclose(exact, QUOTED, atol=5e-5)
    np.testing.assert_allclose(_beam_beta(64), exact, rtol=1e-6)


def test_free_free_beam_converges_at_h4():
    """Cubic Hermite elements: the energy-norm error is O(h^2) (degree 3, second derivatives
    in the energy), the eigenvalue error its square, O(h^4), from above (Rayleigh-Ritz), and so
    is beta = lambda^(1/4). Observed order log2(e_h / e_h/2) within 0.2 of 4."""
    exact = _roots()
    errors = np.array([_beam_beta(n) - exact for n in (8, 16, 32)])
    assert np.all(errors > 0)
    order = np.log2(errors[:-1] / errors[1:])
    assert np.all(np.abs(order - 4.0) < 0.2), order


def test_free_beam_is_psd_with_two_rigid_modes_and_its_mass_is_a_rigid_body():
    xs = jnp.asarray(np.cumsum([0.0, 0.7, 1.3, 0.9, 1.1]))  # unequal elements
    m, k = (np.asarray(a) for a in _BEAM(xs, 2.0e7, 55.8))
    np.testing.assert_allclose(m, m.T, rtol=1e-14, atol=1e-14 * np.abs(m).max())
    lam_k = np.linalg.eigvalsh(0.5 * (k + k.T))
    assert np.all(lam_k[:2] < 1e-9 * lam_k[-1]) and lam_k[2] > 1e-6 * lam_k[-1]
    assert np.linalg.eigvalsh(m)[0] > 0
    # rigid motions: w = 1 (all deflections 1, slopes 0) and w = x (deflection x, slope 1)
    one = np.zeros(len(m))
    one[0::2] = 1.0
    line = np.zeros(len(m))
    line[0::2], line[1::2] = np.asarray(xs), 1.0
    length = float(xs[-1])
    np.testing.assert_allclose(one @ m @ one, 55.8 * length, rtol=1e-13)
    np.testing.assert_allclose(one @ m @ line, 55.8 * length**2 / 2, rtol=1e-13)
    np.testing.assert_allclose(line @ m @ line, 55.8 * length**3 / 3, rtol=1e-13)
    np.testing.assert_allclose(k @ one, 0.0, atol=1e-9 * np.abs(k).max())
    np.testing.assert_allclose(k @ line, 0.0, atol=1e-9 * np.abs(k).max())


def test_element_matrices_are_the_closed_form_consistent_ones():
    """One element: K = EI/h^3 [[12, 6h, -12, 6h], ...], M = mu h/420 [[156, 22h, 54, -13h],
    ...], the textbook consistent matrices (Przemieniecki), to rounding."""
    h, ei, mu = 1.7, 3.0e6, 40.0
    m, k = (np.asarray(a) for a in _BEAM(jnp.array([0.0, h]), ei, mu))
    k_ref = np.array(
        [
            [12, 6 * h, -12, 6 * h],
            [6 * h, 4 * h * h, -6 * h, 2 * h * h],
            [-12, -6 * h, 12, -6 * h],
            [6 * h, 2 * h * h, -6 * h, 4 * h * h],
        ]
    )
    m_ref = np.array(
        [
            [156, 22 * h, 54, -13 * h],
            [22 * h, 4 * h * h, 13 * h, -3 * h * h],
            [54, 13 * h, 156, -22 * h],
            [-13 * h, -3 * h * h, -22 * h, 4 * h * h],
        ]
    )
    k_ref, m_ref = ei / h**3 * k_ref, mu * h / 420 * m_ref  # fmt: skip
    np.testing.assert_allclose(k, k_ref, rtol=1e-13, atol=1e-13 * np.abs(k_ref).max())
    np.testing.assert_allclose(m, m_ref, rtol=1e-13, atol=1e-13 * np.abs(m_ref).max())


def _embed(flex, q_rigid):
    """A rigid-model coordinate vector in the flexible model's coordinates, every u, v = 0."""
    q = np.zeros(flex.n_dof)
    for name, v in zip(HOWITZER.dof_names, q_rigid, strict=True):
        q[flex.dof_names.index(name)] = v
    return q


def test_rigid_motions_have_the_rigid_models_energies_body_by_body(flex, values, matrices):
    """With every relative node coordinate at 0 the frame is the rigid Tg: M and K restricted
    to the rigid coordinates are the rigid model's (absolute), and each body's kinetic energy
    is, to rounding; so Tg's total mass, centre of gravity and pitch inertia are conserved."""
    rigid_p = {k: values[k] for k in HOWITZER.reference_parameters().names}
    embed = np.stack([_embed(flex, e) for e in np.eye(HOWITZER.n_dof)], axis=1)  # (31, 23)
    m, k = matrices(values)
    m_rigid, k_rigid = (np.asarray(a) for a in mass_stiffness(HOWITZER, rigid_p,
                                                              formulation="absolute"))  # fmt: skip
    np.testing.assert_allclose(embed.T @ m @ embed, m_rigid, rtol=1e-12, atol=1e-12 * m.max())
    np.testing.assert_allclose(embed.T @ k @ embed, k_rigid, rtol=1e-12, atol=1e-12 * k.max())
    q = np.random.default_rng(3).normal(size=HOWITZER.n_dof)
    t_flex = np.asarray(flex.kinetic_terms(jnp.asarray(embed @ q), values, "absolute"))
    t_rigid = np.asarray(HOWITZER.kinetic_terms(jnp.asarray(q), rigid_p, "absolute"))
    np.testing.assert_allclose(t_flex, t_rigid, rtol=1e-11, atol=1e-11 * t_rigid.max())
    rails, lumped, x_g, j = (float(v) for v in frame_mass(values))
    assert rails + lumped == pytest.approx(values["m_Tg"], rel=1e-15)
    assert lumped > 0 and j > 0


def test_matrices_symmetric_mass_pd_stiffness_psd(flex, values, matrices):
    m, k = matrices(values)
    np.testing.assert_array_equal(m, m.T)
    np.testing.assert_array_equal(k, k.T)
    assert np.linalg.eigvalsh(m)[0] > 0
    assert np.linalg.eigvalsh(k)[0] > 0  # the tyres ground it: positive definite, no rigid mode
    assert flex.n_dof == 23 + 2 * 4 and flex.dof_names[:9] == HOWITZER.dof_names[:9]


def _lowest_23(assemble, p):
    """The lowest 23 frequencies (Hz) by scipy and the solve's round-off in each (Hz): a
    backward-stable solve moves an eigenvalue by ~ n eps lambda_max, f by that / (8 pi^2 f)."""
    m, k = assemble(p)
    lam = sla.eigh(k, m, eigvals_only=True)
    f = np.sqrt(lam) / (2 * np.pi)
    roundoff = 10 * len(m) * np.finfo(float).eps * lam[-1] / (8 * np.pi**2 * f)
    return f[: HOWITZER.n_dof], roundoff[: HOWITZER.n_dof]


def test_stiff_frame_tends_to_the_rigid_model_at_rate_one_over_ei(values, matrices):
    """The rigid model is the flexible one with u = v = 0 imposed; as EI -> inf the elastic
    coordinates' stiffness ~ EI and the low modes' eigenvalues approach the constrained ones
    from below by O(1 / EI) (static condensation: their compliance adds in series), so the
    largest relative error falls tenfold per decade of EI. From EI x 1e3 the first bending mode
    (148 Hz) is far above the rigid model's highest (41.7 Hz), so the regime is asymptotic;
    at EI x 1e4 the round-off bound (10 n eps lambda_max) of the worst mode is still 50 x
    below its error (measured 2.7e-3, 2.6e-4)."""

    def rigid(p):
        return tuple(np.asarray(a) for a in mass_stiffness(HOWITZER, p, formulation="absolute"))

    rigid_f, _ = _lowest_23(rigid, {k: values[k] for k in HOWITZER.reference_parameters().names})
    errors = []
    for factor in (1e3, 1e4):
        f, roundoff = _lowest_23(matrices, dict(values, EI_Tg=values["EI_Tg"] * factor))
        assert np.all(f <= rigid_f + roundoff)  # a relaxed constraint lowers every frequency
        error = (rigid_f - f) / rigid_f
        worst = int(np.argmax(error))  # the top modes, nearest the bending ones
        assert error[worst] > 50 * roundoff[worst] / rigid_f[worst]
        errors.append(error[worst])
    assert 9.0 < errors[0] / errors[1] < 11.0, errors


def test_frame_bending_preset_picks_the_mode_with_most_bending_energy(flex, values, solved):
    """Independent check of the preset: the lowest mode whose strain energy lies mostly in the
    beam's bending (the last 2 n squares of V) is the one ``frame-bending`` picks; it and the
    default MLRF rule (compliance:ph_Tg, as on the rigid model) both dominate (> 1/2)."""
    m, _, modes = solved(values)
    bending_rule = select_mode(parse_rule("frame-bending", flex), modes, m)
    c, w = (np.asarray(a) for a in flex.forms.potential._coefficients_and_weights(values))
    energy = w[:, None] * (c @ np.asarray(modes.shapes)) ** 2
    bending = energy[-2 * 4 :].sum(axis=0) / energy.sum(axis=0)
    assert int(bending_rule.index) == int(np.argmax(bending > 0.5))
    assert float(bending_rule.dominance) > 0.5 and not bool(bending_rule.mixed)
    assert 3.0 < float(modes.frequencies_hz[bending_rule.index]) < 8.0
    default = select_mode(parse_rule(flex.default_preset, flex), modes, m)
    assert flex.presets[flex.default_preset].rule == "compliance:ph_Tg"
    assert float(default.dominance) > 0.5 and not bool(default.mixed)


def test_a_station_off_the_frame_or_rails_heavier_than_tg_is_no_solution(values, solved):
    """A block past the frame's end has no frame under it (NaN rows: the solve fails);
    rails heavier than all of Tg leave no lumped mass (NaN mass: M is not resolved)."""
    _, _, off = solved(dict(values, zeta_rp=3.5, zeta_rpB=3.5))
    assert not bool(off.ok)
    m, _, _ = solved(dict(values, mu_Tg=600.0))
    assert not bool(mass_resolved(m))


@pytest.mark.slow
def test_analyse_names_the_failures(flex, values):
    off = analyse(flex, dict(values, zeta_rp=3.5, zeta_rpB=3.5))
    assert off.status == Status.SOLVE_FAILED.label
    with pytest.raises(NotPositiveDefiniteError, match="flexframe"):
        analyse(flex, dict(values, mu_Tg=600.0))


def test_layout_and_parameters():
    assert rear_elements(4) == 2 and rear_elements(32) == 12
    with pytest.raises(ValueError, match="at least 2 elements"):
        flexframe_model(1)
    assert Layout(8).dof_names.count("u_Tg3") == 0  # node 3 is the centre: y_Tg, ph_Tg
    specs = get_model("flexframe").reference_parameters().specs
    assert specs["EI_Tg"].unit == "N m^2" and specs["mu_Tg"].unit == "kg/m"
    assert set(HOWITZER.reference_parameters().names) < set(specs)


@pytest.mark.slow
def test_default_study_rows_and_the_bending_gradient(flex):
    """The built-in study runs through the batch evaluator: every row usable, the rule's
    confidence reported, the MLRF's gradient finite; and the frame-bending frequency's exact
    d f / d EI matches a central difference (step 1e-4 relative: truncation ~ (1e-4)^2 of the
    gently curved f(EI) ~ EI^0.48, rounding ~ 1e-15 / 1e-4, both far below 1e-6)."""
    study = default_study("flexframe").replace(n_samples=64, chunk_size=64)
    x = study.sample_inputs(0, 64)
    out = BatchEvaluator(study)(x)
    assert np.all(usable(out["status"]))
    assert np.all((out["mlrf_dominance"] > 0) & (out["mlrf_dominance"] <= 1))
    assert np.all(np.isfinite(out.gradient_of(["EI_Tg", "K_S"])))
    bending = BatchEvaluator(study.replace(rule="frame-bending"))
    one = {k: v[:1] for k, v in x.items()}
    g = float(bending(one).gradient_of(["EI_Tg"])[0, 0])
    ei, h = float(one["EI_Tg"][0]), 1e-4
    f = [float(bending(dict(one, EI_Tg=np.array([ei * (1 + s * h)])))["mlrf_hz"][0])
         for s in (1, -1)]  # fmt: skip
    assert g == pytest.approx((f[0] - f[1]) / (2 * h * ei), rel=1e-6)
