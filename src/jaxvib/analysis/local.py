"""Local sensitivities of the MLRF at one design: exact gradients, elasticities, FD check.

The gradient dMLRF/dp of every model parameter comes from autodiff through the assembled
(M, K) and the eigenvalue's exact derivative (`jaxvib.evaluate.analyse(gradient=True)`; for a
simple eigenvalue d lambda = phi^T (dK - lambda dM) phi, M and K from the model's energies). The
elasticity e_p = d ln f / d ln p = (p / f) df/dp is the relative change of the MLRF per relative
change of p, comparable across units: +1 % in p moves the MLRF by about e_p %.

The central finite-difference check evaluates the same selected frequency at p (1 +- delta) for
every parameter in one compiled, vmapped batch (two designs per parameter).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass

import numpy as np

from jaxvib.core.mlrf import MlrfRule
from jaxvib.evaluate import ClusterDerivatives, analyse, compiled_batch
from jaxvib.jaxsetup import configure
from jaxvib.models import Model
from jaxvib.params import ParameterSet
from jaxvib.status import usable

# An elasticity below this is FD rounding noise at a relative step of 1e-5 (~1e-10): zero.
NEGLIGIBLE_ELASTICITY = 1e-8


@dataclass(frozen=True)
class LocalRow:
    """One parameter's local sensitivity. ``gradient`` in Hz per SI unit of the parameter."""

    name: str
    unit: str
    value: float
    gradient: float
    elasticity: float
    fd_gradient: float = float("nan")  # central difference; NaN if not asked
    fd_elasticity: float = float("nan")  # the FD derivative as an elasticity (p / f) df/dp
    fd_step: float = float("nan")  # absolute step h (SI units)
    fd_mode_switched: bool = False  # the selected mode index differs at p +- h

    @property
    def fd_rel_error(self) -> float:
        """|FD - AD| / |AD| (NaN without FD)."""
        return abs(self.fd_gradient - self.gradient) / max(abs(self.gradient), 1e-300)


@dataclass(frozen=True)
class LocalSensitivity:
    """The MLRF of one design and its local sensitivities, ranked by |elasticity|.

    Where the selected eigenvalue is repeated (``cluster`` is a
    :class:`jaxvib.evaluate.ClusterDerivatives`) the MLRF has no gradient: the rows' gradient
    and elasticity are then those of the cluster's mean frequency (smooth), and ``cluster``
    holds the directional derivatives and the selected branch's one-sided derivatives.
    """

    formulation: str
    rule: str
    mlrf_hz: float
    mlrf_mode: int  # 0-based
    mlrf_label: str
    rows: tuple[LocalRow, ...]
    rel_step: float | None  # FD relative step, None without FD
    frequencies_hz: tuple[float, ...] = ()  # all natural frequencies of the design, ascending
    rule_name: str = ""  # the preset name, or the rule text
    cluster: ClusterDerivatives | None = None  # at a repeated selected eigenvalue

    @property
    def gradient_defined(self) -> bool:
        """False at a repeated selected eigenvalue (only directional derivatives exist)."""
        return self.cluster is None or self.cluster.size <= 1

    @property
    def neighbour_gap(self) -> float:
        """Relative distance of the selected frequency to its nearest neighbour (a small gap
        makes the eigenvalue's derivative change fast: near-degenerate modes)."""
        f = np.asarray(self.frequencies_hz)
        others = np.delete(f, self.mlrf_mode)
        return float(np.min(np.abs(others - self.mlrf_hz)) / self.mlrf_hz)

    def top(self, n: int | None) -> tuple[LocalRow, ...]:
        return self.rows if n is None or n <= 0 else self.rows[:n]

    def to_frame(self):
        """One row per parameter, ranked by |elasticity| (the FD columns are NaN without FD)."""
        import pandas as pd

        frame = pd.DataFrame([asdict(r) for r in self.rows])
        frame.insert(0, "rank", range(1, len(frame) + 1))
        return frame

    def to_dict(self, top: int | None = None) -> dict:
        rows = []
        for rank, r in enumerate(self.top(top), start=1):
            row = {
                "rank": rank,
                "name": r.name,
                "unit": r.unit,
                "value": r.value,
                "gradient": r.gradient,
                "elasticity": r.elasticity,
            }
            if self.rel_step is not None:
                row.update(
                    fd_gradient=r.fd_gradient,
                    fd_elasticity=r.fd_elasticity,
                    fd_step=r.fd_step,
                    fd_rel_error=r.fd_rel_error,
                    fd_mode_switched=r.fd_mode_switched,
                )
            rows.append(row)
        return {
            "formulation": self.formulation,
            "rule": self.rule,
            "mlrf_hz": self.mlrf_hz,
            "mlrf_mode": self.mlrf_mode + 1,
            "mlrf_label": self.mlrf_label,
            "fd_rel_step": self.rel_step,
            "rule_name": self.rule_name or self.rule,
            "neighbour_gap": self.neighbour_gap,
            "gradient_defined": self.gradient_defined,
            "gradient_meaning": "d MLRF / dp"
            if self.gradient_defined
            else "d (cluster mean frequency) / dp: the MLRF has no gradient here",
            "cluster": None if self.gradient_defined else self._cluster_dict(top),
            "parameters": rows,
        }

    def _cluster_dict(self, top: int | None) -> dict:
        c = self.cluster
        names = [r.name for r in self.top(top)]
        return {
            "size": c.size,
            "modes": [int(j) + 1 for j in c.members],
            "gap": c.gap,
            "separation": c.separation,
            "rank": c.rank,
            "directional_derivatives": {n: list(c.directional_derivatives[n]) for n in names},
            "right": {n: c.right[n] for n in names},
            "left": {n: c.left[n] for n in names},
            "mean_gradient": {n: c.mean_gradient[n] for n in names},
        }


def central_differences(
    model: Model,
    params: Mapping[str, float],
    names: Sequence[str],
    *,
    formulation: str,
    rule: str | MlrfRule,
    nominal: Mapping[str, float] | None = None,
    rel_step: float | None = None,
) -> dict[str, tuple[float, float, bool]]:
    """Central differences (f(p + h) - f(p - h)) / 2h of the MLRF for each parameter in names.

    h = rel_step |p| (rel_step where p = 0; default the model's ``fd_rel_step``). All
    2 len(names) designs are one batch of the cached compiled evaluator
    (:func:`jaxvib.evaluate.compiled_batch`).
    Returns name -> (derivative in Hz per SI unit, h, mode_switched) where mode_switched says
    the rule selected a different mode index at p + h or p - h than at p (the difference then
    mixes two branches and does not approximate the derivative).
    """
    nominal = nominal if nominal is not None else model.reference_parameters().values
    rel_step = model.fd_rel_step if rel_step is None else rel_step
    base = {k: float(v) for k, v in params.items()}
    evaluate = compiled_batch(
        model,
        formulation=formulation,
        rule=rule,
        inputs={k: {k: 0.0} for k in base},  # every parameter an input: one batch of designs
        n_frequencies=1,
        gradients=False,
        nominal=nominal,
    )
    steps = [rel_step * abs(base[n]) if base[n] != 0.0 else rel_step for n in names]
    rows = [dict(base)]
    for name, h in zip(names, steps, strict=True):
        rows.append({**base, name: base[name] + h})
        rows.append({**base, name: base[name] - h})
    out = evaluate({k: np.array([r[k] for r in rows]) for k in base}, base)
    f = np.asarray(out["mlrf_hz"])
    mode = np.asarray(out["mlrf_mode"])
    status = np.asarray(out["status"])
    numbered = usable(status)
    if not numbered[0]:
        raise ValueError("the MLRF rule selects no mode at this design")
    result = {}
    for j, (name, h) in enumerate(zip(names, steps, strict=True)):
        plus, minus = 1 + 2 * j, 2 + 2 * j
        switched = bool(mode[plus] != mode[0] or mode[minus] != mode[0])
        switched |= bool(not numbered[plus] or not numbered[minus])
        result[name] = (float((f[plus] - f[minus]) / (2.0 * h)), float(h), switched)
    return result


def local_sensitivity(
    model: Model,
    params: ParameterSet | Mapping[str, float],
    *,
    formulation: str,
    rule: str | MlrfRule,
    nominal: Mapping[str, float] | None = None,
    fd: bool = False,
    rel_step: float | None = None,
) -> LocalSensitivity:
    """Gradient and elasticity of the MLRF w.r.t. every parameter, ranked by |elasticity|.

    ``params``: a `ParameterSet` (units are taken from its specs) or a mapping name -> value
    (SI). ``fd=True`` adds the central finite-difference derivative of each parameter, with
    the relative step ``rel_step`` (default the model's ``fd_rel_step``).
    """
    configure()  # float64 before any array: see jaxvib.jaxsetup
    if isinstance(params, ParameterSet):
        values, specs = dict(params.values), params.specs
    else:
        values, specs = dict(params), model.reference_parameters().specs
    rel_step = model.fd_rel_step if rel_step is None else rel_step
    report = analyse(
        model, values, formulation=formulation, rule=rule, nominal=nominal, gradient=True
    )
    f = report.mlrf_hz
    fd_values = (
        central_differences(
            model,
            values,
            list(values),
            formulation=formulation,
            rule=rule,
            nominal=nominal,
            rel_step=rel_step,
        )
        if fd
        else {}
    )
    rows = []
    for name, value in values.items():
        g = report.gradient[name]
        extra = {}
        if name in fd_values:
            d, h, switched = fd_values[name]
            extra = {
                "fd_gradient": d,
                "fd_elasticity": d * float(value) / f,
                "fd_step": h,
                "fd_mode_switched": switched,
            }
        unit = specs[name].unit if name in specs else ""
        rows.append(
            LocalRow(
                name=name,
                unit=unit,
                value=float(value),
                gradient=g,
                elasticity=g * float(value) / f,
                **extra,
            )
        )
    rows.sort(key=lambda r: -abs(r.elasticity))
    return LocalSensitivity(
        formulation=formulation,
        rule=report.rule,
        mlrf_hz=f,
        mlrf_mode=report.mlrf_mode,
        mlrf_label=report.mlrf_label,
        rows=tuple(rows),
        rel_step=rel_step if fd else None,
        frequencies_hz=tuple(float(v) for v in report.frequencies_hz),
        rule_name=report.rule_name,
        cluster=report.cluster,
    )
