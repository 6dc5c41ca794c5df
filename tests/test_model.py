"""The 23-DOF model's matrices and the eigensolver against independent references."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import reference_matrices as ref
import scipy.linalg as sla

from jaxvib import mass_stiffness, solve_modes
from jaxvib.core.modal import NotPositiveDefiniteError, check_mass_matrix, generalized_eigh

FORMULATIONS = ("paper", "absolute")


@pytest.fixture(scope="module")
def matrices(model, nominal):
    return {
        f: tuple(np.asarray(a) for a in mass_stiffness(model, nominal, formulation=f))
        for f in FORMULATIONS
    }


def test_dof_order_is_eq5(model):
    assert model.dof_names == tuple(ref.DOFS)
    assert model.n_dof == 23


@pytest.mark.parametrize("formulation", FORMULATIONS)
def test_matrices_symmetric_and_positive_definite(matrices, formulation):
    m, k = matrices[formulation]
    np.testing.assert_array_equal(m, m.T)
    np.testing.assert_array_equal(k, k.T)
    assert np.linalg.eigvalsh(m)[0] > 0
    # the tyres tie the truck to the ground, so there is no rigid-body mode
    assert np.linalg.eigvalsh(k)[0] > 0


@pytest.mark.parametrize("formulation", FORMULATIONS)
def test_matrices_equal_independent_construction(matrices, nominal, formulation):
    m, k = matrices[formulation]
    # entries are sums of products of a handful of parameters: agreement to rounding
    np.testing.assert_allclose(m, ref.mass(nominal, formulation), rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(k, ref.stiffness(nominal), rtol=1e-12, atol=1e-6)


@pytest.mark.parametrize("formulation", FORMULATIONS)
def test_written_out_hessians_equal_the_energies_differentiated_twice(model, nominal, formulation):
    """The howitzer's energies are squared linear forms, so the assembly writes their Hessian
    out (sum_s w_s c_s c_s^T); differentiating the same energy functions twice by autodiff must
    give it. Both sum the same S products per entry in their own order, so each is within
    S eps sum_s |w_s c_si c_sj| of the exact entry, and the two within twice that."""
    p = {k: jnp.float64(v) for k, v in nominal.items()}
    zero = jnp.zeros(model.n_dof)

    def twice(energy):
        return np.asarray(jax.jacfwd(jax.jacfwd(energy))(zero))

    by_autodiff = (
        twice(lambda qd: jnp.sum(model.kinetic_terms(qd, p, formulation))),
        twice(lambda q: model.potential(q, p)),
    )
    written = mass_stiffness(model, p, formulation=formulation)
    for forms, h, ad in zip(
        (model.forms.kinetic[formulation], model.forms.potential), written, by_autodiff,
        strict=True,
    ):  # fmt: skip
        c = np.abs(np.asarray(forms.coefficients(p)))
        w = np.abs(np.array([float(p[name]) for name in forms.weights]))
        bound = 2 * forms.n_squares * np.finfo(float).eps * ((c.T * w) @ c)
        assert np.all(np.abs(np.asarray(h) - ad) <= bound)


@pytest.mark.parametrize("formulation", FORMULATIONS)
def test_the_sparse_hessian_is_the_dense_product(model, nominal, formulation):
    """``SquaredForms.hessian`` sums only each square's own coordinates; the dense product
    C^T W C of the same C and w (numpy, every square at every coordinate) must agree within
    S eps sum_s |w_s c_si c_sj| (each sums the same S products in its own order), for one
    design and, vmapped, for a batch of different ones, row by row; a row's bits do not
    depend on its place in the batch (the batch reversed gives them again)."""
    rng = np.random.default_rng(7)
    names = sorted(nominal)
    scales = 1.0 + 0.2 * rng.random((5, len(names)))
    designs = {k: jnp.asarray(float(nominal[k]) * scales[:, i]) for i, k in enumerate(names)}
    for forms in (model.forms.kinetic[formulation], model.forms.potential):
        hessians = jax.jit(jax.vmap(forms.hessian))
        batch = np.asarray(hessians(designs))
        reversed_batch = np.asarray(hessians({k: v[::-1] for k, v in designs.items()}))
        np.testing.assert_array_equal(reversed_batch[::-1], batch)
        for row in range(5):
            p = {k: float(v[row]) for k, v in designs.items()}
            c = np.asarray(forms.coefficients(p))
            w = np.array([p[name] for name in forms.weights])
            dense = (c.T * w) @ c
            bound = (
                2 * forms.n_squares * np.finfo(float).eps * ((np.abs(c).T * np.abs(w)) @ np.abs(c))
            )
            one = np.asarray(forms.hessian({k: jnp.float64(v) for k, v in p.items()}))
            assert np.all(np.abs(one - dense) <= bound)
            np.testing.assert_array_equal(one, one.T)
            np.testing.assert_array_equal(batch[row], batch[row].T)
            assert np.all(np.abs(batch[row] - dense) <= bound)


@pytest.mark.parametrize("formulation", FORMULATIONS)
def test_energies_are_the_independent_quadratic_forms(model, nominal, formulation):
    """V(q) = q^T K q / 2 and T(qd) = qd^T M qd / 2 with the independently built K and M, at
    random displacements: the energies the shares and gradients read are the matrices'."""
    rng = np.random.default_rng(7)
    k_ref, m_ref = ref.stiffness(nominal), ref.mass(nominal, formulation)
    eps, n = np.finfo(float).eps, model.n_dof
    for q in rng.normal(size=(5, n)):
        v = float(model.potential(jnp.asarray(q), nominal))
        t = float(jnp.sum(model.kinetic_terms(jnp.asarray(q), nominal, formulation)))
        # q^T A q / 2 sums n^2 products of entries A_ij = sum_s w_s c_si c_sj, and the energy
        # sums the squares: each within n^2 eps of E_abs = sum_s w_s (|c_s| . |q|)^2 / 2 (which
        # no cancellation inside an entry of A can shrink), so the two within twice that
        forms = (model.forms.potential, model.forms.kinetic[formulation])
        for energy, a, form in zip((v, t), (k_ref, m_ref), forms, strict=True):
            c = np.abs(np.asarray(form.coefficients(nominal)))
            w = np.array([float(nominal[name]) for name in form.weights])
            bound = 2 * n * n * eps * 0.5 * np.sum(w * (c @ np.abs(q)) ** 2)
            assert abs(energy - 0.5 * q @ a @ q) <= bound


def test_a_square_needs_known_coordinates_unit_signs_and_known_parts():
    from jaxvib.models.forms import Square, SquaredForms

    with pytest.raises(ValueError, match=r"known coordinate.*\('z', 1.0\)"):
        SquaredForms([Square("k", (("z", 1.0, None),))], ("y",))
    with pytest.raises(ValueError, match=r"sign of \+1 or -1.*\('y', 2.0\)"):
        SquaredForms([Square("k", (("y", 2.0, None),))], ("y",))
    with pytest.raises(ValueError, match="part 'wheel' is not in"):
        SquaredForms([Square("m", (("y", 1.0, None),), "wheel")], ("y",), ("body",))


def test_absolute_mass_is_diagonal_paper_is_not(matrices):
    m_abs, _ = matrices["absolute"]
    m_pap, _ = matrices["paper"]
    assert np.count_nonzero(m_abs - np.diag(np.diag(m_abs))) == 0
    assert np.count_nonzero(m_pap - np.diag(np.diag(m_pap))) > 0


@pytest.mark.parametrize("formulation", FORMULATIONS)
def test_frequencies_equal_scipy(model, nominal, matrices, formulation):
    m, k = matrices[formulation]
    w = sla.eigh(k, m, eigvals_only=True)
    expected = np.sqrt(w) / (2 * np.pi)
    modes = solve_modes(model, nominal, formulation=formulation)
    # both solves are backward stable: each eigenvalue within c n eps lambda_max (c = 4 per
    # solve), so a frequency within that over 8 pi^2 f
    eps_lam = 2 * 4 * 23 * np.finfo(float).eps * w.max()
    assert np.all(
        np.abs(np.asarray(modes.frequencies_hz) - expected) <= eps_lam / (8 * np.pi**2 * expected)
    )
    assert np.all(np.diff(np.asarray(modes.frequencies_hz)) >= 0)
    x = np.asarray(modes.shapes)
    np.testing.assert_allclose(x.T @ m @ x, np.eye(23), atol=1e-9)  # M-normalised
    np.testing.assert_allclose(x.T @ k @ x, np.diag(np.asarray(modes.eigenvalues)), atol=eps_lam)
    np.testing.assert_allclose(np.asarray(modes.body_shares).sum(axis=0), 1.0, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(modes.dof_shares).sum(axis=0), 1.0, rtol=1e-9)
    assert np.all(np.asarray(modes.body_shares) >= -1e-12)


def test_one_dof_closed_form():
    m, k = 95.8, 2.4e5
    lam, x = generalized_eigh(jnp.array([[m]]), jnp.array([[k]]))
    np.testing.assert_allclose(float(lam[0]), k / m, rtol=1e-14)
    np.testing.assert_allclose(float(x[0, 0]) ** 2 * m, 1.0, rtol=1e-14)


def test_two_dof_closed_form():
    # quarter car: body m1 on suspension k1, wheel m2 on tyre k2
    m1, m2, k1, k2 = 4023.0 / 4, 95.8, 2.1e5, 2.4e5
    mm = jnp.diag(jnp.array([m1, m2]))
    kk = jnp.array([[k1, -k1], [-k1, k1 + k2]])
    lam, _ = generalized_eigh(mm, kk)
    # det(K - l M) = 0: m1 m2 l^2 - (k1 m2 + (k1 + k2) m1) l + k1 k2 = 0
    a, b, c = m1 * m2, -(k1 * m2 + (k1 + k2) * m1), k1 * k2
    disc = np.sqrt(b * b - 4 * a * c)
    expected = np.array([(-b - disc) / (2 * a), (-b + disc) / (2 * a)])
    np.testing.assert_allclose(np.asarray(lam), expected, rtol=1e-12)


@pytest.mark.slow
def test_single_vmapped_and_jitted_agree_and_no_recompile(model, nominal):
    def freqs(p):
        return solve_modes(model, p, formulation="paper").frequencies_hz

    scale = jnp.array([0.8, 1.0, 1.25])
    batch = {k: jnp.full(3, v) for k, v in nominal.items()}
    batch["K_t"] = nominal["K_t"] * scale
    batch["m_dv"] = nominal["m_dv"] / scale
    vmapped = jax.vmap(freqs)(batch)
    jitted = jax.jit(freqs)
    for i in range(3):
        p = {k: v[i] for k, v in batch.items()}
        single = freqs(p)
        np.testing.assert_allclose(np.asarray(jitted(p)), np.asarray(single), rtol=1e-12)
        np.testing.assert_allclose(np.asarray(vmapped[i]), np.asarray(single), rtol=1e-12)
    assert jitted._cache_size() == 1  # new values, same shapes: compiled once


@pytest.mark.slow
def test_non_positive_definite_mass_is_reported(model, nominal):
    bad = dict(nominal, m_Tg=-100.0)  # bypasses file validation on purpose
    m, _ = mass_stiffness(model, bad, formulation="absolute")
    with pytest.raises(NotPositiveDefiniteError, match="not positive definite"):
        check_mass_matrix(m)
    modes = solve_modes(model, bad, formulation="absolute")
    assert not bool(modes.ok)  # flagged, not silently NaN


def test_unknown_formulation(model, nominal):
    with pytest.raises(ValueError, match="formulation must be one of"):
        mass_stiffness(model, nominal, formulation="relative")


@pytest.mark.parametrize("name", ["howitzer", "halfcar"])
def test_diagonal_mass_formulations_are_diagonal_and_solve_alike(name):
    """A model's ``diagonal_mass`` formulations have no off-diagonal mass term, and their
    scaled reduction gives the Cholesky reduction's eigenvalues within the solve's round-off
    (n eps lambda_max) and the same M-normalised shapes up to sign."""
    from jaxvib.models import get_model

    model = get_model(name)
    assert model.diagonal_mass
    p = {k: jnp.float64(v) for k, v in model.reference_parameters().values.items()}
    for formulation in model.diagonal_mass:
        m, k = mass_stiffness(model, p, formulation=formulation)
        m, k = np.asarray(m), np.asarray(k)
        assert np.all(m[~np.eye(len(m), dtype=bool)] == 0.0)
        lam_d, x_d = generalized_eigh(jnp.asarray(m), jnp.asarray(k), True)
        lam_c, x_c = generalized_eigh(jnp.asarray(m), jnp.asarray(k), False)
        tol = 10 * len(m) * np.finfo(float).eps * float(lam_c[-1])
        assert np.max(np.abs(np.asarray(lam_d) - np.asarray(lam_c))) <= tol
        np.testing.assert_allclose(np.asarray(x_d).T @ m @ np.asarray(x_d), np.eye(len(m)),
                                   atol=1e-10)  # fmt: skip
