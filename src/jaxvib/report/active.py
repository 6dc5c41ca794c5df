"""Active-subspace report of a run: eigenvalues and the first direction with bootstrap
intervals, DGSM and linear shares, JSON, the Parquet/CSV table and the sufficient-summary PNG."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from jaxvib.report.figure import save_figure
from jaxvib.report.table_file import result_metadata, write_rows


def _f(v: float, spec: str = ".4f") -> str:
    return format(v, spec) if math.isfinite(v) else "n/a"


def input_rows(res) -> list[dict]:
    """One row per input: w1 (CI), DGSM nu, bound, linear share, scaling."""
    a, d = res.active, res.dgsm
    return [
        {
            "input": name,
            "scaling": a.scaling[j],
            "w1": float(a.w1[j]),
            "w1_lo": float(a.w1_ci[j, 0]),
            "w1_hi": float(a.w1_ci[j, 1]),
            "w2": float(a.eigenvectors[j, 1]) if len(a.names) > 1 else math.nan,
            "dgsm_nu": float(d.nu[j]),
            "dgsm_bound": float(d.bound[j]),
            "linear_share": float(d.linear_share[j]),
            "mean_gradient": float(d.mean_gradient[j]),
        }
        for j, name in enumerate(a.names)
    ]


def eigen_rows(res) -> list[dict]:
    a = res.active
    total = float(a.eigenvalues.sum())
    rows = []
    for k, lam in enumerate(a.eigenvalues):
        rows.append(
            {
                "k": k + 1,
                "eigenvalue": float(lam),
                "lo": float(a.eigenvalue_ci[k, 0]),
                "hi": float(a.eigenvalue_ci[k, 1]),
                "share": float(lam) / total if total > 0 else math.nan,
                "subspace_distance": float(a.subspace_distance[k])
                if k < len(a.names) - 1
                else math.nan,
            }
        )
    return rows


def active_lines(res) -> list[str]:
    a = res.active
    pct = round(100 * a.confidence)
    excl = ", ".join(f"{k} {v}" for k, v in res.excluded.items())
    lines = [
        f"{res.directory}: {res.model}, formulation {res.formulation!r}, rule {res.rule!r}",
        f"rows: {res.n_rows}, used {res.n_used} (excluded: {excl}); {a.n_boot} bootstrap "
        f"replicates, {pct}% percentile intervals",
        "active subspace, C = E[grad f grad f^T] in normalised inputs (Hz^2):",
        f"{'k':>3} {'eigenvalue':>11} {f'[{pct}% CI]':>23} {'share':>7} {'dist(W_k)':>10}",
    ]
    for r in eigen_rows(res):
        dist = _f(r["subspace_distance"], ".3f") if math.isfinite(r["subspace_distance"]) else ""
        lines.append(
            f"{r['k']:>3} {r['eigenvalue']:11.4e} [{r['lo']:10.4e}, {r['hi']:10.4e}] "
            f"{r['share']:7.4f} {dist:>10}"
        )
    lines.append(
        f"{'input':<10} {'scaling':<8} {'w1':>8} {f'[{pct}% CI]':>19} {'w2':>8}  "
        f"{'DGSM nu':>10} {'bound':>7} {'linear':>7}"
    )
    for r in input_rows(res):
        lines.append(
            f"{r['input']:<10} {r['scaling']:<8} {r['w1']:8.4f} [{r['w1_lo']:8.4f},"
            f"{r['w1_hi']:8.4f}] {_f(r['w2']):>8}  {r['dgsm_nu']:10.3e} "
            f"{_f(r['dgsm_bound']):>7} {r['linear_share']:7.4f}"
        )
    lines.append(
        f"sum of linear shares {float(np.sum(res.dgsm.linear_share)):.4f}; MLRF variance "
        f"{res.dgsm.output_variance:.4f} Hz^2 over the used rows"
    )
    return lines


def active_json(res, files: dict | None = None) -> dict:
    a = res.active
    return {
        "directory": res.directory,
        "model": res.model,
        "formulation": res.formulation,
        "rule": res.rule,
        "study_hash": res.study_hash,
        "n_rows": res.n_rows,
        "n_used": res.n_used,
        "excluded": res.excluded,
        "n_boot": a.n_boot,
        "confidence": a.confidence,
        "eigenvalues": eigen_rows(res),
        "inputs": {r.pop("input"): r for r in input_rows(res)},
        "w1": dict(zip(a.names, a.w1, strict=True)),
        "mlrf_variance_hz2": res.dgsm.output_variance,
        "files": files or {},
    }


def write_active(res, path: Path) -> list[Path]:
    """The per-input table at ``path`` and the eigenvalue table beside it (``*_eigen``)."""
    meta = result_metadata(res, "directory")
    path = Path(path)
    eig = path.with_name(path.stem + "_eigen" + path.suffix)
    return [write_rows(input_rows(res), path, meta), write_rows(eigen_rows(res), eig, meta)]


def active_png(res, path: Path, *, max_points: int = 20000) -> Path:
    """Sufficient-summary plot (MLRF against w1^T x) and the eigenvalues with their CIs."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    a = res.active
    fig, (ax, bx) = plt.subplots(
        1, 2, figsize=(10.0, 4.0), dpi=120, gridspec_kw={"width_ratios": [1.6, 1.0]}
    )
    n = a.mlrf_hz.size
    idx = (
        np.random.default_rng(0).choice(n, max_points, replace=False)
        if n > max_points
        else slice(None)
    )
    ax.scatter(
        a.summary_coordinate[idx], a.mlrf_hz[idx], s=2, alpha=0.3, color="#0077bb", rasterized=True
    )
    ax.set_xlabel("w1^T x (normalised inputs)")
    ax.set_ylabel("MLRF (Hz)")
    top = ", ".join(f"{nm} {w:+.2f}" for nm, w in zip(a.names, a.w1, strict=True) if abs(w) >= 0.05)
    ax.set_title(f"sufficient summary; w1: {top}", fontsize=9)
    k = np.arange(1, a.eigenvalues.size + 1)
    lam = np.maximum(a.eigenvalues, np.finfo(float).tiny)
    err = np.abs(np.vstack([lam - a.eigenvalue_ci[:, 0], a.eigenvalue_ci[:, 1] - lam]))
    bx.errorbar(k, lam, yerr=err, fmt="o", color="#cc3311", capsize=3)
    bx.set_yscale("log")
    bx.set_xticks(k)
    bx.set_xlabel("k")
    bx.set_ylabel("eigenvalue of C (Hz^2)")
    bx.set_title(f"eigenvalues, {round(100 * a.confidence)}% bootstrap CI", fontsize=9)
    bx.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    return save_figure(fig, path)


def mixed_comparison(kept, dropped) -> dict:
    """The active subspace's and DGSM's numbers with the mixed rows dropped, beside the
    default's (kept), per input: for the JSON and :func:`mixed_comparison_lines`."""
    return {
        "n_used": {"kept": kept.n_used, "dropped": dropped.n_used},
        "eigenvalue_share_1": {
            "kept": float(kept.active.eigenvalues[0] / kept.active.eigenvalues.sum()),
            "dropped": float(dropped.active.eigenvalues[0] / dropped.active.eigenvalues.sum()),
        },
        "inputs": {
            name: {
                key: {"kept": float(k_vals[j]), "dropped": float(d_vals[j])}
                for key, k_vals, d_vals in (
                    ("w1", kept.active.w1, dropped.active.w1),
                    ("dgsm_bound", kept.dgsm.bound, dropped.dgsm.bound),
                    ("linear_share", kept.dgsm.linear_share, dropped.dgsm.linear_share),
                )
            }
            for j, name in enumerate(kept.active.names)
        },
    }


def mixed_comparison_lines(kept, dropped) -> list[str]:
    """w1, DGSM bound and linear share of each input with the mixed rows kept and dropped."""
    c = mixed_comparison(kept, dropped)
    share = c["eigenvalue_share_1"]
    lines = [
        f"with the mixed rows dropped, conditional on status ok: {dropped.n_used} of "
        f"{kept.n_used} usable rows: "
        f"first eigenvalue's share {share['dropped']:.4f} (kept {share['kept']:.4f})",
        f"{'input':<10} {'w1 kept':>8} {'dropped':>8}  {'bound kept':>10} {'dropped':>8}  "
        f"{'linear kept':>11} {'dropped':>8}",
    ]
    for name, v in c["inputs"].items():
        lines.append(
            f"{name:<10} {v['w1']['kept']:8.4f} {v['w1']['dropped']:8.4f}  "
            f"{_f(v['dgsm_bound']['kept']):>10} {_f(v['dgsm_bound']['dropped']):>8}  "
            f"{v['linear_share']['kept']:11.4f} {v['linear_share']['dropped']:8.4f}"
        )
    return lines
