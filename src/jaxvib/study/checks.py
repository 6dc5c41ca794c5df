"""Field checks used by :func:`jaxvib.study.spec.validate` (one message per bad value, naming
the study's source, the key and the value)."""

from __future__ import annotations

import difflib
import math
from collections.abc import Mapping
from statistics import NormalDist

import numpy as np

from jaxvib import sampling
from jaxvib.params import physical_problem

SYMMETRY_TOL = 1e-12  # |R - R^T| and |diag(R) - 1| allowed in a correlation matrix given


def suggest(key, known) -> str:
    """ "; did you mean X?" for the known names closest to ``key`` (or "")."""
    known = list(known)
    same_case = [k for k in known if k.lower() == str(key).lower()]
    close = same_case + difflib.get_close_matches(str(key), known, n=3, cutoff=0.6)
    close = list(dict.fromkeys(close))[:3]
    return f"; did you mean {', '.join(close)}?" if close else ""


class StudyError(ValueError):
    """A study is invalid; the message names the file, the key and what is wrong."""


def fail(study, where: str, message: str) -> StudyError:
    return StudyError(f"{study.source}: [{where}] {message}")


def choice(study, where, key, value, choices) -> None:
    if not isinstance(value, str):
        raise fail(study, where, f"{key} must be a string; got {value!r}")
    if value not in choices:
        raise fail(
            study,
            where,
            f"{key} must be one of {', '.join(choices)}; got {value!r}{suggest(value, choices)}",
        )


def integer(study, where, key, value, low: int, high: int | None = None, why="") -> None:
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise fail(study, where, f"{key} must be an integer; got {value!r}")
    if value < low or (high is not None and value > high):
        bound = f">= {low}" if high is None or (why and value < low) else f"in {low}..{high}"
        if why and value > high:
            bound = f"<= {high} {why}"
        raise fail(study, where, f"{key} must be {bound}; got {value}")


def check_parameters(study, specs) -> None:
    missing = [k for k in specs if k not in study.parameters]
    if missing:
        raise StudyError(f"{study.source}: parameters lack {', '.join(missing)}")
    for key, value in study.parameters.items():
        where = f"fixed.{key}"
        if key not in specs:
            raise fail(study, where, f"unknown parameter {key!r} of model {study.model}")
        if (
            isinstance(value, bool)
            or not isinstance(value, int | float)
            or not math.isfinite(value)
        ):
            raise fail(study, where, f"value must be a finite number; got {value!r}")
        problem = physical_problem(key, specs[key].kind, specs[key].unit, float(value))
        if problem is not None:
            raise fail(study, where, f"{problem}; got {value!r}")


def check_varied(study, vp, specs) -> None:
    w = f"vary.{vp.name}"
    if not all(hasattr(vp, a) for a in ("name", "targets", "distribution", "args", "ppf")):
        raise StudyError(f"{study.source}: varied entries must be VariedParameter; got {vp!r}")
    if not vp.targets:
        raise fail(study, w, "an input must set at least one parameter")
    for target, offset in vp.targets.items():
        if target not in specs:
            raise fail(study, w, f"no parameter {target!r} in model {study.model}")
        if not isinstance(offset, int | float) or not math.isfinite(offset):
            raise fail(study, w, f"offset of {target} must be finite; got {offset!r}")
    if vp.name in specs and vp.targets.get(vp.name) != 0.0:
        raise fail(study, w, "a parameter input must set itself (offset 0)")
    units = {specs[t].unit for t in vp.targets}
    if len(units) > 1:
        shown = ", ".join(f"{t} ({specs[t].unit})" for t in vp.targets)
        raise fail(study, w, f"targets must share one unit; got {shown}")
    choice(study, w, "distribution", vp.distribution, tuple(sampling.DISTRIBUTIONS))
    needed = sampling.DISTRIBUTIONS[vp.distribution]
    if set(vp.args) != set(needed):
        raise fail(study, w, f"{vp.distribution} takes {', '.join(needed)}; got {dict(vp.args)}")
    for key, value in vp.args.items():
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise fail(study, w, f"{key} must be a number; got {value!r}")
        if not math.isfinite(value):
            raise fail(study, w, f"{key} must be finite; got {value!r}")
    _check_args(study, w, vp.distribution, vp.args)
    _check_physical(study, w, vp, specs)


def _check_args(study, w: str, dist: str, a: Mapping[str, float]) -> None:
    if "low" in a and not a["low"] < a["high"]:
        raise fail(study, w, f"low must be < high; got low={a['low']!r}, high={a['high']!r}")
    if "sd" in a and not a["sd"] > 0:
        raise fail(study, w, f"sd must be > 0; got sd={a['sd']!r}")
    if "sigma" in a and not a["sigma"] > 0:
        raise fail(study, w, f"sigma must be > 0; got sigma={a['sigma']!r}")
    if "median" in a and not a["median"] > 0:
        raise fail(study, w, f"median of a lognormal must be > 0; got median={a['median']!r}")
    if "mode" in a and not a["low"] <= a["mode"] <= a["high"]:
        raise fail(
            study,
            w,
            f"mode must lie in [low, high]; got low={a['low']!r}, mode={a['mode']!r}, "
            f"high={a['high']!r}",
        )
    if dist == "truncnormal":
        mass = sampling.truncated_mass(a)
        if not mass >= sampling.MIN_TRUNCATED_MASS:
            raise fail(
                study,
                w,
                f"[low, high] = [{a['low']!r}, {a['high']!r}] holds {mass:.3g} of the normal's "
                f"probability (mean={a['mean']!r}, sd={a['sd']!r}); move mean or widen it",
            )


# the tail quantiles checked where a distribution is unbounded (a lognormal's two tails):
# z = -Phi^-1(TAIL_PROBABILITY) from the stdlib (no scipy to validate a study), taken in the
# lower tail: Phi^-1(1 - 1e-9) would lose 7 digits to the rounding of 1 - 1e-9
TAIL_PROBABILITY = 1e-9
TAIL_Z = -NormalDist().inv_cdf(TAIL_PROBABILITY)


def _checked_points(vp, offset: float) -> dict[str, float]:
    """The values of input ``vp`` that decide whether all it takes lie in a physical range
    (an interval): the ends of a bounded support; for a lognormal (support (0, inf)) its
    1e-9 and 1 - 1e-9 quantiles, median * exp(-+ z sigma)."""
    if vp.distribution == "lognormal":
        median, sigma = float(vp.args["median"]), float(vp.args["sigma"])
        with np.errstate(over="ignore", under="ignore"):
            low, high = (float(median * np.exp(s * TAIL_Z * sigma)) for s in (-1.0, 1.0))
        return {f"the {TAIL_PROBABILITY:g} quantile": low,
                f"the 1 - {TAIL_PROBABILITY:g} quantile": high}  # fmt: skip
    lo, hi = vp.support()
    return {"low": lo, "high": hi}


def _check_physical(study, w: str, vp, specs) -> None:
    """Every value a target can take lies in its physical range
    (:func:`jaxvib.params.physical_problem`): the input's support ends, or for a lognormal
    (unbounded) its 1e-9 and 1 - 1e-9 quantiles, moved by the target's offset. A length
    reached through a non-zero offset (``shift``) may cross zero and is not checked: the
    model's lengths are distances whose side the energies fix by sign, and they stay exact for
    a point moved past the reference line. A normal is unbounded below: refused."""
    for target, offset in vp.targets.items():
        spec = specs[target]
        if spec.kind == "length" and offset != 0.0:
            continue
        if vp.distribution == "normal":
            problem = physical_problem(target, spec.kind, spec.unit, -math.inf)
            raise fail(
                study,
                w,
                f"{problem}, but a {vp.distribution} distribution is unbounded below; use "
                "truncnormal (with low) or lognormal",
            )
        # the physical range is an interval, so the two extreme points decide
        for name, value in _checked_points(vp, offset).items():
            problem = physical_problem(target, spec.kind, spec.unit, value + offset)
            if problem is not None:
                src = name if offset == 0.0 else f"{name} + offset ({value!r} + {offset!r})"
                raise fail(study, w, f"{problem}; {src} gives {value + offset!r}")


def check_correlation(study) -> None:
    r = study.correlation
    if r is None:
        return
    names, d = study.varied_names, len(study.varied)
    w = "correlation"
    if r.shape != (d, d):
        raise fail(study, w, f"matrix must be {d} x {d} (one row per varied input); got {r.shape}")
    if not np.all(np.isfinite(r)):
        raise fail(study, w, f"entries must be finite; got {r.tolist()}")
    for i in range(d):
        if abs(r[i, i] - 1.0) > SYMMETRY_TOL:
            got = float(r[i, i])
            raise fail(study, w, f"{names[i]},{names[i]} = {got!r}: the diagonal must be 1")
        for j in range(i + 1, d):
            pair = f"{names[i]},{names[j]}"
            if abs(r[i, j] - r[j, i]) > SYMMETRY_TOL:
                raise fail(
                    study, w, f"matrix must be symmetric; {pair} = {float(r[i, j])!r} but "
                    f"{names[j]},{names[i]} = {float(r[j, i])!r}",
                )  # fmt: skip
            if not -1.0 <= r[i, j] <= 1.0:
                raise fail(study, w, f"{pair} = {float(r[i, j])!r} must be in [-1, 1]")
    try:
        np.linalg.cholesky(r)
    except np.linalg.LinAlgError:
        low = float(np.linalg.eigvalsh(r)[0])
        raise fail(
            study,
            w,
            f"matrix must be positive definite (Cholesky fails; smallest eigenvalue {low:.3g}; "
            f"a pair at +-1 or an inconsistent triple); got rows {', '.join(names)}: {r.tolist()}",
        ) from None
