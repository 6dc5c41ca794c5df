"""Time the eigensolver's building blocks on the default study's reduced matrices (n = 23).

Run: nice -n 10 python experiments/perf/solve_blocks.py [--n 4096] [--repeat 5]
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "benchmarks"))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=4096)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--model", default=None)
    args = ap.parse_args()
    from jaxvib.jaxsetup import configure
    configure()
    import jax
    import jax.numpy as jnp
    import throughput as tp
    from jaxvib.study import default_study
    from jaxvib.core import lean

    study = default_study(args.model).replace(n_samples=args.n)
    model, targets, p, x, m, k, a = tp.setup(study)
    dev = jax.devices()[0]
    scale = 1 / np.sqrt(np.diagonal(m, axis1=1, axis2=2))
    a = k * scale[:, :, None] * scale[:, None, :]
    a = 0.5 * (a + np.swapaxes(a, 1, 2))
    aj = jax.device_put(jnp.asarray(a), dev)
    d = 0
    fns = {
        "numpy eigh": lambda: np.linalg.eigh(a),
        "numpy eigvalsh": lambda: np.linalg.eigvalsh(a),
        "jnp eigh": jax.jit(jnp.linalg.eigh),
        "ffi syevd N": jax.jit(lean.eigvals_only),
        "sytrd": jax.jit(lambda a: jax.lax.linalg.tridiagonal(a, lower=True)),
        "lean solve": jax.jit(jax.vmap(lambda a: lean.lean_solve(a, d))),
        "lean solve2": jax.jit(jax.vmap(lambda a: lean.lean_solve2(a, d))),
        "T eigvals": jax.jit(jax.vmap(lambda a: lean.eigvals_only(lean.dense_tridiagonal(a[0], a[1, :-1])))),
        "twisted": jax.jit(jax.vmap(lambda a: lean.twisted_vector(a[0], a[1, :-1], a[2, 2]))),
        "apply q": jax.jit(jax.vmap(lambda a: lean.apply_q(a, a[0, :-1], a[1]))),
        "identity": jax.jit(jax.vmap(lambda a: lean.first_row_squares(a[0], a[1, :-1]))),
    }
    names = list(fns)
    calls = []
    for nm in names:
        f = fns[nm]
        if nm.startswith("numpy"):
            calls.append(f)
        else:
            jax.block_until_ready(f(aj))
            calls.append(lambda f=f: jax.block_until_ready(f(aj)))
    cpu = [np.inf] * len(calls)
    wall = [np.inf] * len(calls)
    for _ in range(args.repeat):
        for i, c in enumerate(calls):
            c0, t0 = time.process_time(), time.perf_counter()
            c()
            wall[i] = min(wall[i], time.perf_counter() - t0)
            cpu[i] = min(cpu[i], time.process_time() - c0)
    print("load", os.getloadavg())
    for nm, w, c in zip(names, wall, cpu):
        print(f"{nm:16s} wall {1e6 * w / args.n:7.2f} us  cpu {1e6 * c / args.n:7.2f} us/design")


if __name__ == "__main__":
    main()
