"""What Dask buys on this machine: the in-process engine against local Dask clusters.

Same study (the built-in default study, resized), same N, gradients off and on. Each setup
is measured warm: the study's evaluator is compiled first (in this process, or on every
worker through ``client.run``), then a full run into a fresh directory is timed, sampling,
evaluation, Parquet parts and (for Dask) scheduling included. The one-off cost of starting
the cluster and compiling is printed apart. Every run's rows are checked equal to the
in-process run's. Ratios are against the in-process engine measured in the same run.

    python3 benchmarks/workers.py                      # N = 32768, chunk 2048
    python3 benchmarks/workers.py --n 20000 --chunk 1000 --setups local,w2 --repeat 2

Setups: ``local`` (in-process engine, this process's XLA threads), ``w1``/``w2`` (Dask,
1 or 2 one-thread worker processes with one XLA thread each: :data:`WORKER_XLA_FLAGS`),
``w2x`` (2 workers with XLA's default threads).
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import shutil
import sys
import tempfile
import time
from pathlib import Path

SETUPS = {
    "local": (None, None),
    "w1": (1, True),
    "w2": (2, True),
    "w2x": (2, False),
}


def _warm(study_text: str) -> float:
    """On a worker: compile the study's evaluator (cached per process); seconds taken."""
    from jaxvib.distributed import worker_evaluator
    from jaxvib.sampling import sample_inputs
    from jaxvib.study import parse_study_text

    t0 = time.perf_counter()
    study = parse_study_text(study_text, source="<benchmark>")
    worker_evaluator(study)(sample_inputs(study, 0, min(study.chunk_size, study.n_samples)))
    return time.perf_counter() - t0


def _cpu_seconds() -> float:
    """User + system CPU seconds of this process so far (all its threads)."""
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def _rows(out_dir: Path):
    from jaxvib.store import read_results

    return read_results(out_dir)


def _differences(rows, base) -> str:
    """Which columns of ``rows`` differ from ``base`` and by how much ("" if none)."""
    if list(rows.columns) != list(base.columns) or len(rows) != len(base):
        return f"columns/length differ: {list(rows.columns)} x {len(rows)}"
    out = []
    for col in base.columns:
        a, b = rows[col], base[col]
        if a.equals(b):
            continue
        if a.dtype.kind == "f":
            d = (a - b).abs()
            out.append(f"{col}: {int((d > 0).sum())} rows, max |diff| {d.max():.3g}")
        else:
            out.append(f"{col}: {int((a.astype(str) != b.astype(str)).sum())} rows")
    return "; ".join(out)


def _load() -> str:
    return "/".join(f"{x:.1f}" for x in os.getloadavg())


def measure(setup: str, study, scratch: Path, repeat: int) -> dict:
    """Best-of-``repeat`` warm samples/s of one setup, its CPU seconds per 1000 samples
    (client and workers together) and its start-up seconds."""
    from jaxvib import distributed as jd
    from jaxvib import engine
    from jaxvib.evaluate import BatchEvaluator

    workers, single = SETUPS[setup]
    load0 = _load()
    t0 = time.perf_counter()
    rates, cpus, client_cpus, outs = [], [], [], []
    if workers is None:
        evaluator = BatchEvaluator(study)
        _warm_local(study, evaluator)
        startup = time.perf_counter() - t0
        for r in range(repeat):
            out = scratch / f"{setup}-{r}"
            cpu0 = _cpu_seconds()
            info = engine.run_study(study, out, progress=False, evaluator=evaluator)
            cpus.append(_cpu_seconds() - cpu0)
            client_cpus.append(cpus[-1])
            rates.append(info["samples_per_s"])
            outs.append(out)
    else:
        with jd.local_cluster(workers, single_thread_xla=single) as cluster:
            with jd.open_client(scheduler=cluster.scheduler_address, connect_timeout=30) as c:
                c.wait_for_workers(workers, timeout=120)
                c.run(_warm, study.to_toml())
                startup = time.perf_counter() - t0
                for r in range(repeat):
                    out = scratch / f"{setup}-{r}"
                    own0, cpu0 = _cpu_seconds(), sum(c.run(_cpu_seconds).values())
                    info = jd.run_on_client(c, study, out, progress=False)
                    own = _cpu_seconds() - own0
                    cpus.append(sum(c.run(_cpu_seconds).values()) - cpu0 + own)
                    client_cpus.append(own)
                    rates.append(info["samples_per_s"])
                    outs.append(out)
    best = rates.index(max(rates))
    return {
        "setup": setup,
        "rate": rates[best],
        "rates": rates,
        "cpu_per_k": 1000 * cpus[best] / study.n_samples,
        "cores": cpus[best] * rates[best] / study.n_samples,
        "client_cores": client_cpus[best] * rates[best] / study.n_samples,
        "startup": startup,
        "out": outs[0],
        "load": f"{load0} -> {_load()}",
    }


def _warm_local(study, evaluator) -> None:
    from jaxvib.sampling import sample_inputs

    evaluator(sample_inputs(study, 0, min(study.chunk_size, study.n_samples)))


def _describe(setup: str) -> str:
    workers, single = SETUPS[setup]
    if workers is None:
        return "in-process engine"
    xla = "1 XLA thread each" if single else "default XLA threads"
    return f"--workers {workers} ({xla})"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=32768, help="samples per run")
    parser.add_argument("--chunk", type=int, default=2048, help="chunk size")
    parser.add_argument("--setups", default="local,w1,w2,w2x", help="comma-separated")
    parser.add_argument("--gradients", default="off,on", help="off, on or off,on")
    parser.add_argument("--repeat", type=int, default=1, help="timed runs per setup (best)")
    args = parser.parse_args()

    import dask
    import distributed
    import jax
    import jaxlib
    import numpy as np

    import jaxvib
    from jaxvib.distributed import WORKER_XLA_FLAGS
    from jaxvib.study import default_study

    setups = [s.strip() for s in args.setups.split(",")]
    unknown = [s for s in setups if s not in SETUPS]
    if unknown:
        sys.exit(f"unknown setups {unknown}; choose from {list(SETUPS)}")
    print(
        f"machine: {platform.machine()} {platform.processor() or ''} {os.cpu_count()} cores, "
        f"{platform.system()} {platform.release()}, Python {platform.python_version()}"
    )
    print(
        f"versions: jaxvib {jaxvib.__version__}, jax {jax.__version__}, jaxlib "
        f"{jaxlib.__version__}, numpy {np.__version__}, dask {dask.__version__}, "
        f"distributed {distributed.__version__}"
    )
    print(
        f"this process XLA_FLAGS={os.environ.get('XLA_FLAGS', '')!r}; workers' one-thread "
        f"flags: {WORKER_XLA_FLAGS!r}"
    )
    print(f"load average before: {_load()}  (1/5/15 min; {os.cpu_count()} cores)")
    print(f"study: built-in default (6 inputs, sobol), N={args.n}, chunk {args.chunk}\n")
    scratch = Path(tempfile.mkdtemp(prefix="jaxvib-bench-workers-"))
    try:
        for i, grad in enumerate(g.strip() for g in args.gradients.split(",")):
            study = default_study().replace(
                n_samples=args.n, chunk_size=args.chunk, gradients=grad == "on"
            )
            print(f"gradients {grad}:")
            print(
                f"  {'setup':36s} {'samples/s':>9s} {'ratio':>5s} {'cpu s/1k':>8s} "
                f"{'cores':>5s} {'client':>6s} {'start':>7s}  rows  load avg (before -> after)"
            )
            base = None
            for setup in setups:
                m = measure(setup, study, scratch / f"{i}-grad-{grad}", args.repeat)
                rows = _rows(m["out"])
                if base is None:
                    base = m | {"rows": rows}
                diff = _differences(rows, base["rows"])
                same = "DIFFER" if diff else "same"
                ratio = m["rate"] / base["rate"]
                print(
                    f"  {_describe(setup):36s} {m['rate']:9.0f} {ratio:5.2f} "
                    f"{m['cpu_per_k']:8.3f} {m['cores']:5.2f} {m['client_cores']:6.2f} "
                    f"{m['startup']:6.1f}s  {same}  {m['load']}",
                    flush=True,
                )
                if diff:
                    print(f"    rows differ from the {_describe(setups[0])}'s: {diff}")
            print(
                f"  ratio: samples/s over the {_describe(setups[0])}'s; cpu s/1k: CPU seconds"
                " per 1000 samples (client + workers); cores: CPU s / wall s of the timed run;"
                " client: the client process's part; start: cluster start + compile (s)\n"
            )
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    print(f"load average after: {_load()}")


if __name__ == "__main__":
    main()
