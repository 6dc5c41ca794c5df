"""The host memory a Saltelli design needs, estimated before anything is allocated, and the
refusal of a design that does not fit."""

from __future__ import annotations

import os

MEMORY_FRACTION = 0.5  # refuse a design whose estimate exceeds this share of available memory


def memory_estimate(n: int, d: int, n_frequencies: int, second_order: bool = False) -> int:
    """Bytes of host memory a Saltelli design of N = ``n`` base rows over ``d`` inputs holds.

    An estimate, counted per base row in float64, with e = d + 2 evaluations per row (2d + 2
    with ``second_order``): the design (the stacked points; the per-input columns the
    evaluator gets) 3 d e values, the evaluator's outputs (k frequencies, MLRF, mode, status,
    label, d gradients and five tracking/cluster columns: k + d + 9 each), the estimators' row
    table 4 + 4d (plus 1 + d + d (d - 1) / 2), all doubled for the concatenations that join
    the pieces; plus the bootstrap's fixed 4e6-cell blocks.
    """
    e = 2 * d + 2 if second_order else d + 2
    table = 4 + 4 * d + ((1 + d + d * (d - 1) // 2) if second_order else 0)
    per_row = 3 * d * e + e * (n_frequencies + d + 9) + table
    return int(2 * 8 * per_row * int(n) + 2 * 8 * 4_000_000)


def available_memory() -> int:
    """Bytes of memory available to this process now (physical memory where unknown)."""
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):  # pragma: no cover - non-POSIX
        return int(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))


def check_memory(
    n: int,
    d: int,
    n_frequencies: int,
    *,
    available: int | None = None,
    second_order: bool = False,
) -> int:
    """Refuse (ValueError) a design of N = ``n`` base rows whose estimate exceeds
    ``MEMORY_FRACTION`` of the available memory, before anything is allocated; returns the
    estimate in bytes."""
    need = memory_estimate(n, d, n_frequencies, second_order)
    have = available_memory() if available is None else int(available)
    e = 2 * d + 2 if second_order else d + 2
    if need > MEMORY_FRACTION * have:
        raise ValueError(
            f"N = {n} base rows ({n * e} MLRF evaluations over {d} inputs) need about "
            f"{need / 2**30:.3g} GiB of memory; {have / 2**30:.3g} GiB are available and at "
            f"most {MEMORY_FRACTION:.0%} is used: choose N <= "
            f"{int(n * MEMORY_FRACTION * have / need)}"
        )
    return need
