"""What a model is: DOF names, body bookkeeping and its two energy functions.

A new model is one module under ``jaxvib.models`` that builds a :class:`Model` and is listed in
``jaxvib.models.MODELS``; the assembler, solver, engine and CLI need no change.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property
from importlib.resources import files
from pathlib import Path


@dataclass(frozen=True)
class Model:
    """A rigid-block vibration model.

    ``kinetic_terms(qd, p, formulation)`` returns each body's kinetic energy (J) as an array in
    ``bodies`` order for generalized velocities ``qd`` (n,); the total kinetic energy is their
    sum. ``potential(q, p)`` returns the potential energy (J). Both are pure JAX functions of a
    parameter mapping ``p`` (name -> scalar, SI units) and are quadratic in ``q``/``qd``.
    """

    name: str
    dof_names: tuple[str, ...]
    dof_labels: tuple[str, ...]
    bodies: tuple[str, ...]
    body_labels: tuple[str, ...]
    body_of_dof: tuple[str, ...]
    formulations: tuple[str, ...]
    kinetic_terms: Callable
    potential: Callable
    reference_file: str

    @property
    def n_dof(self) -> int:
        return len(self.dof_names)

    @property
    def reference_path(self) -> Path:
        return Path(str(files("jaxvib.data") / self.reference_file))

    @cached_property
    def _reference(self):
        from jaxvib.params import read_reference

        return read_reference(self.reference_path)

    def reference_parameters(self):
        """The model's built-in parameter set (a :class:`jaxvib.params.ParameterSet`)."""
        return self._reference

    def check_formulation(self, formulation: str) -> str:
        if formulation not in self.formulations:
            raise ValueError(
                f"model {self.name!r}: formulation must be one of "
                f"{', '.join(self.formulations)}; got {formulation!r}"
            )
        return formulation
