"""Study files: TOML tables -> a validated :class:`Study` (tomllib) and back (tomli-w).

The format is documented in ``docs/studies.md``. The reader resolves names, relative values
and the correlation block into :mod:`jaxvib.study.spec` types (one error per bad field, naming
the file and the key), then :func:`jaxvib.study.spec.validate` checks every value.
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Mapping

import numpy as np

from jaxvib import sampling
from jaxvib.core.mlrf import RuleError, parse_rule
from jaxvib.models import DEFAULT_MODEL, MODELS, get_model
from jaxvib.params import check_input_text
from jaxvib.study.checks import suggest
from jaxvib.study.spec import Study, StudyError, VariedParameter, validate
from jaxvib.study.toml_write import OUTPUT_KEYS as _OUTPUT_KEYS
from jaxvib.study.toml_write import STUDY_KEYS as _STUDY_KEYS
from jaxvib.study.toml_write import input_nominal

_TOP = ("study", "outputs", "fixed", "vary", "correlation")
_VARY_KEYS = (
    "distribution", "relative", "same", "shift", "offsets", "range",
    "low", "high", "mean", "sd", "median", "sigma", "mode",
)  # fmt: skip
_NUMBER = r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?"
_PERCENT = re.compile(rf"^\s*({_NUMBER})\s*%\s*$")
_RANGE = re.compile(rf"^\s*(?:\+-|\+/-|±)\s*({_NUMBER})\s*%\s*$")


def default_rule(model) -> str:
    """The model's default preset name, or its rule text where the rule parser does not read
    preset names."""
    name = model.default_preset
    try:
        parse_rule(name, model)
        return name
    except RuleError:
        preset = model.presets.get(name)
        return preset.rule if preset is not None else name


def parse_study_text(text: str, *, source: str) -> Study:
    """Validate study TOML ``text``; ``source`` names it in errors (a path or a label).
    A text over the input bounds (:func:`jaxvib.params.check_input_text`: 1 MiB, nesting) is
    refused before it is parsed, also one read back from a manifest."""
    check_input_text(text, source, StudyError)
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise StudyError(f"{source}: not valid TOML: {exc}") from None
    return validate(StudyParser(source).study(raw))


def _int_like(value):
    """An integral float (``1e6``) as int; anything else unchanged (validate checks types)."""
    if isinstance(value, float) and math.isfinite(value) and value == int(value):
        return int(value)
    return value


class StudyParser:
    """Reads one study file's TOML tables into a :class:`Study`; ``source`` names it in errors."""

    def __init__(self, source: str) -> None:
        self.src = source

    def fail(self, where: str, message: str) -> StudyError:
        return StudyError(f"{self.src}: [{where}] {message}")

    def table(self, raw: Mapping, name: str, known: tuple[str, ...] | None, where: str) -> dict:
        value = raw.get(name, {})
        if not isinstance(value, dict):
            raise StudyError(f"{self.src}: {where} must be a table; got {value!r}")
        for key in value if known is not None else ():
            if key not in known:
                raise self.fail(
                    where.strip("[]"),
                    f"unknown key {key!r}{suggest(key, known)} (known: {', '.join(known)})",
                )
        return value

    def number(self, where: str, key: str, value) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(where, f"{key} must be a number; got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise self.fail(where, f"{key} must be finite; got {value!r}")
        return value

    def study(self, raw: Mapping) -> Study:
        for key in raw:
            if key not in _TOP:
                raise StudyError(
                    f"{self.src}: unknown table or key {key!r}{suggest(key, _TOP)} "
                    f"(known tables: {', '.join(f'[{t}]' for t in _TOP)})"
                )
        head = self.table(raw, "study", _STUDY_KEYS, "[study]")
        outs = self.table(raw, "outputs", _OUTPUT_KEYS, "[outputs]")
        model_name = head.get("model", DEFAULT_MODEL)
        if not isinstance(model_name, str) or model_name not in MODELS:
            raise self.fail(
                "study", f"model: unknown model {model_name!r}{suggest(model_name, MODELS)}"
            )
        model = get_model(model_name)
        reference = model.reference_parameters()
        parameters = self.fixed(raw.get("fixed", {}), reference)
        vary = raw.get("vary")
        if not isinstance(vary, dict) or not vary:
            raise StudyError(
                f"{self.src}: no [vary.NAME] table; a study must vary at least one input"
            )
        varied = tuple(
            self.varied(name, entry, parameters, reference.specs) for name, entry in vary.items()
        )
        rule = head.get("rule", default_rule(model))
        return Study(
            source=self.src,
            model=model.name,
            formulation=head.get("formulation", model.formulation),
            rule=rule.strip() if isinstance(rule, str) else rule,
            varied=varied,
            parameters=parameters,
            design=head.get("design", "sobol"),
            n_samples=_int_like(head.get("n_samples", 20000)),
            seed=_int_like(head.get("seed", 2016)),
            chunk_size=_int_like(head.get("chunk_size", 4096)),
            n_frequencies=_int_like(outs.get("n_frequencies", 6)),
            gradients=outs.get("gradients", True),
            output_dir=head.get("output_dir", "runs/default"),
            correlation=self.correlation(raw, tuple(v.name for v in varied)),
        )

    def fixed(self, table, reference) -> dict[str, float]:
        if not isinstance(table, dict):
            raise StudyError(f"{self.src}: [fixed] must be a table of NAME = value")
        values = dict(reference.values)
        for key, value in table.items():
            where = f"fixed.{key}"
            if key not in reference.specs:
                raise self.fail(where, f"unknown parameter {key!r}{suggest(key, reference.specs)}")
            values[key] = self.number(where, "value", value)
        return values

    # -- one varied input ----------------------------------------------------------------------

    def varied(self, name: str, entry, nominal: Mapping[str, float], specs) -> VariedParameter:
        w = f"vary.{name}"
        if not isinstance(entry, dict):
            raise StudyError(f"{self.src}: [{w}] must be a table with a distribution")
        for key in entry:
            if key not in _VARY_KEYS:
                raise self.fail(w, f"unknown key {key!r}{suggest(key, _VARY_KEYS)}")
        targets, given = self.targets(w, name, entry, nominal)
        p0 = input_nominal(name, entry, nominal)
        if "distribution" not in entry:
            raise self.fail(
                w, f"distribution is missing; one of {', '.join(sampling.DISTRIBUTIONS)}"
            )
        dist = entry["distribution"]
        if not isinstance(dist, str) or dist not in sampling.DISTRIBUTIONS:
            known = tuple(sampling.DISTRIBUTIONS)
            raise self.fail(
                w, f"distribution must be one of {', '.join(known)}; got {dist!r}"
                f"{suggest(dist, known)}",
            )  # fmt: skip
        needed = sampling.DISTRIBUTIONS[dist]
        given_args = [k for k in ("low", "high", "mean", "sd", "median", "sigma", "mode", "range")
                      if k in entry]  # fmt: skip
        allowed = set(needed) | ({"range"} if "low" in needed else set())
        for key in given_args:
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
        return VariedParameter(name, targets, dist, args, given)

    def targets(self, w, name, entry, nominal) -> tuple[dict[str, float], dict[str, str]]:
        targets: dict[str, float] = {name: 0.0} if name in nominal else {}
        given: dict[str, str] = {}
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
                f"unknown parameter {name!r}{suggest(name, nominal)} (an alias needs "
                "same, shift or offsets naming the parameters it sets)",
            )
        p0 = None
        for kind, names in (("same", lists["same"]), ("shift", lists["shift"]),
                            ("offsets", list(offsets))):  # fmt: skip
            for target in names:
                if target not in nominal:
                    raise self.fail(w, f"{kind}: no parameter {target!r}{suggest(target, nominal)}")
                if target in targets:
                    raise self.fail(w, f"{kind}: {target!r} is already a target of this input")
                given[target] = kind
                if kind == "same":
                    targets[target] = 0.0
                elif kind == "shift":
                    if p0 is None:
                        p0 = self.need_nominal(w, "shift", input_nominal(name, entry, nominal))
                    targets[target] = nominal[target] - p0
                else:
                    targets[target] = self.number(w, f"offsets.{target}", offsets[target])
        return targets, given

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

    # -- the correlation block -----------------------------------------------------------------

    def correlation(self, raw: Mapping, names: tuple[str, ...]) -> np.ndarray | None:
        if "correlation" not in raw:
            return None
        table = self.table(raw, "correlation", None, "[correlation]")
        w, d = "correlation", len(names)
        r = np.eye(d)
        index = {n: i for i, n in enumerate(names)}

        def position(name, key):
            if name not in index:
                raise self.fail(
                    w, f"{key}: {name!r} is not a varied input{suggest(name, names)} "
                    f"(varied: {', '.join(names)})",
                )  # fmt: skip
            return index[name]

        if "names" in table or "matrix" in table:
            extra = [k for k in table if k not in ("names", "matrix")]
            if extra or "names" not in table or "matrix" not in table:
                raise self.fail(
                    w, "give names = [...] with matrix = [[...]], or only pairs \"A,B\" = rho; "
                    f"got keys {', '.join(table)}",
                )  # fmt: skip
            listed, matrix = table["names"], table["matrix"]
            if not isinstance(listed, list) or not all(isinstance(n, str) for n in listed):
                raise self.fail(w, f"names must be a list of varied input names; got {listed!r}")
            if len(set(listed)) != len(listed):
                raise self.fail(w, f"names lists an input twice; got {listed!r}")
            at = [position(n, "names") for n in listed]
            k = len(at)
            square = isinstance(matrix, list) and len(matrix) == k
            if not (square and all(isinstance(row, list) and len(row) == k for row in matrix)):
                raise self.fail(w, f"matrix must be {k} x {k} (one row per name); got {matrix!r}")
            for i, row in enumerate(matrix):
                for j, value in enumerate(row):
                    r[at[i], at[j]] = self.number(w, f"matrix[{i}][{j}]", value)
            return r
        seen: dict[frozenset, str] = {}
        for key, value in table.items():
            parts = [p.strip() for p in key.split(",")]
            if len(parts) != 2:
                raise self.fail(w, f'key {key!r} must name two varied inputs, "A,B"')
            i, j = position(parts[0], repr(key)), position(parts[1], repr(key))
            if i == j:
                raise self.fail(w, f"{key!r}: an input's correlation with itself is 1")
            pair = frozenset((i, j))
            if pair in seen:
                raise self.fail(w, f"{key!r}: this pair is already given as {seen[pair]!r}")
            seen[pair] = key
            r[i, j] = r[j, i] = self.number(w, repr(key), value)
        return r
