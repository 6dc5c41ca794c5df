"""A SALib ``problem`` dict as a jaxvib :class:`~jaxvib.study.Study`.

SALib describes inputs by ``names``, ``bounds`` and optional ``dists``; each becomes one
``[vary.NAME]`` entry of the model's default study (its model, rule, formulation, design and
outputs), so the study is validated exactly like a study file. The distributions map as SALib
defines them (``SALib.util._nonuniform_scale_samples``):

================  ==========================  ==========================================
SALib ``dists``   SALib ``bounds`` entry      jaxvib distribution
================  ==========================  ==========================================
``unif`` (or no   ``[low, high]``             ``uniform`` low, high
``dists``)
``norm``          ``[mean, sd]``              ``normal`` mean, sd
``truncnorm``     ``[low, high, mean, sd]``   ``truncnormal`` mean, sd, low, high
``lognorm``       ``[ln-mean, ln-sd]``        ``lognormal`` median = exp(ln-mean), sigma
``triang``        ``[low, high, c]``          ``triangular`` low, mode = low + c (high -
                                              low), high
================  ==========================  ==========================================

A name must be a parameter of the model or one of its named inputs (``model.inputs``: a tied
spring pair, a block moved with its mounts), which brings its ``same`` or ``shift`` targets.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import tomli_w

from jaxvib.models import DEFAULT_MODEL, get_model
from jaxvib.study.spec import Study, StudyError
from jaxvib.study.toml_io import parse_study_text

SOURCE = "SALib problem"


def from_salib(problem: Mapping, *, model: str | None = None, **study: object) -> Study:
    """The study whose varied inputs are SALib's ``problem`` (see the module doc).

    ``model``: a registered model (default: jaxvib's default model); ``study``: other
    ``[study]`` keys (``n_samples``, ``seed``, ``design``, ``rule``, ``formulation``,
    ``output_dir``...), checked like a study file's. SALib's ``groups`` have no jaxvib
    counterpart (a study's inputs are independent columns) and are refused.
    """
    if not isinstance(problem, Mapping):
        raise StudyError(f"{SOURCE}: expected a dict with 'names' and 'bounds'; got {problem!r}")
    unknown = sorted(set(problem) - {"num_vars", "names", "bounds", "dists", "outputs"})
    if "groups" in problem and problem["groups"] is not None:
        raise StudyError(f"{SOURCE}: key 'groups' = {problem['groups']!r} is not supported")
    unknown = [k for k in unknown if k != "groups"]
    if unknown:
        raise StudyError(f"{SOURCE}: unknown key(s) {', '.join(map(repr, unknown))}")
    names, bounds = list(problem.get("names", ())), list(problem.get("bounds", ()))
    if not names:
        raise StudyError(f"{SOURCE}: key 'names' must list at least one input; got {names!r}")
    if len(bounds) != len(names):
        raise StudyError(f"{SOURCE}: key 'bounds' has {len(bounds)} entries for {len(names)} names")
    if "num_vars" in problem and problem["num_vars"] != len(names):
        raise StudyError(
            f"{SOURCE}: key 'num_vars' = {problem['num_vars']!r}, but 'names' has {len(names)}"
        )
    dists = problem.get("dists") or ["unif"] * len(names)
    if len(dists) != len(names):
        raise StudyError(f"{SOURCE}: key 'dists' has {len(dists)} entries for {len(names)} names")
    mdl = get_model(model or DEFAULT_MODEL)
    parameters = mdl.reference_parameters().values
    vary = {}
    for name, bound, dist in zip(names, bounds, dists, strict=True):
        if name not in parameters and name not in mdl.inputs:
            raise StudyError(
                f"{SOURCE}: names entry {name!r} is neither a parameter nor a named input of "
                f"model {mdl.name!r} (see `jaxvib params --model {mdl.name}`)"
            )
        entry = _targets(mdl, name)
        entry.update(_distribution(name, dist, bound))
        vary[name] = entry
    text = tomli_w.dumps({"study": {"model": mdl.name, **study}, "vary": vary})
    return parse_study_text(text, source=SOURCE)


def _targets(model, name: str) -> dict:
    named = model.inputs.get(name)
    if named is None:
        return {}
    if named.kind == "same":
        return {"same": list(named.targets)}
    return {"shift": [t for t in named.targets if t != name]}


def _distribution(name: str, dist: str, bound) -> dict:
    where = f"{SOURCE}: input {name!r}"
    try:
        b = [float(v) for v in bound]
    except (TypeError, ValueError):
        raise StudyError(f"{where}: bounds entry must be numbers; got {bound!r}") from None
    sizes = {"unif": 2, "norm": 2, "lognorm": 2, "truncnorm": 4, "triang": 3}
    if dist not in sizes:
        raise StudyError(
            f"{where}: dists entry {dist!r} has no jaxvib counterpart; use one of "
            f"{', '.join(sizes)}"
        )
    if len(b) != sizes[dist]:
        raise StudyError(
            f"{where}: a {dist!r} bounds entry has {sizes[dist]} numbers; got {bound!r}"
        )
    if dist == "unif":
        return {"distribution": "uniform", "low": b[0], "high": b[1]}
    if dist == "norm":
        return {"distribution": "normal", "mean": b[0], "sd": b[1]}
    if dist == "lognorm":
        try:
            median = math.exp(b[0])
        except OverflowError:  # a median written where SALib wants its logarithm
            raise StudyError(
                f"{where}: a 'lognorm' bounds entry is [ln-mean, ln-sd] (SALib's convention); "
                f"got ln-mean {b[0]:g}, whose median exp({b[0]:g}) overflows: if {b[0]:g} is "
                f"the median, give its logarithm {math.log(b[0]):.6g}"
            ) from None
        return {"distribution": "lognormal", "median": median, "sigma": b[1]}
    if dist == "truncnorm":
        return {"distribution": "truncnormal", "low": b[0], "high": b[1], "mean": b[2], "sd": b[3]}
    low, high, c = b
    return {"distribution": "triangular", "low": low, "mode": low + c * (high - low), "high": high}
