"""Summary of a study's MLRF distribution: pure functions of arrays, and one directory reader.

Statistics are over the samples whose status is ``ok``; every other sample (``solve_failed``,
``mass_not_pd``, ``no_mode``) is counted in ``failed`` and broken down in ``status_counts``.
P(MLRF < x) is the fraction of ok samples below x, with a Wilson score interval.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

QUANTILES = (0.01, 0.05, 0.50, 0.95, 0.99)


def wilson_interval(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion k/n (Wilson 1927); (nan, nan) if n=0."""
    from scipy.stats import norm

    if n <= 0:
        return (math.nan, math.nan)
    z = float(norm.ppf(0.5 + confidence / 2.0))
    p = k / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


def mlrf_summary(
    mlrf_hz: np.ndarray,
    status: Sequence[str] | np.ndarray,
    *,
    below: float | None = None,
    confidence: float = 0.95,
    quantiles: Sequence[float] = QUANTILES,
) -> dict:
    """N, failures, MLRF mean/sd/quantiles (Hz) and optionally P(MLRF < below) with its CI.

    ``mlrf_hz`` (n,) Hz; ``status`` (n,) status names ("ok" for a usable sample). The sd is
    the sample sd (ddof=1); quantiles use numpy's default (linear) interpolation.
    """
    mlrf = np.asarray(mlrf_hz, dtype=np.float64)
    status = np.asarray(status, dtype=object)
    ok = (status == "ok") & np.isfinite(mlrf)
    values = mlrf[ok]
    names, counts = np.unique(status.astype(str), return_counts=True)
    out = {
        "n": int(mlrf.size),
        "n_ok": int(values.size),
        "failed": int(mlrf.size - values.size),
        "status_counts": {str(k): int(c) for k, c in zip(names, counts, strict=True)},
        "mlrf_mean_hz": float(values.mean()) if values.size else math.nan,
        "mlrf_sd_hz": float(values.std(ddof=1)) if values.size > 1 else math.nan,
        "mlrf_min_hz": float(values.min()) if values.size else math.nan,
        "mlrf_max_hz": float(values.max()) if values.size else math.nan,
        "mlrf_quantiles_hz": {
            f"{q:g}": (float(np.quantile(values, q)) if values.size else math.nan)
            for q in quantiles
        },
    }
    if below is not None:
        k = int(np.count_nonzero(values < below))
        lo, hi = wilson_interval(k, values.size, confidence)
        out["below"] = {
            "x_hz": float(below),
            "count": k,
            "p": k / values.size if values.size else math.nan,
            "ci": [lo, hi],
            "confidence": confidence,
            "method": "wilson",
        }
    return out


def histogram_png(mlrf_hz: np.ndarray, path: Path, *, bins: int = 60, title: str = "") -> Path:
    """Write a histogram of the finite MLRF values (Hz) to ``path`` (PNG, Agg backend)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    values = np.asarray(mlrf_hz, dtype=np.float64)
    values = values[np.isfinite(values)]
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=120)
    ax.hist(values, bins=bins, color="#4477aa", edgecolor="white", linewidth=0.4)
    ax.set_xlabel("MLRF (Hz)")
    ax.set_ylabel("samples")
    ax.set_title(title or f"MLRF distribution, {values.size} samples")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def summarize_directory(
    out_dir: Path,
    *,
    below: float | None = None,
    confidence: float = 0.95,
    hist: Path | None = None,
) -> dict:
    """:func:`mlrf_summary` of a results directory (reads only ``mlrf_hz`` and ``status``)."""
    from jaxvib.store import read_manifest, read_results

    frame = read_results(out_dir, columns=["mlrf_hz", "status"])
    out = {"directory": str(out_dir)}
    manifest = read_manifest(out_dir)
    if manifest is not None:
        out["study_hash"] = manifest.get("study_hash")
        out["n_samples_planned"] = manifest.get("n_samples")
        out["complete"] = manifest.get("complete")
    out.update(
        mlrf_summary(
            frame["mlrf_hz"].to_numpy(),
            frame["status"].astype(str).to_numpy(),
            below=below,
            confidence=confidence,
        )
    )
    if hist is not None:
        out["histogram"] = str(histogram_png(frame["mlrf_hz"].to_numpy(), hist))
    return out


def format_summary(summary: dict) -> str:
    """The summary as a few readable lines."""
    lines = [
        f"results: {summary.get('directory', '')}",
        f"N = {summary['n']}  ok = {summary['n_ok']}  failed = {summary['failed']}  "
        + ", ".join(f"{k}: {v}" for k, v in summary["status_counts"].items()),
        f"MLRF mean = {summary['mlrf_mean_hz']:.4f} Hz  sd = {summary['mlrf_sd_hz']:.4f} Hz  "
        f"min = {summary['mlrf_min_hz']:.4f}  max = {summary['mlrf_max_hz']:.4f}",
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
    if summary.get("complete") is False:
        lines.append(
            f"note: incomplete run ({summary['n']} of {summary.get('n_samples_planned')} samples)"
        )
    if "histogram" in summary:
        lines.append(f"histogram: {summary['histogram']}")
    return "\n".join(lines)
