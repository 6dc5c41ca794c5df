"""Cost of the flexible frame: samples/s at n = 4, 8, 16, 32 beam elements against scipy.

Run:  nice -n 10 python benchmarks/flexframe.py [--n 1024] [--repeat 3] [--gradients]

For each mesh (23 + 2 n DOF) the same N designs of the flexframe default study (the Table
III inputs and EI) are solved in this one process, round-robin best of ``--repeat``:

a. ``scipy.linalg.eigh(K, M)`` one design at a time on matrices pre-assembled by jaxvib (the
   baseline, ratio 1.00: no assembly, no selection, no shares);
e. the engine's batch evaluator (``jaxvib.evaluate.BatchEvaluator``): assembly from the
   energies, the solve, the MLRF rule with its confidence, labels, frame shares, no I/O
   (``--gradients``: with the exact gradient of the MLRF too).

The models for n != 4 are built here (``flexframe_model(n)``) and registered for this process
only. Timings are wall-clock on whatever machine runs it: on a shared machine only the ratios
measured in the same run mean something, and the printed header says what ran.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from throughput import BATCH, batched, machine, race  # noqa: E402

MESHES = (4, 8, 16, 32)


def study_for(n: int, n_samples: int, gradients: bool):
    from jaxvib.models import MODELS
    from jaxvib.models.flexframe import flexframe_model
    from jaxvib.study import default_study

    model = flexframe_model(n)
    MODELS.setdefault(model.name, model)  # this process only: n = 4 is the registered one
    study = default_study("flexframe")
    return model, study.replace(model=model.name, n_samples=n_samples, chunk_size=BATCH,
                                gradients=gradients)  # fmt: skip


def matrices(model, study, x):
    """Pre-assembled (M, K) stacks (numpy) of the study's designs, for the scipy loop."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from jaxvib.core.assemble import mass_stiffness
    from jaxvib.models import apply_inputs

    targets = {v.name: dict(v.targets) for v in study.varied}
    p = {k: jnp.float64(v) for k, v in study.parameters.items()}
    fn = jax.jit(jax.vmap(lambda xi: mass_stiffness(model, apply_inputs(targets, xi, p),
                                                     formulation=study.formulation)))  # fmt: skip
    m, k = batched(fn, x)  # the last piece: N is one batch here
    return np.asarray(m), np.asarray(k)


def one_mesh(n: int, n_samples: int, repeat: int, gradients: bool, loop_n: int) -> dict:
    import scipy.linalg

    from jaxvib.evaluate import BatchEvaluator

    model, study = study_for(n, n_samples, gradients)
    x = study.sample_inputs(0, n_samples)
    m, k = matrices(model, study, {a: b[:BATCH] for a, b in x.items()})
    ev = BatchEvaluator(study)
    t0 = time.perf_counter()
    ev({a: b[:1] for a, b in x.items()})  # compile outside the race
    compile_s = time.perf_counter() - t0

    def scipy_loop():
        for i in range(loop_n):
            scipy.linalg.eigh(k[i], m[i])

    def engine():
        ev(x)

    t_scipy, t_engine = race([scipy_loop, engine], repeat)
    rate_scipy, rate_engine = loop_n / t_scipy, n_samples / t_engine
    return {"n": n, "dof": model.n_dof, "scipy_per_s": rate_scipy, "engine_per_s": rate_engine,
            "ratio": rate_engine / rate_scipy, "compile_s": compile_s}  # fmt: skip


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=BATCH, help="designs per mesh (<= 1024)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--gradients", action="store_true")
    args = ap.parse_args()
    import jaxvib

    jaxvib.configure()
    print(json.dumps(machine()))
    print("the machine may be shared: compare the ratios of one run, not its rates")
    head = ("n", 3), ("DOF", 4), ("scipy eigh/s", 13), ("engine/s", 10), ("ratio", 7)
    print(" ".join(f"{h:>{w}}" for h, w in head), f"{'compile s':>10}")
    rows = []
    for n in MESHES:
        row = one_mesh(n, min(args.n, BATCH), args.repeat, args.gradients, min(args.n, BATCH))
        rows.append(row)
        print(f"{row['n']:>3} {row['dof']:>4} {row['scipy_per_s']:>13.0f} "
              f"{row['engine_per_s']:>10.0f} {row['ratio']:>7.2f} {row['compile_s']:>10.1f}",
              flush=True)  # fmt: skip
    print(json.dumps({"gradients": args.gradients, "rows": rows}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
