"""Active subspaces from stored gradients: a ridge function with a known rank-one C."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from records import assert_recorded
from studies import K_T_SOFT, K_T_WIDE, M_DV, wheel_hop_head

from jaxvib.analysis.active import analyse_frame
from jaxvib.estimators.active import active_subspace
from jaxvib.study import parse_study_text

EPS = np.finfo(float).eps

STUDY = (
    """
[study]
design = "mc"
n_samples = 4000
seed = 3
[outputs]
gradients = true
"""
    + K_T_WIDE
    + M_DV
    + """\
[vary.m_rp]
distribution = "lognormal"
sigma = 0.1
"""
)


def _ridge_frame(study, n, a, seed=0):
    """f = sin(a . x_n), x_n the normalised inputs: C = E[cos^2] a a^T (rank one)."""
    rng = np.random.default_rng(seed)
    cols, scale = {}, []
    xn = np.empty((n, 3))
    for j, vp in enumerate(study.varied):
        x = vp.ppf(rng.random(n))
        if vp.distribution == "uniform":
            lo, hi = vp.args["low"], vp.args["high"]
            xn[:, j], s = (2 * x - lo - hi) / (hi - lo), (hi - lo) / 2
        else:
            sd = np.sqrt(vp.variance())
            xn[:, j], s = (x - vp.mean()) / sd, sd
        cols[vp.name] = x
        scale.append(s)
    f = np.sin(xn @ a)
    for j, vp in enumerate(study.varied):
        cols[f"grad_{vp.name}"] = np.cos(xn @ a) * a[j] / scale[j]
    cols["mlrf_hz"] = 10.0 + f
    cols["status"] = np.array(["ok"] * n, dtype=object)
    return pd.DataFrame(cols), xn


def test_ridge_function_has_rank_one_active_subspace():
    study = parse_study_text(STUDY, source="test")
    a = np.array([0.7, -0.4, 0.2])
    frame, xn = _ridge_frame(study, 4000, a)
    res = analyse_frame(frame, study, n_boot=200, confidence=0.99)
    act = res.active
    np.testing.assert_allclose(act.w1, a / np.linalg.norm(a), atol=1e-12)
    # the other eigenvalues are zero up to the rounding of the rank-one sum (~ eps lambda_1 n^0.5)
    assert np.all(act.eigenvalues[1:] <= 100 * EPS * act.eigenvalues[0])
    np.testing.assert_allclose(act.summary_coordinate, xn @ act.w1, rtol=1e-12, atol=1e-12)
    # lambda_1 = |a|^2 E[cos^2(a.x)] has no closed form with a lognormal input; check the
    # estimator against its definition on the same rows, and the bootstrap CI brackets it
    lam = np.mean(np.cos(xn @ a) ** 2) * (a @ a)
    assert act.eigenvalues[0] == pytest.approx(lam, rel=1e-12)
    assert act.eigenvalue_ci[0, 0] <= lam <= act.eigenvalue_ci[0, 1]
    assert act.subspace_distance[0] < 1e-10  # a rank-one C: w1 is the same in every replicate
    assert res.n_used == 4000 and res.dgsm.n == 4000


def test_eigenvalue_bootstrap_covers_the_closed_form_for_uniform_inputs():
    """Uniform x on [-1, 1]^d: E[cos^2(a.x)] = 1/2 + 1/2 prod_i sin(2 a_i) / (2 a_i)."""
    rng = np.random.default_rng(7)
    a = np.array([1.1, 0.5, -0.3, 0.05])
    x = rng.uniform(-1, 1, (20000, 4))
    g = np.cos(x @ a)[:, None] * a
    res = active_subspace(
        x, g, np.sin(x @ a), names="abcd", scaling=["[-1, 1]"] * 4, n_boot=300, confidence=0.99
    )
    lam = (a @ a) * (0.5 + 0.5 * np.prod(np.sin(2 * a) / (2 * a)))
    assert res.eigenvalue_ci[0, 0] <= lam <= res.eigenvalue_ci[0, 1]
    assert res.w1[0] > 0 and np.allclose(res.w1, a / np.linalg.norm(a), atol=1e-12)


def test_excluded_rows_are_counted():
    study = parse_study_text(STUDY, source="test")
    frame, _ = _ridge_frame(study, 500, np.array([1.0, 0.0, 0.0]))
    frame.loc[:9, "status"] = "solve_failed"
    frame.loc[:9, "mlrf_hz"] = np.nan
    frame["mlrf_cluster"] = np.int8(1)
    frame.loc[10:14, "mlrf_cluster"] = 2
    frame.loc[20:26, "status"] = "mixed"
    res = analyse_frame(frame, study, n_boot=10)
    assert res.excluded == {"not usable": 10, "non-finite": 0, "mixed (kept)": 7, "cluster > 1": 5}
    assert res.n_used == 485
    kept = analyse_frame(frame, study, n_boot=10, keep_clusters=True)
    assert kept.n_used == 490
    dropped = analyse_frame(frame, study, n_boot=10, keep_mixed=False)
    assert dropped.n_used == 478 and dropped.excluded["not usable"] == 17


def test_missing_gradients_are_refused_with_the_reason():
    study = parse_study_text(STUDY, source="test")
    frame, _ = _ridge_frame(study, 20, np.ones(3))
    with pytest.raises(ValueError, match="gradients = true"):
        analyse_frame(frame.drop(columns=["grad_K_t"]), study, directory="runs/x")


def _app():
    import typer

    from jaxvib.cli.analyse import register
    from jaxvib.cli.run import register as register_run

    app = typer.Typer()
    register(app)
    register_run(app)
    return app


def test_cli_analyse_refuses_a_missing_directory(tmp_path):
    from typer.testing import CliRunner

    r = CliRunner().invoke(_app(), ["analyse", str(tmp_path / "nope")])
    assert r.exit_code == 2 and "no such run directory" in r.output


# K_S over the 5e4..5e5 of K_T_SOFT: the equal ranges the check of w1 below relies on
RUN_STUDY = (
    wheel_hop_head("sobol", n_samples=1024, seed=4, chunk_size=512)
    + """\
[vary.K_S]
same = ["K_SM", "K_SB"]
distribution = "uniform"
low = 5.0e4
high = 5.0e5
"""
    + K_T_SOFT
    + M_DV
)


@pytest.mark.slow
def test_cli_analyse_a_real_run(tmp_path):
    """The rear-tyre twist mode: f = sqrt((K_t + K_S) / m_t) / 2 pi, independent of m_dv, so
    w1 weights K_S and K_t (equal ranges: equal weights at equal gradients) and not m_dv."""
    import json

    from typer.testing import CliRunner

    study = tmp_path / "s.toml"
    study.write_text(RUN_STUDY)
    run = tmp_path / "run"
    runner = CliRunner()
    r = runner.invoke(_app(), ["run", str(study), "--out", str(run), "--no-progress"])
    assert r.exit_code == 0, r.output
    args = ["analyse", str(run), "--boot", "100", "--gd-boot", "20", "--hsic-rows", "300"]
    r = runner.invoke(_app(), [*args, "--json"])
    assert r.exit_code == 0, r.output
    data = json.loads(r.stdout)
    w1 = data["w1"]
    assert abs(w1["m_dv"]) < 0.05 and abs(w1["K_S"] - w1["K_t"]) < 0.05
    assert data["n_used"] + sum(data["excluded"].values()) >= 1024
    assert (tmp_path / "run_analyses" / "analyse" / "active.png").stat().st_size > 0
    # given data from the same rows: the MLRF does not depend on m_dv, so its S1 and delta
    # intervals reach 0 and its HSIC does not reject independence, while K_S and K_t matter
    gd = data["given_data"]["rows_ok_and_mixed"]["parameters"]
    assert gd["m_dv"]["S1"]["ci"][0] <= 0.0 < gd["K_t"]["S1"]["ci"][0]
    assert gd["m_dv"]["delta"]["ci"][0] <= 0.0 < gd["K_S"]["delta"]["ci"][0]
    assert gd["m_dv"]["hsic_pvalue"] > 0.01 and gd["K_t"]["hsic_pvalue"] < 0.05
    assert gd["K_t"]["hsic_verdict"] == "dependent" != gd["m_dv"]["hsic_verdict"]
    assert (tmp_path / "run_analyses" / "analyse" / "given_data.png").stat().st_size > 0
    assert not (run / "active.parquet").exists()  # nothing written into the run directory
    record = assert_recorded(tmp_path / "run_analyses" / "analyse", "analyse")
    assert "given-data S1 = " in record.headline and "linear share" in record.headline


def test_correlated_inputs_use_the_independent_nataf_coordinates():
    """f = sin(b . u), u the independent normals of the copula: w1 = b / |b| in u-space."""
    from jaxvib.analysis.reliability.transform import NatafTransform

    study = parse_study_text(STUDY + '[correlation]\n"K_t,m_dv" = 0.7\n', source="test")
    t = NatafTransform.from_study(study)
    b = np.array([0.3, 0.9, -0.2])
    u = np.random.default_rng(2).standard_normal((3000, 3))
    x = t.x_of_u(u)
    grad_u = np.cos(u @ b)[:, None] * b
    # grad_u = (D L)^T grad_x, D = diag(dx/dz): solve for the stored grad_x
    dxdz = t.jacobian_diag(t.z_of_u(u), x)
    grad_x = np.linalg.solve(t.chol.T, grad_u.T).T / dxdz
    frame = pd.DataFrame({n: x[:, j] for j, n in enumerate(study.varied_names)})
    for j, n in enumerate(study.varied_names):
        frame[f"grad_{n}"] = grad_x[:, j]
    frame["mlrf_hz"] = 10 + np.sin(u @ b)
    frame["status"] = "ok"
    res = analyse_frame(frame, study, n_boot=20)
    assert res.active.scaling == ("nataf u",) * 3
    np.testing.assert_allclose(res.active.w1, b / np.linalg.norm(b), atol=1e-8)


def test_mixed_rows_are_compared_kept_and_dropped():
    from jaxvib.report.active import mixed_comparison, mixed_comparison_lines

    study = parse_study_text(STUDY, source="test")
    frame, _ = _ridge_frame(study, 400, np.array([1.0, 0.5, 0.0]))
    frame.loc[:99, "status"] = "mixed"
    kept = analyse_frame(frame, study, n_boot=10)
    dropped = analyse_frame(frame, study, n_boot=10, keep_mixed=False)
    assert kept.n_mixed == 100 and kept.n_used == 400 and dropped.n_used == 300
    c = mixed_comparison(kept, dropped)
    assert c["n_used"] == {"kept": 400, "dropped": 300}
    w1 = c["inputs"]["K_t"]["w1"]
    assert w1["kept"] == pytest.approx(float(kept.active.w1[0]))
    assert w1["dropped"] == pytest.approx(float(dropped.active.w1[0]))
    text = "\n".join(mixed_comparison_lines(kept, dropped))
    assert "with the mixed rows dropped, conditional on status ok: 300 of 400 usable rows" in text
