"""Open a results directory for a run: check everything, then lock, then scan and repair.

Order matters, so that a refused run leaves the directory as it found it: every check that
can refuse the run is made before anything is written; then the writer lock is taken and the
checks are made again under it; only then are dead temporaries removed, damaged parts set
aside and the manifest written.
"""

from __future__ import annotations

import errno
from dataclasses import dataclass, field
from pathlib import Path

from jaxvib.store import journal
from jaxvib.store.layout import (
    PART_RE,
    RUN_DIR,
    StoreError,
    check_run_dirs,
    part_files,
    part_name,
    plan_chunks,
)
from jaxvib.store.lock import RunLock
from jaxvib.store.manifest import read_manifest, rebuild_from_parts, write_manifest
from jaxvib.store.parts import (
    check_part,
    checked_part,
    part_digest,
    part_footer,
    remove_temporaries,
    set_aside,
)
from jaxvib.store.reader import unverified_line
from jaxvib.store.schema import result_columns
from jaxvib.store.spec import RunSpec


@dataclass
class Prepared:
    """A directory opened for the run ``spec`` (holding its lock until :meth:`close`)."""

    spec: RunSpec
    out_dir: Path
    plan: list[tuple[int, int, int]]
    done: dict[int, int]  # chunk -> rows of each valid part
    missing: list[tuple[int, int, int]]  # (chunk, start, stop) still to compute
    problems: list[str] = field(default_factory=list)
    removed: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    created: str | None = None
    grown_from: list[str] = field(default_factory=list)
    lock: RunLock | None = None
    digests: dict[int, str] = field(default_factory=dict)  # chunk -> sha256 of its part
    manifest: dict | None = None  # set only when opened read-only (complete, nothing to write)
    # chunks done whose digest was taken from the part as found (a lost manifest), not
    # recorded when it was written: kept, said, never called verified (store.manifest)
    unverified: set[int] = field(default_factory=set)
    journal: str | None = None  # the token of the manifest this run last wrote (store.journal)

    @property
    def since(self) -> str | None:
        """When this run took the directory's lock."""
        return self.lock.since if self.lock is not None else None

    def record(self, done: dict[int, int], digests: dict[int, str]) -> dict:
        """Write the run's manifest with ``done`` (chunk -> rows) as its chunks done and
        ``digests`` (chunk -> sha256) as their parts' content digests."""
        manifest = write_manifest(
            self.out_dir,
            self.spec,
            done,
            n_chunks=len(self.plan),
            created=self.created,
            grown_from=self.grown_from,
            since=self.since,
            digests=digests,
            unverified=self.unverified,
        )
        self.journal = manifest["journal"]
        return manifest

    def land(self, chunk: int, rows: int, digest: str) -> None:
        """Record one chunk's part as it lands: a line appended to the manifest's journal (a
        cost that does not grow with the chunks done), its digest as this run wrote it."""
        journal.append(self.out_dir, self.journal, chunk, rows, digest)
        self.done[chunk], self.digests[chunk] = rows, digest
        self.unverified.discard(chunk)

    def part_table(self, chunk: int):
        """The rows of chunk ``chunk``'s part, read whole and checked (its recorded digest
        included); :class:`StoreError` naming the part if it fails."""
        _, lo, hi = self.plan[chunk]
        path = self.out_dir / part_name(chunk)
        table, problem = checked_part(
            path, self.spec.part, chunk, lo, hi, result_columns(self.spec.part),
            self.grown_from, self.digests.get(chunk),
        )  # fmt: skip
        if problem is not None:
            raise StoreError(f"{path}: {problem}")
        return table

    def vouch(self, chunk: int) -> None:
        """Chunk ``chunk``'s rows were recomputed and matched: its part is verified again,
        its digest recorded from the file as it is (by the next :meth:`record`)."""
        self.digests[chunk] = part_digest(self.out_dir / part_name(chunk))
        self.unverified.discard(chunk)

    def reject(self, chunk: int, why: str) -> str:
        """Set chunk ``chunk``'s part aside (``why`` it is wrong) and count it missing; the
        problem line, which names the part and where it went."""
        path = self.out_dir / part_name(chunk)
        aside = set_aside(path)
        for table in (self.done, self.digests):
            table.pop(chunk, None)
        self.unverified.discard(chunk)
        self.missing = sorted({*self.missing, self.plan[chunk]})
        line = f"{path.name}: {why}; set aside as {aside}: run the study again to recompute it"
        self.problems.append(line)
        return line

    def close(self) -> None:
        if self.lock is not None:
            self.lock.release()
            self.lock = None


def _check(spec: RunSpec, out_dir: Path) -> tuple[dict | None, list[str], list[str]]:
    """Read-only checks: (manifest or None, hashes the study grew from, notes); raises."""
    if out_dir.exists() and not out_dir.is_dir():
        raise StoreError(f"{out_dir}: exists and is not a directory")
    if not out_dir.exists():
        return None, [], []
    check_run_dirs(out_dir)
    notes: list[str] = []
    try:
        manifest = read_manifest(out_dir)
    except StoreError as exc:
        manifest = None
        notes.append(f"{exc}; rebuilding it from the parts' metadata")
    if manifest is None:
        _check_parts_alone(spec, out_dir)
        return None, [], notes
    return manifest, _check_manifest(spec, out_dir, manifest, notes), notes


def _check_parts_alone(spec: RunSpec, out_dir: Path) -> None:
    """Without a readable manifest: the directory holds only parts (and hidden or ``_``
    entries), and parts of this study alone; raises."""
    stray = [
        p.name
        for p in out_dir.iterdir()
        if not p.name.startswith((".", "_")) and not PART_RE.match(p.name)
    ]
    if stray:
        raise StoreError(
            f"{out_dir} is not a jaxvib results directory (it holds {', '.join(stray[:5])});"
            " use an empty or new output directory"
        )
    rebuilt = rebuild_from_parts(out_dir)
    if rebuilt is None:
        return
    if rebuilt["study_hash"] != spec.study_hash or rebuilt["other_hashes"]:
        raise StoreError(
            f"{out_dir} holds parts of a different study (hash "
            f"{rebuilt['study_hash'][:12]}); this study has hash "
            f"{spec.study_hash[:12]}; refusing to mix them: use another output directory"
        )


def _check_manifest(spec: RunSpec, out_dir: Path, manifest: dict, notes: list[str]) -> list:
    """The manifest's study is this one (same rows, same chunks), or its prefix that this
    run grows (said in ``notes``); the hashes the study grew from; raises otherwise."""
    digest, old_hash = spec.study_hash, manifest.get("study_hash")
    old_n, old_chunk = manifest.get("n_samples"), manifest.get("chunk_size")
    lineage = list(manifest.get("grown_from", []))
    same_rows = old_hash == digest or (isinstance(old_n, int) and spec.hash_at(old_n) == old_hash)
    if same_rows and old_chunk == spec.chunk_size and old_n != spec.n_samples:
        if old_n > spec.n_samples:
            raise StoreError(
                f"{out_dir} holds {old_n} samples of this study; refusing to shrink it to "
                f"{spec.n_samples}: use n_samples >= {old_n}, or another output directory"
            )
        if not spec.prefix_stable:
            raise StoreError(
                f"{out_dir}: cannot grow this {spec.design} study from {old_n} to "
                f"{spec.n_samples} samples in place: {spec.growth_refusal}; use another "
                "output directory"
            )
        notes.append(f"growing the study from {old_n} to {spec.n_samples} samples")
        return lineage
    if old_hash == digest and old_chunk == spec.chunk_size:
        return lineage
    if old_hash == digest:  # the same rows in other chunks: one hash, said once
        raise StoreError(
            f"{out_dir} holds this study (hash {digest[:12]}, n_samples {old_n}) in chunks of "
            f"chunk_size {old_chunk}; this run has chunk_size {spec.chunk_size}, and parts of "
            f"two chunk sizes do not line up; refusing to mix them: use chunk_size {old_chunk} "
            "or another output directory"
        )
    raise StoreError(
        f"{out_dir} holds a different study (hash {str(old_hash)[:12]}, n_samples {old_n}, "
        f"chunk_size {old_chunk}); this study has hash {digest[:12]}, n_samples "
        f"{spec.n_samples}, chunk_size {spec.chunk_size}; refusing to mix them: use another "
        "output directory"
    )


def _scan(spec: RunSpec, out_dir: Path, plan, lineage: list[str], old_n: int | None, manifest):
    """(done, digests, unverified, missing, problems): every part verified, the others set
    aside, against ``manifest`` (None if lost or damaged).

    A part with a recorded digest must match it. A part the manifest does not record (its
    writer ended between the rename and the manifest, or it was put here) is set aside and
    recomputed: nothing vouches for it. Without a recording manifest every part that passes
    the other checks is kept as unverified (see :mod:`jaxvib.store.manifest`), and a part
    the manifest says is unverified stays so."""
    recorded, carried = _recorded(manifest), _unverified(manifest)
    columns = result_columns(spec.part)
    bounds = {c: (lo, hi) for c, lo, hi in plan}
    done, digests, unverified, problems = {}, {}, set(), []
    for chunk, path in part_files(out_dir).items():
        if chunk not in bounds:
            aside = set_aside(path)
            problems.append(
                f"{path.name}: chunk {chunk} is not in this study (set aside as {aside})"
            )
            continue
        lo, hi = bounds[chunk]
        footer = part_footer(path)
        if footer is not None and footer[0].get("study_hash") in {*lineage, spec.study_hash}:
            if old_n is not None and hi != old_n and footer[0].get("stop") == str(old_n):
                continue  # the old last chunk of a grown study: recomputed whole, replaced
        digest = None if recorded is None else recorded.get(chunk)
        if recorded is not None and digest is None:
            problem = (
                "not recorded in the manifest (its writer ended before recording it, or it was "
                "put here), so nothing vouches for its rows"
            )
        else:
            problem = check_part(path, spec.part, chunk, lo, hi, columns, lineage, digest)
        if problem is None:
            done[chunk], digests[chunk] = hi - lo, digest or part_digest(path)
            if digest is None or chunk in carried:
                unverified.add(chunk)
        else:
            aside = set_aside(path)
            problems.append(f"{path.name}: {problem}; set aside as {aside}, recomputing")
    missing = [(c, lo, hi) for c, lo, hi in plan if c not in done]
    return done, digests, unverified, missing, problems


def _recorded(manifest: dict | None) -> dict[int, str] | None:
    """chunk -> digest the manifest recorded; None without a manifest that records them."""
    if manifest is None or manifest.get("digests") is None:
        return None
    return {int(c): str(d) for c, d in manifest["digests"].items()}


def _unverified(manifest: dict | None) -> set[int]:
    return {int(c) for c in (manifest or {}).get("unverified") or ()}


def open_run(
    spec: RunSpec, out_dir: Path, *, wait: bool = False, timeout: float | None = None
) -> Prepared:
    """Check, lock and prepare ``out_dir`` for the run ``spec``; the caller closes the result."""
    out_dir = Path(out_dir)
    manifest, lineage, _ = _check(spec, out_dir)  # refuse before writing anything
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        lock = RunLock(out_dir, wait=wait, timeout=timeout).acquire()
    except OSError as exc:
        if exc.errno not in _READ_ONLY or manifest is None:
            raise
        return _open_complete(spec, out_dir, manifest, lineage, exc)
    try:
        manifest, lineage, notes = _check(spec, out_dir)  # again, now that we hold the lock
        notes += (manifest or {}).get("journal_problems") or []
        created = manifest.get("created") if manifest else None
        old = {int(c): r for c, r in (manifest or {}).get("chunks_done", {}).items()}
        recorded = _recorded(manifest)
        if manifest is not None and manifest.get("n_samples") == spec.n_samples:
            # record this writer at once (a refused run names it); the chunks as they were
            write_manifest(
                out_dir,
                spec,
                old,
                n_chunks=manifest.get("n_chunks", 0),
                created=created,
                grown_from=lineage,
                since=lock.since,
                digests=recorded,
                unverified=_unverified(manifest),
            )
        plan = plan_chunks(spec.n_samples, spec.chunk_size)
        removed = remove_temporaries(out_dir)
        old_n = manifest.get("n_samples") if manifest else None
        done, digests, unverified, missing, problems = _scan(
            spec, out_dir, plan, lineage, old_n, manifest
        )
        if unverified:
            notes.append(unverified_line(out_dir, unverified))
        prepared = Prepared(
            spec, out_dir, plan, done, missing, problems, removed, notes, created, lineage, lock,
            digests, unverified=unverified,
        )  # fmt: skip
        prepared.record(done, digests)
        return prepared
    except BaseException:
        lock.release()
        raise


_READ_ONLY = (errno.EROFS, errno.EACCES, errno.EPERM)


def _open_complete(spec: RunSpec, out_dir: Path, manifest: dict, lineage, exc: OSError) -> Prepared:
    """A directory that cannot be written (no lock can be taken): usable only if it is
    complete and every part verifies against its recorded digest; nothing is written."""
    plan = plan_chunks(spec.n_samples, spec.chunk_size)
    recorded, columns = _recorded(manifest) or {}, result_columns(spec.part)
    why = f"{out_dir}: cannot take the writer lock ({exc.strerror})"
    if manifest.get("n_samples") != spec.n_samples or set(recorded) != {c for c, _, _ in plan}:
        raise StoreError(f"{why} and the run is not complete: make it writable to finish it")
    for chunk, lo, hi in plan:
        path = out_dir / part_name(chunk)
        problem = check_part(path, spec.part, chunk, lo, hi, columns, lineage, recorded[chunk])
        if problem is not None:
            raise StoreError(f"{why} and {path.name}: {problem}; make it writable to repair it")
    done = {c: hi - lo for c, lo, hi in plan}
    notes = [f"{out_dir} is complete and cannot be written: nothing to compute, nothing written"]
    return Prepared(spec, out_dir, plan, done, [], notes=notes, created=manifest.get("created"),
                    grown_from=lineage, digests=recorded, manifest=manifest,
                    unverified=_unverified(manifest))  # fmt: skip


def finalize(prepared: Prepared, digests: dict | None = None) -> dict:
    """Remove dead temporaries and write the manifest from the parts on disk.

    ``digests`` (chunk -> sha256) are those the run's writers reported (default: the ones
    found when the directory was opened). A part on disk whose digest nobody reported (an
    executor's writer ended before reporting it) appeared while this run held the lock, so it
    is this run's: it is verified whole and its digest recorded.
    """
    if prepared.manifest is not None:  # opened without the lock: read-only and complete
        return prepared.manifest
    spec, out_dir = prepared.spec, prepared.out_dir
    prepared.removed += remove_temporaries(out_dir)
    digests = dict(prepared.digests if digests is None else digests)
    hashes = {spec.study_hash, *prepared.grown_from}
    columns = result_columns(spec.part)
    done, kept = {}, {}
    for chunk, lo, hi in prepared.plan:
        path = out_dir / part_name(chunk)
        footer = part_footer(path)
        if footer is None:
            continue
        meta, rows = footer
        if meta.get("study_hash") not in hashes or meta.get("stop") != str(hi) or rows != hi - lo:
            continue
        if chunk not in digests:
            if check_part(path, spec.part, chunk, lo, hi, columns, hashes=prepared.grown_from):
                continue
            digests[chunk] = part_digest(path)
        done[chunk], kept[chunk] = rows, digests[chunk]
    return prepared.record(done, kept)


__all__ = ["Prepared", "RUN_DIR", "finalize", "open_run"]
