"""Whole-process timings of the commands a user meets first, and the peer, paired.

Run:  python benchmarks/startup.py [--n 16384] [--repeat 3] [--grow 65536,262144]
      [--big 1000000] [--json]

Each case is one fresh process (``python -m jaxvib ...`` or ``python benchmarks/peer.py``),
timed from start to exit; the cases run interleaved, round after round (``--repeat``
rounds), so a load change on a shared machine hits every case alike. Printed per case:
median, min and max wall seconds, the median peak RSS of the process (its ``ru_maxrss``
from ``wait4``: the largest of it and the children it waited for, the VmHWM of a one-process
run) and, for a run, how many times faster than the peer at the same n it is.

Cases: ``jaxvib run`` of the default study at ``--n`` designs with a cold compile cache
(an empty ``JAXVIB_CACHE_DIR`` every time) and a warm one (filled by an untimed first run);
the peer (benchmarks/peer.py, same designs); ``--version``, ``--help``, ``params``,
``summary`` of a run, ``modes`` (cold and warm), a bare ``import jax`` (the floor of every
command that computes, printed with the jax, jaxlib and ml_dtypes versions); then ``--grow``
sizes of run and peer (warm cache) for the gap as N grows; and one ``jaxvib run -n BIG`` for
its peak RSS (``--big 0`` skips it). Every run writes into a new directory (a run into an
existing one would resume and compute nothing).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from importlib import metadata
from pathlib import Path

HERE = Path(__file__).resolve().parent


def timed(argv: list[str], env: dict[str, str]) -> tuple[float, float, int]:
    """(wall seconds, peak RSS MB, exit code) of one process."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(argv, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    err = proc.stderr.read().decode(errors="replace") if proc.stderr else ""
    proc.stderr.close()
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)} exited {proc.returncode}:\n{err[-2000:]}")
    return wall, usage.ru_maxrss / 1024.0, proc.returncode


class Cases:
    """The cases of one benchmark, their fresh directories and their two compile caches."""

    def __init__(self, root: Path, n: int):
        self.root, self.n, self.count = root, n, 0
        self.warm = root / "cache-warm"
        self.summary_dir = root / "summary-run"

    def fresh(self, name: str) -> Path:
        self.count += 1
        return self.root / f"{name}-{self.count}"

    def env(self, cache: str) -> dict[str, str]:
        env = dict(os.environ)
        env["JAXVIB_CACHE_DIR"] = str(self.warm if cache == "warm" else self.fresh("cache"))
        env.pop("JAXVIB_NO_COMPILE_CACHE", None)
        return env

    def argv(self, case: str, n: int, out: Path | None = None) -> list[str]:
        jaxvib = [sys.executable, "-m", "jaxvib"]
        if case == "run":
            out = out or self.fresh("run")
            return [*jaxvib, "run", "-n", str(n), "-o", str(out), "--no-progress"]
        if case == "peer":
            out = self.fresh("peer") / "peer.parquet"
            return [sys.executable, str(HERE / "peer.py"), "--n", str(n), "--out", str(out)]
        if case == "summary":
            return [*jaxvib, "summary", str(self.summary_dir)]
        if case == "modes":
            return [*jaxvib, "modes"]
        if case == "import jax":  # the floor under every command that computes
            return [sys.executable, "-c", "import jax"]
        return [*jaxvib, *case.split()]


def stats(rows: list[tuple[float, float, int]]) -> dict:
    walls, rss = [r[0] for r in rows], [r[1] for r in rows]
    return {
        "median_s": statistics.median(walls),
        "min_s": min(walls),
        "max_s": max(walls),
        "runs": len(walls),
        "peak_rss_mb": statistics.median(rss),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=16384, help="designs of run and peer")
    ap.add_argument("--repeat", type=int, default=3, help="rounds (>= 1; 3+ for a spread)")
    ap.add_argument("--grow", default="65536,262144", help="more sizes (comma list; '' none)")
    ap.add_argument("--big", type=int, default=1_000_000, help="run size for peak RSS (0: skip)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)
    try:
        grow = [int(v) for v in args.grow.split(",") if v.strip()]
    except ValueError:
        ap.error(f"--grow must be a comma list of integers; got {args.grow!r}")
    if args.n < 1 or args.repeat < 1 or args.big < 0 or any(g < 1 for g in grow):
        ap.error("--n, --repeat and --grow sizes must be >= 1, --big >= 0")
    with tempfile.TemporaryDirectory(prefix="jaxvib-startup-") as tmp:
        c = Cases(Path(tmp), args.n)
        main_cases = [
            ("run (cold cache)", "run", "cold"),
            ("run (warm cache)", "run", "warm"),
            ("peer", "peer", "cold"),
            ("import jax", "import jax", "cold"),
            ("--version", "--version", "cold"),
            ("--help", "--help", "cold"),
            ("params", "params", "cold"),
            ("summary", "summary", "cold"),
            ("modes (cold cache)", "modes", "cold"),
            ("modes (warm cache)", "modes", "warm"),
        ]
        # untimed: fill the warm cache, write the run the summary reads
        timed(c.argv("run", args.n, out=c.summary_dir), c.env("warm"))
        timed(c.argv("modes", 1), c.env("warm"))
        results: dict[str, list] = {label: [] for label, _, _ in main_cases}
        for _ in range(args.repeat):
            for label, case, cache in main_cases:
                results[label].append(timed(c.argv(case, args.n), c.env(cache)))
        table = {label: stats(rows) for label, rows in results.items()}
        peers = {"run (cold cache)": "peer", "run (warm cache)": "peer"}
        for size in grow:
            rows = {"run": [], "peer": []}
            for _ in range(args.repeat):  # paired: run and peer alternate
                for case in rows:
                    rows[case].append(timed(c.argv(case, size), c.env("warm")))
            table[f"run n={size} (warm cache)"] = stats(rows["run"])
            table[f"peer n={size}"] = stats(rows["peer"])
            peers[f"run n={size} (warm cache)"] = f"peer n={size}"
        if args.big:
            big = [timed(c.argv("run", args.big), c.env("warm"))]
            table[f"run n={args.big} (warm cache)"] = stats(big)
    versions = {name: metadata.version(name) for name in ("jax", "jaxlib", "ml_dtypes")}
    for label, row in table.items():  # how many times faster than the peer at the same n
        peer = table[peers[label]]["median_s"] if label in peers else None
        row["speedup_vs_peer"] = peer / row["median_s"] if peer else None
    if args.json:
        out = {"n": args.n, "repeat": args.repeat, "versions": versions, "cases": table}
        print(json.dumps(out, indent=2))
        return 0
    print(f"jax {versions['jax']}, jaxlib {versions['jaxlib']}, ml_dtypes {versions['ml_dtypes']}")
    print(f"whole processes, n = {args.n}, {args.repeat} round(s), median [min, max]:")
    print(f"{'case':<30} {'median s':>9} {'min':>7} {'max':>7} {'peak MB':>8} {'vs peer':>8}")
    for label, row in table.items():
        ratio = f"{row['speedup_vs_peer']:7.2f}x" if row["speedup_vs_peer"] else ""
        print(
            f"{label:<30} {row['median_s']:9.2f} {row['min_s']:7.2f} {row['max_s']:7.2f} "
            f"{row['peak_rss_mb']:8.0f} {ratio:>8}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
