"""The frozen study types and :func:`validate`, the one check of a :class:`Study`'s values.

The TOML reader (:mod:`jaxvib.study.toml_io`) resolves a file into these types and calls
:func:`validate`; :meth:`Study.replace` is ``dataclasses.replace`` plus :func:`validate`. The
file format is documented in ``docs/studies.md``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property
from os import PathLike

import numpy as np
import scipy

from jaxvib import sampling
from jaxvib.core.mlrf import RuleError, parse_rule
from jaxvib.models import MODELS, get_model
from jaxvib.sampling import sample_inputs as _sample_inputs
from jaxvib.study import checks
from jaxvib.study.checks import StudyError
from jaxvib.study.toml_write import study_to_toml

DEFAULT_SOURCE = "<built-in default>"


@dataclass(frozen=True)
class VariedParameter:
    """One varied input: its name, the parameters it sets and its distribution.

    ``targets`` maps each parameter the input sets to an offset: value = x + offset (SI), which
    is exactly the evaluator's ``inputs[name]``. ``args`` are the distribution's resolved
    absolute parameters (see :mod:`jaxvib.sampling`). ``given`` records how each target was
    given in the file (``same``, ``shift`` or ``offsets``) so that ``to_toml`` writes it back
    the same way; it does not take part in equality or the content hash.
    """

    name: str
    targets: Mapping[str, float]
    distribution: str
    args: Mapping[str, float]
    given: Mapping[str, str] = field(default_factory=dict, compare=False)

    @cached_property
    def dist(self):
        """The frozen ``scipy.stats`` distribution."""
        return sampling.frozen(self.distribution, self.args)

    def ppf(self, u: np.ndarray) -> np.ndarray:
        """Inverse CDF: u in (0, 1) (any shape) -> values of the input, float64."""
        return sampling.ppf(self.distribution, self.args, u)

    def mean(self) -> float:
        """The input's mean (SI): the one owner of a distribution's moments."""
        return float(self.dist.mean())

    def variance(self) -> float:
        """The input's variance (SI units squared)."""
        return float(self.dist.var())

    def support(self) -> tuple[float, float]:
        """(lowest, highest) value the input can take (may be infinite; lognormal open at 0).

        Closed forms (the tests hold them to scipy's ``support()``), so that validating a study
        does not import scipy.stats."""
        a = self.args
        if self.distribution == "normal":
            return (-math.inf, math.inf)
        if self.distribution == "lognormal":
            return (0.0, math.inf)
        return (float(a["low"]), float(a["high"]))  # uniform, triangular, truncnormal


@dataclass(frozen=True, eq=False)
class Study:
    """A validated study. Equality ignores ``source``; ``docs/studies.md`` describes the file.

    ``correlation`` is None (independent inputs) or the read-only (d, d) normal-scores
    correlation matrix of a Gaussian copula over ``varied`` (in that order).
    """

    source: str
    model: str
    formulation: str
    rule: str
    varied: tuple[VariedParameter, ...]
    parameters: Mapping[str, float]
    design: str
    n_samples: int
    seed: int
    chunk_size: int
    n_frequencies: int
    gradients: bool
    output_dir: str
    correlation: np.ndarray | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "varied", tuple(self.varied))
        if isinstance(self.output_dir, PathLike):
            object.__setattr__(self, "output_dir", str(self.output_dir))
        if self.correlation is not None:
            r = np.array(self.correlation, dtype=np.float64)
            r.setflags(write=False)
            if r.shape == (len(self.varied),) * 2 and np.array_equal(r, np.eye(len(r))):
                r = None  # the identity copula is independence: same rows, same hash
            object.__setattr__(self, "correlation", r)

    def _key(self) -> tuple:
        names = [
            f.name for f in dataclasses.fields(self) if f.name not in ("source", "correlation")
        ]
        r = self.correlation
        return (*(getattr(self, n) for n in names), None if r is None else r.tolist())

    def __eq__(self, other) -> bool:
        if other.__class__ is not self.__class__:
            return NotImplemented
        return self._key() == other._key()

    __hash__ = None

    @property
    def varied_names(self) -> tuple[str, ...]:
        return tuple(v.name for v in self.varied)

    @property
    def inputs(self) -> dict[str, dict[str, float]]:
        """``{input: {target: offset}}``, as the evaluator takes it."""
        return {v.name: dict(v.targets) for v in self.varied}

    @property
    def independent(self) -> bool:
        return self.correlation is None

    @property
    def prefix_stable(self) -> bool:
        """True when row i does not depend on n_samples (mc, sobol): a larger n_samples is the
        same study, extended, and has the same :meth:`content_hash`."""
        return sampling.PREFIX_STABLE[self.design]

    @property
    def growth_refusal(self) -> str | None:
        """Why a run of this study cannot be extended to more samples (None if it can)."""
        return None if self.prefix_stable else sampling.GROWTH_REFUSAL[self.design]

    def notes(self) -> tuple[str, ...]:
        """Advice that is not an error (e.g. Sobol with n_samples not a power of two)."""
        return sampling.design_notes(self.design, self.n_samples)

    def sample_inputs(self, start: int, stop: int) -> dict[str, np.ndarray]:
        """float64 values of every varied input for global sample ids ``start..stop-1``, in
        ``varied_names`` order; any chunking gives the same values."""
        dists = {v.name: v.dist for v in self.varied}
        return _sample_inputs(
            self.design, dists, self.seed, start, stop, self.n_samples, self.correlation
        )

    def _row_defining(self) -> dict:
        out = {
            "scheme": sampling.SCHEME_VERSION,
            "model": self.model,
            "formulation": self.formulation,
            "rule": self.rule,
            # a preset's meaning can change between releases: the rows follow the resolved rule
            "rule_text": parse_rule(self.rule, get_model(self.model)).text,
            "design": self.design,
            "seed": self.seed,
            "n_frequencies": self.n_frequencies,
            "gradients": self.gradients,
            "parameters": {k: float(v) for k, v in self.parameters.items()},
            "varied": [
                {
                    "name": v.name,
                    "targets": {k: float(o) for k, o in sorted(v.targets.items())},
                    "distribution": v.distribution,
                    "args": {k: float(a) for k, a in sorted(v.args.items())},
                }
                for v in self.varied
            ],
        }
        if not self.prefix_stable:  # rows depend on the size only for these designs
            out["n_samples"] = self.n_samples
        if self.correlation is not None:
            out["correlation"] = self.correlation.tolist()
        if self.design == "sobol":  # scrambling comes from scipy's generator
            out["sobol_impl"] = "scipy-" + ".".join(scipy.__version__.split(".")[:2])
        return out

    def content_hash(self) -> str:
        """sha256 (hex) of the canonical JSON of everything that decides the rows; not
        chunk_size, output_dir or source, nor n_samples for a prefix-stable design (row i is
        then the same in every size). Stable across processes and machines."""
        text = json.dumps(self._row_defining(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()

    def to_toml(self) -> str:
        """Canonical TOML (absolute values; targets written as given); reading it back gives
        an equal Study."""
        return study_to_toml(self)

    def replace(self, **changes) -> Study:
        """A copy with ``changes`` (field=value) applied, validated (no TOML round trip)."""
        return validate(dataclasses.replace(self, **changes))


# ---------------------------------------------------------------------------------------------
# validation


# A chunk is evaluated whole, two at a time (one on the devices while the host finishes the
# other), so memory grows with chunk_size (2**30 rows are 8 GiB per varied input before any
# matrix). The default 4096 already amortises the per-chunk overhead; 16 times that is
# allowed, more would only run out of memory.
MAX_CHUNK_SIZE = 2**16


def max_samples(design: str) -> int:
    return sampling.MAX_SAMPLES[design]


def validate(study: Study) -> Study:
    """Check every value of ``study``; return it, or raise :class:`StudyError` naming the
    source, the key and the value."""
    w = "study"
    if study.model not in MODELS:
        hint = checks.suggest(study.model, MODELS)
        raise checks.fail(study, w, f"model: unknown model {study.model!r}{hint}")
    model = get_model(study.model)
    checks.choice(study, w, "formulation", study.formulation, model.formulations)
    if not isinstance(study.rule, str):
        raise checks.fail(study, w, f"rule must be a string; got {study.rule!r}")
    try:
        parse_rule(study.rule, model)
    except RuleError as exc:
        raise checks.fail(study, w, f"rule: {exc}") from None
    checks.choice(study, w, "design", study.design, sampling.DESIGNS)
    top = max_samples(study.design)
    why = f"(2**{top.bit_length() - 1}, the most a {study.design} design supports)"
    checks.integer(study, w, "n_samples", study.n_samples, 1, top, why)
    checks.integer(study, w, "seed", study.seed, 0, 2**63 - 1)
    checks.integer(
        study, w, "chunk_size", study.chunk_size, 1, MAX_CHUNK_SIZE,
        "(2**16: a chunk is evaluated whole, and its memory grows with it)",
    )  # fmt: skip
    if not isinstance(study.output_dir, str) or not study.output_dir.strip():
        raise checks.fail(
            study, w, f"output_dir must be a non-empty string; got {study.output_dir!r}"
        )
    checks.integer(study, "outputs", "n_frequencies", study.n_frequencies, 1, model.n_dof)
    if not isinstance(study.gradients, bool):
        raise checks.fail(
            study, "outputs", f"gradients must be true or false; got {study.gradients!r}"
        )
    specs = model.reference_parameters().specs
    checks.check_parameters(study, specs)
    if not study.varied:
        raise StudyError(
            f"{study.source}: no [vary.NAME] table; a study must vary at least one input"
        )
    owner: dict[str, str] = {}
    for vp in study.varied:
        checks.check_varied(study, vp, specs)
        for target in vp.targets:
            if target in owner:
                raise checks.fail(
                    study,
                    f"vary.{vp.name}",
                    f"parameter {target!r} is already set by [vary.{owner[target]}]",
                )
            owner[target] = vp.name
    if len(set(study.varied_names)) != len(study.varied):
        raise StudyError(f"{study.source}: two [vary] inputs share a name")
    checks.check_correlation(study)
    return study
