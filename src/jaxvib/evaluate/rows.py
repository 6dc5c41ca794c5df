"""What a batch evaluation returns: :class:`EvaluatedRows`, one row per design."""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from jaxvib.core.modal import Modes


def _frozen(value: np.ndarray) -> np.ndarray:
    array = np.asarray(value)
    if array.flags.writeable:
        array = array.view()
        array.flags.writeable = False
    return array


@dataclass(frozen=True, eq=False)
class EvaluatedRows(Mapping[str, np.ndarray]):
    """The evaluator's rows: a read-only mapping of its per-row outputs, and the gradient.

    Keys (arrays of n rows): ``mlrf_hz`` (Hz, NaN where the row has no usable number),
    ``mlrf_mode`` (0-based, -1 where none), ``mlrf_label`` (str, "" where none), ``status``
    (int8 :class:`~jaxvib.status.Status` codes), ``frequencies_hz`` (n, k) Hz, the selected
    mode's diagnostics ``mlrf_frame_share``, ``mlrf_gap``, ``mlrf_cluster``, ``mlrf_mac``,
    ``mlrf_mac_margin``, ``mlrf_dominance``, ``mlrf_runner_up_hz``, ``mlrf_runner_up_share``,
    ``mlrf_participation``.
    The store writes each as the row schema's column of that name (the mode 1-based, the
    frequencies as ``f1_hz..``).

    ``gradient`` (n, p): d mlrf_hz / d input in Hz per SI unit, its columns in
    ``gradient_names`` order (None when evaluated without gradients); ``modes`` and ``mass``:
    each design's full :class:`~jaxvib.core.modal.Modes` and mass matrix (only for one-design
    reports, else None). Every array is read-only.
    """

    columns: Mapping[str, np.ndarray]
    gradient: np.ndarray | None = None
    gradient_names: tuple[str, ...] = ()
    modes: Modes | None = None
    mass: np.ndarray | None = None

    def __post_init__(self) -> None:
        cols = MappingProxyType({k: _frozen(v) for k, v in self.columns.items()})
        object.__setattr__(self, "columns", cols)
        names = tuple(self.gradient_names)
        object.__setattr__(self, "gradient_names", names)
        if self.gradient is None:
            if names:
                raise ValueError("gradient_names given without a gradient")
            return
        gradient = _frozen(np.asarray(self.gradient, dtype=np.float64))
        n = len(cols["mlrf_hz"]) if "mlrf_hz" in cols else gradient.shape[0]
        if gradient.shape != (n, len(names)):
            raise ValueError(
                f"gradient has shape {gradient.shape}, expected {(n, len(names))} "
                "(rows, gradient_names)"
            )
        object.__setattr__(self, "gradient", gradient)

    def __reduce__(self):  # a mapping proxy does not pickle: rebuild from a plain dict
        fields = (self.gradient, self.gradient_names, self.modes, self.mass)
        return (type(self), (dict(self.columns), *fields))

    def __getitem__(self, key: str) -> np.ndarray:
        return self.columns[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self.columns)

    def __len__(self) -> int:
        return len(self.columns)

    def __repr__(self) -> str:
        grad = f", gradient {self.gradient_names}" if self.gradient is not None else ""
        return f"EvaluatedRows({self.n_rows} rows: {', '.join(self.columns)}{grad})"

    @property
    def n_rows(self) -> int:
        return len(self.columns["mlrf_hz"])

    def gradient_of(self, names: Sequence[str]) -> np.ndarray:
        """(n, len(names)): the gradient's columns of ``names``, in that order."""
        if self.gradient is None:
            raise ValueError("these rows were evaluated without gradients")
        index = {name: j for j, name in enumerate(self.gradient_names)}
        missing = [name for name in names if name not in index]
        if missing:
            raise KeyError(f"no gradient with respect to {missing}; have {self.gradient_names}")
        return self.gradient[:, [index[name] for name in names]]
