"""``jaxvib report RUN_DIR``: one self-contained HTML page of a run and its analyses.

The page holds the verified summary, the histogram, the sensitivity the run's own gradients
give (DGSM, linear shares and their tornado: no new solve), the Sobol indices with their
intervals, the reliability table, and every figure and table the run's analyses wrote. Figures
are embedded as base64 PNG, so the one file can be mailed or archived.

The analyses are found where the commands write them: folders inside the run directory other
than the store's ``_jaxvib`` (``sensitivity/``, ``robust/``) and folders beside it named
``RUN_DIR_*`` (``RUN_DIR_analysis`` of ``jaxvib analyse``, ``RUN_DIR_reliability``...).
Numbers carry a ``data-key`` attribute naming the summary field they show, so a reader (or a
test) can check them against ``jaxvib summary --json``.
"""

from __future__ import annotations

import base64
import html
import math
import tempfile
from dataclasses import dataclass, replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from jaxvib.report.summary import DirectorySummary, summarize_directory
from jaxvib.store.atomic import write_text

MAX_TABLE_ROWS = 60  # a longer table is cut, with the number of rows left out said
STORE_FOLDER = "_jaxvib"


def analysis_folders(run_dir: Path) -> list[Path]:
    """Folders holding the run's analyses (see the module doc), in name order."""
    run_dir = Path(run_dir)
    inside = [p for p in run_dir.iterdir() if p.is_dir() and p.name != STORE_FOLDER]
    beside = [p for p in run_dir.parent.glob(run_dir.name + "_*") if p.is_dir() and p != run_dir]
    return sorted(inside) + sorted(beside)


def _png_tag(path: Path, alt: str) -> str:
    data = base64.b64encode(Path(path).read_bytes()).decode("ascii")
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{data}">'


def _num(value, spec: str = ".6g") -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    if isinstance(value, bool | np.bool_ | str):
        return html.escape(str(value))
    if isinstance(value, int | np.integer):
        return str(int(value))
    return format(float(value), spec)


def _cell(key: str | None, value) -> str:
    attr = f' data-key="{html.escape(key)}"' if key else ""
    return f"<td{attr}>{_num(value)}</td>"


def _frame_table(frame, caption: str = "") -> str:
    cut = len(frame) - MAX_TABLE_ROWS
    frame = frame.head(MAX_TABLE_ROWS)
    head = "".join(f"<th>{html.escape(str(c))}</th>" for c in frame.columns)
    body = "".join(
        "<tr>" + "".join(_cell(None, v) for v in row) + "</tr>"
        for row in frame.itertuples(index=False)
    )
    note = f"<p class=note>{cut} more rows not shown</p>" if cut > 0 else ""
    cap = f"<caption>{html.escape(caption)}</caption>" if caption else ""
    return f"<table>{cap}<tr>{head}</tr>{body}</table>{note}"


def _summary_section(summary: DirectorySummary) -> str:
    """The summary's table; each cell names the key of ``jaxvib summary --json`` it shows
    (``q<level>`` for a quantile, ``below_p``, ``below_lo``, ``below_hi`` for P(MLRF < x))."""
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
    left_text = ", ".join(f"{k}: {v}" for k, v in stats.excluded.items()) or "none"
    notes = [f"rows left out of the statistics by status: {html.escape(left_text)}"]
    if not summary.complete:
        notes.append("incomplete results: not every planned chunk was read")
    notes += [html.escape(w) for w in summary.warnings]
    items = "".join(f"<li>{n}</li>" for n in notes)
    return f"<h2>Summary</h2><table class=summary>{body}</table><ul>{items}</ul>"


def _gradient_section(run_dir: Path, folder: Path) -> str:
    """DGSM, linear shares and a tornado from the run's stored gradients (no new solve)."""
    from jaxvib.analysis.active import analyse_run
    from jaxvib.report.figure import pyplot, save_figure

    title = "<h2>Sensitivity from the run's gradients</h2>"
    try:
        res = analyse_run(run_dir, n_boot=200)
    except (ValueError, KeyError) as exc:  # no gradients stored, too few usable rows
        return f"{title}<p class=note>not available: {html.escape(str(exc))}</p>"
    frame = res.to_frame().reset_index()
    dg = res.dgsm
    effect = np.sign(dg.mean_gradient) * np.sqrt(np.clip(dg.linear_share, 0, None))
    order = np.argsort(np.abs(effect))
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 0.45 * len(order) + 1.6), dpi=110)
    colors = np.where(effect[order] >= 0, "#4477aa", "#cc6677")
    ax.barh([dg.names[i] for i in order], effect[order], color=colors)
    ax.axvline(0, color="k", lw=0.8)
    ax.set_xlabel("linear effect: sign(E[dMLRF/dx]) sqrt(linear share of Var MLRF)")
    ax.set_title(f"Tornado of the run's inputs ({res.n_used} rows with gradients)", fontsize=10)
    fig.tight_layout()
    tornado = save_figure(fig, folder / "tornado.png")
    left = ", ".join(f"{k}: {v}" for k, v in res.excluded.items()) or "none"
    return (
        title
        + _frame_table(frame, "active direction w1 (with interval) and DGSM per input")
        + f"<p class=note>rows left out: {html.escape(left)}</p>"
        + _png_tag(tornado, "tornado")
    )


def _sobol_section(parquet: Path, folder: Path) -> str:
    """Sobol indices with their intervals from a ``jaxvib sensitivity`` table."""
    import pyarrow.parquet as pq

    from jaxvib.report.sobol_chart import sobol_png

    table = pq.read_table(parquet)
    meta = {k.decode(): v.decode() for k, v in (table.schema.metadata or {}).items()}
    frame = table.to_pandas()
    result = SimpleNamespace(
        names=tuple(frame["parameter"]),
        s1=frame["S1"].to_numpy(), s1_ci=frame[["S1_lo", "S1_hi"]].to_numpy(),
        st=frame["ST"].to_numpy(), st_ci=frame[["ST_lo", "ST_hi"]].to_numpy(),
        n=int(meta.get("n", "0")), confidence=float(meta.get("confidence", "nan")),
    )  # fmt: skip
    png = sobol_png(result, folder / f"sobol_{parquet.parent.name}.png")
    columns = ["parameter", "S1", "S1_lo", "S1_hi", "ST", "ST_lo", "ST_hi"]
    return (
        f"<h3>Sobol indices ({html.escape(str(parquet.parent.name))})</h3>"
        + _frame_table(frame[columns], f"from {parquet.name}")
        + _png_tag(png, "Sobol indices")
    )


def _folder_section(folder: Path, work: Path) -> str:
    """Every figure and table of one analysis folder; a Sobol table also as a bar chart."""
    import pandas as pd

    parts = [f"<h2>{html.escape(folder.name)}</h2>"]
    for path in sorted(folder.rglob("*")):
        if not path.is_file() or path.name.startswith("."):
            continue
        label = str(path.relative_to(folder))
        if path.suffix == ".png":
            parts.append(f"<figure>{_png_tag(path, label)}<figcaption>{html.escape(label)}"
                         "</figcaption></figure>")  # fmt: skip
        elif path.suffix == ".parquet":
            if path.name == "sobol.parquet":
                parts.append(_sobol_section(path, work))
            else:
                parts.append(_frame_table(pd.read_parquet(path), label))
        elif path.suffix == ".csv":
            parts.append(_frame_table(pd.read_csv(path), label))
    return "".join(parts)


STYLE = """
body { font-family: sans-serif; max-width: 1100px; margin: 2em auto; color: #222; }
table { border-collapse: collapse; margin: 0.6em 0; font-size: 0.85em; }
th, td { border: 1px solid #ccc; padding: 2px 8px; text-align: right; }
th { background: #f3f3f3; }
caption { text-align: left; font-style: italic; }
img { max-width: 100%; display: block; margin: 0.6em 0; }
.note { color: #555; font-size: 0.85em; }
"""


@dataclass(frozen=True)
class HtmlReport:
    """What :func:`write_report` wrote: the page, the summary it shows (what
    ``summarize_directory`` returns, without a histogram file: the page embeds the picture)
    and the analysis folders it embedded."""

    path: Path
    summary: DirectorySummary
    analyses: tuple[Path, ...]


def write_report(run_dir: Path, out: Path, *, below: float | None = None) -> HtmlReport:
    """Write the page for ``run_dir`` to ``out`` (atomically); what it holds is returned."""
    run_dir = Path(run_dir)
    with tempfile.TemporaryDirectory(prefix="jaxvib-report-") as tmp:
        work = Path(tmp)
        # the summary draws the histogram from the same rows as its statistics
        summary = summarize_directory(run_dir, below=below, hist=work / "histogram.png")
        sections = [
            f"<h1>jaxvib run {html.escape(run_dir.name)}</h1>",
            f"<p class=note>directory {html.escape(str(run_dir))}; study hash "
            f"{html.escape(str(summary.study_hash))}; MLRF rule "
            f"{html.escape(summary.statistics.rule or '?')}</p>",
            _summary_section(summary),
            "<h2>Histogram</h2>" + _png_tag(Path(summary.histogram), "histogram"),
            _gradient_section(run_dir, work),
        ]
        folders = analysis_folders(run_dir)
        sections += [_folder_section(f, work) for f in folders]
        if not folders:
            sections.append(
                "<p class=note>no analyses found next to the run (sensitivity, analyse, "
                "reliability, optimise write them there)</p>"
            )
        page = (
            "<!DOCTYPE html><html><head><meta charset='utf-8'>"
            f"<title>jaxvib report: {html.escape(run_dir.name)}</title>"
            f"<style>{STYLE}</style></head><body>{''.join(sections)}</body></html>"
        )
    # the histogram's file lived in the temporary folder only: the page embeds it
    shown = replace(summary, histogram=None)
    return HtmlReport(write_text(Path(out), page), shown, tuple(folders))
