"""``jaxvib report``: the page built from the analyses' records, opened in a real headless
browser (Debian's chromium driven by Playwright): its sections, width, images, console and
numbers; and what it does with files it must not trust (unreadable, unrecorded, links,
hostile names). The run is made-up rows (tests/synthetic_run.py) and the analyses are written
by the report's own writers from small hand-made results, so no test here solves a model."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from synthetic_run import write_fake_run
from typer.testing import CliRunner

from jaxvib.cli import app
from jaxvib.report.record import Column, Figure, Table, write_record
from jaxvib.store.layout import analysis_dir, report_path
from jaxvib.study import default_study

CHROMIUM = Path("/usr/bin/chromium")
ARGS = [
    "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]  # fmt: skip
REL_PRINTED = 5e-6  # the page prints 6 significant digits: within half a unit of the 6th
HOSTILE = "<script>alert(1)</script><img src=x onerror=alert(2)>"
runner = CliRunner()


def _sensitivity(run: Path, study) -> object:
    """``DIR_analyses/sensitivity`` written by the sensitivity writer from a hand-made result."""
    from jaxvib.analysis.study_sensitivity import StudySensitivity
    from jaxvib.estimators.dgsm import dgsm
    from jaxvib.estimators.sobol import sobol_indices
    from jaxvib.report.sensitivity import write_study_outputs

    rng = np.random.default_rng(0)
    names, d = list(study.varied_names), len(study.varied)
    fa, fb, fab = rng.normal(size=64), rng.normal(size=64), rng.normal(size=(64, d))
    sob = sobol_indices(fa + 2 * fab[:, 0], fb, fab, names=names, n_boot=50)
    g = dgsm(rng.normal(size=(64, d)), input_variances=[1] * d, poincare=[1] * d,
             output_variance=1.0, names=names)  # fmt: skip
    res = StudySensitivity(
        sobol=sob, dgsm=g, distributions=tuple(v.distribution for v in study.varied),
        labels={}, study_hash=study.content_hash(), seed=0, sequence="random", converged=True,
        target_halfwidth=None, n_evaluations=64 * (d + 2), n_failed=0,
    )  # fmt: skip
    write_study_outputs(res, analysis_dir(run, "sensitivity"), study)
    return sob


def _given_data(run: Path, study) -> None:
    """``DIR_analyses/analyse`` from the run's own rows (given-data indices only)."""
    from jaxvib.analysis.given_data import given_data_frame
    from jaxvib.report.given_data import given_data_png, write_analyse_record, write_given_data
    from jaxvib.store import read_results

    out = analysis_dir(run, "analyse")
    gd = given_data_frame(read_results(run), study, directory=str(run), n_boot=10,
                          hsic_rows=40, hsic_permutations=0)  # fmt: skip
    write_given_data(gd, out / "given_data.parquet")
    given_data_png(gd, out / "given_data.png")
    write_analyse_record(out, study, None, gd)


def _hostile(run: Path) -> Path:
    """A reliability record whose every text is markup, with a CSV and a PNG of its own."""
    from jaxvib.report.figure import pyplot, save_figure

    out = analysis_dir(run, "reliability")
    out.mkdir(parents=True)
    pd.DataFrame({"method": [HOSTILE, "MC"], "p": [0.25, 0.5], "lo": [0.2, 0.4],
                  "hi": [0.3, 0.6]}).to_csv(out / "p.csv", index=False)  # fmt: skip
    fig, ax = pyplot().subplots(figsize=(4, 3))
    ax.plot([0, 1], [0, 1])
    save_figure(fig, out / "p.png")
    table = Table("p.csv", HOSTILE, (Column("method"), Column("p", "1", ("lo", "hi"))))
    write_record(out, "reliability", HOSTILE, tables=[table], figures=[Figure("p.png", HOSTILE)])
    return out


@pytest.fixture(scope="module")
def reported(tmp_path_factory):
    """A run with three recorded analyses (sensitivity, reliability, analyse) and its page."""
    tmp = tmp_path_factory.mktemp("report")
    study = default_study().replace(n_samples=300, chunk_size=100)
    run = write_fake_run(study, tmp / "run")
    sob = _sensitivity(run, study)
    _given_data(run, study)
    _hostile(run)
    # in the folders but named by no record: never in the page
    pd.DataFrame({"stray_column": [1]}).to_csv(analysis_dir(run, "sensitivity") / "x.csv")
    result = runner.invoke(app, ["report", str(run), "--below", "1.5", "--json"])
    assert result.exit_code == 0, result.output
    obj = json.loads(result.stdout)
    assert obj["report"] == str(report_path(run)) and obj["skipped"] == []
    return run, Path(obj["report"]), obj, sob


def test_sections_follow_the_records_in_a_stable_order(reported):
    run, page, obj, sob = reported
    text = page.read_text()
    assert obj["analyses"] == [str(analysis_dir(run, c))
                               for c in ("sensitivity", "reliability", "analyse")]  # fmt: skip
    order = [text.index(f'data-command="{c}"') for c in ("sensitivity", "reliability", "analyse")]
    assert order == sorted(order)
    for heading in ("<h2>Study</h2>", "<h2>MLRF distribution</h2>", "varied inputs"):
        assert heading in text
    assert text.count("(sobol.parquet)") == 1  # one table, once (no CSV twin, no Parquet twin)
    assert "stray_column" not in text and "x.csv" not in text
    assert "S1 [1] (CI)" in text and "K_t" in text and f"{sob.s1[0]:.6g}" in text
    assert "mixed, kept in the statistics" in text and "P(MLRF &lt; 1.5 Hz)" in text
    assert "@page" in text and "@media print" in text


def test_hostile_names_are_text_not_markup(reported):
    from html.parser import HTMLParser

    _, page, _, _ = reported
    tags: list[tuple[str, dict]] = []

    class Tags(HTMLParser):
        def handle_starttag(self, tag, attrs):
            tags.append((tag, dict(attrs)))

    text = page.read_text()
    Tags().feed(text)
    assert not any(tag == "script" or "onerror" in attrs for tag, attrs in tags)
    images = [attrs for tag, attrs in tags if tag == "img"]
    # histogram, Sobol bars, p.png, given-data bars: each embedded, none fetched
    assert len(images) == 4 and all(a["src"].startswith("data:image/png;base64,") for a in images)
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in text


@pytest.mark.skipif(not CHROMIUM.exists(), reason="no /usr/bin/chromium (apt-get install chromium)")
def test_the_page_in_a_headless_browser(reported, tmp_path):
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is not installed")
    run, page_file, obj, _ = reported
    summary = obj["summary"]
    errors: list[str] = []
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), headless=True, args=ARGS)
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(page_file.as_uri())
            widths = page.evaluate(
                "Array.from(document.images).map(i => i.complete ? i.naturalWidth : 0)"
            )
            scroll = page.evaluate("[document.documentElement.scrollWidth, window.innerWidth]")
            sections = page.evaluate(
                "Array.from(document.querySelectorAll('section.analysis h2'))"
                ".map(h => h.textContent)"
            )
            shown = page.evaluate(
                "Object.fromEntries(Array.from(document.querySelectorAll('[data-key]'))"
                ".map(e => [e.dataset.key, e.textContent]))"
            )
            scripts = page.evaluate("document.scripts.length")
            text = page.inner_text("body")
            page.screenshot(path=str(tmp_path / "report.png"), full_page=True)
            # A4 with the page's 14 mm margins leaves 182 mm = 688 CSS px for the content
            page.set_viewport_size({"width": 688, "height": 1000})
            page.emulate_media(media="print")
            printed = page.evaluate("document.documentElement.scrollWidth")
            page.pdf(path=str(tmp_path / "report.pdf"), format="A4")
        finally:
            browser.close()
    assert errors == [] and scripts == 0
    assert len(widths) == 4 and all(w > 0 for w in widths), widths
    assert scroll[0] <= scroll[1] == 1280, scroll  # no horizontal scroll at 1280 x 800
    assert printed <= 688, printed  # nothing cut off the right of an A4 page
    assert (tmp_path / "report.pdf").read_bytes()[:5] == b"%PDF-"
    assert [s.split(":")[0] for s in sections] == [
        "Sensitivity",
        "Reliability",
        "Given-data indices and active subspace of the run",
    ]
    assert HOSTILE in text  # shown as the text it is
    expected = {"n": summary["n"], "n_used": summary["n_used"], "below_p": summary["below"]["p"],
                "mlrf_mean_hz": summary["mlrf_mean_hz"], "mlrf_sd_hz": summary["mlrf_sd_hz"],
                **{f"q{q}": v for q, v in summary["mlrf_quantiles_hz"].items()}}  # fmt: skip
    for key, value in expected.items():
        assert float(shown[key]) == pytest.approx(value, rel=REL_PRINTED), key
    assert (tmp_path / "report.png").read_bytes()[:4] == b"\x89PNG"


def _small_run(tmp_path: Path) -> Path:
    return write_fake_run(default_study().replace(n_samples=100, chunk_size=100), tmp_path / "run")


def test_unreadable_files_are_named_as_skipped_and_the_page_is_written(tmp_path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    run = _small_run(tmp_path)
    cases = {
        "lists": ("lists.parquet", "holds lists"),
        "malformed": ("bad.csv", "not a readable CSV"),
        "binary": ("bin.csv", "not UTF-8"),
        "notpng": ("fake.png", "not a PNG"),
        "missing": ("gone.csv", "cannot be read"),
    }
    for command, (name, _) in cases.items():
        out = analysis_dir(run, command)
        out.mkdir(parents=True)
        (out / name).write_bytes(b"placeholder")
    pq.write_table(pa.table({"x": [[1.0, 2.0]]}), analysis_dir(run, "lists") / "lists.parquet")
    (analysis_dir(run, "malformed") / "bad.csv").write_text('x,y\n1,2\n"3,4\n5,6,7,8\n')
    (analysis_dir(run, "binary") / "bin.csv").write_bytes(bytes(range(256)))
    for command, (name, _) in cases.items():
        out = analysis_dir(run, command)
        figures = [Figure(name, "f")] if name.endswith(".png") else []
        tables = [] if figures else [Table(name, "t", (Column("x"),))]
        write_record(out, command, f"headline of {command}", tables=tables, figures=figures)
    (analysis_dir(run, "missing") / "gone.csv").unlink()
    result = runner.invoke(app, ["report", str(run), "--json"])
    assert result.exit_code == 0, result.output
    skipped = json.loads(result.stdout)["skipped"]
    text = report_path(run).read_text()
    for command, (name, reason) in cases.items():
        line = next(s for s in skipped if f"{command}/{name}" in s)
        assert reason in line, line
        assert f"headline of {command}" in text  # the section is there, without the file
    assert "<h2>Skipped</h2>" in text and result.stderr.count("warning: skipped") == len(cases)


def test_no_link_is_followed_out_of_the_folder(tmp_path):
    """Issue 28 G7: a results folder from someone else cannot make the page carry a file of
    the reader's: a linked file, a linked record, a linked folder are skipped, never read."""
    secret = tmp_path / "secret"
    secret.mkdir()
    (secret / "key.csv").write_text("x\nSECRET-1\n")
    pd.DataFrame({"x": ["SECRET-2"]}).to_csv(secret / "own.csv", index=False)
    write_record(secret, "morris", "SECRET-3", tables=[Table("own.csv", "t", (Column("x"),))])
    run = _small_run(tmp_path)
    linked = analysis_dir(run, "sensitivity")
    linked.mkdir(parents=True)
    (linked / "key.csv").write_text("x\n1\n")
    write_record(linked, "sensitivity", "links", tables=[Table("key.csv", "t", (Column("x"),))])
    (linked / "key.csv").unlink()
    os.symlink(secret / "key.csv", linked / "key.csv")  # the record names a link
    os.symlink(secret, analysis_dir(run, "morris"))  # a linked analysis folder
    by_link = analysis_dir(run, "shapley")
    by_link.mkdir()
    os.symlink(secret / "record.json", by_link / "record.json")  # a linked record
    result = runner.invoke(app, ["report", str(run), "--json"])
    assert result.exit_code == 0, result.output
    text = report_path(run).read_text()
    assert "SECRET" not in text
    skipped = json.loads(result.stdout)["skipped"]
    assert len(skipped) == 3 and all("symbolic link" in s for s in skipped), skipped


def test_a_bad_record_is_named_and_the_rest_of_the_page_stands(tmp_path):
    from jaxvib.report.record import RecordError, read_record

    run = _small_run(tmp_path)
    bad = {
        "notjson": "{",
        "schema": json.dumps({"schema": "other"}),
        "escape": None,  # a table named ../x.csv
        "types": None,  # headline a number
    }
    for command, text in bad.items():
        out = analysis_dir(run, command)
        out.mkdir(parents=True)
        (out / "t.csv").write_text("x\n1\n")
        write_record(out, command, "h", tables=[Table("t.csv", "t", (Column("x"),))])
        obj = json.loads((out / "record.json").read_text())
        if command == "escape":
            obj["tables"][0]["file"] = "../x.csv"
        if command == "types":
            obj["headline"] = 3
        (out / "record.json").write_text(text if text is not None else json.dumps(obj))
        with pytest.raises(RecordError, match=str(out / "record.json").replace("/", ".")):
            read_record(out)
    result = runner.invoke(app, ["report", str(run), "--json"])
    assert result.exit_code == 0, result.output
    skipped = json.loads(result.stdout)["skipped"]
    assert len(skipped) == 4
    assert any("not a plain file name" in s for s in skipped)
    assert any("headline must be a str" in s for s in skipped)


def test_a_record_names_only_files_written(tmp_path):
    from jaxvib.report.record import RecordError

    with pytest.raises(RecordError, match="not written"):
        write_record(tmp_path, "x", "h", tables=[Table("none.csv", "t", ())])
    with pytest.raises(RecordError, match="plain file name"):
        write_record(tmp_path, "x", "h", figures=[Figure("../a.png", "c")])


def test_unverified_parts_warn_at_the_top(tmp_path, monkeypatch):
    import jaxvib.report.html as html_module

    real = html_module.summarize_directory

    def with_unverified(*args, **kwargs):
        summary = real(*args, **kwargs)
        object.__setattr__(summary, "unverified", (0,))  # the field another change adds
        return summary

    monkeypatch.setattr(html_module, "summarize_directory", with_unverified)
    run = _small_run(tmp_path)
    html_module.write_report(run, tmp_path / "r.html")
    text = (tmp_path / "r.html").read_text()
    warn = text.index("role=alert")
    assert "could not be verified" in text[warn:] and warn < text.index("<h2>Study</h2>")
