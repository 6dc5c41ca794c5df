"""Writing a study as its canonical TOML (tomli-w).

Works on the attributes of a :class:`jaxvib.study.spec.Study` without importing it, so
``Study.to_toml`` can call it and the reader (:mod:`jaxvib.study.toml_io`) can share its
helpers without an import circle.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import tomli_w

from jaxvib import sampling
from jaxvib.models import get_model

if TYPE_CHECKING:  # pragma: no cover
    from jaxvib.study.spec import Study, VariedParameter

STUDY_KEYS = (
    "model", "formulation", "rule", "design", "n_samples", "seed", "chunk_size", "output_dir",
)  # fmt: skip
OUTPUT_KEYS = ("n_frequencies", "gradients")


def input_nominal(name, entry, nominal) -> float | None:
    """The input's nominal: its own, or the common nominal of its ``same`` targets."""
    if name in nominal:
        return nominal[name]
    same = entry.get("same", [])
    values = {nominal[t] for t in same if isinstance(t, str) and t in nominal}
    return values.pop() if len(values) == 1 and len(same) else None


def _vary_table(study: Study, vp: VariedParameter) -> dict:
    nominal = study.parameters
    rest = [t for t in vp.targets if t != vp.name]
    same = [t for t in rest if vp.targets[t] == 0.0 and vp.given.get(t, "same") == "same"]
    p0 = input_nominal(vp.name, {"same": same}, nominal)
    shift, offsets = [], {}
    for t in rest:  # written as given where that still gives the offset, else inferred
        if t in same:
            continue
        if (
            vp.given.get(t, "shift") == "shift"
            and p0 is not None
            and (vp.targets[t] == nominal[t] - p0)
        ):
            shift.append(t)
        else:
            offsets[t] = float(vp.targets[t])
    out: dict = {}
    if same:
        out["same"] = same
    if shift:
        out["shift"] = shift
    if offsets:
        out["offsets"] = offsets
    out["distribution"] = vp.distribution
    for key in sampling.DISTRIBUTIONS[vp.distribution]:
        out[key] = float(vp.args[key])
    return out


def study_to_toml(study: Study) -> str:
    """The study's canonical TOML; :func:`parse_study_text` reads it back equal."""
    reference = get_model(study.model).reference_parameters().values
    doc: dict = {
        "study": {key: getattr(study, key) for key in STUDY_KEYS},
        "outputs": {key: getattr(study, key) for key in OUTPUT_KEYS},
    }
    for key in ("n_samples", "seed", "chunk_size"):
        doc["study"][key] = int(doc["study"][key])
    doc["outputs"]["n_frequencies"] = int(study.n_frequencies)
    fixed = {k: float(v) for k, v in study.parameters.items() if reference.get(k) != float(v)}
    if fixed:
        doc["fixed"] = fixed
    doc["vary"] = {vp.name: _vary_table(study, vp) for vp in study.varied}
    if study.correlation is not None:
        names, r = study.varied_names, study.correlation
        doc["correlation"] = {
            f"{names[i]},{names[j]}": float(r[i, j])
            for i in range(len(names))
            for j in range(i + 1, len(names))
            if r[i, j] != 0.0
        }
    return tomli_w.dumps(doc)
