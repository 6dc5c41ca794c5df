"""The evaluator with the compliance rule's spectral solve against the full eigensolve, same
designs, same process: rows compared, and CPU and wall time per design of each, round-robin.

Run: PYTHONPATH=src nice -n 10 python3 experiments/perf/spectral_vs_full.py [--model howitzer]
     [--n 4096] [--repeat 5] [--rule R]; spectral_vs_full.txt holds its output on the default
     howitzer and half-car studies.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np


def evaluators(study, rule_text):
    import jax
    import jax.numpy as jnp

    from jaxvib.core.mlrf import parse_rule
    from jaxvib.evaluate import one
    from jaxvib.models import get_model

    model = get_model(study.model)
    rule = parse_rule(rule_text or study.rule, model)
    targets = {v.name: dict(v.targets) for v in study.varied}
    p = {k: jnp.float64(v) for k, v in study.parameters.items()}
    out = {}
    for spectral in (False, True):
        plan = one.make_plan(
            model, formulation=study.formulation, rule=rule, inputs=targets, spectral=spectral
        )
        fn = jax.jit(
            jax.vmap(lambda xi, plan=plan: one.evaluate_stages(plan, xi, p, jnp.int32(-1), True))
        )
        out["spectral" if plan.spectral else "full"] = fn
    return out


def excess(study, rule_text, x):
    """max |sum_j x_j[d]^2 - 1| over the designs in n eps (``spectral.SPECTRAL_EXCESS`` is the
    check's limit), and how many designs exceed the limit."""
    import jax
    import jax.numpy as jnp

    from jaxvib.core import modal, spectral
    from jaxvib.core.mlrf import parse_rule
    from jaxvib.evaluate import one
    from jaxvib.models import get_model

    model = get_model(study.model)
    rule = parse_rule(rule_text or study.rule, model)
    targets = {v.name: dict(v.targets) for v in study.varied}
    p = {k: jnp.float64(v) for k, v in study.parameters.items()}
    plan = one.make_plan(model, formulation=study.formulation, rule=rule, inputs=targets)

    def one_design(xi):
        _, m, k = one.assemble(plan, xi, p)
        return spectral.dof_spectrum(modal.diagonal_reduction(m, k)[1], rule.mode).excess

    e = np.abs(np.asarray(jax.jit(jax.vmap(one_design))(x))) / (model.n_dof * np.finfo(float).eps)
    limit = spectral.SPECTRAL_EXCESS
    print(f"|sum of the DOF's squares - 1|: max {np.nanmax(e):.0f} n eps, "
          f"{int(np.sum(e > limit))} designs above {limit:g} n eps")  # fmt: skip


def run(fn, x, n, piece=512):
    import jax

    outs = [fn({k: v[lo : lo + piece] for k, v in x.items()}) for lo in range(0, n, piece)]
    return jax.tree.map(lambda *a: np.concatenate(a), *jax.device_get(outs))


def compare(a, b):
    """Largest differences of the spectral rows (``b``) from the full solve's (``a``). The
    compiled batch redoes a spectral SOLVE_FAILED row by the full solve and a clustered
    row's gradient by a pass over every mode; here neither is redone, so those are counted
    and the gradients compared on simple rows only."""
    from jaxvib.status import Status

    redo = (b["status"] == Status.SOLVE_FAILED) & (a["status"] != Status.SOLVE_FAILED)
    print("rows the spectral pass leaves to the full solve:", int(redo.sum()))
    print("status equal:", np.array_equal(a["status"], b["status"]),
          " mode equal:", np.array_equal(a["mlrf_mode"], b["mlrf_mode"]),
          " top DOFs equal:", np.array_equal(a["mlrf_top_dofs"], b["mlrf_top_dofs"]),
          " rows in a cluster:", int((a["mlrf_cluster"] > 1).sum()))  # fmt: skip
    keys = ("frequencies_hz", "mlrf_hz", "mlrf_dominance", "mlrf_runner_up_share",
            "mlrf_participation", "mlrf_top_shares", "mlrf_frame_share", "mlrf_gap")  # fmt: skip
    for key in keys:
        u, v = np.asarray(a[key], float), np.asarray(b[key], float)
        fin = np.isfinite(u)
        rel = np.abs(u[fin] - v[fin]) / np.maximum(np.abs(u[fin]), 1e-300)
        print(f"  {key:22s} NaN equal {np.array_equal(np.isnan(u), np.isnan(v))}, "
              f"max rel diff {rel.max() if rel.size else 0.0:.2e}")  # fmt: skip
    simple = a["mlrf_cluster"] == 1
    for name in a["grad"]:
        u, v = a["grad"][name][simple], b["grad"][name][simple]
        fin = np.isfinite(u)
        err = np.max(np.abs(u[fin] - v[fin])) / np.max(np.abs(u[fin])) if fin.any() else 0.0
        print(f"  grad {name:12s} max diff / column max {err:.2e}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=None)
    ap.add_argument("--rule", default=None)
    ap.add_argument("--n", type=int, default=4096)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    from jaxvib.jaxsetup import configure

    configure()
    from jaxvib.study import default_study

    study = default_study(args.model)
    n = args.n if args.n > 0 else study.n_samples  # --n 0: the whole study
    study = study.replace(n_samples=n)
    x = study.sample_inputs(0, n)
    fns = evaluators(study, args.rule)
    rows = {name: run(fn, x, n) for name, fn in fns.items()}
    if "spectral" in rows:
        excess(study, args.rule, x)
        compare(rows["full"], rows["spectral"])
    wall = {k: np.inf for k in fns}
    cpu = dict(wall)
    for _ in range(args.repeat):
        for name, fn in fns.items():
            c0, t0 = time.process_time(), time.perf_counter()
            run(fn, x, n)
            wall[name] = min(wall[name], time.perf_counter() - t0)
            cpu[name] = min(cpu[name], time.process_time() - c0)
    import jax
    import jaxlib

    print(f"model {study.model}, rule {args.rule or study.rule}, {n} designs; jax "
          f"{jax.__version__}, jaxlib {jaxlib.__version__}, {os.cpu_count()} CPUs, "
          f"load average {os.getloadavg()}")  # fmt: skip
    for name in fns:
        print(f"{name:9s} wall {1e6 * wall[name] / n:7.2f} us  CPU {1e6 * cpu[name] / n:7.2f} us "
              f"per design (one device)")  # fmt: skip
    if "spectral" in fns:
        print(
            f"full / spectral: wall {wall['full'] / wall['spectral']:.2f}x, "
            f"CPU {cpu['full'] / cpu['spectral']:.2f}x"
        )


if __name__ == "__main__":
    main()
