"""What checking the compile cache costs a warm run: `jaxvib run` of the default study with
the checks (every entry's seal, every loaded program's known-answer replay) and without them.

Run:  python benchmarks/cache_check.py [--n 16384] [--repeat 5] [--json]

One cache is filled by an untimed run; then each round runs two fresh processes on it, one
per arm, in alternating order (a load change on a shared machine hits both alike), each
writing a new run directory. Both arms start through the same wrapper (this file's
``WRAPPER``), which runs the CLI's ``main``; the unchecked arm first replaces the two checks
with their bare reads: ``compile_cache.unseal`` strips the seal without verifying it and
``programs.loaded`` deserializes the program without replaying its known answer. Printed per
arm: median, min and max wall seconds of the process and of the run phase (the run's own
"in X s", which includes loading the programs and their check); the ratios checked /
unchecked of the medians; and the seconds the checked arm spent in the check itself (the
seals' sha256, and the replay's run with its digest: the replay's compile, a load from the
cache, is not the check's, as the unchecked arm pays it at its first call), timed inside its
processes, and their share of the checked run phase.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import statistics
import subprocess
import sys
import tempfile
import time
from importlib import metadata
from pathlib import Path

WRAPPER = r"""
import json, sys, time
arm = sys.argv.pop(1)
spent = {"seal": 0.0, "replay": 0.0}
from jaxvib import compile_cache
from jaxvib.evaluate import program_entries, programs

if arm == "unchecked":
    def unseal(name, data):
        head = len(compile_cache.MAGIC) + 32
        return (data[head:], "") if data.startswith(compile_cache.MAGIC) else (None, "no")

    def loaded(path, signature, like):
        payload = compile_cache.read_entry(path)
        if payload is None:
            return None
        exported, _, _ = program_entries._unpacked(payload, signature)
        program_entries._initialize_lapack()
        import jax
        return jax.jit(exported.call)

    compile_cache.unseal = unseal
    programs.loaded = loaded
else:
    def timed(fn, key):
        def wrapper(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                spent[key] += time.perf_counter() - t0
        return wrapper

    # the replay is dispatched asynchronously: its execution finishes inside known_answer's
    # fetch, so known_answer's time is the replay's run and digest (its compile, a cache
    # load, the unchecked arm pays at its first call instead)
    compile_cache.unseal = timed(compile_cache.unseal, "seal")
    program_entries.known_answer = timed(program_entries.known_answer, "replay")
from jaxvib.cli import main
try:
    main()
except SystemExit as exc:
    if exc.code:
        raise
finally:
    print("CHECK " + json.dumps(spent), file=sys.stderr)
"""


def one_run(arm: str, cache: Path, out: Path, n: int) -> dict:
    """Wall seconds of one process, its run phase and its check seconds."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("JAXVIB_")}
    env["JAXVIB_CACHE_DIR"] = str(cache)
    argv = [sys.executable, "-c", WRAPPER, arm, "run", "-n", str(n), "-o", str(out),
            "--no-progress"]  # fmt: skip
    t0 = time.perf_counter()
    done = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=900)
    wall = time.perf_counter() - t0
    if done.returncode != 0:
        raise RuntimeError(f"{arm} run exited {done.returncode}:\n{done.stderr[-2000:]}")
    phase = re.search(r"samples in ([0-9.]+) s", done.stderr)
    check = next(line for line in done.stderr.splitlines() if line.startswith("CHECK "))
    if "warning:" in done.stderr:
        raise RuntimeError(f"{arm} run warned (the cache is not warm):\n{done.stderr[-2000:]}")
    spent = json.loads(check[len("CHECK ") :])
    return {"wall": wall, "phase": float(phase.group(1)) if phase else float("nan"), **spent}


def summary(rows: list[dict], key: str) -> dict:
    values = [r[key] for r in rows]
    return {"median": statistics.median(values), "min": min(values), "max": max(values)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=16384, help="designs of the default study")
    ap.add_argument("--repeat", type=int, default=5, help="rounds (>= 1)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)
    if args.n < 1 or args.repeat < 1:
        ap.error("--n and --repeat must be >= 1")
    arms = ("checked", "unchecked")
    with tempfile.TemporaryDirectory(prefix="jaxvib-cache-check-") as tmp:
        root = Path(tmp)
        one_run("checked", root / "cache", root / "fill", args.n)  # untimed: fill the cache
        rows: dict[str, list] = {arm: [] for arm in arms}
        for i in range(args.repeat):
            for arm in arms if i % 2 == 0 else arms[::-1]:
                rows[arm].append(one_run(arm, root / "cache", root / f"{arm}-{i}", args.n))
    table = {arm: {k: summary(rows[arm], k) for k in ("wall", "phase")} for arm in arms}
    check = {k: summary(rows["checked"], k) for k in ("seal", "replay")}
    checked, bare = table["checked"], table["unchecked"]
    out = {
        "n": args.n, "repeat": args.repeat, "load_average": os.getloadavg(),
        "versions": {m: metadata.version(m) for m in ("jax", "jaxlib")},
        "machine": f"{platform.machine()} {os.cpu_count()} cores", "arms": table, "check": check,
        "ratio_wall": checked["wall"]["median"] / bare["wall"]["median"],
        "ratio_phase": checked["phase"]["median"] / bare["phase"]["median"],
        "check_share_of_phase": (check["seal"]["median"] + check["replay"]["median"])
        / checked["phase"]["median"],
    }  # fmt: skip
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(f"jax {out['versions']['jax']}, jaxlib {out['versions']['jaxlib']}, {out['machine']},"
          f" load average {', '.join(f'{v:.1f}' for v in out['load_average'])}")  # fmt: skip
    print(f"warm `jaxvib run -n {args.n}` of the default study, {args.repeat} rounds")
    print(f"{'arm':<10} {'wall median (min-max) s':>26} {'run phase median (min-max) s':>30}")
    for arm in arms:
        w, p = table[arm]["wall"], table[arm]["phase"]
        print(f"{arm:<10} {w['median']:>10.2f} ({w['min']:.2f}-{w['max']:.2f})"
              f"{p['median']:>17.2f} ({p['min']:.2f}-{p['max']:.2f})")  # fmt: skip
    print(f"checked / unchecked: wall {out['ratio_wall']:.3f}, run phase {out['ratio_phase']:.3f}")
    print(f"the check itself: seals {check['seal']['median']:.4f} s, replay and digest "
          f"{check['replay']['median']:.4f} s per run = {out['check_share_of_phase']:.1%} of "
          "the checked run phase")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
