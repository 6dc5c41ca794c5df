"""Throughput, stage profile, compile time and memory of jaxvib against scipy/numpy baselines.

Run:  python benchmarks/throughput.py [--quick] [--n 16384] [--repeat 3] [--rule R]
      [--formulation F]

Every row solves the same designs (the default study's first N samples, its model's default
rule and formulation unless overridden) in this one process, so the ratios to the scipy loop
compare like with like on a shared, noisy machine (best of ``--repeat`` for each row):

a. ``scipy.linalg.eigh(K, M)`` one design at a time on pre-assembled matrices (ratio 1.00);
b. numpy batched ``eigh`` of the Cholesky-reduced A = L^-1 K L^-T (and with the reduction);
c. numpy batched ``eigvalsh`` of A (LAPACK's eigenvalue-only rate);
d. JAX building blocks: the assembly alone, ``vmap(eigh)`` of A, Cholesky + triangular solves
   + eigh of (M, K) (``jaxvib.core.modal.generalized_eigh``);
e. the engine's batch evaluator (``jaxvib.evaluate.BatchEvaluator``), no I/O, +/- gradients;
f. end to end through ``jaxvib.driver.run_study`` (sample, assemble, solve, select, labels,
   gradients, Parquet), +/- gradients, default executor; cores used = (process + children CPU
   time) / wall;
g. compile time per study and the latency of a second one-design ``analyse`` (fresh process,
   an empty compile cache, then the same cache again);
h. peak RSS of 1e5 (and without ``--quick`` 1e6) samples with gradients, fresh process each;
i. per-stage profile of the evaluator: cumulative prefixes of the pipeline compiled and timed
   on the same batch; each stage's cost is the difference to the previous prefix.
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

BATCH = 1024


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
        "affinity": len(os.sched_getaffinity(0)),
        "load_avg": [round(v, 2) for v in os.getloadavg()],
        "python": platform.python_version(),
        "jax": jax.__version__,
        "jaxlib": jaxlib.__version__,
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "pyarrow": pyarrow.__version__,
    }


def best(fn, repeat: int) -> float:
    """Best wall time of ``fn()`` over ``repeat`` runs (the machine is shared)."""
    return race([fn], repeat)[0]


CPU_TIMES: list[float] = []  # the last race's best process CPU seconds, per entry


def race(fns, repeat: int) -> list[float]:
    """Best wall time of each of ``fns`` over ``repeat`` rounds, run round-robin so that a
    change of the machine's load hits every entry alike. The best process CPU time of each
    (all threads of this process, no children) is left in ``CPU_TIMES``: on a machine
    shared with other jobs it measures the work, where the wall time measures the share
    of the cores this process got."""
    times = [float("inf")] * len(fns)
    cpus = [float("inf")] * len(fns)
    for _ in range(repeat):
        for i, fn in enumerate(fns):
            c0, t0 = time.process_time(), time.perf_counter()
            fn()
            times[i] = min(times[i], time.perf_counter() - t0)
            cpus[i] = min(cpus[i], time.process_time() - c0)
    CPU_TIMES[:] = cpus
    return times


def batched(fn, arrays, batch: int = BATCH):
    """Run a jitted ``fn`` over leading-axis pieces of ``arrays`` (a dict or tuple of arrays)
    of exactly ``batch`` rows (N is a multiple of it) and block on every result."""
    import jax

    n = len(next(iter(arrays.values())) if isinstance(arrays, dict) else arrays[0])
    out = None
    for lo in range(0, n, batch):
        if isinstance(arrays, dict):
            piece = ({k: v[lo : lo + batch] for k, v in arrays.items()},)
        else:
            piece = tuple(a[lo : lo + batch] for a in arrays)
        out = jax.block_until_ready(fn(*piece))
    return out


def setup(study):
    """(model, targets, p, x, M, K, A) for the study's first n designs (numpy stacks)."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from jaxvib.core.assemble import mass_stiffness
    from jaxvib.models import apply_inputs, get_model

    model = get_model(study.model)
    targets = {v.name: dict(v.targets) for v in study.varied}
    p = {k: jnp.float64(v) for k, v in study.parameters.items()}
    x = study.sample_inputs(0, study.n_samples)

    def one(xi):
        return mass_stiffness(model, apply_inputs(targets, xi, p), formulation=study.formulation)

    fn = jax.jit(jax.vmap(one))
    ms, ks = [], []
    for lo in range(0, study.n_samples, BATCH):
        m, k = fn({a: b[lo : lo + BATCH] for a, b in x.items()})
        ms.append(np.asarray(m))
        ks.append(np.asarray(k))
    m, k = np.concatenate(ms), np.concatenate(ks)
    return model, targets, p, x, m, k, reduce_numpy(m, k)[0]


def reduce_numpy(m, k):
    """(A = L^-1 K L^-T symmetrised, L) by numpy, batched."""
    import numpy as np

    chol = np.linalg.cholesky(m)
    b = np.linalg.solve(chol, k)
    a = np.linalg.solve(chol, np.swapaxes(b, 1, 2))
    return 0.5 * (a + np.swapaxes(a, 1, 2)), chol


def baselines(m, k, a, loop_n: int) -> tuple[list, float]:
    """Entries (name, samples, fn) of the scipy and numpy baselines; the scipy-numpy check."""
    import numpy as np
    import scipy.linalg

    lam_sp = np.empty((loop_n, m.shape[1]))

    def scipy_loop():
        for i in range(loop_n):
            lam_sp[i] = scipy.linalg.eigh(k[i], m[i])[0]

    def numpy_full():
        a2, chol = reduce_numpy(m, k)
        _, y = np.linalg.eigh(a2)
        np.linalg.solve(np.swapaxes(chol, 1, 2), y)

    n = len(m)
    scipy_loop()
    lam_np = np.linalg.eigvalsh(a[:loop_n])
    err = float(np.max(np.abs(lam_np - lam_sp) / np.abs(lam_sp).max(axis=1)[:, None]))
    return [
        ("(a) scipy.linalg.eigh(K, M) loop, pre-assembled", loop_n, scipy_loop),
        ("(b) numpy batched eigh of reduced A", n, lambda: np.linalg.eigh(a)),
        ("(b') numpy Cholesky reduction + eigh + back-transform", n, numpy_full),
        ("(c) numpy batched eigvalsh of reduced A", n, lambda: np.linalg.eigvalsh(a)),
    ], err


def jax_blocks(study, model, targets, p, x, m, k, a) -> list:
    import jax
    import jax.numpy as jnp

    from jaxvib.core.assemble import mass_stiffness
    from jaxvib.core.modal import generalized_eigh
    from jaxvib.models import apply_inputs

    n = study.n_samples

    def assembly(xi):
        return mass_stiffness(model, apply_inputs(targets, xi, p), formulation=study.formulation)

    fns = [  # fmt: skip
        ("(d) JAX assembly alone (x -> M, K)", jax.jit(jax.vmap(assembly)), x),
        ("(d) JAX vmap(eigh) of reduced A", jax.jit(jax.vmap(jnp.linalg.eigh)), (a,)),
        (
            "(d) JAX Cholesky + triangular solves + eigh",
            jax.jit(jax.vmap(generalized_eigh)),
            (m, k),
        ),
    ]
    entries = []
    for name, fn, args in fns:
        batched(fn, {kk: v[:BATCH] for kk, v in args.items()} if isinstance(args, dict) else
                tuple(v[:BATCH] for v in args))  # fmt: skip
        entries.append((name, n, lambda fn=fn, args=args: batched(fn, args)))
    return entries


def evaluator_entries(study, x) -> list:
    from jaxvib.evaluate import BatchEvaluator

    entries = []
    for grads in (False, True):
        ev = BatchEvaluator(study.replace(gradients=grads))
        ev({kk: v[:1] for kk, v in x.items()})
        name = f"(e) batch evaluator, no I/O, gradients={'on' if grads else 'off'}"
        entries.append((name, study.n_samples, lambda ev=ev: ev(x)))
    return entries


def cpu_seconds() -> float:
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def pids_cpu(pids) -> float:
    """User + system CPU seconds of live processes (the kept-open pool's workers)."""
    total, tick = 0.0, os.sysconf("SC_CLK_TCK")
    for pid in pids:
        try:
            fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        total += (int(fields[11]) + int(fields[12])) / tick
    return total


def end_to_end(study, executor: str = "auto") -> tuple[list, dict]:
    """Entries of driver runs +/- gradients (in-process the evaluator is compiled first and
    passed in; a pool's workers pay their own start-up, included) and their run records."""
    from jaxvib import driver
    from jaxvib.evaluate import BatchEvaluator

    entries, records = [], {}
    for grads in (False, True):
        s = study.replace(gradients=grads)
        ev = BatchEvaluator(s)
        ev({kk: v[:1] for kk, v in s.sample_inputs(0, 1).items()})

        def run(s=s, ev=ev, grads=grads):
            with tempfile.TemporaryDirectory() as tmp:
                t0, c0 = time.perf_counter(), cpu_seconds()
                res = driver.run_study(s, Path(tmp) / "run", executor=executor, evaluator=ev)
                wall = time.perf_counter() - t0
                rec = {**res.to_dict(), "cores_measured": (cpu_seconds() - c0) / wall}
                rec["wall"] = wall
            if grads not in records or wall < records[grads]["wall"]:
                records[grads] = rec

        name = f"(f) end to end (driver, executor={executor}), gradients={'on' if grads else 'off'}"
        entries.append((name, s.n_samples, run))
    # the process pool kept open across rounds: the first round pays its start-up (spawn,
    # import, compile per worker), the best round is warm
    from jaxvib.driver.executors import ProcessPool
    from jaxvib.jaxsetup import cpu_cores

    pool = ProcessPool(cpu_cores())
    s = study.replace(gradients=True)
    workers: set[int] = set()  # the pool's worker PIDs, from the records of the chunks they wrote

    def run_pool():
        with tempfile.TemporaryDirectory() as tmp:
            t0, c0 = time.perf_counter(), cpu_seconds() + pids_cpu(workers)
            res = driver.run_study(
                s, Path(tmp) / "run", executor=pool, progress=lambda r, *_: workers.add(r.pid)
            )
            wall = time.perf_counter() - t0
            c1 = cpu_seconds() + pids_cpu(workers)
            rec = {**res.to_dict(), "cores_measured": (c1 - c0) / wall, "wall": wall}
        if "pool" not in records or wall < records["pool"]["wall"]:
            records["pool"] = rec

    name = f"(f) end to end (driver, kept-open pool of {pool.workers}, warm), gradients=on"
    entries.append((name, s.n_samples, run_pool))
    records["_pool"] = pool
    return entries, records


def stage_profile(study, x, repeat: int, size: int = 2 * BATCH) -> list:
    """[(stage, us/sample)] by cumulative prefixes of the evaluator's own stages
    (:mod:`jaxvib.evaluate.one`: assemble, solve, select + status + outputs, gradient; then
    the host stage and the Parquet write) on the same designs (the first ``size``), each timed
    as the best of ``4 * repeat`` short rounds, round-robin."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from jaxvib import store
    from jaxvib.core.mlrf import parse_rule
    from jaxvib.core.modal import mass_resolved
    from jaxvib.core.selection import bind
    from jaxvib.driver.spec import part_spec
    from jaxvib.evaluate import BatchEvaluator
    from jaxvib.evaluate import one as stages
    from jaxvib.evaluate.devices import Mapped, fetch
    from jaxvib.models import get_model
    from jaxvib.store.schema import rows_table

    model = get_model(study.model)
    form = study.formulation
    rule = bind(parse_rule(study.rule, model), model, study.parameters, formulation=form)
    p = {kk: jnp.float64(v) for kk, v in study.parameters.items()}
    targets = {v.name: dict(v.targets) for v in study.varied}
    # the compiled batch's own plan: the spectral solve where it serves (one.solve_spectral)
    plan = stages.make_plan(model, formulation=form, rule=rule, inputs=targets,
                            n_frequencies=study.n_frequencies, spectral=True)  # fmt: skip
    force = jnp.int32(-1)

    # each prefix is one program from the inputs, as the evaluator's (jaxvib.evaluate.compiled)
    def assembled(xi):
        return stages.assemble(plan, xi, p)[1:]

    def solved(xi):
        full, m, k = stages.assemble(plan, xi, p)
        return stages.solve(plan, full, m, k)

    def selected(xi):
        full, m, k = stages.assemble(plan, xi, p)
        modes = stages.solve(plan, full, m, k)
        pick = stages.select(plan, modes, m, force)
        mass_ok = mass_resolved(m, plan.diagonal)
        status = stages.status_of(plan, modes, mass_ok, pick, force)
        return stages.outputs(plan, full, modes, m, mass_ok, pick, status)

    prefixes = [  # fmt: skip
        ("assemble (M, K)", assembled),
        (
            "solve (spectral: sytrd, eigenvalues, one DOF's row, one shape)"
            if plan.spectral
            else "solve (reduction, eigh, back-transform)",
            solved,
        ),
        ("select, status, outputs (selected mode's shares, top-2 DOFs, diagnostics)", selected),
        (
            "gradient (energies at the cluster's modes)",
            lambda xi: stages.evaluate_stages(plan, xi, p, force, True),
        ),
    ]
    x = {kk: v[:size] for kk, v in x.items()}
    repeat = 4 * repeat
    n = size
    fns = []

    def checksum(fn):
        # one scalar per design that depends on every output of the prefix: the cost of the
        # computation, not of writing its (n, 23, 23) intermediates back to memory
        def one(xi):
            leaves = jax.tree_util.tree_leaves(fn(xi))
            return sum(jnp.sum(jnp.asarray(v, dtype=jnp.float64)) for v in leaves)

        return one

    # every prefix runs as the evaluator runs its pass (jaxvib.evaluate.devices.Mapped: each
    # piece split over this process's devices), so the host stage below, the evaluator's
    # whole call less the last prefix, compares like with like
    pieces = [{kk: v[lo : lo + BATCH] for kk, v in x.items()} for lo in range(0, n, BATCH)]
    for _, fn in prefixes:
        f = Mapped(checksum(fn), (0,))
        fetch(f(pieces[0]))

        def timed_prefix(f=f):
            return [fetch(f(xi)) for xi in pieces]

        fns.append(timed_prefix)
    # 0.5's gradient, from every mode: timed in the same race, outside the chain of prefixes
    every = stages.make_plan(model, formulation=form, rule=rule, inputs=targets,
                             n_frequencies=study.n_frequencies, gradient_columns=None)  # fmt: skip
    f_every = Mapped(checksum(lambda xi: stages.evaluate_stages(every, xi, p, force, True)), (0,))
    fetch(f_every(pieces[0]))
    # host side: the evaluator's full call (device work, its outputs, post-processing and
    # labels) minus the last prefix; then building the Arrow rows and writing the parts
    s = study.replace(gradients=True)
    ev = BatchEvaluator(s, batch_size=BATCH)
    out = ev(x)
    fns.append(lambda: ev(x))
    with tempfile.TemporaryDirectory() as tmp:
        spec = part_spec(s)
        meta = store.part_metadata(spec, 0, 0, n)
        fns.append(
            lambda: store.write_part(Path(tmp), 0, rows_table(spec, 0, x, out, out.gradient), meta)
        )
        times = race(fns + [lambda: [fetch(f_every(xi)) for xi in pieces]], repeat)
    cpus = list(CPU_TIMES)
    every_wall, every_cpu = times.pop() - times[2], cpus.pop() - cpus[2]
    times[-1] += times[-2]
    names = [name for name, _ in prefixes] + [
        "host: outputs, labels (and a mac rule's tracking of its ambiguous rows)",
        "rows (Arrow) + Parquet write",
    ]
    cpus[-1] += cpus[-2]
    cost = np.diff([0.0] + times) / n * 1e6
    cost_cpu = np.diff([0.0] + cpus) / n * 1e6
    rows = list(zip(names, cost, cost_cpu, strict=True))
    reference = "(not in the total) 0.5's gradient, from every mode"
    return rows + [(reference, every_wall / n * 1e6, every_cpu / n * 1e6)]


def print_profile(prof) -> None:
    extra = [row for row in prof if row[0].startswith("(not in the total)")]
    prof = [row for row in prof if row not in extra]
    total = sum(c for _, c, _ in prof)
    total_cpu = sum(c for _, _, c in prof)
    print("\nper-stage profile (cumulative prefixes, same designs, gradients on):")
    print("| stage | us/sample (wall) | share | us/sample (CPU) | share |")
    print("|---|---:|---:|---:|---:|")
    for name, c, cc in prof:
        print(f"| {name} | {c:.1f} | {c / total:.0%} | {cc:.1f} | {cc / total_cpu:.0%} |")
    print(f"| total | {total:.1f} | 100% | {total_cpu:.1f} | 100% |")
    for name, c, cc in extra:
        print(f"| {name} | {c:.1f} | | {cc:.1f} | |")


def child_compile(study_text: str) -> None:
    """In a fresh process: compile time of each study variant and analyse's latencies."""
    import numpy as np

    from jaxvib.evaluate import BatchEvaluator, analyse
    from jaxvib.models import get_model
    from jaxvib.study import parse_study_text

    study = parse_study_text(study_text, source="<benchmark>")
    res = {}
    # the study as given first (the default study's gradients are on): its compile pays the
    # process's first JAX and LAPACK set-up, as a user's first run does
    # (the design is sampled first: the sampler's own import, scipy.stats, is not compile)
    first = {kk: v[:1] for kk, v in study.sample_inputs(0, 1).items()}
    for grads in (study.gradients, not study.gradients):
        s = study.replace(gradients=grads)
        t0 = time.perf_counter()
        ev = BatchEvaluator(s)
        ev(first)
        res[f"compile_s_gradients_{'on' if grads else 'off'}"] = time.perf_counter() - t0
    model = get_model(study.model)
    params = model.reference_parameters().values
    for grads in (False, True):
        lat = []
        for _ in range(3):
            t0 = time.perf_counter()
            rep = analyse(model, params, formulation=study.formulation, rule=study.rule,
                          gradient=grads)  # fmt: skip
            lat.append(time.perf_counter() - t0)
        tag = "on" if grads else "off"
        res[f"analyse_first_s_gradient_{tag}"] = lat[0]
        res[f"analyse_second_s_gradient_{tag}"] = float(np.min(lat[1:]))
        del rep
    print(json.dumps(res))


def child_memory(study_text: str, n: int, executor: str = "auto") -> None:
    """One full driver run (gradients on) of n samples on ``executor``: time, cores, peak RSS
    of this process, the peak of the sum over this process and its workers (sampled every
    0.1 s), and the chunks' times: the median interval between chunks landing in the first
    and the last quarter of the run (a per-chunk cost that grows with the chunks done, a
    manifest rewrite of every chunk so far, would show as a ratio above 1)."""
    import threading

    import numpy as np
    import psutil

    from jaxvib import driver
    from jaxvib.study import parse_study_text

    study = parse_study_text(study_text, source="<benchmark>").replace(n_samples=n, gradients=True)
    me, peak, stop = psutil.Process(), [0.0], threading.Event()

    def sample():  # plain Python, no JAX: safe beside the run
        while not stop.wait(0.1):
            total = 0
            for proc in [me, *me.children(recursive=True)]:
                try:
                    total += proc.memory_info().rss
                except psutil.Error:
                    pass
            peak[0] = max(peak[0], total / 2**20)

    landed = []
    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    with tempfile.TemporaryDirectory() as tmp:
        t0, c0 = time.perf_counter(), cpu_seconds()
        workers = {"workers": os.cpu_count()} if executor == "dask" else {}  # a local cluster
        rec = driver.run_study(
            study,
            Path(tmp) / "run",
            executor=executor,
            progress=lambda *_: landed.append(time.perf_counter()),
            **workers,
        )
        wall = time.perf_counter() - t0
        cores = (cpu_seconds() - c0) / wall
    stop.set()
    rec = rec.to_dict()
    gaps = np.diff(landed)
    q = max(len(gaps) // 4, 1)
    own = peak_rss_mb()
    kids = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024  # KiB on Linux
    print(json.dumps({"n": n, "seconds": wall, "samples_per_s": n / wall, "cores": cores,
                      "peak_rss_mb": own, "peak_child_rss_mb": kids, "peak_tree_mb": peak[0],
                      "chunks": len(landed), "first_quarter_chunk_s": float(np.median(gaps[:q])),
                      "last_quarter_chunk_s": float(np.median(gaps[-q:])),
                      "executor": rec["executor"], "failed": rec["failed"]}))  # fmt: skip


def peak_rss_mb() -> float:
    """This process's peak resident memory since its exec (``VmHWM``): ``ru_maxrss`` keeps
    the forking parent's size across exec, and this benchmark's parent holds ~1.2 GB of
    baseline matrices, so it read 1217 MB for a run whose own peak was 644 MB."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # pragma: no cover


def in_child(*args: str, env: dict | None = None) -> dict:
    full = None if env is None else {**os.environ, **env}
    out = subprocess.run(
        [sys.executable, __file__, "--child", *args],
        check=True, capture_output=True, text=True, env=full,
    )  # fmt: skip
    return json.loads(out.stdout.strip().splitlines()[-1])


def study_of(args):
    from jaxvib.study import default_study

    study = default_study().replace(n_samples=args.n)
    changes = {}
    if args.rule:
        changes["rule"] = args.rule
    if args.formulation:
        changes["formulation"] = args.formulation
    return study.replace(**changes) if changes else study


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=16384, help="designs (a multiple of 1024)")
    parser.add_argument("--loop-n", type=int, default=4096, help="designs for the scipy loop")
    parser.add_argument("--repeat", type=int, default=3, help="best of this many runs per row")
    parser.add_argument("--quick", action="store_true", help="skip the 10^6 memory run")
    parser.add_argument("--rule", help="override the default study's rule")
    parser.add_argument("--formulation", help="override the default study's formulation")
    parser.add_argument("--no-profile", action="store_true", help="skip the stage profile")
    parser.add_argument("--stages", action="store_true", help="only the stage profile")
    parser.add_argument("--memory", help="only the memory runs, on these executors (a,b,..)")
    parser.add_argument("--sizes", default="", help="the memory runs' sizes (default 1e5, 1e6)")
    parser.add_argument("--manifest", action="store_true", help="only what a landed chunk writes")
    parser.add_argument("--child", nargs="+", help=argparse.SUPPRESS)
    args = parser.parse_args()
    import jaxvib

    jaxvib.configure()  # float64, one CPU device per core, the compile cache (as the CLI)
    if args.child:
        kind, text = args.child[0], Path(args.child[1]).read_text()
        if kind == "compile":
            child_compile(text)
        else:
            child_memory(text, int(kind), *args.child[2:])
        return
    if args.n % BATCH:
        parser.error(f"--n must be a multiple of {BATCH}")

    study = study_of(args)
    print("machine:", json.dumps(machine()))
    if args.stages:
        print_profile(stage_profile(study, study.sample_inputs(0, args.n), args.repeat))
        return
    if args.memory:
        memory_runs(args, study, args.memory.split(","))
        return
    if args.manifest:
        manifest_times(study, args.repeat)
        return
    print(
        f"study: default ({study.formulation}, rule {study.rule!r}, {study.design}), first "
        f"N = {args.n} designs, {len(study.varied)} varied inputs; scipy loop on the first "
        f"{min(args.loop_n, args.n)}; best of {args.repeat}"
    )
    model, targets, p, x, m, k, a = setup(study)
    base, err = baselines(m, k, a, min(args.loop_n, args.n))
    e2e, records = end_to_end(study)
    entries = base + jax_blocks(study, model, targets, p, x, m, k, a)
    entries += evaluator_entries(study, x) + e2e
    seconds = race([fn for _, _, fn in entries], args.repeat)
    cpu_rates = [n / c for (_, n, _), c in zip(entries, CPU_TIMES, strict=True)]
    rows = [(name, n / t) for (name, n, _), t in zip(entries, seconds, strict=True)]
    records.pop("_pool").close()
    ev_rows, e2e_rows = rows[-5:-3], rows[-3:-1]
    ref = rows[0][1]
    print(
        "\n| method | samples/s | x scipy loop | x scipy loop, by this process's CPU time |"
        "\n|---|---:|---:|---:|"
    )
    for (name, rate), cpu_rate in zip(rows, cpu_rates, strict=True):
        by_cpu = "(workers)" if "pool" in name else f"{cpu_rate / cpu_rates[0]:.2f}"
        print(f"| {name} | {rate:.0f} | {rate / ref:.2f} | {by_cpu} |")
    grad_cost = e2e_rows[0][1] / e2e_rows[1][1]
    print(f"\nend to end, gradients cost x{grad_cost:.2f} the forward pipeline; evaluator x"
          f"{ev_rows[0][1] / ev_rows[1][1]:.2f}")  # fmt: skip
    for g, rec in records.items():
        tag = {False: "off", True: "on", "pool": "on, kept-open pool"}[g]
        print(f"cores used, gradients={tag}: {rec['cores_measured']:.2f} (driver's record: "
              f"{rec['cores_used']:.2f}; executor {rec['executor']})")  # fmt: skip
    print(f"numpy vs scipy eigenvalues: max difference / lambda_max {err:.1e}")
    print(f"load average now: {os.getloadavg()[0]:.2f}")

    if not args.no_profile:
        print_profile(stage_profile(study, x, args.repeat))

    with tempfile.TemporaryDirectory() as tmp:
        text = Path(tmp) / "study.toml"
        text.write_text(study.to_toml())
        # an empty compile cache (trace, export, compile), then the same one again (load)
        cache = {"JAXVIB_CACHE_DIR": str(Path(tmp) / "cache")}
        for label in ("empty compile cache", "the same cache again"):
            c = in_child("compile", str(text), env=cache)
            print(
                f"\ncompile (fresh process, {label}; the study's own first): "
                f"{c['compile_s_gradients_on']:.2f} s with gradients, "
                f"{c['compile_s_gradients_off']:.2f} s without; one-design "
                f"analyse: first {c['analyse_first_s_gradient_off']:.2f} s, second "
                f"{c['analyse_second_s_gradient_off'] * 1e3:.0f} ms (gradient: first "
                f"{c['analyse_first_s_gradient_on']:.2f} s, second "
                f"{c['analyse_second_s_gradient_on'] * 1e3:.0f} ms)"
            )
    memory_runs(args, study, ["auto"])


def manifest_times(study, repeat: int) -> None:
    """What the driver writes as each chunk lands, with 1, 245 (10^6 rows of 4096) and 2450
    chunks done, best of ``repeat``: one line appended to the manifest's journal (what it
    does), beside the whole manifest rewritten (what 0.6 did, and what a run's start and end
    still do once)."""
    from jaxvib.driver.spec import run_spec
    from jaxvib.store import journal
    from jaxvib.store.manifest import read_manifest, write_manifest

    study = study.replace(n_samples=10_000_000)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        spec = run_spec(study, out)
        for n in (1, 245, 2450):
            done, digests = {c: 4096 for c in range(n)}, {c: "0" * 64 for c in range(n)}

            def rewrite(done=done, digests=digests):
                write_manifest(out, spec, done, n_chunks=2450, digests=digests)

            t_rewrite = best(rewrite, repeat)
            token = write_manifest(out, spec, {}, n_chunks=2450)["journal"]
            for c in range(n - 1):
                journal.append(out, token, c, 4096, "0" * 64)

            def append(n=n, token=token):
                journal.append(out, token, n - 1, 4096, "0" * 64)

            t_append = best(append, repeat)
            assert len(read_manifest(out)["chunks_done"]) == n
            print(f"with {n:>4} chunks done: journal line {t_append * 1e3:.1f} ms, whole "
                  f"manifest rewrite {t_rewrite * 1e3:.1f} ms ({t_rewrite / t_append:.1f}x)")


def memory_runs(args, study, executors) -> None:
    """Peak memory, rate and chunk times of driver runs, a fresh process each; the scipy
    loop's rate measured in this process before and after each run (their mean is the
    run's baseline: the load of a shared machine drifts over a long run)."""
    sizes = [100_000] if args.quick else [100_000, 1_000_000]
    sizes = [int(float(v)) for v in args.sizes.split(",")] if args.sizes else sizes
    loop_n = min(args.loop_n, study.n_samples, 2048)
    _, _, _, _, m, k, a = setup(study.replace(n_samples=max(loop_n, BATCH)))
    loop = baselines(m[:loop_n], k[:loop_n], a[:loop_n], loop_n)[0][0][2]

    def loop_rate() -> float:
        return loop_n / best(loop, args.repeat)

    print("peak memory, driver runs with gradients, fresh process each:")
    with tempfile.TemporaryDirectory() as tmp:
        text = Path(tmp) / "study.toml"
        text.write_text(study.to_toml())
        before = loop_rate()
        for executor in executors:
            for size in sizes:
                r = in_child(str(size), str(text), executor)
                after = loop_rate()
                ref, before = 0.5 * (before + after), after
                print(
                    f"  N = {size:>9,} {executor}: {r['seconds']:6.1f} s "
                    f"{r['samples_per_s']:7.0f} samples/s = {r['samples_per_s'] / ref:.2f}x "
                    f"the scipy loop ({ref:.0f}/s) {r['cores']:.2f} cores ({r['executor']}); "
                    f"peak RSS {r['peak_rss_mb']:.0f} MB, with its workers "
                    f"{r['peak_tree_mb']:.0f} MB (sampled sum); {r['chunks']} chunks, median "
                    f"{r['first_quarter_chunk_s'] * 1e3:.0f} ms apart in the first quarter, "
                    f"{r['last_quarter_chunk_s'] * 1e3:.0f} ms in the last; load avg "
                    f"{os.getloadavg()[0]:.1f}"
                )


if __name__ == "__main__":
    main()
