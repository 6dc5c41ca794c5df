"""The summary of a results directory for a person: text lines and a histogram PNG.

Reads through the verified reader (:func:`jaxvib.store.load_results`), so a damaged part is
named (an error, or with ``on_damage="exclude"`` a warning and ``complete: false``) and
missing parts make ``complete: false``.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from jaxvib.analysis.summary import check_threshold, mlrf_summary
from jaxvib.report.figure import save_figure


def histogram_png(mlrf_hz: np.ndarray, path: Path, *, bins: int = 60, title: str = "") -> Path:
    """Write a histogram of the given MLRF values (Hz; non-finite ones dropped) as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    values = np.asarray(mlrf_hz, dtype=np.float64)
    values = values[np.isfinite(values)]
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=120)
    ax.hist(values, bins=bins, color="#4477aa", edgecolor="white", linewidth=0.4)
    ax.set_xlabel("MLRF (Hz)")
    ax.set_ylabel("samples")
    ax.set_title(title or f"MLRF distribution, {values.size} ok samples")
    fig.tight_layout()
    return save_figure(fig, path)


def summarize_directory(
    out_dir: Path,
    *,
    below: float | None = None,
    confidence: float = 0.95,
    hist: Path | None = None,
    on_damage: str = "raise",
) -> dict:
    """:func:`mlrf_summary` of a results directory, with ``complete``, ``damaged_parts``,
    ``missing_chunks`` and ``warnings`` from the verified read."""
    from jaxvib.store import load_results

    check_threshold(below)
    rule = _recorded_rule(out_dir)
    columns = ["mlrf_hz", "status", "mlrf_frame_share"]
    with warnings.catch_warnings(record=True):
        warnings.simplefilter("always")
        try:
            res = load_results(out_dir, columns, on_damage=on_damage)
        except KeyError:  # results written before the frame share was a column
            columns = columns[:2]
            res = load_results(out_dir, columns, on_damage=on_damage)
    frame = res.frame
    out = {"directory": str(out_dir)}
    if res.manifest is not None:
        out["study_hash"] = res.manifest.get("study_hash")
    out["n_samples_planned"] = res.n_planned
    out["complete"] = res.complete
    out["damaged_parts"] = res.damaged
    out["missing_chunks"] = res.missing
    status = frame["status"].astype(str).to_numpy()
    mlrf = frame["mlrf_hz"].to_numpy(dtype=np.float64, na_value=np.nan)
    share = (
        frame["mlrf_frame_share"].to_numpy(dtype=np.float64, na_value=np.nan)
        if "mlrf_frame_share" in frame
        else None
    )
    stats = mlrf_summary(
        mlrf, status, below=below, confidence=confidence, frame_share=share, rule=rule
    )
    out["warnings"] = [*res.warnings, *stats.pop("warnings", [])]
    out.update(stats)
    if hist is not None:
        ok = (status == "ok") & np.isfinite(mlrf) & (mlrf > 0)
        out["histogram"] = str(histogram_png(mlrf[ok], hist))
    return out


def _recorded_rule(out_dir: Path) -> str:
    """``name = text (formulation)`` of the MLRF rule of the study that made the run."""
    from jaxvib.mlrf import parse_rule
    from jaxvib.models import get_model
    from jaxvib.store import read_study_text
    from jaxvib.study import parse_study_text

    text = read_study_text(out_dir)
    if text is None:
        return ""
    try:
        study = parse_study_text(text, source=f"{out_dir} (recorded study)")
        rule = parse_rule(study.rule, get_model(study.model))
    except ValueError:
        return ""
    named = rule.text if rule.name == rule.text else f"{rule.name} = {rule.text}"
    return f"{named} ({study.formulation})"


def format_summary(summary: dict) -> str:
    """The summary as a few readable lines."""
    excluded = summary.get("excluded", {})
    lines = [
        f"results: {summary.get('directory', '')}"
        + (f"; MLRF rule {summary['rule']}" if summary.get("rule") else ""),
        f"N = {summary['n']}  ok = {summary['n_ok']}  excluded = {summary['failed']}"
        + ("  (" + ", ".join(f"{k}: {v}" for k, v in excluded.items()) + ")" if excluded else ""),
        f"MLRF mean = {summary['mlrf_mean_hz']:.4f} Hz  sd = {summary['mlrf_sd_hz']:.4f} Hz  "
        f"min = {summary['mlrf_min_hz']:.4f}  max = {summary['mlrf_max_hz']:.4f}  "
        f"(ok rows only)",
        "quantiles (Hz): "
        + "  ".join(
            f"{float(q) * 100:g}%: {v:.4f}" for q, v in summary["mlrf_quantiles_hz"].items()
        ),
    ]
    if "below" in summary:
        b = summary["below"]
        lines.append(
            f"P(MLRF < {b['x_hz']:g} Hz) = {b['p']:.4f}  ({b['count']}/{summary['n_ok']}; "
            f"{b['confidence'] * 100:g}% Wilson CI [{b['ci'][0]:.4f}, {b['ci'][1]:.4f}])"
        )
    for line in summary.get("warnings", []):
        lines.append(f"WARNING: {line}")
    if summary.get("complete") is False:
        lines.append(
            f"note: incomplete results ({summary['n']} of {summary.get('n_samples_planned')}"
            " planned samples read): complete = false"
        )
    if "histogram" in summary:
        lines.append(f"histogram: {summary['histogram']}")
    return "\n".join(lines)
