"""``verify_run``: recompute rows of every part of a run and compare them bit for bit.

A part's digest says it has not changed since it was recorded; only its rows computed again
say it holds the study's rows. That is what a part whose manifest was lost needs (the store
keeps such parts ``unverified``, :mod:`jaxvib.store.manifest`), and what anyone who doubts a
run can ask for. Rows are a pure function of the study and the sample id, so the same jaxvib
on the same kind of machine computes them again to the last bit: a part whose rows match is
verified (its digest recorded again), one that differs is named and set aside (kept in
``_jaxvib/bad/``, never deleted) for a run to recompute.

The rows are recomputed without the persistent compile cache (a cache entry is itself read
back from disk), from the study the manifest records. The sampled rows of every part go
through the evaluator together, so a small ``fraction`` costs few batches. A part written by
another jaxvib code (its ``jaxvib_code`` fingerprint differs from this one's) cannot be
compared to the bit: it is reported and left as it was.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from jaxvib import store
from jaxvib.driver.chunk import chunk_job, recompute_rows
from jaxvib.driver.spec import run_spec
from jaxvib.jaxsetup import configure
from jaxvib.store.schema import rows_differ

DEFAULT_FRACTION = 0.01  # of each part's rows, at least MIN_ROWS
MIN_ROWS = 4


@dataclass(frozen=True)
class PartVerdict:
    """One part's check: ``verdict`` is ``match`` (verified), ``mismatch`` (set aside) or
    ``not comparable`` (left as it was);
    ``checked`` of its ``rows`` rows were recomputed; ``detail`` says what differed."""

    chunk: int
    rows: int
    checked: int
    verdict: str
    detail: str = ""

    def to_dict(self) -> dict:
        return {"chunk": self.chunk, "rows": self.rows, "checked": self.checked,
                "verdict": self.verdict, "detail": self.detail}  # fmt: skip


@dataclass(frozen=True)
class VerifyResult:
    """What :func:`verify_run` found: one :class:`PartVerdict` per part kept; ``problems``:
    lines naming each part set aside (damaged or not recorded, found when the directory was
    opened, as a run finds them; or whose rows differ); ``unverified``: chunks still
    unverified after it; ``written``: whether the manifest was updated (False for a
    directory that cannot be written: then nothing was set aside either)."""

    out_dir: Path
    parts: tuple[PartVerdict, ...]
    problems: tuple[str, ...]
    unverified: tuple[int, ...]
    fraction: float
    written: bool

    @property
    def ok(self) -> bool:
        """Every part present matched and none was set aside."""
        return not self.problems and all(p.verdict == "match" for p in self.parts)

    def to_dict(self) -> dict:
        return {
            "directory": str(self.out_dir),
            "ok": self.ok,
            "fraction": self.fraction,
            "parts": [p.to_dict() for p in self.parts],
            "problems": list(self.problems),
            "unverified": list(self.unverified),
            "written": self.written,
        }


def _offsets(rows: int, fraction: float, seed: int, chunk: int) -> np.ndarray:
    """The row offsets of a part to recompute: all (fraction 1) or a random sample of
    ceil(fraction * rows) (at least MIN_ROWS), drawn anew for each ``seed``."""
    k = rows if fraction >= 1.0 else min(rows, max(MIN_ROWS, math.ceil(fraction * rows)))
    if k == rows:
        return np.arange(rows, dtype=np.int64)
    rng = np.random.default_rng([int(seed), int(chunk)])
    return np.sort(rng.choice(rows, size=k, replace=False)).astype(np.int64)


def _open(out_dir: Path, wait: bool, wait_timeout: float | None):
    """(study, prepared): the study the manifest records, and the directory opened for it
    (checked, locked and scanned: damaged parts set aside, as a run does)."""
    from jaxvib.study import parse_study_text

    text = store.read_study_text(out_dir)
    if text is None:
        raise store.StoreError(
            f"{out_dir}: no readable manifest, so no recorded study to recompute the rows "
            "of; run the study on this directory first (it rebuilds the manifest and keeps "
            "the parts as unverified), then verify"
        )
    study = parse_study_text(text, source=f"{out_dir}/{store.MANIFEST_NAME} (recorded study)")
    spec = run_spec(study, out_dir)
    return study, store.open_run(spec, out_dir, wait=wait, timeout=wait_timeout)


def verify_run(
    out_dir: Path | str,
    *,
    fraction: float = DEFAULT_FRACTION,
    seed: int = 0,
    wait: bool = False,
    wait_timeout: float | None = None,
) -> VerifyResult:
    """Recompute ``fraction`` of the rows of every part in ``out_dir`` (1.0: all) and compare
    them bit for bit with the stored rows; see the module doc. ``seed`` picks the rows;
    ``wait`` waits for a run on ``out_dir`` to end, at most ``wait_timeout`` s (default
    :data:`jaxvib.store.lock.WAIT_DEFAULT_S`)."""
    if not (isinstance(fraction, int | float) and 0.0 < fraction <= 1.0):
        raise ValueError(f"fraction must be in (0, 1]; got {fraction!r}")
    configure(compile_cache=False)  # no entry read back from disk computes the reference
    out_dir = Path(out_dir)
    study, prepared = _open(out_dir, wait, wait_timeout)
    try:
        written = prepared.manifest is None  # None: opened with the lock, so it may write
        verdicts = _compare(study, prepared, fraction, seed, judge=written)
        if written:
            prepared.record(prepared.done, prepared.digests)
        return VerifyResult(
            out_dir, tuple(verdicts), tuple(prepared.problems),
            tuple(sorted(prepared.unverified)), float(fraction), written,
        )  # fmt: skip
    finally:
        prepared.close()


def _compare(study, prepared, fraction: float, seed: int, *, judge: bool) -> list[PartVerdict]:
    """Recompute the chosen rows of every part kept and say how each compares; ``judge``:
    vouch for the parts that match and set aside those that do not."""
    job = chunk_job(study)  # compiles: after the directory is checked and locked
    here = store.code_fingerprint()
    chosen, verdicts = {}, []
    for chunk in sorted(prepared.done):
        _, lo, hi = prepared.plan[chunk]
        table = prepared.part_table(chunk)
        code = (table.schema.metadata or {}).get(b"jaxvib_code", b"").decode()
        if code != here:
            detail = f"written by jaxvib code {code or '?'}, this is {here}: not comparable"
            verdicts.append(PartVerdict(chunk, hi - lo, 0, "not comparable", detail))
            continue
        offsets = _offsets(hi - lo, fraction, seed, chunk)
        chosen[chunk] = (lo, hi, offsets, table.take(offsets))
    fresh = recompute_rows(job, [(lo, hi, offsets) for lo, hi, offsets, _ in chosen.values()])
    for (chunk, (lo, hi, offsets, stored)), rows in zip(chosen.items(), fresh, strict=True):
        why = rows_differ(stored, rows)
        if why is None:
            if judge:
                prepared.vouch(chunk)
            verdicts.append(PartVerdict(chunk, hi - lo, len(offsets), "match"))
        else:
            if judge:
                prepared.reject(chunk, f"its rows differ from the study's recomputed: {why}")
            verdicts.append(PartVerdict(chunk, hi - lo, len(offsets), "mismatch", why))
    return sorted(verdicts, key=lambda v: v.chunk)
