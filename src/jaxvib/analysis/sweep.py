"""One-at-a-time (OAT) sweeps of the MLRF and the lowest natural frequencies.

A sweep varies one *input* over given values with every other parameter held at a base design.
An input is either a model parameter (it sets itself) or one of the model's named inputs that sets
several parameters at once, with the same ``{target: offset}`` mechanism as
:func:`jaxvib.evaluate.make_evaluator` (``inputs=``): each target takes ``x + offset``
(:func:`jaxvib.models.apply_inputs`).

The model's named inputs (``model.inputs``: tied springs, a block moved with its mounts) take
their offsets from the base design (:meth:`jaxvib.models.Model.input_targets`).

Numerics: one compiled batch evaluator per (formulation, rule, input set) and process, from
:func:`jaxvib.evaluate.compiled_batch` (the evaluate path's cache), reused for every sweep
value and every later sweep with the same key (:func:`compile_sweep`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from jaxvib.core.mlrf import MlrfRule, parse_rule
from jaxvib.estimators.sobol_memory import MEMORY_FRACTION, available_memory
from jaxvib.estimators.summary import low_frame_fraction, low_frame_warning
from jaxvib.evaluate import CompiledBatch, compiled_batch
from jaxvib.jaxsetup import configure
from jaxvib.models import Model
from jaxvib.params import ParameterSet
from jaxvib.status import STATUS_NAMES, usable


class SweepError(ValueError):
    """A sweep request that cannot be run; the message names the input and the value."""


def resolve_rule(model: Model, rule: str | MlrfRule) -> MlrfRule:
    """``rule`` parsed for ``model``: a raw rule string or one of the model's preset names."""
    return rule if isinstance(rule, MlrfRule) else parse_rule(rule, model)


def check_values(model: Model, base, name: str, values: np.ndarray, targets) -> None:
    """Every sweep value through the parameter checks ``--set`` uses (``ParameterSet.replace``).

    ``base`` is a :class:`jaxvib.params.ParameterSet` or a mapping of SI values (checked
    against the model's reference specs). Raises :class:`jaxvib.params.ParameterError` naming
    the sweep input, the parameter and the value.
    """
    pset = base
    if not isinstance(pset, ParameterSet):
        pset = model.reference_parameters().replace(dict(base), where="sweep base design")
    # as in a study (jaxvib.study.checks): a distance reached through a shift is a signed
    # position that may cross the frame's centre, so only its finiteness is checked
    signed = {t for t, o in targets.items() if o != 0.0 and pset.specs[t].kind == "length"}
    for value in values:
        pset.replace(
            {t: float(value) + o for t, o in targets.items() if t not in signed},
            where=f"sweep of {name} at {float(value):g}",
        )


@dataclass(frozen=True)
class CompiledSweep:
    """Batched evaluator for one (formulation, rule, input set); call with arrays per input."""

    model: Model
    formulation: str
    rule: MlrfRule
    inputs: Mapping[str, Mapping[str, float]]
    n_frequencies: int
    _evaluate: CompiledBatch = field(repr=False)

    def __call__(self, x: Mapping[str, np.ndarray], p: Mapping[str, float]) -> dict:
        """Evaluate every point: ``x[input]`` (n,) in SI units, ``p`` the base design.

        Returns the batch evaluator's numpy arrays (``mlrf_hz``, ``mlrf_mode`` 0-based and -1
        where not ok, ``status``, ``frequencies_hz`` (n, k), the diagnostics) with
        ``mlrf_label`` as a list of n strings ("" where not ok).
        """
        out = dict(self._evaluate(x, p))
        out["mlrf_label"] = [str(v) for v in out["mlrf_label"]]
        return out


def compile_sweep(
    model: Model,
    *,
    formulation: str,
    rule: str | MlrfRule,
    inputs: Mapping[str, Mapping[str, float]],
    nominal: Mapping[str, float],
    n_frequencies: int = 6,
) -> CompiledSweep:
    """The batched evaluator of this (formulation, rule, inputs) from the per-process compile
    cache (:func:`jaxvib.evaluate.compiled_batch`): a second sweep with the same key does not
    recompile. ``nominal`` binds a ``mac`` rule's reference shape (the sweep's base design).
    """
    configure()  # float64 before any array: see jaxvib.jaxsetup
    rule = resolve_rule(model, rule)
    inputs = {n: dict(t) for n, t in inputs.items()}
    fn = compiled_batch(
        model,
        formulation=formulation,
        rule=rule,
        inputs=inputs,
        n_frequencies=n_frequencies,
        gradients=False,
        nominal=nominal,
    )
    return CompiledSweep(model, formulation, rule, inputs, int(n_frequencies), fn)


@dataclass(frozen=True)
class SweepResult:
    """One OAT sweep: the input's values (SI) and, per value, the MLRF and k lowest modes."""

    name: str
    formulation: str
    rule: str
    targets: Mapping[str, float]
    values: np.ndarray  # (n,) SI units
    mlrf_hz: np.ndarray  # (n,)
    mlrf_mode: np.ndarray  # (n,) 0-based
    mlrf_label: tuple[str, ...]
    status: np.ndarray  # (n,) int8
    frequencies_hz: np.ndarray  # (n, k)
    rule_name: str = ""  # the preset name, or the rule text
    frame_share: np.ndarray | None = None  # (n,) the selected mode's frame energy share
    dominance: np.ndarray | None = None  # (n,) a compliance rule's fraction (NaN otherwise)

    @property
    def low_frame_warning(self) -> str | None:
        """The warning when the selected mode is rarely a frame mode
        (:func:`jaxvib.estimators.summary.low_frame_warning`)."""
        if self.frame_share is None:
            return None
        ok = usable(self.status)
        named = (
            self.rule if self.rule_name in ("", self.rule) else f"{self.rule_name} = {self.rule}"
        )
        return low_frame_warning(low_frame_fraction(self.frame_share, ok), named)

    def rows(self) -> list[dict]:
        """One dict per sweep value (mode numbers 1-based, as the mode tables print them)."""
        rows = []
        for i, v in enumerate(self.values):
            row = {
                "input": self.name,
                "value": float(v),
                "formulation": self.formulation,
                "rule": self.rule,
                "mlrf_hz": float(self.mlrf_hz[i]),
                "mlrf_mode": int(self.mlrf_mode[i]) + 1,
                "mlrf_label": self.mlrf_label[i],
                "status": STATUS_NAMES[int(self.status[i])],
            }
            if self.dominance is not None:
                row["dominance"] = float(self.dominance[i])
            for j, f in enumerate(self.frequencies_hz[i]):
                row[f"f{j + 1}_hz"] = float(f)
            rows.append(row)
        return rows

    def to_frame(self):
        """The rows as a pandas DataFrame (one row per sweep value)."""
        import pandas as pd

        return pd.DataFrame(self.rows())


def run_sweep(
    model: Model,
    base: Mapping[str, float],
    name: str,
    values: Sequence[float],
    *,
    formulation: str | None = None,
    rule: str | MlrfRule | None = None,
    n_frequencies: int = 6,
    compiled: CompiledSweep | None = None,
) -> SweepResult:
    """Sweep input ``name`` over ``values`` (SI) from the ``base`` design.

    ``formulation`` and ``rule`` default to the model's. ``base``: a
    :class:`jaxvib.params.ParameterSet` or a mapping of SI values; every value
    is checked like ``--set`` checks it (:func:`check_values`). Pass ``compiled`` (from
    :func:`compile_sweep` with ``inputs={name: model.input_targets(...)}``) to reuse one
    compilation across calls.
    """
    configure()  # float64 before any array: see jaxvib.jaxsetup
    formulation = formulation or model.default_formulation
    rule = rule if rule is not None else model.default_preset
    values = np.asarray(values, dtype=np.float64).reshape(-1)
    if values.size == 0:
        raise SweepError(f"sweep of {name!r}: no values given")
    if not np.all(np.isfinite(values)):
        raise SweepError(f"sweep of {name!r}: values must be finite; got {values.tolist()}")
    check_sweep_size(values.size, model.n_dof)
    values_of_base = dict(base.values if isinstance(base, ParameterSet) else base)
    try:
        targets = model.input_targets(name, values_of_base)
    except ValueError as exc:
        raise SweepError(f"sweep input {exc}") from None
    check_values(model, base, name, values, targets)
    base = values_of_base
    if compiled is None:
        compiled = compile_sweep(
            model,
            formulation=formulation,
            rule=rule,
            inputs={name: targets},
            nominal=base,
            n_frequencies=n_frequencies,
        )
    out = compiled({name: values}, base)
    return SweepResult(
        name=name,
        formulation=compiled.formulation,
        rule=compiled.rule.text,
        targets=targets,
        values=values,
        mlrf_hz=out["mlrf_hz"],
        mlrf_mode=out["mlrf_mode"],
        mlrf_label=tuple(out["mlrf_label"]),
        status=out["status"],
        frequencies_hz=out["frequencies_hz"],
        rule_name=compiled.rule.name,
        frame_share=out.get("mlrf_frame_share"),
        dominance=out.get("mlrf_dominance"),
    )


def sweep_memory_estimate(n_points: int, n_dof: int) -> int:
    """Bytes a sweep of ``n_points`` designs holds at once, an estimate: per point the
    evaluator's stiffness, mass and eigenvector matrices (3 n_dof^2 float64) and the Python row
    dict the result hands out (about 1 kB with a few frequency columns)."""
    return int(n_points) * (3 * 8 * n_dof * n_dof + 1024)


def check_sweep_size(n_points: int, n_dof: int, *, available: int | None = None) -> None:
    """Refuse (SweepError) a sweep whose :func:`sweep_memory_estimate` exceeds
    ``MEMORY_FRACTION`` of the available memory, before any array is allocated."""
    need = sweep_memory_estimate(n_points, n_dof)
    have = available_memory() if available is None else int(available)
    if need > MEMORY_FRACTION * have:
        raise SweepError(
            f"a sweep of {n_points} points needs about {need / 2**30:.3g} GiB of memory; "
            f"{have / 2**30:.3g} GiB are available and at most {MEMORY_FRACTION:.0%} is used: "
            f"choose at most {int(MEMORY_FRACTION * have / (need / n_points))} points"
        )


def sweep_values(
    values: str | None = None,
    range_: str | None = None,
    *,
    log: bool = False,
    n_dof: int | None = None,
) -> np.ndarray:
    """Sweep points from ``values="v1,v2,..."`` or ``range_="LOW:HIGH:N"`` (linear; geometric
    with ``log``). With ``n_dof`` (the model's), a range too large for memory is refused
    (:func:`check_sweep_size`) before its points are made."""
    if (values is None) == (range_ is None):
        raise SweepError("give exactly one of values 'V1,V2,...' or range 'LOW:HIGH:N'")
    if values is not None:
        try:
            return np.array([float(v) for v in values.split(",") if v.strip()], dtype=np.float64)
        except ValueError:
            raise SweepError(f"values must be comma-separated numbers; got {values!r}") from None
    parts = range_.split(":")
    try:
        low, high, n = float(parts[0]), float(parts[1]), int(parts[2])
        if len(parts) != 3:
            raise ValueError
    except (ValueError, IndexError):
        raise SweepError(f"range must be LOW:HIGH:N (N an integer); got {range_!r}") from None
    if n < 1:
        raise SweepError(f"range {range_!r}: N must be >= 1; got {n}")
    if n_dof is not None:
        check_sweep_size(n, n_dof)
    if log:
        if low <= 0 or high <= 0:
            raise SweepError(f"range {range_!r} on a log scale needs LOW, HIGH > 0")
        return np.geomspace(low, high, n)
    return np.linspace(low, high, n)
