"""The summary of a results directory for a person: text lines and a histogram PNG.

Reads part by part through the verified reader (:func:`jaxvib.store.reader.scan_results`), so
a damaged part is named (an error, or with ``on_damage="exclude"`` a warning and ``complete:
false``) and missing parts make ``complete: false``.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from jaxvib.core.mlrf import parse_rule
from jaxvib.estimators.summary import MlrfSummary, MlrfTally, check_threshold
from jaxvib.models import get_model
from jaxvib.report.figure import pyplot, save_figure
from jaxvib.store import read_study_text
from jaxvib.store.reader import scan_results
from jaxvib.store.schema import column_values
from jaxvib.study import parse_study_text


def histogram_png(
    mlrf_hz: np.ndarray,
    path: Path,
    *,
    bins: int = 60,
    title: str = "",
    below: float | None = None,
    quantiles: tuple[float, ...] = (0.05, 0.5, 0.95),
    left_out: dict[str, int] | None = None,
) -> Path:
    """Write a histogram of the given MLRF values (Hz; non-finite ones dropped) as a PNG, with
    the ``quantiles`` of those values as dashed lines and the ``below`` threshold (with the
    share of values under it) as a red line; ``left_out`` (status -> rows) is named in the
    caption, so the reader sees which rows the picture does not show."""
    plt = pyplot()
    values = np.asarray(mlrf_hz, dtype=np.float64)
    values = values[np.isfinite(values)]
    fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=120)
    ax.hist(values, bins=bins, color="#4477aa", edgecolor="white", linewidth=0.4)
    if values.size:
        for q in quantiles:
            x = float(np.quantile(values, q))
            ax.axvline(x, color="0.25", ls="--", lw=1.0)
            ax.annotate(
                f"{q * 100:g} %\n{x:.3f}", (x, 1.0), xycoords=("data", "axes fraction"),
                xytext=(2, -2), textcoords="offset points", va="top", fontsize=7, color="0.25",
                bbox={"fc": "white", "ec": "none", "alpha": 0.8, "pad": 1},
            )  # fmt: skip
    if below is not None:
        share = float(np.mean(values < below)) if values.size else float("nan")
        ax.axvline(
            below, color="#cc3311", lw=1.8, label=f"threshold {below:g} Hz: {share:.2%} below"
        )
        ax.legend(fontsize=8, loc="center left")
    ax.set_xlabel("MLRF (Hz)")
    ax.set_ylabel("samples")
    ax.set_title(title or f"MLRF distribution, {values.size} samples", fontsize=10)
    if left_out:
        gone = ", ".join(f"{k} {v}" for k, v in left_out.items())
        fig.text(0.01, 0.01, f"left out: {gone}", fontsize=7, color="0.3")
    fig.tight_layout(rect=(0, 0.03 if left_out else 0, 1, 1))
    return save_figure(fig, path)


@dataclass(frozen=True)
class DirectorySummary:
    """The verified summary of a results directory.

    ``study_hash`` and ``n_samples_planned`` come from its manifest (None without one);
    ``complete``, ``damaged_parts`` and ``missing_chunks`` from the verified read;
    ``unverified``: chunk ids of the parts read (their rows are in the statistics) that no
    digest recorded at their writing vouches for (a lost or rebuilt manifest; ``jaxvib
    verify`` checks them);
    ``warnings``: the read's and the statistics' warnings; ``statistics``: the MLRF statistics
    of the rows read (:class:`jaxvib.estimators.summary.MlrfSummary`); ``histogram``: the PNG
    written, if one was asked for.
    """

    directory: str
    study_hash: str | None
    n_samples_planned: int | None
    complete: bool
    damaged_parts: tuple[str, ...]
    missing_chunks: tuple[int, ...]
    warnings: tuple[str, ...]
    statistics: MlrfSummary
    histogram: str | None = None
    unverified: tuple[int, ...] = ()

    def to_dict(self) -> dict:
        """The summary as one JSON object (``jaxvib summary --json``): the directory's fields,
        then the statistics' keys, then ``histogram``; ``study_hash`` only with a manifest.
        The statistics' warnings are in ``warnings`` with the read's, so their own key is
        left out."""
        out: dict[str, Any] = {"directory": self.directory}
        if self.study_hash is not None:
            out["study_hash"] = self.study_hash
        out["n_samples_planned"] = self.n_samples_planned
        out["complete"] = self.complete
        out["damaged_parts"] = list(self.damaged_parts)
        out["missing_chunks"] = list(self.missing_chunks)
        out["unverified"] = list(self.unverified)
        out["warnings"] = list(self.warnings)
        out.update((k, v) for k, v in self.statistics.to_dict().items() if k != "warnings")
        if self.histogram is not None:
            out["histogram"] = self.histogram
        return out


def summarize_directory(
    out_dir: Path,
    *,
    below: float | None = None,
    confidence: float = 0.95,
    hist: Path | None = None,
    on_damage: str = "raise",
    keep_mixed: bool = True,
) -> DirectorySummary:
    """:func:`mlrf_summary` of a results directory, with what the verified read found.

    Streams: each verified part gives its status, MLRF and frame-share columns to an
    :class:`MlrfTally` and is dropped, so memory holds one part and the one float column of
    the rows used (8 MB per 10^6 rows), whatever N."""
    check_threshold(below)
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1); got {confidence}")
    rule, inputs = _recorded_rule(out_dir)

    def scan(columns):
        tally = MlrfTally(keep_mixed=keep_mixed)

        def consume(table):
            names = table.column_names
            share = table.column("mlrf_frame_share") if "mlrf_frame_share" in names else None
            tally.add(
                column_values(table.column("mlrf_hz")),
                column_values(table.column("status")),
                None if share is None else column_values(share),
                {n: column_values(table.column(n)) for n in inputs},
            )

        with warnings.catch_warnings(record=True):
            warnings.simplefilter("always")
            return tally, scan_results(out_dir, consume, columns, on_damage=on_damage)

    try:
        tally, res = scan(["mlrf_hz", "status", "mlrf_frame_share", *inputs])
    except KeyError:  # a directory whose row schema has no mlrf_frame_share column
        tally, res = scan(["mlrf_hz", "status", *inputs])
    stats = tally.summary(below=below, confidence=confidence, rule=rule)
    histogram = None
    if hist is not None:
        values = np.concatenate(tally.values) if tally.values else np.empty(0)
        title = f"MLRF distribution, {values.size} rows ({', '.join(stats.statuses_used)})"
        left_out = dict(stats.excluded)
        path = histogram_png(values, hist, title=title, below=below, left_out=left_out)
        histogram = str(path)
    return DirectorySummary(
        directory=str(out_dir),
        study_hash=None if res.manifest is None else res.manifest.get("study_hash"),
        n_samples_planned=res.n_planned,
        complete=res.complete,
        damaged_parts=res.damaged,
        missing_chunks=res.missing,
        warnings=(*res.warnings, *stats.warnings),
        statistics=stats,
        histogram=histogram,
        unverified=res.unverified,
    )


def _recorded_rule(out_dir: Path) -> tuple[str, tuple[str, ...]]:
    """``name = text (formulation)`` of the MLRF rule of the study that made the run, and its
    varied inputs' names (their columns give a conditional summary's mean shifts)."""
    text = read_study_text(out_dir)
    if text is None:
        return "", ()
    try:
        study = parse_study_text(text, source=f"{out_dir} (recorded study)")
        rule = parse_rule(study.rule, get_model(study.model))
    except ValueError:
        return "", ()
    named = rule.text if rule.name == rule.text else f"{rule.name} = {rule.text}"
    return f"{named} ({study.formulation})", study.varied_names


def format_summary(summary: DirectorySummary) -> str:
    """The summary as a few readable lines."""
    stats = summary.statistics
    counts = stats.status_counts
    used = " and ".join(f"{name} ({counts.get(name, 0)})" for name in stats.statuses_used)
    excluded = stats.excluded
    lines = [
        f"results: {summary.directory}" + (f"; MLRF rule {stats.rule}" if stats.rule else ""),
        f"N = {stats.n}  used = {stats.n_used}  excluded = {stats.failed}"
        + ("  (" + ", ".join(f"{k}: {v}" for k, v in excluded.items()) + ")" if excluded else ""),
        f"MLRF mean = {stats.mlrf_mean_hz:.4f} Hz  sd = {stats.mlrf_sd_hz:.4f} Hz  "
        f"min = {stats.mlrf_min_hz:.4f}  max = {stats.mlrf_max_hz:.4f}  "
        f"({used} rows)",
        "quantiles (Hz): "
        + "  ".join(f"{q * 100:g}%: {v:.4f}" for q, v in stats.mlrf_quantiles_hz.items()),
    ]
    if stats.below is not None:
        b = stats.below
        lines.append(
            f"P(MLRF < {b.x_hz:g} Hz) = {b.p:.4f}  ({b.count}/{stats.n_used}; "
            f"{b.confidence * 100:g}% Wilson CI [{b.ci[0]:.4f}, {b.ci[1]:.4f}])"
            + (f"  {stats.conditional.label}" if stats.conditional is not None else "")
        )
    if stats.conditional is not None:
        lines.append(f"statistics {stats.conditional.label}")
        if stats.conditional.mean_shift:
            lines.append(stats.conditional.shift_line())
    for line in summary.warnings:
        lines.append(f"WARNING: {line}")
    if summary.unverified:
        lines.append(
            f"UNVERIFIED: {len(summary.unverified)} part(s), chunks "
            f"{list(summary.unverified[:10])}{' ...' if len(summary.unverified) > 10 else ''}"
            f": these statistics include rows nothing vouches for; `jaxvib verify "
            f"{summary.directory}` checks them"
        )
    if not summary.complete:
        lines.append(
            f"note: incomplete results ({stats.n} of {summary.n_samples_planned}"
            " planned samples read): complete = false"
        )
    if summary.histogram is not None:
        lines.append(f"histogram: {summary.histogram}")
    return "\n".join(lines)
