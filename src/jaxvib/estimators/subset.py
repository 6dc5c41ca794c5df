"""What a statistic computed on a subset of a study's rows is conditional on.

A statistic on the rows of some statuses only (``ok`` with the mixed rows dropped, or the
rows a failed design leaves) is a statistic of the inputs' distribution *given* those
statuses, which is not the study's: where the dropped rows gather in one corner of the box,
the rows kept are no longer a sample of the stated inputs (nor, for Sobol indices, a product
of them). :class:`Conditional` says so: its ``label`` reads "conditional on status ok: N of M
base rows", and ``mean_shift`` gives how far each input's mean over the rows kept lies from
its mean over all of them (in the input's units and in its standard deviations over all), the
first sign of how the subset tilts the inputs. :class:`SubsetMeans` accumulates it part by
part.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np


@dataclass(frozen=True)
class Conditional:
    """A result computed on ``n_used`` of ``n`` ``unit`` (rows, or Saltelli base rows), those
    whose statuses are ``statuses``; ``mean_shift`` (input -> mean over the rows used minus
    the mean over all, SI units) and ``mean_shift_sd`` (the same over the input's standard
    deviation over all rows; nan where it is 0)."""

    statuses: tuple[str, ...]
    n_used: int
    n: int
    unit: str = "rows"
    mean_shift: Mapping[str, float] = field(default_factory=dict)
    mean_shift_sd: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "statuses", tuple(self.statuses))
        for name in ("mean_shift", "mean_shift_sd"):
            object.__setattr__(self, name, MappingProxyType(dict(getattr(self, name))))

    @property
    def label(self) -> str:
        return (
            f"conditional on status {' or '.join(self.statuses)}: "
            f"{self.n_used} of {self.n} {self.unit}"
        )

    def shift_line(self) -> str:
        """The inputs' mean shifts, one readable line."""
        return "input mean shift (used - all): " + ", ".join(
            f"{k} {v:+.4g} ({self.mean_shift_sd[k]:+.3f} sd)" for k, v in self.mean_shift.items()
        )

    def to_dict(self) -> dict:
        return {
            "label": self.label,
            "statuses": list(self.statuses),
            "n_used": self.n_used,
            "n": self.n,
            "unit": self.unit,
            "input_mean_shift": dict(self.mean_shift),
            "input_mean_shift_sd": dict(self.mean_shift_sd),
        }


class SubsetMeans:
    """Sums of each input over all rows and over the rows used, fed part by part."""

    def __init__(self) -> None:
        self.n = 0
        self.n_used = 0
        self.sums: dict[str, list[float]] = {}  # name -> [sum all, sum sq all, sum used]

    def add(self, inputs: Mapping[str, np.ndarray], used: np.ndarray) -> None:
        used = np.asarray(used, dtype=bool)
        self.n += used.size
        self.n_used += int(np.count_nonzero(used))
        for name, values in inputs.items():
            v = np.asarray(values, dtype=np.float64)
            if v.shape != used.shape:
                raise ValueError(f"input {name!r} has shape {v.shape}, the rows {used.shape}")
            acc = self.sums.setdefault(name, [0.0, 0.0, 0.0])
            acc[0] += float(v.sum())
            acc[1] += float(np.dot(v, v))
            acc[2] += float(v[used].sum())

    def conditional(self, statuses: Sequence[str], unit: str = "rows") -> Conditional | None:
        """The :class:`Conditional` of the rows used; None when every row was used."""
        if self.n_used == self.n:
            return None
        shift, shift_sd = {}, {}
        for name, (total, squares, used) in self.sums.items():
            mean = total / self.n
            sd = math.sqrt(max(squares / self.n - mean * mean, 0.0))
            shift[name] = (used / self.n_used - mean) if self.n_used else math.nan
            shift_sd[name] = shift[name] / sd if sd > 0 else math.nan
        return Conditional(tuple(statuses), self.n_used, self.n, unit, shift, shift_sd)


def conditional_of(
    inputs: Mapping[str, np.ndarray], used: np.ndarray, statuses: Sequence[str], unit: str
) -> Conditional | None:
    """:meth:`SubsetMeans.conditional` of one set of rows."""
    means = SubsetMeans()
    means.add(inputs, used)
    return means.conditional(statuses, unit)
