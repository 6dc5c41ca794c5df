"""Reliability report: the comparison table of every method (MC, FORM, IS, multi-start FORM,
SORM, subset simulation, NAIS), the failure regions, importance factors, the Parquet/CSV
tables and the exceedance-probability figure (its JSON:
:mod:`jaxvib.report.reliability.to_json`)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from jaxvib.report.figure import save_figure
from jaxvib.report.table_file import result_metadata, write_rows

SYMBOL = {"below": "<", "above": ">"}


NAN2 = (math.nan, math.nan)
BOUNDS_KIND = "ditlevsen"  # FORM-multi's bounds: of the linearised union, no confidence interval
SORM_LIMITS = (
    "SORM is asymptotic in beta (Breitung; Tvedt beside it) from the curvatures at each design "
    "point, joined to second order: no interval, and it misses what the design points miss"
)


def _row(base, method, p, ci=NAN2, beta=math.nan, calls=0, failed=0, converged=True,
         regions=math.nan, recommended=False, bounds=NAN2, note="") -> dict:  # fmt: skip
    return {
        **base,
        "method": method,
        "p": p,
        "ci_lo": ci[0],
        "ci_hi": ci[1],
        "bounds_lo": bounds[0],
        "bounds_hi": bounds[1],
        "bounds_kind": BOUNDS_KIND if math.isfinite(bounds[0]) else "",
        "note": note,
        "beta": beta,
        "solver_calls": int(calls),
        "n_failed": int(failed),
        "converged": bool(converged),
        "regions_found": regions,
        "recommended": recommended,
    }


def method_entries(r) -> list[dict]:
    """The methods of one threshold row, in the order the table prints them."""
    base: dict = {}
    out = []
    if r.mc is not None:
        m = r.mc
        out.append(_row(base, "MC", m.p, m.ci, calls=m.solver_calls, failed=m.n_failed))
    f = r.form
    out.append(_row(base, "FORM", f.p, beta=f.beta, calls=f.solver_calls,
                    converged=f.converged, regions=1,
                    note="" if f.converged else f.message))  # fmt: skip
    if r.importance is not None:
        s = r.importance
        out.append(_row(base, "IS", s.p, s.ci, calls=s.solver_calls, failed=s.n_failed,
                        regions=1))  # fmt: skip
    if r.multi_form is not None:
        mf = r.multi_form
        beta = mf.points[0].beta if mf.points else math.nan
        note = "" if mf.points else f"all {mf.starts} starts failed"
        out.append(_row(base, "FORM-multi", mf.p, beta=beta, calls=mf.solver_calls,
                        converged=bool(mf.points), regions=mf.regions_found,
                        bounds=mf.bounds, note=note))  # fmt: skip
    if r.sorm:
        beta = r.sorm[0].beta
        out.append(_row(base, "SORM", r.sorm_series, beta=beta, calls=r.sorm_calls,
                        converged=all(math.isfinite(x.p_breitung) for x in r.sorm),
                        regions=len(r.sorm)))  # fmt: skip
    elif r.sorm_skipped:
        out.append(_row(base, "SORM", math.nan, converged=False,
                        note=f"not computed: {r.sorm_skipped}"))  # fmt: skip
    rec = r.recommended
    for name, m in (("subset", r.subset), ("NAIS", r.nais)):
        if m is not None:
            out.append(_row(base, name, m.p, m.ci, calls=m.solver_calls, failed=m.n_failed,
                            converged=m.converged, regions=m.regions_found,
                            recommended=m is rec))  # fmt: skip
    return out


def recommended_name(r) -> str | None:
    """The recommended method's name at one threshold row (None where it has none)."""
    rec = r.recommended
    return None if rec is None else getattr(rec, "method", "mc")


def method_rows(res) -> list[dict]:
    """One flat row per (threshold, method): the table written to Parquet/CSV. ``ci_lo``,
    ``ci_hi`` are confidence intervals only; FORM-multi's Ditlevsen series bounds (of the union
    of the linearised regions, no interval: they hold P's approximation, not P) are in
    ``bounds_lo``, ``bounds_hi`` (``bounds_kind`` "ditlevsen"). ``note`` says why a method
    failed or was not computed (its row stays). SORM is Breitung's, the union of its design
    points to second order."""
    rows = []
    for k, r in enumerate(res.rows):
        base = {
            "threshold_id": k,
            "threshold_hz": r.threshold,
            "direction": r.direction,
            "target_p": r.target if r.target is not None else math.nan,
            "chosen_by": r.chosen_by,
        }
        rows.extend({**base, **e} for e in method_entries(r))
    return rows


def region_rows(res) -> list[dict]:
    """One row per (threshold, region of the recommended sampler): share, beta_min, x."""
    out = []
    for k, r in enumerate(res.rows):
        best = r.nais or r.subset
        if best is None:
            continue
        for i, (reg, x) in enumerate(zip(best.regions, r.regions_x, strict=True)):
            out.append({"threshold_id": k, "method": best.method, "region": i, **reg.row(), **x})
    return out


def importance_rows(res) -> list[dict]:
    """One row per (threshold, input): alpha_i, alpha_i^2, u*_i and the design point x*_i."""
    out = []
    for k, r in enumerate(res.rows):
        for j, name in enumerate(res.names):
            out.append(
                {
                    "threshold_id": k,
                    "threshold_hz": r.threshold,
                    "input": name,
                    "alpha": float(r.form.alpha[j]),
                    "importance": float(r.form.importance[j]),
                    "u_star": float(r.form.u_star[j]),
                    "x_star": r.x_star[name],
                }
            )
    return out


def _fmt_p(p: float) -> str:
    return f"{p:.3e}" if math.isfinite(p) else "n/a"


def _ci(ci) -> str:
    return f"[{_fmt_p(ci[0])}, {_fmt_p(ci[1])}]" if math.isfinite(ci[0]) else ""


def _x_text(x: dict) -> str:
    return ", ".join(f"{n} {v:.4g}" for n, v in x.items())


PAD = " " * 18  # the notes under a threshold's methods start below the method column


def reliability_lines(res) -> list[str]:
    """The readable table `jaxvib reliability` prints: a header, then per threshold its
    methods and the notes under them, then the solver calls and warnings in all."""
    dep = "Gaussian copula (Nataf)" if res.correlated else "independent"
    lines = [
        f"{res.model}, formulation {res.formulation!r}, rule {res.rule!r}; "
        f"{len(res.names)} inputs ({', '.join(res.names)}), {dep}",
        f"{'F (Hz)':>9} {'target':>7}  {'method':<11} {'P':>10} {'95% CI':>23} "
        f"{'Ditlevsen bounds':>23} {'beta':>7} {'calls':>6} {'regions':>7}",
    ]
    for r in res.rows:
        lines += _method_lines(r)
        lines += _threshold_notes(r, res.names)
    return lines + _totals_lines(res)


def _method_lines(r) -> list[str]:
    """One line per method of threshold row ``r``; the threshold and target on the first."""
    target = f"{r.target:.0e}" if r.target is not None else "-"
    head = f"{r.threshold:9.4f} {target:>7}"
    lines = []
    for i, e in enumerate(method_entries(r)):
        name = e["method"] + (" *" if e["recommended"] else "")
        note = "" if e["converged"] else f" (failed: {e['note'] or 'not converged'})"
        beta = f"{e['beta']:7.3f}" if math.isfinite(e["beta"]) else ""
        reg = f"{e['regions_found']:.0f}" if math.isfinite(e["regions_found"]) else ""
        lines.append(
            f"{head if i == 0 else ' ' * len(head)}  {name:<11} {_fmt_p(e['p']):>10} "
            f"{_ci((e['ci_lo'], e['ci_hi'])):>23} {_ci((e['bounds_lo'], e['bounds_hi'])):>23} "
            f"{beta:>7} {e['solver_calls']:>6} "
            f"{reg:>7}{note}"
        )
    return lines


def _threshold_notes(r, names) -> list[str]:
    """The notes under threshold row ``r``'s methods: the event and how F was chosen, the
    failure regions, the design points, FORM's importance factors, each method's limits and
    warnings, the rows left out."""
    how = r.chosen_by
    if how == "mc-quantile":
        how = "the independent selection sample's quantile"
    lines = [f"{PAD}P(MLRF {SYMBOL[r.direction]} {r.threshold:.4f} Hz); threshold from {how}"]
    lines += _region_lines(r) + _design_point_lines(r)
    ranked = sorted(zip(names, r.form.importance, strict=True), key=lambda t: -t[1])
    shown = ", ".join(f"{n} {a:.3f}" for n, a in ranked if a >= 0.0005)
    lines.append(f"{PAD}FORM importance alpha^2: {shown}")
    if r.importance is not None:
        lines.append(f"{PAD}FORM and IS: {r.form.warnings[0]}")
    if r.sorm:
        lines.append(f"{PAD}{SORM_LIMITS}")
    lines += [f"{PAD}warning: {w}" for w in r.warnings]
    failed = [f"{e['method']} {e['n_failed']}" for e in method_entries(r) if e["n_failed"]]
    if failed:
        lines.append(f"{PAD}rows not usable (not ok or mixed), left out: {', '.join(failed)}")
    if r.mc is not None and r.mc.conditional:
        lines.append(f"{PAD}MC P {r.mc.conditional}")
    return lines


def _region_lines(r) -> list[str]:
    """The recommended method, and the failure regions the region-finding sampler found."""
    best = r.nais or r.subset
    if best is None:
        return []
    rec = recommended_name(r)
    why = "" if rec == best.method else f" ({best.method} did not converge)"
    lines = [
        f"{PAD}* recommended: {rec}{why}; {best.method} found {best.regions_found} "
        f"failure region{'s' if best.regions_found != 1 else ''}:"
    ]
    for i, (reg, x) in enumerate(zip(best.regions, r.regions_x, strict=True)):
        lines.append(
            f"{PAD}  {i + 1}. {reg.share:6.1%} of P, nearest sampled point at "
            f"|u| {reg.beta_min:.2f}: {_x_text(x)}"
        )
    return lines


def _design_point_lines(r) -> list[str]:
    """Each design point of multi-start FORM, with its SORM probabilities where computed."""
    if r.multi_form is None or not r.multi_form.points:
        return []
    lines = []
    for i, (pt, x) in enumerate(zip(r.multi_form.points, r.design_points_x, strict=True)):
        sorm = (f", SORM {_fmt_p(r.sorm[i].p_breitung)} (Tvedt {_fmt_p(r.sorm[i].p_tvedt)})"
                if i < len(r.sorm) else "")  # fmt: skip
        lines.append(f"{PAD}design point {i + 1}: beta {pt.beta:.3f}, P {_fmt_p(pt.p)}{sorm}: "
                     f"{_x_text(x)}")  # fmt: skip
    return lines


def _totals_lines(res) -> list[str]:
    """The solver calls of the whole command and the number of warnings."""
    selection = (
        f", {res.selection_calls} choosing thresholds (a selection sample of "
        f"{res.n_select} apart from the MC estimate, or inverse FORM)"
        if res.selection_calls
        else ""
    )
    n_warn = len(res.warnings)
    return [
        f"solver calls: {res.solver_calls} in all (MC {res.n_mc} shared by every threshold"
        f"{selection}); MC seed {res.seed}",
        f"warnings: {n_warn}" + (" (above, at their thresholds)" if n_warn else ""),
    ]


def write_reliability(res, path: Path) -> list[Path]:
    """The method table at ``path``, the importance factors beside it (``*_alpha``) and the
    recommended sampler's failure regions (``*_regions``)."""
    meta = result_metadata(res, "seed")
    path = Path(path)
    alpha = path.with_name(path.stem + "_alpha" + path.suffix)
    regions = path.with_name(path.stem + "_regions" + path.suffix)
    out = [write_rows(method_rows(res), path, meta), write_rows(importance_rows(res), alpha, meta)]
    rows = region_rows(res)
    if rows:
        out.append(write_rows(rows, regions, meta))
    return out


def reliability_png(res, path: Path) -> Path:
    """P(MLRF < F) (or > F) against F: the MC curve, FORM and IS with their intervals."""
    from jaxvib.report.figure import pyplot

    fig, ax = pyplot().subplots(figsize=(6.4, 4.2), dpi=120)
    direction = res.rows[0].direction if res.rows else "below"
    v = res.mc_values
    if v.size:
        p = np.arange(1, v.size + 1) / v.size
        x, y = (v, p) if direction == "below" else (v[::-1], p)
        ax.step(x, y, where="post", color="#999999", lw=1.0, label=f"MC ({v.size} ok)")
    for k, r in enumerate(res.rows):
        _plot_threshold(ax, r, labelled=k == 0)
    ax.set_yscale("log")
    ax.set_xlabel("threshold F (Hz)")
    ax.set_ylabel(f"P(MLRF {SYMBOL[direction]} F)")
    ax.set_title(f"{res.model} ({res.formulation}): P by each method")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path)


def _plot_threshold(ax, r, *, labelled: bool) -> None:
    """Each method's P at threshold row ``r``'s F, the samplers' with their intervals;
    ``labelled`` (the first row) names them in the legend."""

    def with_ci(m, fmt: str, colour: str, label: str, **style) -> None:
        ax.errorbar(r.threshold, m.p, yerr=[[m.p - m.ci[0]], [m.ci[1] - m.p]], fmt=fmt,
                    color=colour, capsize=3, label=label if labelled else None,
                    **style)  # fmt: skip

    ax.plot(r.threshold, r.form.p, "s", color="#cc3311", label="FORM" if labelled else None)
    if r.importance is not None and r.importance.p > 0:
        with_ci(r.importance, "o", "#0077bb", "IS (95% CI)")
    for m, mark, colour in ((r.subset, "D", "#009988"), (r.nais, "v", "#ee7733")):
        if m is not None and m.p > 0 and math.isfinite(m.ci[0]):
            with_ci(m, mark, colour, f"{m.method} (95% CI)")
    if r.multi_form is not None and r.multi_form.points:
        ax.plot(r.threshold, r.multi_form.p, "x", color="#aa3377",
                label="FORM, all design points" if labelled else None)  # fmt: skip
    if r.mc is not None and r.mc.p > 0:
        with_ci(r.mc, "^", "#444444", "MC (Wilson 95%)", mfc="none")
