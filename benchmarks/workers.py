"""In-process against the local process pool (and Dask): rate, cores used, peak RSS.

Each setup runs in a fresh Python process, cold (start-up and compilation included, as a
user's ``jaxvib run`` pays them), on the same study and N into a fresh directory; every
run's rows are checked bit-identical to the in-process run's. Cores used = (user + system
CPU time of the process and its children) / wall time. Peak RSS: the parent's, and the
largest child's (``ru_maxrss`` of RUSAGE_SELF / RUSAGE_CHILDREN).

    python3 benchmarks/workers.py                          # default study, N = 65536
    python3 benchmarks/workers.py --n 16384 --setups inprocess,pool2 --no-gradients

Setups: ``inprocess``, ``poolK`` (K worker processes, one XLA thread each), ``daskK``
(a local Dask cluster of K workers; needs jaxvib[dask]).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

CHILD = r"""
import json, os, resource, sys, time
from jaxvib.driver import run_study
from jaxvib.study import default_study
n, chunk = int(sys.argv[1]), int(sys.argv[2])
gradients, setup, out = sys.argv[3] == "1", sys.argv[4], sys.argv[5]
study = default_study().replace(n_samples=n, chunk_size=chunk, gradients=gradients, design="mc")
kwargs = {"executor": "inprocess"}
if setup.startswith("pool"):
    kwargs = {"executor": "pool", "processes": int(setup[4:])}
elif setup.startswith("dask"):
    kwargs = {"workers": int(setup[4:])}
t0 = time.perf_counter(); c0 = os.times()
info = run_study(study, out, **kwargs)
wall = time.perf_counter() - t0; c1 = os.times()
keys = ("user", "system", "children_user", "children_system")
cpu = sum(getattr(c1, k) - getattr(c0, k) for k in keys)
self_rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
child_rss = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
print(json.dumps({"wall": wall, "rate": n / wall, "cores": cpu / wall, "rss_mb": self_rss,
                  "child_rss_mb": child_rss, "executor": info.executor}))
"""


def run_setup(setup: str, n: int, chunk: int, gradients: bool, out: Path) -> dict:
    cmd = [
        sys.executable,
        "-c",
        CHILD,
        str(n),
        str(chunk),
        "1" if gradients else "0",
        setup,
        str(out),
    ]
    res = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if res.returncode != 0:
        raise SystemExit(f"{setup} failed:\n{res.stderr[-3000:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=65536)
    parser.add_argument("--chunk", type=int, default=4096)
    parser.add_argument("--setups", default="inprocess,pool2")
    parser.add_argument("--no-gradients", action="store_true")
    args = parser.parse_args()
    import pandas as pd

    from jaxvib.store import read_results

    print(
        f"# {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"load average {os.getloadavg()[0]:.2f}, python {platform.python_version()}"
    )
    print(
        f"# default study (mc), N = {args.n}, chunk {args.chunk}, "
        f"gradients {'off' if args.no_gradients else 'on'}; cold runs (start-up included)"
    )
    print(
        "| setup | samples/s | ratio | cores used | wall s | peak RSS MB (parent / largest child) |"
    )
    print("|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        base, reference = None, None
        for setup in args.setups.split(","):
            out = Path(tmp) / setup
            r = run_setup(setup, args.n, args.chunk, not args.no_gradients, out)
            rows = read_results(out)
            if reference is None:
                reference, base = rows, r["rate"]
            else:
                pd.testing.assert_frame_equal(rows, reference, check_exact=True)
            print(
                f"| {setup} ({r['executor']}) | {r['rate']:.0f} | {r['rate'] / base:.2f} | "
                f"{r['cores']:.2f} | {r['wall']:.1f} | "
                f"{r['rss_mb']:.0f} / {r['child_rss_mb']:.0f} |"
            )
    print(f"# rows of every setup bit-identical; load average at the end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
