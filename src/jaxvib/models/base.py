"""What a model is: its DOFs, energies and everything else it knows.

A new model is one module under ``jaxvib.models`` that builds a :class:`Model` and is listed in
``jaxvib.models.MODELS``; the assembler, solver, rules, study code, driver and CLI need no
change. Besides the energies a model declares its body groups (for MLRF share rules), its label
groups (how a near-degenerate cluster is named), its named inputs (one input setting several
parameters), its named MLRF presets and default formulation, the bodies whose energy share says
a mode is a "frame" mode, its default study, any reference data (files under ``jaxvib.data``)
and the step of its finite-difference gradient check.

How an input reaches the parameters is written here once: :func:`apply_inputs` sets each
target to x + offset, :func:`move_inputs` moves targets additively, :func:`input_value` reads
an input back from a design.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from functools import cached_property
from importlib.resources import files
from pathlib import Path

from jaxvib.models.forms import Energies
from jaxvib.params import ParameterError, ParameterSet, read_reference

Offsets = Mapping[str, float]  # {target parameter: offset} of one input: target = x + offset


def input_value(offsets: Offsets, design: Mapping[str, float]) -> float:
    """The value of an input at a design whose parameters it set: target = x + offset read
    back at its first target (the input itself where it is a parameter)."""
    first = next(iter(offsets))
    return float(design[first]) - float(offsets[first])


def apply_inputs(inputs: Mapping[str, Offsets], x: Mapping, p: Mapping) -> dict:
    """The full parameter mapping of one design: each input SETS its targets to x + offset.

    A study's inputs and the evaluator's (each parameter set by at most one input, which the
    study's validation holds)."""
    full = dict(p)
    for name, offsets in inputs.items():
        for target, offset in offsets.items():
            full[target] = x[name] + offset
    return full


def move_inputs(inputs: Mapping[str, Offsets], moves: Mapping, p: Mapping) -> dict:
    """The full parameter mapping after MOVES: each target of an input moves by the input's
    move from ``p``, target = p + sum of the moves of the inputs that set it.

    Not :func:`apply_inputs`: calibrated unknowns may share a target (a tied input and one of
    its targets alone), and then both must act, which setting cannot express."""
    full = dict(p)
    for name, offsets in inputs.items():
        for target in offsets:
            full[target] = full[target] + moves[name]
    return full


@dataclass(frozen=True)
class NamedInput:
    """A design input that sets several parameters at once.

    ``kind == "same"``: every target takes the input's value (tied springs). ``kind ==
    "shift"``: every target keeps its nominal distance to the input's own parameter (a block
    moved with its mounts); the input must then be a parameter and its own first target.
    """

    name: str
    kind: str  # "same" | "shift"
    targets: tuple[str, ...]
    description: str = ""

    def offsets(self, nominal: Mapping[str, float]) -> dict[str, float]:
        """``{target: offset}`` at the ``nominal`` design: target = x + offset."""
        if self.kind == "same":
            return {t: 0.0 for t in self.targets}
        anchor = float(nominal[self.name])
        return {t: float(nominal[t]) - anchor for t in self.targets}


@dataclass(frozen=True)
class Preset:
    """A named MLRF definition: a rule text (see :mod:`jaxvib.core.mlrf`) and what it means."""

    name: str
    rule: str
    description: str


@dataclass(frozen=True)
class Model:
    """A rigid-block vibration model.

    ``kinetic_terms(qd, p, formulation)`` returns each body's kinetic energy (J) as an array in
    ``bodies`` order for generalized velocities ``qd`` (n,); the total kinetic energy is their
    sum. ``potential(q, p)`` returns the potential energy (J). Both are pure JAX functions of a
    parameter mapping ``p`` (name -> scalar, SI units) and are quadratic in ``q``/``qd``.
    ``formulation`` is one of ``formulations``: :meth:`check_formulation`, the one check, runs
    where a formulation enters (the assembly of M and K, the one-design evaluator), so the
    energies do not check it again.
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
    # a second file under jaxvib.data whose parameters the model reads as well (a model built
    # on another shares its parameter set instead of copying it); the two may not share a name
    base_reference_file: str = ""
    groups: Mapping[str, tuple[str, ...]] = field(default_factory=dict)  # body groups, rules
    label_groups: Mapping[str, str] = field(default_factory=dict)  # body -> cluster name
    inputs: Mapping[str, NamedInput] = field(default_factory=dict)
    presets: Mapping[str, Preset] = field(default_factory=dict)
    default_preset: str = "lowest"
    default_formulation: str = ""  # "" means formulations[0]
    frame_bodies: tuple[str, ...] = ()  # bodies whose energy share marks a "frame" mode
    # formulations whose kinetic energy has no cross terms, so M is diagonal by construction
    # (the solve then scales by sqrt(M_ii) instead of a Cholesky reduction; a test holds it)
    diagonal_mass: tuple[str, ...] = ()
    default_study_file: str = ""  # study TOML under jaxvib.data
    reference_data: Mapping[str, str] = field(default_factory=dict)  # name -> jaxvib.data file
    # relative step of the central-difference check of local gradients: truncation ~ C delta^2
    # and rounding ~ 1e-15 / (delta e) (e the elasticity) balance near 1e-5 when C ~ 1; a
    # model whose modes make C large (a near-degenerate pair) sets and argues its own
    fd_rel_step: float = 1e-5
    # the energies as weighted squares of linear forms (:class:`~jaxvib.models.forms.Energies`),
    # where the model writes them so: the assembly then writes their Hessians out (M, K)
    # instead of differentiating ``kinetic_terms`` and ``potential`` twice
    forms: Energies | None = None

    @property
    def n_dof(self) -> int:
        return len(self.dof_names)

    @property
    def reference_path(self) -> Path:
        return data_path(self.reference_file)

    @property
    def formulation(self) -> str:
        """The formulation studies and commands use unless told otherwise."""
        return self.default_formulation or self.formulations[0]

    def default_study_text(self) -> str:
        """The model's built-in study file (TOML text); empty if it has none."""
        return data_path(self.default_study_file).read_text() if self.default_study_file else ""

    def reference_data_path(self, name: str) -> Path:
        """Path of the model's reference data set ``name`` (for example ``"table3"``)."""
        if name not in self.reference_data:
            known = ", ".join(self.reference_data) or "none"
            raise ValueError(f"model {self.name!r} has no reference data {name!r}; it has {known}")
        return data_path(self.reference_data[name])

    @cached_property
    def _reference(self) -> ParameterSet:
        own = read_reference(self.reference_path)
        if not self.base_reference_file:
            return own
        base = read_reference(data_path(self.base_reference_file))
        both = sorted(set(base.values) & set(own.values))
        if both:
            raise ParameterError(
                f"{self.reference_path}: {', '.join(both)} already defined in "
                f"{self.base_reference_file}, which the model reads too"
            )
        values, specs = {**base.values, **own.values}, {**base.specs, **own.specs}
        return ParameterSet(values, specs, f"{base.origin} + {own.origin}")

    def reference_parameters(self) -> ParameterSet:
        """The model's built-in parameter set (read once, on first use)."""
        return self._reference

    def input_targets(self, name: str, nominal: Mapping[str, float]) -> dict[str, float]:
        """``{target: offset}`` of ``name`` at the ``nominal`` design: one of the model's
        named inputs, or a parameter setting itself."""
        if name in self.inputs:
            return self.inputs[name].offsets(nominal)
        if name in nominal:
            return {name: 0.0}
        raise ValueError(
            f"{name!r} is neither a {self.name} parameter nor one of its named inputs "
            f"({', '.join(self.inputs) or 'none'})"
        )

    def check_formulation(self, formulation: str) -> str:
        """``formulation`` if it is one of the model's ``formulations``; else a ValueError."""
        if formulation not in self.formulations:
            raise ValueError(
                f"model {self.name!r}: formulation must be one of "
                f"{', '.join(self.formulations)}; got {formulation!r}"
            )
        return formulation


def data_path(name: str) -> Path:
    """Path of a file shipped as package data (``jaxvib.data``)."""
    return Path(str(files("jaxvib.data") / name))
