"""``jaxvib report``: the page opened in a real headless browser (Debian's chromium driven by
Playwright), every figure rendered and every number the page shows equal to the run's."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from typer.testing import CliRunner

from jaxvib.cli import app

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
ARGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
    "--disable-component-update", "--no-first-run", "--disable-sync",
]  # fmt: skip
STUDY = """
[study]
design = "mc"
n_samples = 96
seed = 4
chunk_size = 64
[outputs]
n_frequencies = 4
gradients = true
[vary.K_t]
distribution = "uniform"
low = 5.0e4
high = 5.0e5
[vary.m_dv]
distribution = "uniform"
low = 500.0
high = 1500.0
"""
# the page prints 6 significant digits: the printed value is within half a unit of the 6th
REL_PRINTED = 5e-6


def _sobol_table(run, study_file):
    """A ``jaxvib sensitivity`` table inside the run, from a hand-made result (no solve)."""
    from jaxvib.analysis.study_sensitivity import StudySensitivity
    from jaxvib.estimators.dgsm import dgsm
    from jaxvib.estimators.sobol import sobol_indices
    from jaxvib.report.sensitivity import write_study_parquet
    from jaxvib.study import load_study

    rng = np.random.default_rng(0)
    fa, fb, fab = rng.normal(size=64), rng.normal(size=64), rng.normal(size=(64, 2))
    names = ["K_t", "m_dv"]
    sob = sobol_indices(fa + fab[:, 0], fb, fab, names=names, n_boot=50)
    g = dgsm(rng.normal(size=(64, 2)), input_variances=[1, 1], poincare=[1, 1],
             output_variance=1.0, names=names)  # fmt: skip
    res = StudySensitivity(
        sobol=sob, dgsm=g, distributions=("uniform", "uniform"), labels={}, study_hash="x",
        seed=0, sequence="random", converged=True, target_halfwidth=None, n_evaluations=256,
        n_failed=0,
    )  # fmt: skip
    write_study_parquet(res, run / "sensitivity" / "sobol.parquet", load_study(study_file))
    return sob


@pytest.mark.slow
@pytest.mark.skipif(CHROMIUM is None, reason="no chromium installed (apt-get install chromium)")
def test_the_report_renders_in_a_browser_with_the_runs_numbers(tmp_path):
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is not installed")
    runner = CliRunner()
    study = tmp_path / "study.toml"
    study.write_text(STUDY)
    run = tmp_path / "run"
    result = runner.invoke(app, ["run", str(study), "--out", str(run), "--no-progress"])
    assert result.exit_code == 0, result.output
    result = runner.invoke(app, ["analyse", str(run)])
    assert result.exit_code == 0, result.output
    sob = _sobol_table(run, study)
    result = runner.invoke(app, ["summary", str(run), "--json", "--below", "0.65"])
    assert result.exit_code == 0, result.output
    import json

    summary = json.loads(result.stdout)
    page_file = tmp_path / "run_report.html"
    result = runner.invoke(app, ["report", str(run), "--below", "0.65"])
    assert result.exit_code == 0, result.output
    assert page_file.is_file()
    expected = {
        "n": summary["n"], "n_used": summary["n_used"], "failed": summary["failed"],
        "mlrf_mean_hz": summary["mlrf_mean_hz"], "mlrf_sd_hz": summary["mlrf_sd_hz"],
        "mlrf_min_hz": summary["mlrf_min_hz"], "mlrf_max_hz": summary["mlrf_max_hz"],
        "below_p": summary["below"]["p"], "below_lo": summary["below"]["ci"][0],
        "below_hi": summary["below"]["ci"][1],
        **{f"q{q}": v for q, v in summary["mlrf_quantiles_hz"].items()},
    }  # fmt: skip
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        try:
            page = browser.new_page()
            page.goto(page_file.as_uri())
            widths = page.evaluate(
                "Array.from(document.images).map(i => i.complete ? i.naturalWidth : 0)"
            )
            shown = page.evaluate(
                "Object.fromEntries(Array.from(document.querySelectorAll('[data-key]'))"
                ".map(e => [e.dataset.key, e.textContent]))"
            )
            text = page.inner_text("body")
        finally:
            browser.close()
    # histogram, tornado, the analyse figures (active subspace, given-data indices), the Sobol
    # bar chart
    assert len(widths) == 5 and all(w > 0 for w in widths), widths
    assert set(expected) <= set(shown)
    for key, value in expected.items():
        assert float(shown[key]) == pytest.approx(value, rel=REL_PRINTED), key
    for name, s1 in zip(sob.names, sob.s1, strict=True):
        assert name in text and f"{s1:.6g}" in text
    assert "run_analysis" in text and "sensitivity" in text
