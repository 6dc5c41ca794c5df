"""Reading and writing study files: TOML tables <-> a validated :class:`jaxvib.study.Study`.

The file format, the distributions and every check are documented in :mod:`jaxvib.study`;
this module holds the parser (one error per bad field, naming the file and the key) and the
canonical writer (``Study.to_toml``).
"""

from __future__ import annotations

import difflib
import json
import math
import re
from collections.abc import Mapping

from jaxvib import sampling
from jaxvib.mlrf import DEFAULT_RULE, RuleError, parse_rule
from jaxvib.models import get_model
from jaxvib.params import POSITIVE_KINDS
from jaxvib.study import Study, StudyError, VariedParameter

_TOP = ("study", "outputs", "fixed", "vary")
_STUDY_KEYS = (
    "model", "formulation", "rule", "design", "n_samples", "seed", "chunk_size", "output_dir",
)  # fmt: skip
_OUTPUT_KEYS = ("n_frequencies", "gradients")
_LOCATION = ("low", "high", "mean", "mode", "median")
_VARY_KEYS = (
    "distribution", "relative", "same", "shift", "offsets", "range",
    "low", "high", "mean", "sd", "median", "sigma", "mode",
)  # fmt: skip
_NUMBER = r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?"
_PERCENT = re.compile(rf"^\s*({_NUMBER})\s*%\s*$")
_RANGE = re.compile(rf"^\s*(?:\+-|\+/-|±)\s*({_NUMBER})\s*%\s*$")


def _suggest(key: str, known) -> str:
    known = list(known)
    same_case = [k for k in known if k.lower() == key.lower()]
    close = same_case + difflib.get_close_matches(key, known, n=3, cutoff=0.6)
    close = list(dict.fromkeys(close))[:3]
    return f"; did you mean {', '.join(close)}?" if close else ""


class StudyParser:
    """Reads one study file's TOML tables into a :class:`Study`; ``source`` names it in errors."""

    def __init__(self, source: str) -> None:
        self.src = source

    def fail(self, where: str, message: str) -> StudyError:
        return StudyError(f"{self.src}: [{where}] {message}")

    # -- scalars -------------------------------------------------------------------------------

    def table(self, raw: Mapping, name: str, known: tuple[str, ...], where: str) -> dict:
        value = raw.get(name, {})
        if not isinstance(value, dict):
            raise StudyError(f"{self.src}: {where} must be a table; got {value!r}")
        for key in value:
            if key not in known:
                raise self.fail(
                    where.strip("[]"),
                    f"unknown key {key!r}{_suggest(key, known)} (known: {', '.join(known)})",
                )
        return value

    def string(self, where: str, key: str, value, choices=None) -> str:
        if not isinstance(value, str):
            raise self.fail(where, f"{key} must be a string; got {value!r}")
        if choices is not None and value not in choices:
            raise self.fail(
                where,
                f"{key} must be one of {', '.join(choices)}; got {value!r}"
                f"{_suggest(value, choices)}",
            )
        return value

    def integer(self, where: str, key: str, value, low: int, high: int | None = None) -> int:
        if isinstance(value, float) and math.isfinite(value) and value == int(value):
            value = int(value)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(where, f"{key} must be an integer; got {value!r}")
        if value < low or (high is not None and value > high):
            bound = f">= {low}" if high is None else f"in {low}..{high}"
            raise self.fail(where, f"{key} must be {bound}; got {value}")
        return value

    def number(self, where: str, key: str, value) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(where, f"{key} must be a number; got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise self.fail(where, f"{key} must be finite; got {value!r}")
        return value

    # -- the study -----------------------------------------------------------------------------

    def study(self, raw: Mapping) -> Study:
        for key in raw:
            if key not in _TOP:
                raise StudyError(
                    f"{self.src}: unknown table or key {key!r}{_suggest(key, _TOP)} "
                    f"(known tables: {', '.join(f'[{t}]' for t in _TOP)})"
                )
        head = self.table(raw, "study", _STUDY_KEYS, "[study]")
        outs = self.table(raw, "outputs", _OUTPUT_KEYS, "[outputs]")
        w = "study"
        model_name = self.string(w, "model", head.get("model", "howitzer"))
        try:
            model = get_model(model_name)
        except ValueError as exc:
            raise self.fail(w, f"model: {exc}{_suggest(model_name, _models())}") from None
        formulation = self.string(
            w, "formulation", head.get("formulation", "paper"), model.formulations
        )
        rule = self.string(w, "rule", head.get("rule", DEFAULT_RULE)).strip()
        try:
            parse_rule(rule, model)
        except RuleError as exc:
            raise self.fail(w, f"rule: {exc}") from None
        design = self.string(w, "design", head.get("design", "sobol"), sampling.DESIGNS)
        n_samples = self.integer(w, "n_samples", head.get("n_samples", 20000), 1)
        if design == "sobol" and n_samples > 2**sampling.SOBOL_BITS:
            raise self.fail(w, f"n_samples must be <= 2**{sampling.SOBOL_BITS} for sobol")
        seed = self.integer(w, "seed", head.get("seed", 2016), 0, 2**63 - 1)
        chunk_size = self.integer(w, "chunk_size", head.get("chunk_size", 4096), 1)
        output_dir = self.string(w, "output_dir", head.get("output_dir", "runs/default"))
        if not output_dir.strip():
            raise self.fail(w, "output_dir must not be empty")
        n_freq = self.integer(
            "outputs", "n_frequencies", outs.get("n_frequencies", 6), 1, model.n_dof
        )
        gradients = outs.get("gradients", True)
        if not isinstance(gradients, bool):
            raise self.fail("outputs", f"gradients must be true or false; got {gradients!r}")

        reference = model.reference_parameters()
        parameters = self.fixed(raw.get("fixed", {}), reference)
        vary = raw.get("vary")
        if not isinstance(vary, dict) or not vary:
            raise StudyError(
                f"{self.src}: no [vary.NAME] table; a study must vary at least one input"
            )
        varied, owner = [], {}
        for name, entry in vary.items():
            vp = self.varied(name, entry, parameters, reference.specs)
            for target in vp.targets:
                if target in owner:
                    raise self.fail(
                        f"vary.{name}",
                        f"parameter {target!r} is already set by [vary.{owner[target]}]",
                    )
                owner[target] = name
            varied.append(vp)
        return Study(
            source=self.src,
            model=model.name,
            formulation=formulation,
            rule=rule,
            varied=tuple(varied),
            parameters=parameters,
            design=design,
            n_samples=n_samples,
            seed=seed,
            chunk_size=chunk_size,
            n_frequencies=n_freq,
            gradients=gradients,
            output_dir=output_dir,
        )

    def fixed(self, table, reference) -> dict[str, float]:
        if not isinstance(table, dict):
            raise StudyError(f"{self.src}: [fixed] must be a table of NAME = value")
        values = dict(reference.values)
        for key, value in table.items():
            where = f"fixed.{key}"
            if key not in reference.specs:
                raise self.fail(where, f"unknown parameter {key!r}{_suggest(key, reference.specs)}")
            spec = reference.specs[key]
            value = self.number(where, "value", value)
            if spec.kind in POSITIVE_KINDS and value <= 0:
                raise self.fail(where, f"{key} is a {spec.kind} and must be > 0; got {value!r}")
            if spec.kind == "length" and value < 0:
                raise self.fail(where, f"{key} is a distance and must be >= 0 m; got {value!r}")
            values[key] = value
        return values

    # -- one varied input ----------------------------------------------------------------------

    def varied(self, name: str, entry, nominal: Mapping[str, float], specs) -> VariedParameter:
        w = f"vary.{name}"
        if not isinstance(entry, dict):
            raise StudyError(f"{self.src}: [{w}] must be a table with a distribution")
        for key in entry:
            if key not in _VARY_KEYS:
                raise self.fail(w, f"unknown key {key!r}{_suggest(key, _VARY_KEYS)}")
        targets = self.targets(w, name, entry, nominal, specs)
        p0 = self.input_nominal(name, entry, nominal)
        if "distribution" not in entry:
            known = ", ".join(sampling.DISTRIBUTIONS)
            raise self.fail(w, f"distribution is missing; one of {known}")
        dist = self.string(w, "distribution", entry["distribution"], tuple(sampling.DISTRIBUTIONS))
        needed = sampling.DISTRIBUTIONS[dist]
        given = [k for k in ("low", "high", "mean", "sd", "median", "sigma", "mode", "range")
                 if k in entry]  # fmt: skip
        allowed = set(needed) | ({"range"} if "low" in needed else set())
        for key in given:
            if key not in allowed:
                raise self.fail(
                    w, f"{key!r} is not a parameter of {dist} (it takes {', '.join(needed)})"
                )
        relative = entry.get("relative", False)
        if not isinstance(relative, bool):
            raise self.fail(w, f"relative must be true or false; got {relative!r}")
        spec_values = dict(entry)
        if "range" in entry:
            if "low" in entry or "high" in entry:
                raise self.fail(w, "give either range or low/high, not both")
            m = _RANGE.match(entry["range"]) if isinstance(entry["range"], str) else None
            if not m:
                raise self.fail(w, f'range must look like "+-10 %"; got {entry["range"]!r}')
            half = float(m.group(1))
            spec_values["low"], spec_values["high"] = f"{-half}%", f"{half}%"
        args: dict[str, float] = {}
        for key in needed:
            if key not in spec_values:
                if key in ("mean", "median"):
                    args[key] = self.need_nominal(w, key, p0)
                    continue
                raise self.fail(w, f"{dist} needs {', '.join(needed)}; {key} is missing")
            args[key] = self.resolve(w, key, spec_values[key], relative, p0)
        self.check_args(w, dist, args)
        vp = VariedParameter(name, targets, dist, args)
        self.check_physical(w, vp, specs)
        return vp

    def targets(self, w, name, entry, nominal, specs) -> dict[str, float]:
        targets: dict[str, float] = {name: 0.0} if name in nominal else {}
        lists = {}
        for key in ("same", "shift"):
            value = entry.get(key, [])
            if not isinstance(value, list) or not all(isinstance(t, str) for t in value):
                raise self.fail(w, f"{key} must be a list of parameter names; got {value!r}")
            lists[key] = value
        offsets = entry.get("offsets", {})
        if not isinstance(offsets, dict):
            raise self.fail(w, f"offsets must be a table {{NAME = offset}}; got {offsets!r}")
        if name not in nominal and not (lists["same"] or lists["shift"] or offsets):
            raise self.fail(
                w,
                f"unknown parameter {name!r}{_suggest(name, nominal)} (an alias needs "
                "same, shift or offsets naming the parameters it sets)",
            )
        p0 = None
        for kind, names in (("same", lists["same"]), ("shift", lists["shift"]),
                            ("offsets", list(offsets))):  # fmt: skip
            for target in names:
                if target not in nominal:
                    raise self.fail(
                        w, f"{kind}: no parameter {target!r}{_suggest(target, nominal)}"
                    )
                if target in targets:
                    raise self.fail(w, f"{kind}: {target!r} is already a target of this input")
                if kind == "same":
                    targets[target] = 0.0
                elif kind == "shift":
                    if p0 is None:
                        p0 = self.need_nominal(w, "shift", self.input_nominal(name, entry, nominal))
                    targets[target] = nominal[target] - p0
                else:
                    targets[target] = self.number(w, f"offsets.{target}", offsets[target])
        units = {specs[t].unit for t in targets}
        if len(units) > 1:
            shown = ", ".join(f"{t} ({specs[t].unit})" for t in targets)
            raise self.fail(w, f"targets must share one unit; got {shown}")
        return targets

    def input_nominal(self, name, entry, nominal) -> float | None:
        """The input's nominal: its own, or the common nominal of its ``same`` targets."""
        if name in nominal:
            return nominal[name]
        same = entry.get("same", [])
        values = {nominal[t] for t in same if isinstance(t, str) and t in nominal}
        return values.pop() if len(values) == 1 and len(same) else None

    def need_nominal(self, w: str, key: str, p0: float | None) -> float:
        if p0 is None:
            raise self.fail(
                w,
                f"{key} needs the input's nominal value, but this alias has none (its 'same' "
                "targets must exist and share one nominal value); give absolute values",
            )
        return p0

    def resolve(self, w: str, key: str, value, relative: bool, p0: float | None) -> float:
        """Absolute value of ``key`` (number, relative number or "X %")."""
        if isinstance(value, str):
            m = _PERCENT.match(value)
            if not m or key == "sigma":
                hint = "a plain number" if key == "sigma" else 'a number or a string like "-10 %"'
                raise self.fail(w, f"{key} must be {hint}; got {value!r}")
            fraction, is_relative = float(m.group(1)) / 100.0, True
        else:
            fraction, is_relative = self.number(w, key, value), relative and key != "sigma"
        if not is_relative:
            return fraction
        p0 = self.need_nominal(w, f"relative {key}", p0)
        if p0 == 0:
            raise self.fail(w, f"relative {key}: the nominal value is 0; give absolute values")
        return abs(p0) * fraction if key == "sd" else p0 * (1.0 + fraction)

    def check_args(self, w: str, dist: str, a: Mapping[str, float]) -> None:
        if "low" in a and not a["low"] < a["high"]:
            raise self.fail(w, f"low must be < high; got low={a['low']!r}, high={a['high']!r}")
        if "sd" in a and not a["sd"] > 0:
            raise self.fail(w, f"sd must be > 0; got sd={a['sd']!r}")
        if "sigma" in a and not a["sigma"] > 0:
            raise self.fail(w, f"sigma must be > 0; got sigma={a['sigma']!r}")
        if "median" in a and not a["median"] > 0:
            raise self.fail(w, f"median of a lognormal must be > 0; got median={a['median']!r}")
        if "mode" in a and not a["low"] <= a["mode"] <= a["high"]:
            raise self.fail(
                w,
                f"mode must lie in [low, high]; got low={a['low']!r}, mode={a['mode']!r}, "
                f"high={a['high']!r}",
            )
        if dist == "truncnormal":
            mass = sampling.truncated_mass(a)
            if not mass >= sampling.MIN_TRUNCATED_MASS:
                raise self.fail(
                    w,
                    f"[low, high] = [{a['low']!r}, {a['high']!r}] holds {mass:.3g} of the normal's "
                    f"probability (mean={a['mean']!r}, sd={a['sd']!r}); move mean or widen it",
                )

    def check_physical(self, w: str, vp: VariedParameter, specs) -> None:
        lo, hi = vp.support()
        for target, offset in vp.targets.items():
            kind = specs[target].kind
            strict = kind in POSITIVE_KINDS
            if not strict and not (kind == "length" and offset == 0.0):
                continue  # lengths reached through a shift may cross zero (module doc)
            what = f"{target} is a {kind}" if strict else f"{target} is a distance"
            bound = "> 0" if strict else ">= 0"
            if lo == -math.inf:
                raise self.fail(
                    w,
                    f"{what} and must stay {bound}, but a {vp.distribution} distribution is "
                    "unbounded below; use truncnormal (with low) or lognormal",
                )
            low_value = lo + offset
            ok = (
                low_value > 0
                or (not strict and low_value >= 0)
                or (vp.distribution == "lognormal" and offset == 0.0)  # open at 0
            )
            if not ok:
                src = "low" if offset == 0.0 else f"low + offset ({lo!r} + {offset!r})"
                raise self.fail(w, f"{what} and must stay {bound}; {src} gives {low_value!r}")


def _models():
    from jaxvib.models import MODELS

    return MODELS


# ---------------------------------------------------------------------------------------------
# writing


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(float(value))
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} as TOML")


def _toml_key(key: str) -> str:
    return key if re.fullmatch(r"[A-Za-z0-9_-]+", key) else json.dumps(key, ensure_ascii=False)


def study_to_toml(study: Study) -> str:
    """The study's canonical TOML; :func:`jaxvib.study.parse_study_text` reads it back equal."""
    model = get_model(study.model)
    reference = model.reference_parameters().values
    lines = ["[study]"]
    for key in _STUDY_KEYS:
        lines.append(f"{key} = {_toml_value(getattr(study, key))}")
    lines += ["", "[outputs]"]
    lines += [f"{key} = {_toml_value(getattr(study, key))}" for key in _OUTPUT_KEYS]
    fixed = {k: float(v) for k, v in study.parameters.items() if reference.get(k) != float(v)}
    unknown = [k for k in study.parameters if k not in reference]
    if unknown:
        raise StudyError(f"{study.source}: parameters not in model {study.model}: {unknown}")
    if fixed:
        lines += ["", "[fixed]"]
        lines += [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in fixed.items()]
    for vp in study.varied:
        lines += ["", f"[vary.{_toml_key(vp.name)}]"]
        same, shift, offsets = [], [], {}
        p0 = StudyParser(study.source).input_nominal(
            vp.name,
            {"same": [t for t, o in vp.targets.items() if o == 0.0 and t != vp.name]},
            study.parameters,
        )
        for target, offset in vp.targets.items():
            if target == vp.name and offset == 0.0:
                continue
            if offset == 0.0:
                same.append(target)
            elif p0 is not None and offset == study.parameters[target] - p0:
                shift.append(target)
            else:
                offsets[target] = float(offset)
        if vp.name in study.parameters and vp.targets.get(vp.name, None) != 0.0:
            raise StudyError(
                f"{study.source}: [vary.{vp.name}] a parameter input must set itself (offset 0)"
            )
        if same:
            lines.append(f"same = {_toml_value(same)}")
        if shift:
            lines.append(f"shift = {_toml_value(shift)}")
        if offsets:
            body = ", ".join(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in offsets.items())
            lines.append(f"offsets = {{ {body} }}")
        lines.append(f"distribution = {_toml_value(vp.distribution)}")
        for key in sampling.DISTRIBUTIONS.get(vp.distribution, tuple(vp.args)):
            lines.append(f"{key} = {_toml_value(float(vp.args[key]))}")
    return "\n".join(lines) + "\n"
