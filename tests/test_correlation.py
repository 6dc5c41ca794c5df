"""Correlated inputs: the [correlation] block (a Gaussian copula), its validation, and samples
whose normal-scores and rank correlations match the requested ones within sampling error."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from scipy import special, stats

from jaxvib.study import StudyError, default_study, load_study, parse_study_text

ROOT = Path(__file__).resolve().parents[1]
PAIRS = '[correlation]\n"K_S,K_t" = 0.6\n"m_dv,m_rp" = -0.4\n"K_t,m_dv" = 0.3\n'


def _with(block: str, base: str | None = None, design: str = "mc", n: int = 20000):
    base = base or default_study().replace(design=design, n_samples=n).to_toml()
    return parse_study_text(base + "\n" + block, source="corr.toml")


def _requested(study) -> np.ndarray:
    return np.asarray(study.correlation)


def _normal_scores(study, x) -> np.ndarray:
    """z_j = Phi^-1(F_j(x_j)) with each input's own cdf (an independent path from the ppf)."""
    cols = []
    for vp in study.varied:
        u = vp.dist.cdf(x[vp.name])
        cols.append(special.ndtri(np.clip(u, 1e-300, 1 - 1e-16)))
    return np.column_stack(cols)


def test_pairs_and_matrix_forms_agree_and_round_trip():
    s = _with(PAIRS)
    names = s.varied_names
    r = _requested(s)
    assert r.shape == (6, 6) and np.array_equal(r, r.T) and np.all(np.diag(r) == 1)
    assert r[names.index("K_S"), names.index("K_t")] == 0.6
    assert r[names.index("m_rp"), names.index("m_dv")] == -0.4
    assert r[names.index("K_S"), names.index("m_dv")] == 0.0
    matrix = (
        '[correlation]\nnames = ["m_dv", "K_t", "K_S", "m_rp"]\n'
        "matrix = [[1, 0.3, 0, -0.4], [0.3, 1, 0.6, 0], [0, 0.6, 1, 0], [-0.4, 0, 0, 1]]\n"
    )
    m = _with(matrix)
    assert m == s and m.content_hash() == s.content_hash()
    assert not s.independent and default_study().independent
    again = parse_study_text(s.to_toml(), source="again")
    assert again == s and again.content_hash() == s.content_hash()
    assert tomllib.loads(s.to_toml())["correlation"]["K_S,K_t"] == 0.6
    assert s.content_hash() != s.replace(correlation=None).content_hash()


def test_identity_is_independence():
    s = _with('[correlation]\n"K_S,K_t" = 0.0\n')
    assert s.independent and s.correlation is None
    assert s.content_hash() == _with("").content_hash()


@pytest.mark.parametrize("design", ["mc", "lhs", "sobol"])
def test_sample_correlation_matches_within_sampling_error(design):
    """Normal scores: the Pearson estimate of rho has se ~ (1 - rho^2) / sqrt(n); ranks:
    Spearman's rho_S = (6/pi) asin(rho/2) with se ~ 1.06 (1 - rho_S^2) / sqrt(n - 3)
    (Fieller et al. 1957, normal parent). 5 standard errors each."""
    n = 2**14
    s = _with(PAIRS, design=design, n=n)
    x = s.sample_inputs(0, n)
    r = _requested(s)
    z = _normal_scores(s, x)
    got = np.corrcoef(z.T)
    se = (1 - r**2) / math.sqrt(n)
    off = ~np.eye(6, dtype=bool)
    assert np.all(np.abs(got - r)[off] <= 5 * se[off] + 1e-12), np.abs(got - r) / (se + 1e-300)
    rank = stats.spearmanr(np.column_stack([x[v] for v in s.varied_names])).statistic
    rho_s = 6 / math.pi * np.arcsin(r / 2)
    se_s = 1.06 * (1 - rho_s**2) / math.sqrt(n - 3)
    assert np.all(np.abs(rank - rho_s)[off] <= 5 * se_s[off])


def test_marginals_are_unchanged_by_the_copula():
    """Each input keeps its own distribution: KS against its cdf, and uniform bounds."""
    n = 20000
    s = _with(PAIRS, n=n)
    x = s.sample_inputs(0, n)
    for vp in s.varied:
        assert stats.kstest(x[vp.name], vp.dist.cdf).pvalue > 1e-4, vp.name
        lo, hi = vp.support()
        assert lo <= x[vp.name].min() and x[vp.name].max() <= hi


def test_mixed_distributions_and_tails():
    """truncnormal, triangular and lognormal inputs under a strong correlation: normal scores
    still match, and no value is infinite (upper tails go through the survival function)."""
    base = load_study(ROOT / "experiments" / "studies" / "tolerances.toml")
    base = base.replace(design="mc", n_samples=2**14).to_toml()
    s = _with('[correlation]\n"K_S,K_t" = 0.9\n"m_dv,m_rp" = -0.7\n"K_SF,zeta_fp" = 0.5\n', base)
    n = s.n_samples
    x = s.sample_inputs(0, n)
    assert all(np.all(np.isfinite(v)) for v in x.values())
    got, r = np.corrcoef(_normal_scores(s, x).T), _requested(s)
    off = ~np.eye(len(r), dtype=bool)
    assert np.all(np.abs(got - r)[off] <= 5 * ((1 - r**2) / math.sqrt(n))[off] + 1e-12)


@pytest.mark.parametrize("design", ["mc", "lhs", "sobol"])
def test_correlated_rows_are_keyed_by_global_index(design):
    n = 3000
    s = _with(PAIRS, design=design, n=n)
    whole = s.sample_inputs(0, n)
    starts = list(range(0, n, 701))[::-1]
    parts = {a: s.sample_inputs(a, min(a + 701, n)) for a in starts}
    for name in s.varied_names:
        joined = np.concatenate([parts[a][name] for a in sorted(parts)])
        np.testing.assert_array_equal(joined, whole[name])


def test_correlated_mc_grows_as_a_prefix():
    s = _with(PAIRS, n=1000)
    big = s.replace(n_samples=4000)
    assert big.content_hash() == s.content_hash()
    a, b = s.sample_inputs(0, 1000), big.sample_inputs(0, 1000)
    assert all(np.array_equal(a[k], b[k]) for k in a)


BAD = [
    ("not-pd", '"K_S,K_t" = 0.9\n"K_t,m_dv" = 0.9\n"K_S,m_dv" = -0.9\n', "positive definite"),
    ("one", '"K_S,K_t" = 1.0\n', "positive definite"),
    ("out-of-range", '"K_S,K_t" = 1.5\n', "K_S,K_t = 1.5 must be in [-1, 1]"),
    ("unknown-name", '"K_S,K_tt" = 0.2\n', "'K_tt' is not a varied input; did you mean K_t"),
    ("self", '"K_S,K_S" = 0.2\n', "with itself"),
    ("twice", '"K_S,K_t" = 0.2\n"K_t,K_S" = 0.2\n', "already given as 'K_S,K_t'"),
    ("three-names", '"K_S,K_t,m_dv" = 0.2\n', "must name two varied inputs"),
    ("not-number", '"K_S,K_t" = "high"\n', "'K_S,K_t' must be a number; got 'high'"),
    ("nan", '"K_S,K_t" = nan\n', "must be finite"),
    ("asymmetric", 'names = ["K_S", "K_t"]\nmatrix = [[1, 0.3], [0.2, 1]]\n', "symmetric"),
    ("diagonal", 'names = ["K_S", "K_t"]\nmatrix = [[2, 0.3], [0.3, 1]]\n', "diagonal must be 1"),
    ("shape", 'names = ["K_S", "K_t"]\nmatrix = [[1, 0.3]]\n', "matrix must be 2 x 2"),
    ("names-twice", 'names = ["K_S", "K_S"]\nmatrix = [[1, 0], [0, 1]]\n', "twice"),
    ("mixed", 'names = ["K_S"]\nmatrix = [[1]]\n"K_S,K_t" = 0.1\n', "or only pairs"),
    ("no-matrix", 'names = ["K_S", "K_t"]\n', "or only pairs"),
]  # fmt: skip


@pytest.mark.parametrize(("block", "what"), [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_bad_correlation_blocks_name_file_key_and_value(tmp_path, block, what):
    path = tmp_path / "corr_study.toml"
    path.write_text(default_study().to_toml() + "\n[correlation]\n" + block)
    with pytest.raises(StudyError) as info:
        load_study(path)
    msg = str(info.value)
    assert msg.startswith(f"{path}: [correlation]"), msg
    assert what in msg, msg


def test_replace_validates_a_correlation_matrix():
    s = default_study()
    r = np.eye(6)
    r[0, 1] = r[1, 0] = 0.5
    assert s.replace(correlation=r).correlation[0, 1] == 0.5
    with pytest.raises(StudyError, match="must be 6 x 6"):
        s.replace(correlation=np.eye(3))
    r[0, 1] = -0.5
    with pytest.raises(StudyError, match="symmetric"):
        s.replace(correlation=r)
    c = s.replace(correlation=np.where(np.eye(6) > 0, 1.0, 0.2))
    assert not c.correlation.flags.writeable


def test_sobol_indices_are_refused_for_correlated_inputs():
    """Sobol's decomposition assumes independent inputs: a correlated study gets the reason."""
    from jaxvib.analysis.study_sensitivity import study_sensitivity
    from jaxvib.study import default_study

    base = default_study()
    r = np.eye(len(base.varied))
    r[0, 1] = r[1, 0] = 0.5
    correlated = base.replace(correlation=r)
    assert not correlated.independent
    with pytest.raises(ValueError, match="assume independent inputs"):
        study_sensitivity(correlated, n=8)
