"""What the store is told of a run: plain values, built by the driver from the study, so the
store neither imports nor inspects the study layer.

:class:`PartSpec` is what every part carries and is checked against (the study hash, the
metadata written on it, the row schema's shape); :class:`RunSpec` adds what opening, resuming,
growing and recording a whole directory needs. :class:`ChunkRecord` is what writing (or
keeping) one chunk's part did: every executor reports it, the manifest records its digest.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field


@dataclass(frozen=True)
class PartSpec:
    """What every part of a run carries and is checked against.

    ``inputs``: the varied inputs, one float64 column each (and one ``grad_<input>`` column
    with ``gradients``), in this order; ``n_frequencies``: the columns ``f1_hz..fk_hz``.
    """

    study_hash: str
    model: str
    formulation: str
    rule: str
    seed: int
    inputs: tuple[str, ...]
    n_frequencies: int
    gradients: bool


@dataclass(frozen=True)
class RunSpec:
    """What opening, resuming, growing and recording a results directory needs.

    ``study_toml`` is the study as run into the directory (its ``output_dir`` is the
    directory); ``growth_refusal`` says why the run cannot grow to more samples in place, None
    where row i does not depend on ``n_samples`` (the design is prefix-stable);
    ``hash_at(n)`` is the study hash at ``n`` samples, which tells "this study at another size"
    from "another study" where the hash depends on the size.
    """

    part: PartSpec
    n_samples: int
    chunk_size: int
    design: str
    study_toml: str
    growth_refusal: str | None
    hash_at: Callable[[int], str] = field(repr=False, compare=False)

    @property
    def study_hash(self) -> str:
        return self.part.study_hash

    @property
    def prefix_stable(self) -> bool:
        return self.growth_refusal is None


@dataclass(frozen=True)
class ChunkRecord:
    """One chunk's part as an executor left it: written now, or kept (``skipped``) because a
    valid part was already there. ``failed``: its rows that failed (neither ok nor mixed);
    ``sha256``: the part's content digest (the manifest records it); ``pid``: the process that
    wrote or checked it; ``worker``: the Dask worker's address (None elsewhere)."""

    chunk: int
    start: int
    stop: int
    failed: int
    skipped: bool
    seconds: float
    sha256: str
    pid: int
    worker: str | None = None

    @property
    def rows(self) -> int:
        return self.stop - self.start
