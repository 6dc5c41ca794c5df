"""Throughput and memory of the study engine against plain scipy/numpy baselines.

Run:  python benchmarks/throughput.py [--n 16384] [--loop-n 2000] [--quick] [--dask]

All methods solve the same designs: the built-in default study (six Table III variables,
uniform, Sobol), its first N samples.

1. engine: the full pipeline (sample + assemble + solve + MLRF + label + write Parquet), with
   and without gradients, compile excluded (reported separately);
2. scipy loop: ``scipy.linalg.eigh(K, M)`` one design at a time (what a user of the paper's
   method would write), on the first ``--loop-n`` designs' pre-assembled matrices;
3. numpy batched: ``np.linalg.cholesky`` + ``solve`` + ``np.linalg.eigh`` on all N
   pre-assembled (M, K) stacks (the reduction the engine does, without JAX).

Baselines 2 and 3 get the matrices for free (assembled beforehand by jaxvib) and stop at the
eigenpairs: no MLRF selection, no labels, no I/O. Then the peak memory (RSS high-water mark,
``resource.getrusage``) of full engine runs (default study, gradients on) at N = 10^5 and
10^6, each in a fresh subprocess (``--quick`` skips 10^6).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def machine() -> dict:
    import jax
    import jaxlib
    import numpy as np
    import pyarrow
    import scipy

    cpu = platform.processor()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "load_avg_1m": os.getloadavg()[0],
        "python": platform.python_version(),
        "jax": jax.__version__,
        "jaxlib": jaxlib.__version__,
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "pyarrow": pyarrow.__version__,
    }


def child(n: int) -> None:
    """One full engine run of the default study with n samples; print time and peak RSS."""
    from jaxvib import engine
    from jaxvib.study import default_study

    study = default_study().replace(n_samples=n)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        info = engine.run_study(study, Path(tmp) / "run", progress=False)
        seconds = time.perf_counter() - t0
    peak_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux
    print(
        json.dumps(
            {
                "n": n,
                "seconds": seconds,
                "samples_per_s": n / seconds,
                "peak_rss_mb": peak_kb / 1024,
                "failed": info["failed"],
                "compilations": info["compilations"],
            }
        )
    )


def engine_rate(study, n: int) -> tuple[float, float]:
    """(samples/s with compile excluded, compile seconds) of a full run_study of n samples."""
    from jaxvib import engine
    from jaxvib.evaluate import BatchEvaluator
    from jaxvib.sampling import sample_inputs

    t0 = time.perf_counter()
    ev = BatchEvaluator(study)
    ev({k: v[:1] for k, v in sample_inputs(study, 0, 1).items()})  # compile
    compile_s = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        info = engine.run_study(study, Path(tmp) / "run", progress=False, evaluator=ev)
        seconds = time.perf_counter() - t0
    assert info["compilations"] == 1 and info["computed"] == len(engine.plan_chunks(study))
    return n / seconds, compile_s


def matrices(study, n: int):
    """(M, K) stacks (n, 23, 23) of the study's first n designs, assembled by jaxvib."""
    import jax
    import numpy as np

    from jaxvib.assemble import mass_stiffness
    from jaxvib.evaluate import apply_inputs
    from jaxvib.models import get_model
    from jaxvib.sampling import sample_inputs

    model = get_model(study.model)
    targets = {v.name: dict(v.targets) for v in study.varied}
    p = {k: jax.numpy.float64(v) for k, v in study.parameters.items()}

    def one(x, p):
        return mass_stiffness(model, apply_inputs(targets, x, p), formulation=study.formulation)

    fn = jax.jit(jax.vmap(one, in_axes=(0, None)))
    x = sample_inputs(study, 0, n)
    ms, ks = [], []
    for lo in range(0, n, 1024):
        m, k = fn({a: b[lo : lo + 1024] for a, b in x.items()}, p)
        ms.append(np.asarray(m))
        ks.append(np.asarray(k))
    return np.concatenate(ms), np.concatenate(ks)


def scipy_loop_rate(m, k):
    import numpy as np
    import scipy.linalg

    lam = np.empty(m.shape[:2])
    t0 = time.perf_counter()
    for i in range(len(m)):
        lam[i] = scipy.linalg.eigh(k[i], m[i])[0]
    return len(m) / (time.perf_counter() - t0), lam


def numpy_batched_rate(m, k):
    import numpy as np

    t0 = time.perf_counter()
    chol = np.linalg.cholesky(m)
    b = np.linalg.solve(chol, k)  # L^-1 K
    a = np.linalg.solve(chol, np.swapaxes(b, 1, 2))  # L^-1 (L^-1 K)^T = L^-1 K L^-T
    a = 0.5 * (a + np.swapaxes(a, 1, 2))
    lam, y = np.linalg.eigh(a)
    x = np.linalg.solve(np.swapaxes(chol, 1, 2), y)  # L^-T y: M-normalised shapes
    seconds = time.perf_counter() - t0
    del x
    return len(m) / seconds, lam


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=16384, help="designs for the throughput runs")
    parser.add_argument("--loop-n", type=int, default=2000, help="designs for the scipy loop")
    parser.add_argument("--quick", action="store_true", help="skip the 10^6 memory run")
    parser.add_argument(
        "--dask", action="store_true", help="also run benchmarks/workers.py: local vs --workers 2"
    )
    parser.add_argument("--child", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(args.child)
        return

    import numpy as np

    from jaxvib.study import default_study

    info = machine()
    print("machine:", json.dumps(info))
    base = default_study().replace(n_samples=args.n)
    print(f"default study, first N = {args.n} designs; scipy loop on {args.loop_n}")

    rate_grad, compile_grad = engine_rate(base, args.n)
    rate_plain, compile_plain = engine_rate(base.replace(gradients=False), args.n)
    m, k = matrices(base, args.n)
    rate_np, lam_np = numpy_batched_rate(m, k)
    rate_sp, lam_sp = scipy_loop_rate(m[: args.loop_n], k[: args.loop_n])
    # the same matrices give the same eigenvalues (relative to the largest, ~1e-12)
    err = np.max(np.abs(lam_np[: args.loop_n] - lam_sp) / np.abs(lam_sp).max(axis=1)[:, None])

    rows = [
        ("engine, no gradients (assemble+solve+MLRF+write)", rate_plain),
        ("engine, with gradients", rate_grad),
        ("numpy batched cholesky+eigh (pre-assembled)", rate_np),
        ("scipy.linalg.eigh loop (pre-assembled)", rate_sp),
    ]
    print(f"\n{'method':<52} {'samples/s':>11} {'x scipy loop':>13}")
    for name, rate in rows:
        print(f"{name:<52} {rate:11.0f} {rate / rate_sp:13.2f}")
    print(f"compile: {compile_plain:.1f} s (no gradients), {compile_grad:.1f} s (gradients)")
    print(f"engine with gradients / without: {rate_grad / rate_plain:.2f}")
    print(f"numpy vs scipy eigenvalues: max relative difference {err:.1e}")

    sizes = [100_000] if args.quick else [100_000, 1_000_000]
    print("\npeak memory, full engine runs (default study, gradients on), fresh process each:")
    for n in sizes:
        out = subprocess.run(
            [sys.executable, __file__, "--child", str(n)],
            check=True,
            capture_output=True,
            text=True,
        )
        r = json.loads(out.stdout.strip().splitlines()[-1])
        print(
            f"  N = {n:>9,}: {r['seconds']:7.1f} s  {r['samples_per_s']:7.0f} samples/s  "
            f"peak RSS {r['peak_rss_mb']:7.0f} MB  (load avg now {os.getloadavg()[0]:.1f})"
        )

    if args.dask:  # the in-process engine against a local Dask cluster, same study and rows
        print("\nin-process engine vs --workers 2 (benchmarks/workers.py):", flush=True)
        script = Path(__file__).with_name("workers.py")
        subprocess.run([sys.executable, str(script), "--setups", "local,w2"], check=True)


if __name__ == "__main__":
    main()
