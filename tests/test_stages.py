"""The evaluator's stages (jaxvib.evaluate.one): the gradient reads only the selected mode's
cluster window; a cluster wider than the window gets the gradient from every mode.

The reference is the same evaluator with ``gradient_columns=None`` (every mode, the 0.5
engine's gradient): the window leaves out only terms whose weight is an exact 0, so both sum
the same nonzero products and the rows agree to round-off of the order of the sum (1e-12
relative). ``experiments/compare_engines.py`` compares the whole default study against the
earlier engine itself.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxvib.core.mlrf import parse_rule
from jaxvib.core.selection import bind
from jaxvib.evaluate import BatchEvaluator, make_evaluator
from jaxvib.evaluate.one import GRADIENT_COLUMNS
from jaxvib.models import MODELS
from jaxvib.study import default_study


def _batch_fn(study, columns):
    from jaxvib.models import get_model

    model = get_model(study.model)
    rule = bind(parse_rule(study.rule, model), model, study.parameters,
                formulation=study.formulation)  # fmt: skip
    one = make_evaluator(
        model, formulation=study.formulation, rule=rule, n_frequencies=study.n_frequencies,
        inputs={v.name: dict(v.targets) for v in study.varied}, gradients=True,
        gradient_columns=columns,
    )  # fmt: skip
    p = {k: jnp.float64(v) for k, v in study.parameters.items()}
    return jax.jit(jax.vmap(lambda xi: one(xi, p, -1)))


@pytest.mark.parametrize("name", sorted(MODELS))
def test_the_cluster_window_gives_the_every_mode_rows(name):
    study = default_study(name).replace(n_samples=128)
    x = study.sample_inputs(0, 128)
    window = jax.device_get(_batch_fn(study, GRADIENT_COLUMNS)(x))
    every = jax.device_get(_batch_fn(study, None)(x))
    np.testing.assert_array_equal(window["status"], every["status"])
    np.testing.assert_array_equal(window["mlrf_mode"], every["mlrf_mode"])
    assert np.all(window["mlrf_cluster"] <= GRADIENT_COLUMNS)  # else the host stage redoes it
    for key in ("frequencies_hz", "mlrf_hz", "mlrf_dominance", "mlrf_frame_share"):
        np.testing.assert_array_equal(window[key], every[key])
    for g, h in zip(window["grad"].values(), every["grad"].values(), strict=True):
        assert np.array_equal(np.isnan(g), np.isnan(h))
        ok = ~np.isnan(g)
        scale = np.max(np.abs(h[ok]))
        np.testing.assert_allclose(g[ok], h[ok], rtol=0, atol=1e-12 * scale)


@pytest.mark.slow  # three compiles of the paper formulation's gradient
def test_a_cluster_wider_than_the_window_gets_the_every_mode_gradient(nominal):
    """K_SF = K_SM = K_SB: the rear wheel-hop twist modes are three-fold (tests/test_cluster),
    wider than the window; the batch's host stage recomputes that row from every mode."""
    base = default_study()
    study = base.replace(
        n_samples=2, chunk_size=2, gradients=True, rule="paper-number", formulation="paper",
        parameters=dict(base.parameters, K_SF=nominal["K_SM"]),
    )  # fmt: skip
    x = {v.name: np.full(2, float(nominal.get(v.name, v.mean()))) for v in study.varied}
    x["K_S"][:] = [nominal["K_SM"], nominal["K_SM"] * 1.3]
    out = BatchEvaluator(study)(x)
    assert out["mlrf_cluster"].tolist() == [3, 1] and GRADIENT_COLUMNS < 3
    every = jax.device_get(_batch_fn(study, None)(x))["grad"]
    window = jax.device_get(_batch_fn(study, GRADIENT_COLUMNS)(x))["grad"]
    every = np.stack([every[n] for n in study.varied_names], axis=1)
    window = np.stack([window[n] for n in study.varied_names], axis=1)
    scale = np.max(np.abs(every), axis=1, keepdims=True)
    assert np.max(np.abs(window[0] - every[0])) > 1e-3 * scale[0, 0]  # the window alone: wrong
    # another program (the host stage's, forced to the same mode): the same sums to round-off
    assert np.all(np.abs(out.gradient - every) <= 1e-12 * scale), (out.gradient, every)
