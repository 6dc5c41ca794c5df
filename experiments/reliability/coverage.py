"""Truth and coverage of the reliability methods: the numbers docs/analyses.md quotes.

    python experiments/reliability/coverage.py truth   # 4 x 10^6 MC designs, seeds 7-10
    python experiments/reliability/coverage.py study   # every method, seeds 100-139, 3 levels
    python experiments/reliability/coverage.py study --reverse  # a second process, 139 down
    python experiments/reliability/coverage.py ridge   # NAIS on analytic limit states, 100 seeds
    python experiments/reliability/coverage.py table   # TABLE.md from whatever has finished

Resumable: each seed's result is one JSON file under results/ (written atomically when that
seed finishes); a rerun skips the seeds already there, so the script can be stopped and
restarted, and `table` regenerates the tables from what exists. Run it niced: the study part
is a few minutes of solves per seed.

- truth: the default study's MLRF at 10^6 iid designs per seed (the `mc` stream of
  jaxvib.sampling, through the study's input map), hits below each threshold counted; pooled
  over seeds with a Wilson interval.
- study: `jaxvib.analysis.reliability.reliability` of the default study at the three
  thresholds with the CLI's default sample counts but no MC (its coverage comes from the
  truth's blocks of MC_N designs, each one replicate of the command's MC), one seed per file;
  a method covers where
  the pooled truth lies inside its 95 % interval (FORM-multi's Ditlevsen bounds are counted
  apart: they are bounds of the linearised union, not a confidence interval).
- ridge: NAIS on g = b - u1 - 0.15 u2^2 (d = 6, P = 1e-4, exact P by quadrature) and on the
  two separated half-spaces of tests/test_reliability_methods.py (d = 4, P = 1e-2, 1e-4,
  1e-6), with Silverman's bandwidth (widen 1) and the default widened one, on the same seeds.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path

import numpy as np
from scipy import integrate, optimize, special

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"
THRESHOLDS = (0.4254, 0.2257, 0.1698)  # the docs' thresholds (targets 1e-1, 1e-2, 1e-4)
TRUTH_SEEDS = (7, 8, 9, 10)
TRUTH_N = 10**6
MC_N = 20000  # the reliability command's default Monte-Carlo sample
STUDY_SEEDS = range(100, 140)
STUDY_BATCH = 8
RIDGE_SEEDS = range(0, 100)
RIDGE_K, RIDGE_D, RIDGE_P = 0.15, 6, 1e-4
TWO_DIM, TWO_GAP, TWO_LEVELS = 4, 0.3, (1e-2, 1e-4, 1e-6)
WIDENS = (1.0, None)  # Silverman's bandwidth, and NAIS's default


def _write(path: Path, obj) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(obj, indent=1))
    os.replace(tmp, path)


def _read(folder: Path) -> list[dict]:
    """Every finished seed file of a part, checked for the keys the tables use."""
    out = []
    for p in sorted(folder.glob("seed-*.json")):
        obj = json.loads(p.read_text())
        if "seed" not in obj:
            raise ValueError(f"{p}: no 'seed' key; not a result of this script")
        out.append(obj)
    return out


def run_truth(reverse: bool = False) -> None:
    """Per seed, the hits in each block of MC_N designs: pooled they are the truth, and each
    block is one replicate of the reliability command's Monte Carlo (n = MC_N), so the Wilson
    interval's coverage costs no further solves."""
    from jaxvib.analysis.reliability.transform import NatafTransform
    from jaxvib.evaluate import BatchEvaluator
    from jaxvib.sampling import unit_samples
    from jaxvib.status import usable
    from jaxvib.study import default_study

    study = default_study()
    # the reliability command's MC map u -> x, without gradients (half the cost)
    transform = NatafTransform.from_study(study)
    evaluator = BatchEvaluator(study.replace(gradients=False), batch_size=1024)
    d = len(transform.names)
    for seed in reversed(TRUTH_SEEDS) if reverse else TRUTH_SEEDS:
        path = RESULTS / "truth" / f"seed-{seed:04d}.json"
        if path.exists():
            continue
        blocks = []
        for lo in range(0, TRUTH_N, MC_N):
            u = special.ndtri(unit_samples("mc", d, seed, lo, lo + MC_N, TRUTH_N))
            x = transform.x_of_u(u)
            out = evaluator({n: x[:, j] for j, n in enumerate(transform.names)})
            mlrf = np.asarray(out["mlrf_hz"], dtype=np.float64)
            v = mlrf[usable(out["status"]) & np.isfinite(mlrf)]
            blocks.append([int(v.size)] + [int(np.count_nonzero(v < f)) for f in THRESHOLDS])
        b = np.array(blocks)
        hits = {f"{f}": int(b[:, 1 + i].sum()) for i, f in enumerate(THRESHOLDS)}
        _write(path, {"seed": seed, "n": TRUTH_N, "n_ok": int(b[:, 0].sum()),
                      "hits_below": hits, "block": MC_N, "blocks": blocks})  # fmt: skip
        print(f"truth seed {seed}: {hits} of {b[:, 0].sum()}", flush=True)


def _interval(m) -> list[float]:
    return [float(m.ci[0]), float(m.ci[1])]


def _methods(r) -> dict:
    """One threshold row's methods: p, interval (or bounds), converged, calls."""
    out = {}
    if r.mc is not None:
        out["MC"] = {"p": r.mc.p, "ci": _interval(r.mc), "calls": r.mc.solver_calls}
    out["FORM"] = {"p": r.form.p, "converged": r.form.converged, "calls": r.form.solver_calls}
    if r.importance is not None:
        out["IS"] = {"p": r.importance.p, "ci": _interval(r.importance),
                     "calls": r.importance.solver_calls}  # fmt: skip
    mf = r.multi_form
    out["FORM-multi"] = {"p": mf.p, "bounds": list(mf.bounds), "converged": bool(mf.points),
                         "calls": mf.solver_calls}  # fmt: skip
    out["SORM"] = {"p": r.sorm_series, "converged": bool(r.sorm), "calls": r.sorm_calls}
    for m in (r.subset, r.nais):
        if m is not None:
            out[m.method] = {"p": m.p, "ci": _interval(m), "converged": m.converged,
                             "calls": m.solver_calls}  # fmt: skip
    return out


def run_study(reverse: bool = False, seeds: range = STUDY_SEEDS) -> None:
    from jaxvib.analysis.reliability import reliability
    from jaxvib.analysis.reliability.problem import ReliabilityProblem
    from jaxvib.study import default_study

    # FORM evaluates one point per trial, padded to the evaluator's batch: a batch of 8 makes
    # its ~1000 calls per seed cheap (the samplers' 1000-point levels run as 8-point chunks)
    prob = ReliabilityProblem(default_study(), batch_size=STUDY_BATCH)
    for seed in reversed(seeds) if reverse else seeds:
        path = RESULTS / "study" / f"seed-{seed:04d}.json"
        if path.exists():
            continue
        res = reliability(prob.study, thresholds=THRESHOLDS, n_mc=0, seed=seed, problem=prob)
        rows = {f"{r.threshold}": _methods(r) for r in res.rows}
        _write(path, {"seed": seed, "thresholds": rows, "warnings": list(res.warnings)})
        print(f"study seed {seed} done", flush=True)


def ridge_truth() -> tuple[float, float]:
    """(b, exact P) of P(u1 + k u2^2 >= b) = E[Phi(k u2^2 - b)] = RIDGE_P."""

    def p_of(b):
        def f(t):
            return math.exp(-t * t / 2) / math.sqrt(2 * math.pi) * special.ndtr(RIDGE_K * t * t - b)

        return integrate.quad(f, -np.inf, np.inf, epsabs=0.0, epsrel=1e-12)[0]

    b = optimize.brentq(lambda b: p_of(b) - RIDGE_P, 0.0, 10.0, xtol=1e-14)
    return b, p_of(b)


def _two_regions(p):
    def union(b):
        q1, q2 = special.ndtr(-b), special.ndtr(-(b + TWO_GAP))
        return q1 + q2 - q1 * q2

    b1 = optimize.brentq(lambda b: union(b) - p, 0.0, 10.0, xtol=1e-14)
    b2 = b1 + TWO_GAP
    return (lambda u: np.minimum(b1 - u[:, 0], b2 - u[:, 1])), union(b1)


def run_ridge() -> None:
    from jaxvib.estimators.reliability.nais import WIDEN, nais

    b, exact = ridge_truth()
    cases = {"ridge": (lambda u: b - u[:, 0] - RIDGE_K * u[:, 1] ** 2, RIDGE_D, exact)}
    for p in TWO_LEVELS:
        g, ex = _two_regions(p)
        cases[f"two-regions {p:.0e}"] = (g, TWO_DIM, ex)
    for seed in RIDGE_SEEDS:
        path = RESULTS / "ridge" / f"seed-{seed:04d}.json"
        if path.exists():
            continue
        out = {"seed": seed, "default_widen": WIDEN, "cases": {}}
        for name, (g, d, ex) in cases.items():
            for w in WIDENS:
                r = nais(g, d, seed=seed, widen=WIDEN if w is None else w)
                key = f"{name} widen {WIDEN if w is None else w:g}"
                out["cases"][key] = {"exact": ex, "p": r.p, "ci": _interval(r)}
        _write(path, out)
    print(f"ridge: {len(RIDGE_SEEDS)} seeds", flush=True)


def _wilson(k, n, z=1.959963984540054):
    c = k / n
    den = 1 + z * z / n
    mid = (c + z * z / (2 * n)) / den
    half = z * math.sqrt(c * (1 - c) / n + z * z / (4 * n * n)) / den
    return mid - half, mid + half


def truth_table(truth: list[dict]) -> tuple[dict, list[str]]:
    n = sum(t["n_ok"] for t in truth)
    lines = [
        f"Truth: {n} Monte-Carlo designs pooled over seeds "
        f"{', '.join(str(t['seed']) for t in truth)} ({TRUTH_N} each), Wilson 95 % intervals.",
        "",
        "| F (Hz) | hits per seed | pooled P | 95 % CI |",
        "|---:|---|---:|---|",
    ]
    out = {}
    for f in THRESHOLDS:
        hits = [t["hits_below"][f"{f}"] for t in truth]
        k = sum(hits)
        lo, hi = _wilson(k, n)
        out[f"{f}"] = (k / n, lo, hi)
        lines.append(f"| {f} | {', '.join(map(str, hits))} | {k / n:.4e} | [{lo:.4e}, {hi:.4e}] |")
    return out, lines


def mc_table(truth: list[dict], pooled: dict) -> list[str]:
    """The command's MC (n = MC_N, Wilson) replicated by the truth's blocks."""
    blocks = np.array([b for t in truth for b in t["blocks"]])
    lines = [
        "",
        f"MC with n = {MC_N} (the command's default), Wilson 95 % interval: {len(blocks)} "
        "disjoint blocks of the truth's designs, each one replicate (the pooled truth includes "
        "the block itself, 1/" + f"{len(blocks)} of it).",
        "",
        "| F (Hz) | covered | ratio | blocks with 0 hits |",
        "|---:|---:|---:|---:|",
    ]
    for i, f in enumerate(THRESHOLDS):
        p_true = pooled[f"{f}"][0]
        k, n = blocks[:, 1 + i], blocks[:, 0]
        cov = sum(
            lo <= p_true <= hi for lo, hi in (_wilson(a, b) for a, b in zip(k, n, strict=True))
        )
        ratio = np.mean(k / n) / p_true
        lines.append(f"| {f} | {cov}/{len(blocks)} | {ratio:.3f} | {int(np.sum(k == 0))} |")
    return lines


def study_table(study: list[dict], truth: dict) -> list[str]:
    lines = [
        "",
        f"Coverage over {len(study)} seeds ({', '.join(str(s['seed']) for s in study)}) of "
        "`reliability` with the CLI's default counts: how often the pooled truth lies in the "
        "method's 95 % interval (FORM-multi: in its Ditlevsen bounds, which are no confidence "
        "interval); ratio = mean P / truth over the seeds where the method converged (+- its "
        "standard error over them); failed = seeds where it did not converge.",
        "",
        "| F (Hz) | method | covered | ratio | failed | mean calls |",
        "|---:|---|---:|---:|---:|---:|",
    ]
    for f in THRESHOLDS:
        p_true = truth[f"{f}"][0]
        methods = study[0]["thresholds"][f"{f}"].keys()
        for name in methods:
            runs = [s["thresholds"][f"{f}"][name] for s in study]
            ok = [r for r in runs if r.get("converged", True) and _finite(r["p"])]
            ratio = np.array([r["p"] / p_true for r in ok])
            se = ratio.std(ddof=1) / math.sqrt(ratio.size) if ratio.size > 1 else math.nan
            box = "ci" if "ci" in runs[0] else "bounds" if "bounds" in runs[0] else None
            cov = (f"{sum(_inside(r[box], p_true) for r in runs)}/{len(runs)}"
                   if box else "no interval")  # fmt: skip
            if box == "bounds":
                cov += " (bounds)"
            mean = f"{ratio.mean():.3f} +- {se:.3f}" if ratio.size else "n/a (none converged)"
            lines.append(
                f"| {f} | {name} | {cov} | {mean} | "
                f"{len(runs) - len(ok)} | {np.mean([r['calls'] for r in runs]):.0f} |"
            )
    return lines


def summary_table(truth: list[dict], pooled: dict, study: list[dict]) -> list[str]:
    """One row per method, one column per level: covered / runs, mean ratio (docs quote it)."""
    blocks = np.array([b for t in truth for b in t["blocks"]])
    head = " | ".join(f"F = {f} Hz" for f in THRESHOLDS)
    lines = ["", f"| method | {head} |", "|---|" + "---|" * len(THRESHOLDS)]
    cells = []
    for i, f in enumerate(THRESHOLDS):
        p_true = pooled[f"{f}"][0]
        k, n = blocks[:, 1 + i], blocks[:, 0]
        cov = sum(
            lo <= p_true <= hi for lo, hi in (_wilson(a, b) for a, b in zip(k, n, strict=True))
        )
        cells.append(f"{cov}/{len(blocks)}, ratio {np.mean(k / n) / p_true:.2f}")
    lines.append(f"| MC, n = {MC_N} | {' | '.join(cells)} |")
    for name in study[0]["thresholds"][f"{THRESHOLDS[0]}"]:
        cells = []
        for f in THRESHOLDS:
            p_true = pooled[f"{f}"][0]
            runs = [s["thresholds"][f"{f}"][name] for s in study]
            ok = [r["p"] / p_true for r in runs if r.get("converged", True) and _finite(r["p"])]
            box = "ci" if "ci" in runs[0] else "bounds" if "bounds" in runs[0] else None
            cov = f"{sum(_inside(r[box], p_true) for r in runs)}/{len(runs)}, " if box else ""
            fail = f", {len(runs) - len(ok)} failed" if len(ok) < len(runs) else ""
            ratio = f"ratio {np.mean(ok):.2f}" if ok else "no result"
            cells.append(cov + ratio + fail)
        label = {"FORM-multi": "FORM-multi (Ditlevsen bounds)", "FORM": "FORM (no interval)",
                 "SORM": "SORM (no interval)"}.get(name, name)  # fmt: skip
        lines.append(f"| {label} | {' | '.join(cells)} |")
    return lines


def _finite(x) -> bool:
    return x is not None and math.isfinite(x)


def _inside(box, p) -> bool:
    return _finite(box[0]) and _finite(box[1]) and box[0] <= p <= box[1]


def ridge_table(ridge: list[dict]) -> list[str]:
    lines = [
        "",
        f"NAIS on analytic limit states over {len(ridge)} seeds: coverage of the exact P by the "
        "95 % interval, and mean P / exact; widen = the kernel variances over Silverman's.",
        "",
        "| case | covered | ratio |",
        "|---|---:|---:|",
    ]
    for key in ridge[0]["cases"]:
        runs = [r["cases"][key] for r in ridge]
        cov = sum(_inside(r["ci"], r["exact"]) for r in runs)
        first50 = sum(_inside(r["ci"], r["exact"]) for r in runs[:50])
        ratio = np.mean([r["p"] / r["exact"] for r in runs])
        lines.append(f"| {key} | {cov}/{len(runs)} (first 50: {first50}/50) | {ratio:.3f} |")
    return lines


def make_table() -> None:
    lines = ["# Reliability: truth and coverage", "", "Regenerated by `coverage.py table`.", ""]
    truth = _read(RESULTS / "truth")
    if truth:
        t, tl = truth_table(truth)
        lines += tl + mc_table(truth, t)
        study = _read(RESULTS / "study")
        if study:
            lines += summary_table(truth, t, study) + study_table(study, t)
    ridge = _read(RESULTS / "ridge")
    if ridge:
        lines += ridge_table(ridge)
    (HERE / "TABLE.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("part", choices=("truth", "study", "ridge", "table", "all"))
    parser.add_argument(
        "--reverse", action="store_true", help="truth, study: last seed first (a second process)"
    )
    parser.add_argument("--seeds", help="study: a range of seeds A:B (more processes)")
    args = parser.parse_args(argv)
    seeds = STUDY_SEEDS
    if args.seeds:
        lo, hi = (int(v) for v in args.seeds.split(":"))
        seeds = range(lo, hi)
    if args.part in ("truth", "all"):
        run_truth(args.reverse)
    if args.part in ("ridge", "all"):
        run_ridge()
    if args.part in ("study", "all"):
        run_study(args.reverse, seeds)
    make_table()
    return 0


if __name__ == "__main__":
    sys.exit(main())
