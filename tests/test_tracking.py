"""Mode tracking (``mac:`` rules): one-to-one assignment on the MAC matrix, clusters as
subspaces, the continuation fallback, and the fraction of ambiguous samples."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxvib.core.assemble import mass_stiffness
from jaxvib.core.mlrf import TRACK_MAC_MIN, TRACK_MARGIN_MIN
from jaxvib.evaluate import BatchEvaluator, compiled_batch
from jaxvib.models.base import Model
from jaxvib.status import Status
from jaxvib.study import default_study


def _chain_model() -> Model:
    """Three unit masses on ground springs k1, k2, k3, a weak spring c between 2 and 3."""

    def kinetic(qd, p, formulation):
        return 0.5 * jnp.stack([p["m"] * qd[0] ** 2, p["m"] * qd[1] ** 2, p["m"] * qd[2] ** 2])

    def potential(q, p):
        return 0.5 * (
            p["k1"] * q[0] ** 2 + p["k2"] * q[1] ** 2 + p["k3"] * q[2] ** 2
            + p["c"] * (q[1] - q[2]) ** 2
        )  # fmt: skip

    return Model(
        name="chain3", dof_names=("y1", "y2", "y3"), dof_labels=("b1 hop", "b2 hop", "b3 hop"),
        bodies=("b1", "b2", "b3"), body_labels=("b1", "b2", "b3"), body_of_dof=("b1", "b2", "b3"),
        formulations=("absolute",), kinetic_terms=kinetic, potential=potential,
        reference_file="",
    )  # fmt: skip


def _rotor_model() -> Model:
    """Two DOFs whose stiffness eigenvectors turn by the angle ``t``: K = R(t) diag(1, 4)
    R(t)^T, so each mode shape rotates continuously with t while the frequencies stay."""

    def kinetic(qd, p, formulation):
        return 0.5 * jnp.stack([qd[0] ** 2, qd[1] ** 2])

    def potential(q, p):
        c, s = jnp.cos(p["t"]), jnp.sin(p["t"])
        u = c * q[0] + s * q[1]
        v = -s * q[0] + c * q[1]
        return 0.5 * (p["k"] * u**2 + 4.0 * p["k"] * v**2)

    return Model(
        name="rotor2", dof_names=("u", "v"), dof_labels=("u", "v"), bodies=("a", "b"),
        body_labels=("a", "b"), body_of_dof=("a", "b"), formulations=("absolute",),
        kinetic_terms=kinetic, potential=potential, reference_file="",
    )  # fmt: skip


@pytest.mark.slow
def test_two_mode_crossing_is_tracked():
    """k1 swept through k2: the b1 mode goes from first to second; tracking follows it."""
    model = _chain_model()
    nominal = {"m": 1.0, "k1": 500.0, "k2": 1000.0, "k3": 4000.0, "c": 10.0}
    fn = compiled_batch(
        model, formulation="absolute", rule="mac:share:b1>=0.9", inputs={"k1": {"k1": 0.0}},
        n_frequencies=3, gradients=True, nominal=nominal,
    )  # fmt: skip
    k1 = np.concatenate([np.linspace(400.0, 990.0, 12), np.linspace(1010.0, 3000.0, 12)])
    out = fn({"k1": k1}, nominal)
    assert np.all(out["status"] == Status.OK)
    expect = np.sqrt(k1 / nominal["m"]) / (2 * np.pi)  # b1 is uncoupled: closed form
    np.testing.assert_allclose(out["mlrf_hz"], expect, rtol=1e-12)
    assert np.all(out["mlrf_mode"][k1 < 1000] == 0) and np.all(out["mlrf_mode"][k1 > 1000] == 1)
    np.testing.assert_allclose(out["mlrf_mac"], 1.0, atol=1e-9)
    # d f / d k1 = 1 / (4 pi sqrt(k1 m)) on both sides of the crossing
    np.testing.assert_allclose(
        out.gradient_of(["k1"])[:, 0], 1 / (4 * np.pi * np.sqrt(k1)), rtol=1e-10
    )


@pytest.mark.slow
def test_continuation_resolves_an_ambiguous_rotation():
    """At t near 45 degrees the direct MAC of the lower mode is ~0.5 against both modes (so
    ambiguous); stepping from t = 0 follows the lower mode as it rotates."""
    model = _rotor_model()
    nominal = {"k": 100.0, "t": 0.0}
    fn = compiled_batch(
        model, formulation="absolute", rule="mac:lowest", inputs={"t": {"t": 0.0}},
        n_frequencies=2, gradients=False, nominal=nominal,
    )  # fmt: skip
    t = np.deg2rad([10.0, 44.0, 45.0, 46.0])
    raw = fn.program.plain(
        {"t": t}, {k: jnp.float64(v) for k, v in nominal.items()}, np.full(4, -1)
    )
    direct = np.asarray(raw["mlrf_mac"])
    np.testing.assert_allclose(direct, np.maximum(np.cos(t) ** 2, np.sin(t) ** 2), atol=1e-9)
    assert np.asarray(raw["status"])[1:].tolist() == [Status.AMBIGUOUS] * 3
    out = fn({"t": t}, nominal)
    assert np.all(out["status"] == Status.OK) and np.all(out["mlrf_mode"] == 0)
    np.testing.assert_allclose(out["mlrf_hz"], np.sqrt(100.0) / (2 * np.pi), rtol=1e-12)
    assert np.all(out["mlrf_mac"] >= TRACK_MAC_MIN)
    assert np.all(out["mlrf_mac_margin"] >= TRACK_MARGIN_MIN)


@pytest.mark.slow
def test_rear_tyre_cluster_tracked_as_a_subspace(model):
    """``mac:paper-number``: the target sits in the four-mode rear wheel-hop cluster, tracked
    by its summed MAC; it agrees with the untracked rule wherever the cluster stays together."""
    base = default_study().replace(n_samples=256, chunk_size=256, gradients=False)
    rng = np.random.default_rng(5)
    x = {v.name: v.ppf(rng.random(256)) for v in base.varied}
    tracked = BatchEvaluator(base.replace(rule="mac:paper-number"))
    assert tracked.rule.cluster_sizes[tracked.rule.clusters[tracked.rule.target]] == 4
    out = tracked(x)
    plain = BatchEvaluator(base.replace(rule="paper-number"))(x)
    ok = out["status"] == Status.OK
    assert ok.mean() > 0.9
    assert np.median(out["mlrf_mac"][ok]) > 0.95
    same = np.isclose(out["mlrf_hz"][ok], plain["mlrf_hz"][ok], rtol=1e-12)
    assert same.mean() > 0.9, same.mean()


@pytest.mark.slow
def test_fraction_of_ambiguous_samples_in_a_random_study(model):
    study = default_study().replace(
        rule="longitudinal-mac", n_samples=1024, chunk_size=1024, gradients=False
    )
    out = BatchEvaluator(study)(study.sample_inputs(0, 1024))
    fraction = float(np.mean(out["status"] == Status.AMBIGUOUS))
    print(f"ambiguous fraction ({study.formulation}, longitudinal-mac, N=1024): {fraction:.4f}")
    assert fraction < 0.05
    ok = out["status"] == Status.OK
    assert np.all(out["mlrf_mac"][ok] >= TRACK_MAC_MIN)
    assert np.all(out["mlrf_mac_margin"][ok] >= TRACK_MARGIN_MIN)


def test_host_assignment_where_the_argmax_is_not_one_to_one():
    from jaxvib.core.mlrf import MlrfRule
    from jaxvib.core.selection import pick_in_cluster
    from jaxvib.evaluate.tracking import assignment_members

    rule = MlrfRule("mac:lowest", "mac", reference=((1.0, 0.0), (0.0, 1.0)), clusters=(0, 1),
                    target=1)  # fmt: skip
    scores = np.array([[0.6, 0.5], [0.4, 0.45]])  # both modes' best cluster is 0
    members = assignment_members(rule, scores)
    assert members.tolist() == [False, True]  # 0.6 + 0.45 beats 0.5 + 0.4
    index, mac, margin = pick_in_cluster(rule, scores, members, xp=np)
    assert int(index) == 1 and mac == pytest.approx(0.45) and margin == pytest.approx(0.05)


def test_batched_host_tracking_equals_the_per_sample_form():
    """The vectorised assignment and pick give, bit for bit, what the per-sample forms
    (``assignment_members``, ``pick_in_cluster``) give."""
    from jaxvib.core.mlrf import MlrfRule
    from jaxvib.core.selection import pick_in_cluster
    from jaxvib.evaluate.tracking import assignment_members, batch_members, pick_rows

    rng = np.random.default_rng(3)
    n, k = 9, 12
    reference = np.linalg.qr(rng.standard_normal((n, n)))[0]
    for clusters, target in [(tuple(range(n)), 2), ((0, 1, 1, 1, 2, 3, 4, 5, 6), 3)]:
        rule = MlrfRule("mac:lowest", "mac", reference=tuple(map(tuple, reference)),
                        clusters=clusters, target=target)  # fmt: skip
        scores = rng.random((k, max(clusters) + 1, n))
        members = batch_members(rule, scores, np.zeros(k, dtype=bool))
        index, mac, margin = pick_rows(rule, scores, members)
        for s in range(k):
            assert members[s].tolist() == assignment_members(rule, scores[s]).tolist()
            i, a, b = pick_in_cluster(rule, scores[s], members[s], xp=np)
            assert (int(i), float(a), float(b)) == (index[s], mac[s], margin[s])
        # where the argmax fills every cluster it is the optimal assignment
        one = np.eye(max(clusters) + 1)[np.asarray(clusters)].T[None] + 0.01 * scores[:1]
        assert batch_members(rule, one, np.ones(1, bool))[0].tolist() == (
            assignment_members(rule, one[0]).tolist()
        )


def _reference_continuation(assemble, rule, inputs, nominal, x_nominal, x):
    """One path stepped on the host: scipy's generalized eigh at each step, numpy scores;
    (index, mac, margin, bound) with bound the eigenvector round-off the MACs can carry,
    sum over steps of 8 eps lambda_max / gap (gap: the chosen modes' distance to the rest)."""
    import scipy.linalg

    from jaxvib.core.mlrf import CONTINUATION_STEPS
    from jaxvib.models import apply_inputs

    members = np.asarray(rule.clusters) == rule.clusters[rule.target]
    ref = np.asarray(rule.reference)[:, members]
    size = ref.shape[1]
    bound = 0.0
    for t in np.arange(1, CONTINUATION_STEPS + 1) / CONTINUATION_STEPS:
        design = {n: x_nominal[n] + t * (x[n] - x_nominal[n]) for n in x}
        full = apply_inputs(inputs, design, {k: np.float64(v) for k, v in nominal.items()})
        m, k = (np.asarray(a) for a in assemble(full))
        lam, shapes = scipy.linalg.eigh(k, m)
        mref = m @ ref
        score = np.sum((mref.T @ shapes) ** 2 / np.sum(ref * mref, axis=0)[:, None], axis=0)
        chosen = np.sort(np.argsort(-score)[:size])
        rest = np.setdiff1d(np.arange(len(lam)), chosen)
        gap = np.min(np.abs(lam[chosen][:, None] - lam[rest][None, :]))
        bound += 8 * np.finfo(float).eps * np.max(np.abs(lam)) / gap
        top = score[chosen]
        mac, margin = top.mean(), top.min() - score[rest].max()
        ref = shapes[:, chosen]
    return int(chosen[rule.rank]), float(mac), float(margin), bound


@pytest.mark.slow
def test_compiled_continuation_matches_a_host_reference(model):
    """The compiled continuation (``follow_step`` per t, split over devices) picks the same
    mode as a host stepping with scipy's eigh on paths to 24 designs of the default study (a
    path is defined for any design; about 14 % need it); its MAC and margin agree within the
    eigenvector round-off bound (MACs among the 13 modes below 2.6 Hz carry ~1e-11)."""
    study = default_study().replace(
        rule="longitudinal-mac", n_samples=512, chunk_size=512, gradients=False
    )
    ev = BatchEvaluator(study)
    fn = ev._compiled
    x = study.sample_inputs(0, 512)
    p = {k: jnp.float64(v) for k, v in study.parameters.items()}
    paths = {k: v[:24] for k, v in x.items()}
    index, mac, margin = fn.tracking.follow_paths(paths, p)
    assemble = jax.jit(lambda full: mass_stiffness(fn.model, full, formulation=fn.formulation))
    for s in range(24):
        one = {k: float(v[s]) for k, v in paths.items()}
        i, a, b, bound = _reference_continuation(
            assemble, fn.rule, fn.inputs, study.parameters, fn.tracking.x_nominal, one
        )
        assert int(index[s]) == i, (s, one)
        assert abs(mac[s] - a) <= bound and abs(margin[s] - b) <= 2 * bound, (s, bound)
