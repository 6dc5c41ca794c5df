"""The peer: the plain script a user would write for the default study's job, without the engine.

Run:  python benchmarks/peer.py [--n 16384] [--out runs/peer.parquet] [--check 2048] [--json]

What it does, as simply as a user would (the benchmark's startup.py times it as a whole
process beside ``jaxvib run``):

- the same designs: the study's own samples (``Study.sample_inputs``, global ids 0..n-1) and
  its mapping of each input to the parameters it sets (tied springs, shifted blocks);
- the project's own assembly: M and K of every design from ``jaxvib.mass_stiffness``, one
  jitted ``vmap`` call per batch of designs (assembling 23 x 23 Hessians by hand in numpy
  is not what a user would do);
- per design ``scipy.linalg.eigh(K, M)`` (M-orthonormal shapes) and the MLRF by a stated
  simple rule: the lowest mode with >= 30 % of its kinetic energy in the frame's pitch DOF
  ``ph_Tg`` (DOF share x_i (M x)_i), i.e. the engine's untracked rule ``share:ph_Tg>=0.3``;
- finite-difference gradients dMLRF/dx: one forward step per varied input (6 more solves a
  design), h = 1e-6 * max(|x|, 1), the mode re-selected by the same rule;
- one pandas Parquet file (sample_id, inputs, mlrf_hz, mlrf_mode (1-based), f1..f6_hz,
  grad_<input>).

``--check K`` then evaluates the first K designs with the engine's batch evaluator under
``share:ph_Tg>=0.3`` (no gradients) and prints how many pick the same mode and the largest
relative MLRF difference where they do: the peer is only a fair peer if it does the same job.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

T0 = time.perf_counter()  # the imports below are part of what a user waits for

import jax  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from scipy.linalg import eigh  # noqa: E402

import jaxvib  # noqa: E402

RULE = "share:ph_Tg>=0.3"
TARGET_DOF, THRESHOLD = "ph_Tg", 0.3
N_FREQ = 6
BATCH = 1024


def designs(study, x: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Every model parameter of each design (arrays of n): nominal values with each varied
    input's targets set to input + offset."""
    n = len(next(iter(x.values())))
    p = {k: np.full(n, float(v)) for k, v in study.parameters.items()}
    for vp in study.varied:
        for target, offset in vp.targets.items():
            p[target] = x[vp.name] + offset
    return p


def mlrf_of(k: np.ndarray, m: np.ndarray, dof: int) -> tuple[float, int, np.ndarray]:
    """(MLRF Hz, 0-based mode, lowest N_FREQ frequencies Hz) of one design; NaN, -1 if no
    mode passes the rule."""
    w2, x = eigh(k, m)
    f = np.sqrt(np.clip(w2, 0.0, None)) / (2.0 * np.pi)
    share = x[dof] * (m @ x)[dof]
    passing = np.flatnonzero(share >= THRESHOLD)
    if passing.size == 0:
        return float("nan"), -1, f[:N_FREQ]
    return float(f[passing[0]]), int(passing[0]), f[:N_FREQ]


def solve(study, n: int):
    """(inputs, MLRF Hz, 0-based mode, frequencies, gradients) of the study's first n designs."""
    model = jaxvib.get_model(study.model)
    dof = model.dof_names.index(TARGET_DOF)
    names = list(study.varied_names)
    assemble = jax.jit(
        jax.vmap(lambda p: jaxvib.mass_stiffness(model, p, formulation=study.formulation))
    )
    x = study.replace(n_samples=n).sample_inputs(0, n)  # as `jaxvib run -n N` samples them
    mlrf, mode = np.full(n, np.nan), np.full(n, -1, dtype=np.int32)
    freqs, grads = np.full((n, N_FREQ), np.nan), np.full((n, len(names)), np.nan)
    steps = {v: 1e-6 * np.maximum(np.abs(x[v]), 1.0) for v in names}
    for lo in range(0, n, BATCH):
        hi = min(lo + BATCH, n)
        xs = {v: x[v][lo:hi] for v in names}
        variants = [xs] + [{**xs, v: xs[v] + steps[v][lo:hi]} for v in names]
        mats = [jax.device_get(assemble(designs(study, d))) for d in variants]
        for i in range(hi - lo):
            f0, j0, f6 = mlrf_of(mats[0][1][i], mats[0][0][i], dof)
            mlrf[lo + i], mode[lo + i], freqs[lo + i] = f0, j0, f6
            for c, v in enumerate(names):
                fh, _, _ = mlrf_of(mats[c + 1][1][i], mats[c + 1][0][i], dof)
                grads[lo + i, c] = (fh - f0) / steps[v][lo + i]
    return x, mlrf, mode, freqs, grads


def check(study, x, mlrf, mode, k: int) -> dict:
    """The engine's batch evaluator on the first k designs under the peer's rule: designs
    whose selected mode differs, and the largest relative MLRF difference where it agrees."""
    from jaxvib.evaluate import BatchEvaluator

    engine = BatchEvaluator(study.replace(rule=RULE, gradients=False))
    out = engine({v: x[v][:k] for v in study.varied_names})
    theirs, their_mode = np.asarray(out["mlrf_hz"], float), np.asarray(out["mlrf_mode"])
    same = their_mode == mode[:k]
    both = same & (mode[:k] >= 0)
    rel = np.abs(theirs[both] - mlrf[:k][both]) / theirs[both]
    return {
        "designs": k,
        "other_mode": int(np.count_nonzero(~same)),
        "max_rel_diff": float(rel.max()) if rel.size else float("nan"),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=16384, help="designs (default 16384)")
    ap.add_argument("--out", default="runs/peer.parquet", help="the Parquet file written")
    ap.add_argument("--check", type=int, default=0, help="compare K designs with the engine")
    ap.add_argument("--json", action="store_true", help="print one JSON line")
    args = ap.parse_args(argv)
    if args.n < 1 or args.check < 0:
        ap.error(f"--n must be >= 1 and --check >= 0; got --n {args.n} --check {args.check}")
    jax.config.update("jax_enable_x64", True)  # float64, as any user of this model needs
    study = jaxvib.default_study()
    x, mlrf, mode, freqs, grads = solve(study, args.n)
    names = list(study.varied_names)
    frame = pd.DataFrame({"sample_id": np.arange(args.n), **{v: x[v] for v in names}})
    frame["mlrf_hz"], frame["mlrf_mode"] = mlrf, np.where(mode >= 0, mode + 1, -1)
    for j in range(N_FREQ):
        frame[f"f{j + 1}_hz"] = freqs[:, j]
    for c, v in enumerate(names):
        frame[f"grad_{v}"] = grads[:, c]
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    frame.to_parquet(args.out)
    result = {"n": args.n, "rule": RULE, "seconds": time.perf_counter() - T0, "out": args.out}
    if args.check:
        result["check"] = check(study, x, mlrf, mode, min(args.check, args.n))
    if args.json:
        print(json.dumps(result))
        return 0
    print(
        f"peer: {args.n} designs, MLRF by {RULE}, 6 finite-difference solves each, "
        f"{result['seconds']:.1f} s -> {args.out}"
    )
    if "check" in result:
        c = result["check"]
        print(
            f"check against the engine ({RULE}, first {c['designs']} designs): another mode in "
            f"{c['other_mode']}, largest relative MLRF difference elsewhere {c['max_rel_diff']:.2e}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
