"""Verified reads of a results directory: content digests, page checksums, part metadata,
completeness.

Every part is read whole (a regular file, never through a symbolic link), its sha256
compared with the one the manifest recorded when the part was committed (a part rewritten
since is damaged, one the manifest does not list is left out as missing), its Parquet page
checksums verified and its metadata checked against the manifest (study hash, chunk bounds,
rows, columns, sample ids). A damaged part is named: ``on_damage="raise"`` raises
:class:`DamagedError`; ``"exclude"`` leaves it out with a loud warning and the result is not
complete. Missing parts make it not complete, with a warning. A part no digest recorded when
it was written vouches for (the manifest lists it as ``unverified``: it was lost or damaged
and rebuilt; or the manifest is older than digests, or unreadable) is read, but named
``unverified`` in :class:`Verification` and in a warning until ``jaxvib verify`` or a new
run checks it. (A plain ``pd.read_parquet(DIR)`` verifies none of this.)

Two readers with two jobs: :func:`read_results` gives the verified rows (a pandas DataFrame);
:func:`verify_results` gives what the verification found (a :class:`Verification`) and keeps
no rows. Both stream the parts through :func:`scan_results`.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pyarrow as pa
import pyarrow.parquet as pq

from jaxvib.store.layout import (
    MANIFEST_NAME,
    StoreError,
    check_run_dirs,
    part_files,
    plan_chunks,
)
from jaxvib.store.manifest import read_manifest, rebuild_from_parts
from jaxvib.store.parts import open_regular, part_footer, verify_part

if TYPE_CHECKING:
    import pandas as pd


class DamagedError(StoreError):
    """One or more parts failed verification; the message names each."""


class ResultsWarning(UserWarning):
    """Results read with parts missing or excluded."""


@dataclass(frozen=True)
class Verification:
    """What a verified read of a results directory found.

    ``complete``: every planned part is there and passed; ``n_planned``: the samples the
    manifest plans (None without one); ``damaged``: ``"part-...: why"`` of each part left out;
    ``missing``: chunk ids without a (recorded) part; ``unverified``: chunk ids of the parts
    read whose content no digest recorded at their writing vouches for (see the module doc;
    their rows are in the result); ``warnings``: every line warned; ``manifest``: the
    directory's manifest (None if it has no readable one).
    """

    complete: bool
    n_planned: int | None
    damaged: tuple[str, ...] = ()
    missing: tuple[int, ...] = ()
    warnings: tuple[str, ...] = ()
    manifest: Mapping[str, Any] | None = None
    unverified: tuple[int, ...] = ()


def read_results(
    out_dir: Path, columns: list[str] | None = None, *, on_damage: str = "raise"
) -> pd.DataFrame:
    """All verified rows of a results directory (``columns``, default all) as a pandas
    DataFrame sorted by sample_id; see the module doc for what is verified."""
    tables: list[pa.Table] = []
    scan_results(out_dir, tables.append, columns, on_damage=on_damage)
    table = pa.concat_tables(
        [t.replace_schema_metadata(None) for t in tables], promote_options="permissive"
    )
    frame = table.to_pandas()
    if "sample_id" in frame:
        frame = frame.sort_values("sample_id", kind="stable").reset_index(drop=True)
    return frame


def verify_results(out_dir: Path, *, on_damage: str = "raise") -> Verification:
    """Verify every part of a results directory and say what was found; no rows are kept."""
    return scan_results(out_dir, lambda table: None, on_damage=on_damage)


def scan_results(
    out_dir: Path,
    consume: Callable[[pa.Table], None],
    columns: list[str] | None = None,
    *,
    on_damage: str = "raise",
) -> Verification:
    """The verified read, part by part: ``consume(table)`` gets each verified part's
    ``columns`` (in chunk order) and no rows are kept here, so a reader that reduces each
    part holds one part at a time."""
    if on_damage not in ("raise", "exclude"):
        raise ValueError(f"on_damage must be 'raise' or 'exclude'; got {on_damage!r}")
    out_dir = Path(out_dir)
    check_run_dirs(out_dir)
    parts = part_files(out_dir)
    if not parts:
        raise StoreError(f"{out_dir}: no result parts (part-*.parquet) found")
    notes: list[str] = []
    manifest, hashes, plan, expected, digests = _expected(out_dir, notes)
    scan = _Scan(plan, hashes, expected, digests, _doubtful(manifest, digests), notes)
    for chunk, path in parts.items():
        table = scan.read(chunk, path)
        if table is not None:
            consume(table.select(columns) if columns else table)
        del table
    damaged = scan.damaged
    if damaged and on_damage == "raise":
        raise DamagedError(
            f"{out_dir}: {len(damaged)} damaged part(s): "
            + "; ".join(damaged)
            + " (run the study again on this directory to set them aside and recompute them)"
        )
    missing = scan.missing(parts)
    _note_gaps(out_dir, scan, missing)
    for line in notes:
        warnings.warn(line, ResultsWarning, stacklevel=3)
    if not scan.passed:
        raise StoreError(f"{out_dir}: no part passed verification ({'; '.join(damaged)})")
    complete = plan is not None and not damaged and not missing
    n_planned = manifest["n_samples"] if manifest is not None else None
    return Verification(
        complete, n_planned, tuple(damaged), tuple(missing), tuple(notes), manifest,
        tuple(scan.unverified),
    )  # fmt: skip


class _Scan:
    """The parts' verification, one part at a time, against what the manifest expects
    (:func:`_expected`; ``doubtful`` from :func:`_doubtful`): the parts damaged, not recorded
    and unverified so far, how many passed, and ``notes`` (appended to) to warn."""

    def __init__(self, plan, hashes, expected, digests, doubtful, notes: list[str]):
        self.plan, self.hashes, self.expected = plan, hashes, expected
        self.digests, self.doubtful, self.notes = digests, doubtful, notes
        self.bounds = {c: (lo, hi) for c, lo, hi in plan} if plan else {}
        self.damaged: list[str] = []
        self.unrecorded: list[int] = []
        self.unverified: list[int] = []
        self.reference = None  # the first part that passed: its columns hold the others
        self.passed = 0

    def read(self, chunk: int, path: Path):
        """The part's verified table, or None where it is left out (and said why)."""
        if self.plan is not None and chunk not in self.bounds:
            self.damaged.append(f"{path.name}: chunk {chunk} is not in the study's plan")
            return None
        if self.plan is None:
            meta = (part_footer(path) or ({}, 0))[0]
            lo, hi = int(meta.get("start", -1)), int(meta.get("stop", -1))
        else:
            lo, hi = self.bounds[chunk]
        digest = None if self.digests is None else self.digests.get(str(chunk))
        if self.digests is not None and digest is None:
            self.unrecorded.append(chunk)
            self.notes.append(
                f"{path.name}: not recorded in the manifest, left out (a run is writing it, "
                "or one ended before recording it, or it was put here: a run verifies it)"
            )
            return None
        reference = self.reference
        names = self.expected or (reference.column_names if reference is not None else None)
        table, problem = verify_part(
            path,
            hashes=self.hashes,
            chunk=chunk,
            start=lo,
            stop=hi,
            columns=names if names is not None else _columns_of(path),
            digest=digest,
        )
        if problem is not None:
            self.damaged.append(f"{path.name}: {problem}")
            return None
        self.reference = reference or table
        self.passed += 1
        if self.doubtful is None or chunk in self.doubtful:
            self.unverified.append(chunk)
        return table

    def missing(self, parts) -> list[int]:
        """The planned chunks without a part, or with one the manifest did not record."""
        if self.plan is None:
            return []
        return sorted(set(self.bounds) - set(parts) | set(self.unrecorded))


def _note_gaps(out_dir: Path, scan: _Scan, missing: list[int]) -> None:
    """Append to the scan's notes the parts excluded, unverified and missing."""
    notes = scan.notes
    for line in scan.damaged:
        notes.append(f"EXCLUDED damaged part {line}")
    if scan.unverified:
        notes.append(unverified_line(out_dir, scan.unverified))
    if missing:
        notes.append(
            f"{out_dir}: {len(missing)} of {len(scan.plan)} part(s) missing: chunks {missing[:10]}"
        )


def _doubtful(manifest, digests) -> set[int] | None:
    """The chunks a read calls unverified: those the manifest lists so; None (every part)
    without a manifest or its digests."""
    if manifest is None or digests is None:
        return None
    return {int(c) for c in manifest.get("unverified") or ()}


def unverified_line(out_dir: Path, chunks) -> str:
    """The warning that names the unverified parts read and what checks them."""
    shown = sorted(chunks)
    more = " ..." if len(shown) > 10 else ""
    return (
        f"{out_dir}: {len(shown)} part(s) UNVERIFIED (chunks {shown[:10]}{more}): their rows "
        "are read, but no digest recorded when they were written vouches for them (the "
        f"manifest was lost, damaged or rebuilt); `jaxvib verify {out_dir}` recomputes and "
        "checks them"
    )


def _expected(out_dir: Path, notes: list[str]):
    """(manifest, study hashes accepted, plan, column names, digests) a verified read holds
    the parts to: the manifest's, or without one what the parts' footers say (no plan, no
    columns, no digests); appends to ``notes`` what cannot be checked."""
    try:
        manifest = read_manifest(out_dir)
    except StoreError as exc:
        manifest = None
        notes.append(str(exc))
    if manifest is None:
        rebuilt = rebuild_from_parts(out_dir)
        notes.append(
            f"{out_dir}: no readable manifest; completeness is unknown and the parts' "
            "content digests cannot be checked"
        )
        return None, ({rebuilt["study_hash"]} if rebuilt else set()), None, None, None
    notes.extend(manifest.get("journal_problems") or ())
    hashes = {manifest["study_hash"], *manifest.get("grown_from", [])}
    plan = plan_chunks(manifest["n_samples"], manifest["chunk_size"])
    with open_regular(out_dir / MANIFEST_NAME) as handle:
        expected = pq.read_schema(handle).names
    digests = manifest.get("digests")
    if digests is None:
        notes.append(
            f"{out_dir}: the manifest records no content digests (written by a jaxvib "
            "that did not); parts checked by page checksums and metadata only: run the "
            "study again on this directory to record them"
        )
    return manifest, hashes, plan, expected, digests


def _columns_of(path: Path) -> list[str]:
    try:
        with open_regular(path) as handle:
            return pq.read_schema(handle).names
    except Exception:  # noqa: BLE001 - verify_part reports the unreadable file
        return []
