"""The evaluator of this tree against an earlier commit's, row by row, on a whole study.

Run:  python experiments/compare_engines.py [--ref 0419dae] [--n 16384] [--rule R]

Both engines' ``make_evaluator`` (the earlier one's ``src/jaxvib/evaluate/one.py`` read with
``git show REF:...`` and imported beside this one; it imports the rest of jaxvib from this tree)
are compiled as ``jit(vmap(...))`` and run on the default study's first N designs (gradients
on). Printed: rows whose status or selected mode differ (must be 0), and the largest relative
difference of every float output (frequencies, dominance, gradients, ...) over the rows where
both are finite, relative to each output's largest magnitude; a NaN in one engine only counts
as a difference.
"""

from __future__ import annotations

import argparse
import importlib.util
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
ONE = "src/jaxvib/evaluate/one.py"


def old_module(ref: str):
    text = subprocess.run(
        ["git", "-C", str(ROOT), "show", f"{ref}:{ONE}"], check=True, capture_output=True,
        text=True,
    ).stdout  # fmt: skip
    path = Path(tempfile.mkdtemp()) / "one_old.py"
    path.write_text(text)
    spec = importlib.util.spec_from_file_location("jaxvib_one_old", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def run(make, study, x, p, batch=1024):
    import jax

    from jaxvib.core.mlrf import parse_rule
    from jaxvib.core.selection import bind
    from jaxvib.models import get_model

    model = get_model(study.model)
    rule = bind(parse_rule(study.rule, model), model, study.parameters,
                formulation=study.formulation)  # fmt: skip
    targets = {v.name: dict(v.targets) for v in study.varied}
    one = make(model, formulation=study.formulation, rule=rule, inputs=targets,
               n_frequencies=study.n_frequencies, gradients=True)  # fmt: skip
    fn = jax.jit(jax.vmap(lambda xi: one(xi, p, -1)))
    pieces = []
    for lo in range(0, len(next(iter(x.values()))), batch):
        out = fn({k: v[lo : lo + batch] for k, v in x.items()})
        out.pop("track_scores", None), out.pop("track_injective", None)
        pieces.append(jax.device_get(out))
    return jax.tree_util.tree_map(lambda *a: np.concatenate(a), *pieces)


def flat(tree, prefix=""):
    if isinstance(tree, dict):
        for k, v in tree.items():
            yield from flat(v, f"{prefix}{k}.")
    else:
        yield prefix.rstrip("."), np.asarray(tree)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ref", default="0419dae", help="the earlier commit")
    ap.add_argument("--n", type=int, default=16384)
    ap.add_argument("--rule", help="override the default study's rule")
    args = ap.parse_args()
    import jax.numpy as jnp

    import jaxvib
    from jaxvib.evaluate.one import make_evaluator
    from jaxvib.study import default_study

    jaxvib.configure()
    study = default_study().replace(n_samples=args.n)
    if args.rule:
        study = study.replace(rule=args.rule)
    x = study.sample_inputs(0, args.n)
    p = {k: jnp.float64(v) for k, v in study.parameters.items()}
    new = run(make_evaluator, study, x, p)
    old = run(old_module(args.ref).make_evaluator, study, x, p)
    differ = {k: int(np.count_nonzero(old[k] != new[k])) for k in ("status", "mlrf_mode")}
    print(f"{args.n} designs, rule {study.rule!r}; rows whose status / mode differ: {differ}")
    worst = 0.0
    for (name, a), (_, b) in zip(flat(old), flat(new), strict=True):
        if a.dtype.kind != "f":
            continue
        both = np.isfinite(a) & np.isfinite(b)
        lone = int(np.count_nonzero(np.isfinite(a) != np.isfinite(b)))
        scale = np.max(np.abs(a[both]), initial=0.0) or 1.0
        rel = float(np.max(np.abs(a[both] - b[both]), initial=0.0) / scale)
        worst = max(worst, rel) if not name.startswith("grad") else worst
        print(f"  {name:24s} max |old - new| / max |old| {rel:.1e}; finite in one only: {lone}")
    ok = not any(differ.values()) and worst <= 1e-12
    print("same rows (status, mode; every non-gradient output within 1e-12):", ok)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
