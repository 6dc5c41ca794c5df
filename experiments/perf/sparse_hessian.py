"""The squared-form Hessian summed over each square's own coordinates against the dense product
C^T W C, same designs, same process: the assembly alone and the compiled pass with gradients,
wall time per design on one device, best of round-robin rounds (the machine is shared).

Run: PYTHONPATH=src python3 experiments/perf/sparse_hessian.py [--n 1024] [--repeat 30] [--rows];
     sparse_hessian.txt holds its output on the default howitzer study (the one registered
     model whose energies are SquaredForms).
"""

from __future__ import annotations

import argparse
import os
import time


def programs(study, x):
    """{(hessian, stage): (jitted batch function, its output on ``x``)}; each is traced and
    compiled (by that first call) while its Hessian is in place."""
    import jax
    import jax.numpy as jnp

    from jaxvib.core.mlrf import parse_rule
    from jaxvib.core.selection import bind
    from jaxvib.evaluate import one
    from jaxvib.models import forms, get_model

    model = get_model(study.model)
    rule = bind(
        parse_rule(study.rule, model), model, study.parameters, formulation=study.formulation
    )
    p = {k: jnp.float64(v) for k, v in study.parameters.items()}
    targets = {v.name: dict(v.targets) for v in study.varied}
    plan = one.make_plan(
        model, formulation=study.formulation, rule=rule, inputs=targets,
        n_frequencies=study.n_frequencies, spectral=True,
    )  # fmt: skip
    stages = {
        "assembly (M, K)": lambda xi: one.assemble(plan, xi, p)[1:],
        "compiled pass, gradients on": lambda xi: one.evaluate_stages(
            plan, xi, p, jnp.int32(-1), True
        ),
    }
    sparse = forms.SquaredForms.hessian
    out = {}
    try:
        for name, hessian in (("dense C^T W C", forms.WeightedSquares.hessian), ("sparse", sparse)):
            forms.SquaredForms.hessian = hessian
            for stage, fn in stages.items():
                batch = jax.jit(jax.vmap(fn))
                out[(name, stage)] = batch, jax.block_until_ready(batch(x))
    finally:
        forms.SquaredForms.hessian = sparse
    return out


def rows_compared(study, compiled, batch: int = 1024) -> None:
    """Every row of ``study`` from both compiled passes: status and mode must agree, each of
    the lowest frequencies within the backward-error bound n eps lambda_max / (2 lambda_i)
    (the same M and K to round-off, solved by one backward-stable solver), printed as the
    largest ratio of difference to bound."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    x = study.sample_inputs(0, study.n_samples)
    out = {name: [] for name in ("dense C^T W C", "sparse")}
    lam = []
    for lo in range(0, study.n_samples, batch):
        xi = {k: jnp.asarray(v[lo : lo + batch]) for k, v in x.items()}
        for name in out:
            out[name].append(jax.device_get(compiled[(name, "compiled pass, gradients on")][0](xi)))
        m, k = (np.asarray(a) for a in compiled[("sparse", "assembly (M, K)")][0](xi))
        d = np.sqrt(np.einsum("bii->bi", m))
        lam.append(np.linalg.eigvalsh(k / d[:, :, None] / d[:, None, :]))
    dense, sparse = ({key: np.concatenate([o[key] for o in out[name]]) for key in
                      ("status", "mlrf_mode", "frequencies_hz")} for name in out)  # fmt: skip
    lam = np.concatenate(lam)
    n = lam.shape[1]
    status = np.sum(dense["status"] != sparse["status"])
    mode = np.sum(dense["mlrf_mode"] != sparse["mlrf_mode"])
    print(f"{study.n_samples} rows: status differs in {status}, mode in {mode}")
    f_dense, f_sparse = dense["frequencies_hz"], sparse["frequencies_hz"]
    k = f_dense.shape[1]
    rel = np.abs(f_sparse - f_dense) / f_dense
    bound = 0.5 * n * np.finfo(float).eps * lam[:, -1:] / lam[:, :k]
    print(f"f1..f{k}: largest relative difference {rel.max():.2e}, largest difference / bound "
          f"{(rel / bound).max():.3f}")  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1024, help="designs a call")
    ap.add_argument("--repeat", type=int, default=30, help="round-robin rounds")
    ap.add_argument("--rows", action="store_true", help="also compare every row of the study")
    args = ap.parse_args()
    from jaxvib.jaxsetup import configure

    configure()
    import jax
    import jax.numpy as jnp

    from jaxvib.study import default_study

    study = default_study("howitzer")
    x = {k: jnp.asarray(v) for k, v in study.sample_inputs(0, args.n).items()}
    compiled = programs(study, x)
    fns = {key: fn for key, (fn, _) in compiled.items()}
    results = {key: out for key, (_, out) in compiled.items()}
    best = dict.fromkeys(fns, float("inf"))
    for _ in range(args.repeat):
        for key, fn in fns.items():
            t0 = time.perf_counter()
            jax.block_until_ready(fn(x))
            best[key] = min(best[key], time.perf_counter() - t0)
    print(f"load average {os.getloadavg()[0]:.2f}; {args.n} designs a call, best of {args.repeat}")
    for stage in dict.fromkeys(stage for _, stage in fns):
        dense, sparse = best[("dense C^T W C", stage)], best[("sparse", stage)]
        print(
            f"{stage:30s} dense {dense / args.n * 1e6:6.2f} us/design  sparse "
            f"{sparse / args.n * 1e6:6.2f} us/design  ratio {dense / sparse:.2f}x"
        )
    if args.rows:
        rows_compared(study, compiled)
    a, b = results[("dense C^T W C", "assembly (M, K)")], results[("sparse", "assembly (M, K)")]
    for name, u, v in zip(("M", "K"), a, b, strict=True):
        rel = float(jnp.max(jnp.abs(u - v)) / jnp.max(jnp.abs(u)))
        print(f"{name}: max |sparse - dense| / max |dense| = {rel:.1e}")


if __name__ == "__main__":
    main()
