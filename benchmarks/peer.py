"""The peer: the default study's job as an expert would write it without JAX or the engine.

Run:  python benchmarks/peer.py [--n 16384] [--out runs/peer.parquet] [--check 2048] [--json]

What it does, in numpy and pandas only (``startup.py`` times it as a whole process beside
``jaxvib run``; ``--check`` is the only part that imports JAX):

- the same designs: the study's own samples (``Study.sample_inputs``, global ids 0..n-1) and
  its mapping of each input to the parameters it sets (tied springs, shifted blocks);
- the same model: M and K from the model's own tables of energies as weighted squares
  (``model.forms``: E = sum_s w_s (c_s . q)^2 / 2, so M, K = C^T diag(w) C), assembled by
  batched numpy products; its energy tables are read, not retyped, so the peer cannot
  differ from the engine by a transcription slip;
- batched ``numpy.linalg.eigh`` of the reduced A = D^-1/2 K D^-1/2 (a diagonal M, as the
  default ``absolute`` formulation's) or L^-1 K L^-T (Cholesky), chunks of ``--chunk``
  designs;
- the study's own compliance rule (``compliance:DOF``): the mode with the largest fraction of
  the DOF's static compliance x_jd^2 / lambda_j, modes within 1e-6 in frequency summed as
  one, ``mixed`` unless it leads the runner-up by the rule's factor and holds the
  rule's least energy share in the DOF, ``unstable`` where an eigenvalue is not
  resolved above round-off (10 n eps lambda_max);
- analytic gradients of the selected frequency, d lambda = x^T (dK - lambda dM) x with dK and
  dM exact (the tables are linear in each input's parameters), at the selected mode only;
  where the selected eigenvalue is repeated (a cluster within 1e-6), the mean over the
  cluster of x_i^T (dK - lambda_i dM) x_i (the cluster mean's gradient, basis-invariant), as
  the engine defines it;
- one pandas Parquet file (sample_id, inputs, mlrf_hz, mlrf_mode (0-based, -1 if none),
  status, mlrf_dominance, f1..f6_hz, grad_<input>).

``--check K`` evaluates the first K designs with the engine's batch evaluator (default
rule, gradients on) and prints the rows whose mode or status differ and the largest relative
differences of frequencies, MLRF, dominance and gradients: the peer is only a fair peer if
it does the same job.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

T0 = time.perf_counter()  # the imports below are part of what a user waits for

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

import jaxvib  # noqa: E402  (the study, its samples and the model's tables; no JAX)

N_FREQ = 6
CLUSTER_RTOL = 1e-6  # modes closer than this in frequency are one (repeated) eigenvalue


class Tables:
    """One energy's squares as numpy index tables. Square s has the form c_s . q with
    coefficients c_si = sign * v[slot] (v = (0, 1, parameters...) of each design) and the
    weight w_s = v[weight]; only its few nonzero terms are stored, and M or K = sum_s w_s
    c_s c_s^T is summed pair of terms by pair of terms into the entries they reach."""

    def __init__(self, forms):
        self.names = forms.parameters
        slot, sign, weight = forms._indices[:3]
        square, coord = np.nonzero(sign)  # the terms, square by square
        self.square, self.coord = square, coord
        self.slot, self.sign, self.weight = slot[square, coord], sign[square, coord] * 1.0, weight
        pairs = [(t, u) for s in range(len(weight)) for t in np.flatnonzero(square == s)
                 for u in np.flatnonzero(square == s)]  # fmt: skip
        self.first, self.second = (np.array(side) for side in zip(*pairs, strict=True))
        d = slot.shape[1]
        self.d = d
        # the pairs ordered by the entry (i, j) they add to, summed by one reduceat each
        entry = coord[self.first] * d + coord[self.second]
        order = np.argsort(entry, kind="stable")
        self.first, self.second, entry = self.first[order], self.second[order], entry[order]
        self.entries, self.entry_starts = np.unique(entry, return_index=True)
        # the terms are in square order (np.nonzero is row-major): where each square starts
        self.square_starts = np.searchsorted(square, np.arange(len(weight)))
        if len(np.unique(square)) != len(weight):
            raise ValueError("a square without terms")

    def vector(self, p: dict, n: int) -> np.ndarray:
        """(n, 2 + parameters) the vector v of each design."""
        cols = [np.zeros(n), np.ones(n)] + [np.broadcast_to(p[k], (n,)) for k in self.names]
        return np.stack(cols, axis=1)

    def matrix(self, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(each term's coefficient (n, terms), w (n, squares), sum_s w_s c_s c_s^T (n, d, d))."""
        coef = self.sign * v[:, self.slot]
        w = v[:, self.weight]
        pair = w[:, self.square[self.first]] * coef[:, self.first] * coef[:, self.second]
        h = np.zeros((len(v), self.d * self.d))
        h[:, self.entries] = np.add.reduceat(pair, self.entry_starts, axis=1)
        h = h.reshape(len(v), self.d, self.d)
        return coef, w, 0.5 * (h + np.swapaxes(h, 1, 2))

    def forms(self, coef, x) -> np.ndarray:
        """c_s . x of each design's column x (n, d): (n, squares)."""
        return np.add.reduceat(coef * x[:, self.coord], self.square_starts, axis=1)

    def derivative(self, q, w, dv, x) -> np.ndarray:
        """d (x^T H x) / d input at the columns x (n, d) whose forms are q: sum_s dw_s q_s^2
        + 2 w_s q_s dq_s, with dv the derivative of v (constant: the inputs set parameters)."""
        dq = np.add.reduceat(self.sign * dv[self.slot] * x[:, self.coord], self.square_starts, 1)
        return (q * q) @ dv[self.weight] + 2.0 * np.sum(w * q * dq, axis=1)


def parameters(study, x: dict) -> dict:
    """Every parameter of each design: nominal, with each input's targets at input + offset."""
    p = {k: float(v) for k, v in study.parameters.items()}
    for vp in study.varied:
        for target, offset in vp.targets.items():
            p[target] = x[vp.name] + offset
    return p


def solve(m: np.ndarray, k: np.ndarray):
    """(eigenvalues (n, d) ascending, M-normalised shapes (n, d, d)) by batched numpy eigh."""
    if not np.any(m - np.diagonal(m, axis1=1, axis2=2)[:, :, None] * np.eye(m.shape[1])):
        s = 1.0 / np.sqrt(np.diagonal(m, axis1=1, axis2=2))
        a = k * s[:, :, None] * s[:, None, :]
        lam, y = np.linalg.eigh(0.5 * (a + np.swapaxes(a, 1, 2)))
        return lam, s[:, :, None] * y
    chol = np.linalg.cholesky(m)
    linv = np.linalg.inv(chol)
    a = linv @ k @ np.swapaxes(linv, 1, 2)
    lam, y = np.linalg.eigh(0.5 * (a + np.swapaxes(a, 1, 2)))
    return lam, np.swapaxes(linv, 1, 2) @ y


def compliance(lam, shapes, m, dof: int, threshold: float, participation_min: float):
    """(index, dominance, members (n, d) of the selected cluster, status) by the rule: the
    pick's part over the runner-up's must exceed ``threshold`` and its kinetic-energy share in
    the DOF (averaged over a repeated eigenvalue) reach ``participation_min``."""
    f = np.sign(lam) * np.sqrt(np.abs(lam)) / (2 * np.pi)
    contribution = shapes[:, dof, :] ** 2 / np.abs(lam)
    same = np.abs(f[:, :, None] - f[:, None, :]) <= CLUSTER_RTOL * np.abs(f[:, None, :])
    summed = np.einsum("nij,ni->nj", same, contribution)
    fraction = summed / contribution.sum(axis=1, keepdims=True)
    index = np.argmax(fraction, axis=1)
    rows = np.arange(len(lam))
    dominance = fraction[rows, index]
    members = same[rows, :, index]
    runner_share = np.where(members, 0.0, fraction).max(axis=1)
    energy = shapes[:, dof, :] * np.einsum("nj,njk->nk", m[:, dof, :], shapes)
    participation = (energy * members).sum(axis=1) / members.sum(axis=1)
    clear = (dominance > threshold * runner_share) & (participation >= participation_min)
    rel = np.abs(f - f[rows, index][:, None]) / np.abs(f[rows, index])[:, None]
    tol = 10 * lam.shape[1] * np.finfo(np.float64).eps
    unstable = ~np.all(lam > tol * np.abs(lam).max(axis=1, keepdims=True), axis=1)
    status = np.where(unstable, "unstable", np.where(clear, "ok", "mixed"))
    return index, dominance, rel <= CLUSTER_RTOL, status, f


def chunk(study, tables, names, x, rule):
    """The rows of one chunk of designs (a dict of columns)."""
    n = len(x[names[0]])
    p = parameters(study, x)
    (tm, tk), vm, vk = tables, tables[0].vector(p, n), tables[1].vector(p, n)
    cm, wm, m = tm.matrix(vm)
    ck, wk, k = tk.matrix(vk)
    lam, shapes = solve(m, k)
    index, dominance, members, status, f = compliance(
        lam, shapes, m, rule.mode, rule.threshold, rule.participation
    )
    rows = np.arange(n)
    good = status != "unstable"
    out = {"mlrf_hz": np.where(good, f[rows, index], np.nan),
           "mlrf_mode": np.where(good, index, -1), "status": status,
           "mlrf_dominance": np.where(good, dominance, np.nan)}  # fmt: skip
    for j in range(N_FREQ):
        out[f"f{j + 1}_hz"] = f[:, j]
    # at the selected column; for the (rare) repeated eigenvalues, every member's mean
    members_of = [np.flatnonzero(members[i]) for i in np.flatnonzero(members.sum(axis=1) > 1)]
    wide = np.flatnonzero(members.sum(axis=1) > 1)
    col, lam_sel = shapes[rows, :, index], lam[rows, index]
    qm, qk = tm.forms(cm, col), tk.forms(ck, col)
    for name in names:
        dvm, dvk = (np.isin(["", ""] + list(t.names), _targets(study, name)) * 1.0 for t in tables)
        dlam = tk.derivative(qk, wk, dvk, col) - lam_sel * tm.derivative(qm, wm, dvm, col)
        grad = dlam / (4 * np.pi * np.sqrt(np.abs(lam_sel)))
        for i, sel in zip(wide, members_of, strict=True):
            xs = shapes[i][:, sel].T  # (members, d)
            one = (np.repeat(cm[i : i + 1], len(sel), 0), np.repeat(ck[i : i + 1], len(sel), 0))
            wmi, wki = np.repeat(wm[i : i + 1], len(sel), 0), np.repeat(wk[i : i + 1], len(sel), 0)
            dl = tk.derivative(tk.forms(one[1], xs), wki, dvk, xs)
            dl -= lam[i, sel] * tm.derivative(tm.forms(one[0], xs), wmi, dvm, xs)
            grad[i] = np.mean(dl / (4 * np.pi * np.sqrt(np.abs(lam[i, sel]))))
        out[f"grad_{name}"] = np.where(good, grad, np.nan)
    return out


def _targets(study, name: str) -> list[str]:
    return [t for vp in study.varied if vp.name == name for t in vp.targets]


def run(study, n: int, size: int):
    """(inputs, rows) of the study's first n designs, in chunks of ``size``."""
    model = jaxvib.get_model(study.model)
    rule = jaxvib.core.mlrf.parse_rule(study.rule, model)
    if rule.kind != "compliance":
        raise SystemExit(f"peer.py does the compliance rule only; the study's is {rule.text!r}")
    forms = model.forms
    tables = (Tables(forms.kinetic[study.formulation]), Tables(forms.potential))
    names = list(study.varied_names)
    x = study.replace(n_samples=n).sample_inputs(0, n)  # as `jaxvib run -n N` samples them
    parts = []
    for lo in range(0, n, size):
        xs = {v: x[v][lo : lo + size] for v in names}
        parts.append(chunk(study, tables, names, xs, rule))
    rows = {k: np.concatenate([part[k] for part in parts]) for k in parts[0]}
    return x, rows


def check(study, x, rows, k: int) -> dict:
    """The engine's batch evaluator on the first k designs (gradients on): rows whose mode or
    status differ, and the largest relative differences where both give numbers."""
    from jaxvib.evaluate import BatchEvaluator

    names = list(study.varied_names)
    out = BatchEvaluator(study.replace(gradients=True))({v: x[v][:k] for v in names})
    status = np.array([s.label for s in map(jaxvib.status.Status, out["status"])])
    res = {"designs": k,
           "other_mode": int(np.count_nonzero(out["mlrf_mode"] != rows["mlrf_mode"][:k])),
           "other_status": int(np.count_nonzero(status != rows["status"][:k]))}  # fmt: skip

    def rel(a, b):
        both = np.isfinite(a) & np.isfinite(b)
        return float(np.max(np.abs(a[both] - b[both]) / np.abs(a[both]), initial=0.0))

    freqs = np.stack([rows[f"f{j + 1}_hz"][:k] for j in range(N_FREQ)], axis=1)
    res["max_rel_frequencies"] = rel(np.asarray(out["frequencies_hz"]), freqs)
    res["max_rel_mlrf"] = rel(np.asarray(out["mlrf_hz"]), rows["mlrf_hz"][:k])
    res["max_rel_dominance"] = rel(np.asarray(out["mlrf_dominance"]), rows["mlrf_dominance"][:k])

    def scaled(a, b):  # a gradient crosses zero: relative to its column's largest magnitude
        both = np.isfinite(a) & np.isfinite(b)
        return float(np.max(np.abs(a[both] - b[both])) / np.max(np.abs(a[both])))

    g = [scaled(out.gradient[:, c], rows[f"grad_{v}"][:k]) for c, v in enumerate(names)]
    res["max_gradient_diff_over_column_max"] = max(g)
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=16384, help="designs (default 16384)")
    ap.add_argument("--chunk", type=int, default=4096, help="designs per numpy batch")
    ap.add_argument("--out", default="runs/peer.parquet", help="the Parquet file written")
    ap.add_argument("--check", type=int, default=0, help="compare K designs with the engine")
    ap.add_argument("--json", action="store_true", help="print one JSON line")
    args = ap.parse_args(argv)
    if args.n < 1 or args.check < 0 or args.chunk < 1:
        ap.error(f"--n and --chunk must be >= 1, --check >= 0; got {args.n}, {args.chunk}, "
                 f"{args.check}")  # fmt: skip
    import jaxvib.core.mlrf  # noqa: F401  (the rule's parser: plain Python)

    study = jaxvib.default_study()
    x, rows = run(study, args.n, args.chunk)
    names = list(study.varied_names)
    frame = pd.DataFrame({"sample_id": np.arange(args.n), **{v: x[v] for v in names}, **rows})
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    frame.to_parquet(args.out)
    result = {"n": args.n, "rule": study.rule, "seconds": time.perf_counter() - T0,
              "out": args.out, "jax_imported": "jax" in sys.modules}  # fmt: skip
    if args.check:
        result["check"] = check(study, x, rows, min(args.check, args.n))
    if args.json:
        print(json.dumps(result))
        return 0
    print(
        f"peer: {args.n} designs, rule {study.rule}, batched numpy eigh, analytic gradients, "
        f"{result['seconds']:.2f} s -> {args.out} (JAX imported: {result['jax_imported']})"
    )
    if "check" in result:
        print("check against the engine:", json.dumps(result["check"]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
