"""The JSON object ``jaxvib reliability --json`` prints: every method of every threshold, the
failure regions and design points (numpy values as the CLI's strict JSON writes them)."""

from __future__ import annotations

from jaxvib.report.reliability.tables import SORM_LIMITS, recommended_name


def reliability_json(res, files: dict | None = None) -> dict:
    """The JSON object `jaxvib reliability --json` prints."""
    return {
        "model": res.model,
        "formulation": res.formulation,
        "rule": res.rule,
        "study": res.study_source,
        "study_hash": res.study_hash,
        "inputs": list(res.names),
        "correlated": res.correlated,
        "n_mc": res.n_mc,
        "n_is": res.n_is,
        "n_select": res.n_select,
        "seed": res.seed,
        "solver_calls": res.solver_calls,
        "selection_calls": res.selection_calls,
        "thresholds": [_threshold_json(r, res.names) for r in res.rows],
        "warnings": list(res.warnings),
        "files": files or {},
    }


def _threshold_json(r, names) -> dict:
    """Every method of one threshold row: FORM, MC and IS where run, then the region-finding
    ones (:func:`_rare_json`) and the row's warnings."""
    f = r.form
    item = {
        "threshold_hz": r.threshold,
        "direction": r.direction,
        "target_p": r.target,
        "chosen_by": r.chosen_by,
        "form": {
            "beta": f.beta,
            "p": f.p,
            "converged": f.converged,
            "message": f.message,
            "iterations": f.iterations,
            "solver_calls": f.solver_calls,
            "u_star": f.u_star,
            "x_star": r.x_star,
            "alpha": dict(zip(names, f.alpha, strict=True)),
            "importance": dict(zip(names, f.importance, strict=True)),
        },
    }
    if r.mc is not None:
        item["mc"] = _mc_json(r.mc)
    if r.importance is not None:
        item["is"] = _is_json(r.importance)
    item.update(_rare_json(r, names))
    item["warnings"] = list(r.warnings)
    return item


def _mc_json(m) -> dict:
    """Monte Carlo's estimate with its Wilson interval."""
    return {
        "p": m.p,
        "ci": list(m.ci),
        "count": m.count,
        "n_ok": m.n_ok,
        "n_failed": m.n_failed,
        "conditional": m.conditional,
        "solver_calls": m.solver_calls,
        "confidence": m.confidence,
        "interval": "wilson",
    }


def _is_json(s) -> dict:
    """Importance sampling's estimate at FORM's design point."""
    return {
        "p": s.p,
        "se": s.se,
        "ci": list(s.ci),
        "cov": s.cov,
        "n_ok": s.n_ok,
        "n_failed": s.n_failed,
        "n_hits": s.n_hits,
        "solver_calls": s.solver_calls,
        "confidence": s.confidence,
    }


def _regions_json(m, xs) -> list[dict]:
    return [{**reg.row(), "x": x} for reg, x in zip(m.regions, xs, strict=True)]


def _sampler_json(m, xs) -> dict:
    out = {
        "p": m.p,
        "ci": list(m.ci),
        "cov": m.cov,
        "levels": list(m.levels),
        "solver_calls": m.solver_calls,
        "n_failed": m.n_failed,
        "converged": m.converged,
        "confidence": m.confidence,
        "regions_found": m.regions_found,
        "regions": _regions_json(m, xs) if xs else [{**reg.row()} for reg in m.regions],
        "warnings": list(m.warnings),
    }
    if hasattr(m, "ci_bound"):
        out |= {"cov_bound": m.cov_bound, "ci_bound": list(m.ci_bound), "sampler": m.sampler}
        out["acceptance"] = list(m.acceptance)
    else:
        out |= {"se": m.se, "ess": m.ess, "n_final": m.n_final, "n_hits": m.n_hits}
    return out


def _rare_json(r, names) -> dict:
    """The region-finding methods of one threshold row."""
    out: dict = {"form_warnings": list(r.form.warnings)}
    best = r.nais or r.subset
    out["recommended"] = recommended_name(r)
    for key, m in (("subset", r.subset), ("nais", r.nais)):
        if m is not None:
            out[key] = _sampler_json(m, r.regions_x if m is best else ())
    mf = r.multi_form
    if mf is not None:
        out["form_multi"] = {
            "p": mf.p,
            "ditlevsen_bounds": list(mf.bounds),  # of the linearised union: no interval
            "simple_bounds": list(mf.simple_bounds),
            "regions_found": mf.regions_found,
            "starts": mf.starts,
            "failed_starts": list(mf.failed_starts),
            "solver_calls": mf.solver_calls,
            "correlation": mf.correlation,
            "points": [
                {
                    "beta": pt.beta,
                    "p": pt.p,
                    "u_star": pt.u_star,
                    "x_star": x,
                    "alpha": dict(zip(names, pt.alpha, strict=True)),
                    "iterations": pt.iterations,
                    "solver_calls": pt.solver_calls,
                }
                for pt, x in zip(mf.points, r.design_points_x, strict=True)
            ],
            "warnings": list(mf.warnings),
        }
    if r.sorm_skipped:
        out["sorm"] = {"p_series": None, "skipped": r.sorm_skipped, "points": []}
    if r.sorm:
        out["sorm"] = {
            "limits": SORM_LIMITS,
            "p_series": r.sorm_series,
            "solver_calls": r.sorm_calls,
            "points": [
                {
                    "beta": x.beta,
                    "p_form": x.p_form,
                    "p_breitung": x.p_breitung,
                    "p_tvedt": x.p_tvedt,
                    "curvatures": x.curvatures,
                    "warnings": list(x.warnings),
                }
                for x in r.sorm
            ],
        }
    if r.importance is not None:
        out["is_warnings"] = list(r.importance.warnings)
    return out
