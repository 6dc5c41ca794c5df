"""The paper's Table III as data, and its six sweeps re-run through the model.

The model's reference data ``table3`` (a CSV and a TOML of the same name, package data)
holds the table exactly as printed (the CSV) and what each sweep means (the TOML: printed
unit, conversion to SI, baseline, and the readings: which jaxvib input it sets).
:func:`run_table3` runs every sweep for the given formulations and MLRF rules with one compile
per (formulation, rule) (:func:`jaxvib.analysis.sweep.compile_sweep`); :func:`table3_metrics`
scores them; :func:`eigenvalue_bounds` gives the bounds any model of the form of eq. (1), (2),
(7) obeys between neighbouring rows (Rayleigh: a stiffer spring raises each frequency by at
most sqrt(k2/k1), a heavier mass lowers it by at most sqrt(m1/m2)).
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from jaxvib.analysis.steps import ProgressCallback, report
from jaxvib.analysis.sweep import SweepError, compile_sweep
from jaxvib.jaxsetup import configure
from jaxvib.models import Model, input_value
from jaxvib.status import STATUS_NAMES


@dataclass(frozen=True)
class Reading:
    """One interpretation of a Table III sweep: the jaxvib input and the parameters it sets."""

    name: str
    input: str
    targets: Mapping[str, float]


@dataclass(frozen=True)
class Table3Sweep:
    """One Table III sweep: printed values and MLRFs, units and readings (table3.toml)."""

    name: str
    label: str
    unit: str
    si_unit: str
    to_si: float  # printed value * to_si = SI value
    baseline: float  # printed baseline row
    appendix: str  # appendix parameter the baseline equals (after to_si)
    default_reading: str
    readings: Mapping[str, Reading]
    values: np.ndarray  # printed values, (n,)
    paper_hz: np.ndarray  # printed MLRF, (n,)

    def values_si(self) -> np.ndarray:
        return self.values * self.to_si

    def from_si(self, values_si) -> np.ndarray:
        return np.asarray(values_si, dtype=np.float64) / self.to_si


def load_table3(toml_path) -> dict[str, Table3Sweep]:
    """Read a Table III description (TOML) and the CSV of the same name; sweeps in table order.

    The model's own copy is ``model.reference_data_path("table3")``.
    """
    import pandas as pd

    toml_path = Path(toml_path)
    csv_path = toml_path.with_suffix(".csv")
    table = pd.read_csv(csv_path)
    expected = ["sweep", "value", "value_unit", "mlrf_hz"]
    if list(table.columns[:4]) != expected:
        raise SweepError(f"{csv_path}: columns must start {expected}; got {list(table.columns)}")
    with open(toml_path, "rb") as fh:
        meta = tomllib.load(fh).get("sweeps", {})
    sweeps = {}
    for name in dict.fromkeys(table["sweep"]):
        if name not in meta:
            raise SweepError(f"{toml_path}: no [sweeps.{name}] for the CSV's sweep {name!r}")
        m = meta[name]
        rows = table[table["sweep"] == name]
        units = set(rows["value_unit"])
        if units != {m["unit"].split(" ")[0]}:
            raise SweepError(
                f"{csv_path}: sweep {name!r} value_unit {sorted(units)} does not match "
                f"{toml_path} [sweeps.{name}] unit = {m['unit']!r}"
            )
        readings = {
            r: Reading(r, spec["input"], {t: float(o) for t, o in spec["targets"].items()})
            for r, spec in m["readings"].items()
        }
        if m["default_reading"] not in readings:
            raise SweepError(
                f"{toml_path}: [sweeps.{name}] default_reading {m['default_reading']!r} "
                f"is not one of {list(readings)}"
            )
        if float(m["baseline"]) not in set(rows["value"].astype(float)):
            raise SweepError(f"{toml_path}: [sweeps.{name}] baseline {m['baseline']} not in CSV")
        sweeps[name] = Table3Sweep(
            name=name,
            label=m["label"],
            unit=m["unit"],
            si_unit=m["si_unit"],
            to_si=float(m["to_si"]),
            baseline=float(m["baseline"]),
            appendix=m["appendix"],
            default_reading=m["default_reading"],
            readings=readings,
            values=rows["value"].to_numpy(dtype=np.float64),
            paper_hz=rows["mlrf_hz"].to_numpy(dtype=np.float64),
        )
    return sweeps


def table3_inputs(sweeps: Mapping[str, Table3Sweep]) -> dict[str, dict[str, float]]:
    """Every input any reading uses, ``{input: {target: offset}}`` (one evaluator for all)."""
    inputs: dict[str, dict[str, float]] = {}
    for sweep in sweeps.values():
        for reading in sweep.readings.values():
            targets = dict(reading.targets)
            if inputs.setdefault(reading.input, targets) != targets:
                raise SweepError(
                    f"table3.toml: input {reading.input!r} has two target sets: "
                    f"{inputs[reading.input]} and {targets} ([sweeps.{sweep.name}])"
                )
    return inputs


def table3_points(sweeps: Mapping[str, Table3Sweep], base: Mapping[str, float]):
    """Every sweep point of every reading as one batch: ``(inputs, blocks, x)``.

    ``inputs`` ``{input: {target: offset}}`` (one evaluator for all), ``blocks`` the (sweep,
    reading) of each consecutive run of ``sweep.values.size`` points, ``x`` ``{input: (P,)}``
    with every input other than the block's own held at the base design.
    """
    inputs = table3_inputs(sweeps)
    for name, targets in inputs.items():
        for target in targets:
            if target not in base:
                raise SweepError(f"table3.toml: input {name!r} target {target!r} is no parameter")
    anchor = {name: input_value(t, base) for name, t in inputs.items()}
    blocks, x = [], {name: [] for name in inputs}
    for sweep in sweeps.values():
        for reading in sweep.readings.values():
            blocks.append((sweep, reading))
            for name in inputs:
                if name == reading.input:
                    x[name].append(sweep.values_si())
                else:
                    x[name].append(np.full(sweep.values.size, anchor[name]))
    return inputs, blocks, {name: np.concatenate(v) for name, v in x.items()}


def run_table3(
    model: Model,
    base: Mapping[str, float],
    sweeps: Mapping[str, Table3Sweep],
    *,
    formulations: Sequence[str],
    rules: Sequence[str],
    n_frequencies: int | None = None,
    progress: ProgressCallback | None = None,
):
    """Every sweep and reading for every (formulation, rule): a long pandas DataFrame.

    Columns: ``sweep, value, paper_hz, jaxvib_hz, rule, formulation`` then ``reading, input,
    value_si, mlrf_mode`` (1-based), ``mlrf_label, status, abs_err_hz, rel_err``.
    ``nearest_hz`` is the model frequency (of all ``n_frequencies``, default every mode)
    closest to the paper's value: the best any selection rule could do at that point.
    One compile per (formulation, rule): the evaluator takes every input at once and each
    sweep's points hold the other inputs at the base design. ``progress(phase, done,
    total)`` hears of each (formulation, rule) done (:mod:`jaxvib.analysis.steps`).
    """
    configure()  # float64 before any array: see jaxvib.jaxsetup
    import pandas as pd

    inputs, blocks, x = table3_points(sweeps, base)
    n_frequencies = model.n_dof if n_frequencies is None else int(n_frequencies)
    frames = []
    pairs = [(formulation, rule) for formulation in formulations for rule in rules]
    for k, (formulation, rule) in enumerate(pairs):
        report(progress, f"evaluating {rule} ({formulation})", k, len(pairs))
        compiled = compile_sweep(
            model,
            formulation=formulation,
            rule=rule,
            inputs=inputs,
            nominal=base,
            n_frequencies=n_frequencies,
        )
        out = compiled(x, base)
        start = 0
        for sweep, reading in blocks:
            sl = slice(start, start + sweep.values.size)
            start = sl.stop
            jax_hz = out["mlrf_hz"][sl]
            frame = pd.DataFrame(
                {
                    "sweep": sweep.name,
                    "value": sweep.values,
                    "paper_hz": sweep.paper_hz,
                    "jaxvib_hz": jax_hz,
                    "rule": rule,
                    "formulation": formulation,
                    "reading": reading.name,
                    "input": reading.input,
                    "value_si": sweep.values_si(),
                    "mlrf_mode": out["mlrf_mode"][sl] + 1,
                    "mlrf_label": out["mlrf_label"][sl],
                    "status": [STATUS_NAMES[int(s)] for s in out["status"][sl]],
                    "abs_err_hz": jax_hz - sweep.paper_hz,
                    "rel_err": (jax_hz - sweep.paper_hz) / sweep.paper_hz,
                    "nearest_hz": _nearest(out["frequencies_hz"][sl], sweep.paper_hz),
                }
            )
            frames.append(frame)
    report(progress, "evaluated every rule", len(pairs), len(pairs))
    return pd.concat(frames, ignore_index=True)


def _nearest(frequencies: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Per row, the natural frequency closest to ``target`` (any mode: what no rule can beat)."""
    idx = np.nanargmin(np.abs(frequencies - target[:, None]), axis=1)
    return frequencies[np.arange(target.size), idx]


def pearson(a: np.ndarray, b: np.ndarray) -> float:
    """Pearson correlation of two curves; NaN when undefined (NaN point, constant curve)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.size < 2 or not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        return float("nan")
    da, db = a - a.mean(), b - b.mean()
    na, nb = np.sqrt(da @ da), np.sqrt(db @ db)
    scale = max(np.abs(a).max(), np.abs(b).max(), 1.0)
    if na <= 1e-9 * scale * np.sqrt(a.size) or nb <= 1e-9 * scale * np.sqrt(a.size):
        return float("nan")
    return float(da @ db / (na * nb))


def table3_metrics(results):
    """Per (sweep, reading, rule, formulation): mean and max |relative error| and Pearson r.

    ``pearson`` is NaN where undefined: a NaN point (no mode passed the rule) or a constant
    jaxvib curve (then ``pearson_note`` says which).
    """
    import pandas as pd

    rows = []
    keys = ["sweep", "reading", "input", "rule", "formulation"]
    for key, group in results.groupby(keys, sort=False):
        rel = np.abs(group["rel_err"].to_numpy())
        jax_hz = group["jaxvib_hz"].to_numpy()
        r = pearson(group["paper_hz"].to_numpy(), jax_hz)
        note = ""
        if not np.all(np.isfinite(jax_hz)):
            note = f"{int(np.sum(~np.isfinite(jax_hz)))} point(s) without a mode"
        elif np.isnan(r):
            note = f"jaxvib curve constant (range {np.ptp(jax_hz):.1e} Hz)"
        rows.append(
            dict(
                zip(keys, key, strict=True),
                mean_rel_err=float(np.nanmean(rel)) if np.any(np.isfinite(rel)) else np.nan,
                max_rel_err=float(np.nanmax(rel)) if np.any(np.isfinite(rel)) else np.nan,
                pearson=r,
                pearson_note=note,
                nearest_mean_rel_err=float(
                    np.mean(np.abs(group["nearest_hz"] / group["paper_hz"] - 1.0))
                ),
                n_points=int(group.shape[0]),
            )
        )
    return pd.DataFrame(rows)


def eigenvalue_bounds(sweep: Table3Sweep):
    """Which consecutive rows of a stiffness or mass sweep no eigenfrequency of eq. (7) allows.

    With K = K0 + k B (B, K0 >= 0) and M = M0 + m A (A >= 0), min-max gives for the j-th
    ordered eigenvalue, and Hellmann-Feynman for any smoothly tracked branch, whatever the
    other parameters are: for k2 > k1, f(k1) <= f(k2) <= f(k1) sqrt(k2 / k1); for m2 > m1,
    f(m1) sqrt(m1 / m2) <= f(m2) <= f(m1). Only a rule that jumps to another mode can leave
    these bounds. Returns a DataFrame (one row per consecutive pair, ``allowed`` False where
    the paper's pair breaks them) or None for sweeps without such a bound (positions).
    """
    import pandas as pd

    if sweep.si_unit == "N/m":
        power = 0.5
    elif sweep.si_unit == "kg":
        power = -0.5
    else:
        return None
    order = np.argsort(sweep.values)
    v, f = sweep.values_si()[order], sweep.paper_hz[order]
    rows = []
    for i in range(v.size - 1):
        scale = (v[i + 1] / v[i]) ** power
        low, high = (f[i], f[i] * scale) if power > 0 else (f[i] * scale, f[i])
        rows.append(
            {
                "from": sweep.values[order][i],
                "to": sweep.values[order][i + 1],
                "paper_from_hz": f[i],
                "paper_to_hz": f[i + 1],
                "allowed_low_hz": low,
                "allowed_high_hz": high,
                "allowed": bool(low - 1e-9 <= f[i + 1] <= high + 1e-9),
            }
        )
    return pd.DataFrame(rows)
