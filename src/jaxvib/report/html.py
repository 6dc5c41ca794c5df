"""``jaxvib report RUN_DIR``: one self-contained HTML page of a run and its analyses.

The page opens with what makes it reproducible (date, jaxvib version, the study's file and
hash, its inputs and sample size) and a warning where parts of the run could not be verified,
then the MLRF distribution (histogram, quantiles, P(MLRF < X) where asked, the mixed rows),
then one section per analysis record found in ``DIR_analyses/*/record.json``
(:mod:`jaxvib.report.html_analysis`), each with its figures, one table with units and CIs and
its headline. Nothing is found by a folder scan: a file no record names is not in the page.
Figures are embedded as base64 PNG, so the one file can be mailed or archived; the summary's
numbers carry a ``data-key`` attribute naming the field of ``jaxvib summary --json`` they show.
"""

from __future__ import annotations

import datetime
import html
import tempfile
from dataclasses import dataclass, replace
from pathlib import Path

from jaxvib.report.html_analysis import find_records, number, png_tag, record_section
from jaxvib.report.summary import DirectorySummary, summarize_directory
from jaxvib.store.atomic import write_text

MIXED_MEANING = (
    "no mode stands clear of the others by the rule's measure (the chosen mode's part is not "
    "above the rule's lead over its runner-up, or too little of its energy is in the rule's "
    "DOF): the number is that of the largest contributor, flagged (docs/mlrf.md)"
)


def _cell(key: str | None, value) -> str:
    attr = f' data-key="{html.escape(key)}"' if key else ""
    return f"<td{attr}>{number(value)}</td>"


def _recorded_study(run_dir: Path):
    """The study recorded in the run's manifest (None without a readable one)."""
    from jaxvib.store import read_study_text
    from jaxvib.study import parse_study_text

    text = read_study_text(run_dir)
    if text is None:
        return None
    try:
        return parse_study_text(text, source=f"{run_dir} (recorded study)")
    except ValueError:
        return None


def _header(run_dir: Path, summary: DirectorySummary, study, study_file: str | None) -> str:
    from jaxvib._version import __version__

    date = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    name = study_file or ("study recorded in the run" if study is not None else "unknown")
    rule = summary.statistics.rule or "?"
    return (
        f"<h1>jaxvib report: {html.escape(run_dir.name)}</h1>"
        f"<p class=meta>{html.escape(date)}; jaxvib {html.escape(__version__)}; study "
        f"<b>{html.escape(name)}</b>, hash <code>{html.escape(str(summary.study_hash))}</code>"
        f"; MLRF rule {html.escape(rule)}</p>"
    )


def _warnings(summary: DirectorySummary) -> str:
    """What the reader must know first: parts not verified, damaged or missing."""
    notes = []
    unverified = tuple(getattr(summary, "unverified", ()) or ())
    if unverified:
        chunks = ", ".join(str(c) for c in unverified)
        notes.append(f"{len(unverified)} part(s) of the run could not be verified against its "
                     f"manifest (chunks {chunks}): their rows are in the numbers below "
                     "unchecked; recompute them before relying on this page")  # fmt: skip
    if summary.damaged_parts:
        notes.append(f"damaged parts left out: {', '.join(summary.damaged_parts)}")
    if not summary.complete:
        notes.append(f"incomplete results: {summary.statistics.n} of "
                     f"{summary.n_samples_planned} planned samples read")  # fmt: skip
    notes += list(summary.warnings)
    if not notes:
        return ""
    items = "".join(f"<li>{html.escape(n)}</li>" for n in notes)
    return f"<div class=warn role=alert><b>Warning</b><ul>{items}</ul></div>"


def _inputs_section(study) -> str:
    """The study's varied inputs: distribution, its parameters, unit, meaning; the size."""
    if study is None:
        return "<h2>Study</h2><p class=note>the run records no readable study</p>"
    from jaxvib.models import get_model
    from jaxvib.report.record import input_units

    model = get_model(study.model)
    units = input_units(study.model)
    specs = model.reference_parameters().specs
    rows = []
    for v in study.varied:
        meaning = model.inputs[v.name].description if v.name in model.inputs else ""
        meaning = meaning or (specs[v.name].description if v.name in specs else "")
        sets = sorted(v.targets)
        if sets != [v.name]:
            meaning += f" (sets {', '.join(sets)})"
        args = ", ".join(f"{k} = {float(a):.6g}" for k, a in v.args.items())
        cells = (v.name, v.distribution, args, units.get(v.name, ""), meaning.strip())
        rows.append("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in cells) + "</tr>")
    size = (f"{study.n_samples} samples, {html.escape(study.design)} design, seed {study.seed}"
            f", model {html.escape(study.model)}, formulation "
            f"{html.escape(study.formulation)}")  # fmt: skip
    head = "".join(f"<th>{h}</th>" for h in ("input", "distribution", "parameters (SI)",
                                              "unit", "meaning"))  # fmt: skip
    return (
        f"<h2>Study</h2><p>{size}</p><div class=tablewrap><table class=inputs>"
        f"<caption>varied inputs</caption><tr>{head}</tr>{''.join(rows)}</table></div>"
    )


def _distribution_section(summary: DirectorySummary, histogram: bytes) -> str:
    """Histogram, the summary's numbers (each cell names its ``--json`` key: ``q<level>``
    for a quantile, ``below_p``, ``below_lo``, ``below_hi`` for P(MLRF < x)) and the mixed."""
    stats = summary.statistics
    rows = [
        ("samples", "n", stats.n),
        ("rows in the statistics", "n_used", stats.n_used),
        ("rows left out", "failed", stats.failed),
        ("MLRF mean (Hz)", "mlrf_mean_hz", stats.mlrf_mean_hz),
        ("MLRF sd (Hz)", "mlrf_sd_hz", stats.mlrf_sd_hz),
        ("MLRF min (Hz)", "mlrf_min_hz", stats.mlrf_min_hz),
        ("MLRF max (Hz)", "mlrf_max_hz", stats.mlrf_max_hz),
    ]
    rows += [
        (f"{q * 100:g} % quantile (Hz)", f"q{q:g}", v) for q, v in stats.mlrf_quantiles_hz.items()
    ]
    if stats.below is not None:
        b = stats.below
        rows += [
            (f"P(MLRF < {b.x_hz:g} Hz)", "below_p", b.p),
            (f"{b.confidence:.0%} Wilson CI, low", "below_lo", b.ci[0]),
            (f"{b.confidence:.0%} Wilson CI, high", "below_hi", b.ci[1]),
        ]
    body = "".join(f"<tr><th>{html.escape(t)}</th>{_cell(k, v)}</tr>" for t, k, v in rows)
    mixed = int(stats.status_counts.get("mixed", 0))
    share = mixed / stats.n if stats.n else float("nan")
    used = "kept in" if "mixed" in stats.statuses_used else "left out of"
    left = ", ".join(f"{k}: {v}" for k, v in stats.excluded.items()) or "none"
    notes = [
        f"{mixed} rows ({share:.1%}) are mixed, {used} the statistics: {MIXED_MEANING}",
        f"rows left out of the statistics by status: {left}",
    ]
    items = "".join(f"<li>{html.escape(n)}</li>" for n in notes)
    return (
        "<h2>MLRF distribution</h2><div class=pair>"
        f"<figure>{png_tag(histogram, 'histogram of the MLRF')}</figure>"
        f"<table class=summary>{body}</table></div><ul>{items}</ul>"
    )


STYLE = """
body { font-family: sans-serif; max-width: 1100px; margin: 1.5em auto; padding: 0 1em;
       color: #222; line-height: 1.35; }
h1 { font-size: 1.5em; } h2 { border-bottom: 1px solid #ccc; margin-top: 1.6em; }
.meta, .note { color: #555; font-size: 0.85em; }
.headline { font-size: 1.05em; font-weight: bold; color: #124; }
.warn { background: #fff3cd; border: 1px solid #d9a400; padding: 0.4em 1em; }
.tablewrap { max-width: 100%; overflow-x: auto; }
table { border-collapse: collapse; margin: 0.6em 0; font-size: 0.85em; }
th, td { border: 1px solid #ccc; padding: 2px 8px; text-align: right;
         overflow-wrap: anywhere; }
table.inputs td { text-align: left; }
th { background: #f3f3f3; }
caption { text-align: left; font-style: italic; }
.ci, .file { color: #666; }
img { max-width: 100%; height: auto; display: block; margin: 0.4em 0; }
figure { margin: 0.6em 0; max-width: 100%; }
figcaption { font-size: 0.85em; color: #444; }
.pair { display: flex; flex-wrap: wrap; gap: 1em; align-items: flex-start; }
.pair figure { flex: 1 1 520px; min-width: 0; }
code { overflow-wrap: anywhere; }
@page { size: A4; margin: 14mm; }
@media print {
  body { max-width: none; margin: 0; padding: 0; font-size: 10pt; }
  .tablewrap { overflow: visible; }
  figure, table, .headline { break-inside: avoid; }
  h2 { break-after: avoid; }
}
"""


@dataclass(frozen=True)
class HtmlReport:
    """What :func:`write_report` wrote: the page, the summary it shows (what
    ``summarize_directory`` returns, without a histogram file: the page embeds the picture),
    the analysis folders whose records it shows and what it skipped (``"path: reason"``)."""

    path: Path
    summary: DirectorySummary
    analyses: tuple[Path, ...]
    skipped: tuple[str, ...] = ()


def write_report(run_dir: Path, out: Path, *, below: float | None = None) -> HtmlReport:
    """Write the page for ``run_dir`` to ``out`` (atomically); what it holds is returned."""
    run_dir = Path(run_dir)
    with tempfile.TemporaryDirectory(prefix="jaxvib-report-") as tmp:
        # the summary draws the histogram from the same rows as its statistics
        summary = summarize_directory(
            run_dir, below=below, hist=Path(tmp) / "histogram.png", on_damage="exclude"
        )
        histogram = Path(summary.histogram).read_bytes()
    found = find_records(run_dir)
    study = _recorded_study(run_dir)
    # the study's name as the analyses of the same study (hash) recorded it
    same = [r for _, r in found.records if r.study_hash and r.study_hash == summary.study_hash]
    files = [r.study_file for r in same if r.study_file]
    files += [f"the built-in default study of {r.model}" for r in same if r.builtin]
    sections = [
        _header(run_dir, summary, study, files[0] if files else None),
        _warnings(summary),
        _inputs_section(study),
        _distribution_section(summary, histogram),
    ]
    skipped = list(found.skipped)
    for folder, record in found.records:
        text, missed = record_section(folder, record, summary.study_hash)
        sections.append(text)
        skipped += missed
    if not found.records:
        sections.append("<p class=note>no analyses recorded beside the run (the analysis "
                        "commands write them to DIR_analyses/&lt;command&gt;/)</p>")  # fmt: skip
    if skipped:
        items = "".join(f"<li>{html.escape(s)}</li>" for s in skipped)
        sections.append(f"<h2>Skipped</h2><ul class=skipped>{items}</ul>")
    page = (
        "<!DOCTYPE html><html lang=en><head><meta charset='utf-8'>"
        "<meta name=viewport content='width=device-width, initial-scale=1'>"
        f"<title>jaxvib report: {html.escape(run_dir.name)}</title>"
        f"<style>{STYLE}</style></head><body>{''.join(sections)}</body></html>"
    )
    # the histogram's file lived in the temporary folder only: the page embeds it
    shown = replace(summary, histogram=None)
    folders = tuple(folder for folder, _ in found.records)
    return HtmlReport(write_text(Path(out), page), shown, folders, tuple(skipped))
