"""Study files (TOML) -> a frozen, validated :class:`Study`.

A study says which model to solve, how to pick the MLRF, which parameters vary and how, the
sample design and the outputs. Every field is checked on load; a bad one raises
:class:`StudyError` naming the file, the key and what is wrong, e.g.
``my.toml: [vary.K_t] low must be < high; got low=5e5, high=5e3``.

File shape (all tables but ``[vary]`` optional; defaults shown)::

    [study]
    model = "howitzer"
    formulation = "paper"          # paper | absolute
    rule = "share:rear_tyres>=0.5" # MLRF rule, see jaxvib.mlrf
    design = "sobol"               # mc | lhs | sobol  (see jaxvib.sampling)
    n_samples = 20000              # > 0 (an integral float such as 1e6 is accepted)
    seed = 2016                    # integer, 0 <= seed < 2**63
    chunk_size = 4096              # > 0; does not change any row
    output_dir = "runs/default"    # the CLI's --out overrides it

    [outputs]
    n_frequencies = 6              # the k lowest frequencies stored, 1..n_dof
    gradients = true               # store d MLRF / d input for each varied input

    [fixed]                        # overrides of the model's nominal values, SI units
    K_SF = 6.0e4

    [vary.K_S]                     # one table per varied input, in sample-dimension order
    same = ["K_SM", "K_SB"]        # tied: each target takes the input's value
    distribution = "uniform"
    low = 5.0e3
    high = 5.0e5

    [vary.zeta_fp]
    shift = ["zeta_fpF", "zeta_fpB"]  # move with it: target = x + (nominal[target] - nominal)
    distribution = "uniform"
    low = 0.5
    high = 4.0

Inputs and targets. The table name is the input's name. If it is a model parameter it is its
own target (offset 0); ``same = [...]`` adds targets set to the input's value, ``shift = [...]``
adds targets that keep their nominal distance to it (offset = nominal[target] - nominal of the
input), ``offsets = {P = 0.1}`` adds targets with an explicit offset in SI units. A name that is
not a parameter (an alias such as ``K_S``) must give ``same``, ``shift`` or ``offsets``; its
nominal, needed by relative values and by ``shift``, is the common nominal of its ``same``
targets. A parameter may be the target of only one input. ``[fixed]`` values change the
nominal that relative values and ``shift`` offsets use.

Distributions and their keys (see :mod:`jaxvib.sampling`): ``uniform`` low, high;
``normal`` mean, sd; ``truncnormal`` mean, sd, low, high (mean and sd of the parent normal);
``lognormal`` median, sigma (sigma = sd of ln X, a plain number; CV ~ sigma for small sigma);
``triangular`` low, mode, high. ``mean`` and ``median`` default to the nominal value.

Relative values. ``relative = true`` makes every number of the entry relative to the input's
nominal value p0: ``low``, ``high``, ``mean``, ``mode``, ``median`` given as r mean
p0 * (1 + r); ``sd`` given as r means |p0| * r; ``sigma`` is always a plain number. Independently of
``relative``, any of those keys may be a string ``"X %"`` (X a signed number, e.g. ``"-10 %"``,
``"+5%"``, ``"2.5 %"``), which means the fraction X/100 of p0 in the same way, and
``range = "+-10 %"`` (also ``"±10 %"`` or ``"+/-10 %"``) is short for ``low = "-10 %"``,
``high = "+10 %"``. So ``relative = true, low = -0.1, high = 0.1`` and ``range = "+-10 %"`` are
the same uniform over nominal +- 10 %. Loaded studies hold the resolved absolute values;
:meth:`Study.to_toml` writes them absolute.

Physical ranges. Every target of a mass, inertia or stiffness must stay > 0 over the whole
support of the distribution, and every length set with offset 0 must stay >= 0: an unbounded
``normal`` there is an error (use ``truncnormal`` with a positive ``low``, or ``lognormal``).
A length reached through a non-zero offset (``shift``) may cross zero: the model's lengths are
distances whose side is fixed by sign in the energies, and the formulas stay exact for a
point moved past the reference line (the default study's ``zeta_rp`` down to 0.1 m moves
``zeta_rpF`` to -0.185 m).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from jaxvib import sampling

DEFAULT_SOURCE = "<built-in default>"


class StudyError(ValueError):
    """A study file is invalid; the message names the file, the key and what is wrong."""


@dataclass(frozen=True)
class VariedParameter:
    """One varied input: its name, the parameters it sets and its distribution.

    ``targets`` maps each parameter the input sets to an offset: value = x + offset (SI), which
    is exactly :func:`jaxvib.evaluate.make_evaluator`'s ``inputs[name]``. ``args`` are the
    distribution's resolved absolute parameters (see :mod:`jaxvib.sampling`).
    """

    name: str
    targets: Mapping[str, float]
    distribution: str
    args: Mapping[str, float]

    def ppf(self, u: np.ndarray) -> np.ndarray:
        """Inverse CDF: u in (0, 1) (any shape) -> values of the input, float64."""
        return sampling.ppf(self.distribution, self.args, u)

    def mean(self) -> float:
        return sampling.dist_mean(self.distribution, self.args)

    def variance(self) -> float:
        return sampling.dist_variance(self.distribution, self.args)

    def support(self) -> tuple[float, float]:
        """(lowest, highest) value the input can take (may be infinite)."""
        return sampling.support(self.distribution, self.args)


@dataclass(frozen=True)
class Study:
    """A validated study. Equality ignores ``source``; see the module doc for the file."""

    source: str = field(compare=False)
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

    @property
    def varied_names(self) -> tuple[str, ...]:
        return tuple(v.name for v in self.varied)

    @property
    def inputs(self) -> dict[str, dict[str, float]]:
        """``{input: {target: offset}}``, as :func:`jaxvib.evaluate.make_evaluator` takes it."""
        return {v.name: dict(v.targets) for v in self.varied}

    def notes(self) -> tuple[str, ...]:
        """Advice that is not an error (e.g. Sobol with n_samples not a power of two)."""
        return sampling.design_notes(self.design, self.n_samples)

    def _row_defining(self) -> dict:
        out = {
            "scheme": sampling.SCHEME_VERSION,
            "model": self.model,
            "formulation": self.formulation,
            "rule": self.rule,
            "design": self.design,
            "n_samples": self.n_samples,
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
        if self.design == "sobol":  # scrambling comes from scipy's generator
            import scipy

            out["sobol_impl"] = "scipy-" + ".".join(scipy.__version__.split(".")[:2])
        return out

    def content_hash(self) -> str:
        """sha256 (hex) of the canonical JSON of everything that decides the rows; not
        chunk_size, output_dir or source. Stable across processes and machines."""
        text = json.dumps(self._row_defining(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()

    def to_toml(self) -> str:
        """Canonical TOML (absolute values); :func:`parse_study_text` on it gives an equal
        Study."""
        from jaxvib.study_toml import study_to_toml

        return study_to_toml(self)

    def replace(self, **changes) -> Study:
        """A copy with ``changes`` (field=value) applied, validated like a file."""
        new = dataclasses.replace(self, **changes)
        return parse_study_text(new.to_toml(), source=new.source)


# ---------------------------------------------------------------------------------------------
# loading


def load_study(path: str | Path | None = None) -> Study:
    """Read and validate a study file; ``None`` gives :func:`default_study`."""
    if path is None:
        return default_study()
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise StudyError(f"{path}: study file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise StudyError(f"{path}: cannot read study file: {exc}") from None
    return parse_study_text(text, source=str(path))


def default_study() -> Study:
    """The six Table III variables, uniform over their Table III ranges (SI), 2**14 Sobol points."""
    from jaxvib.models import get_model

    return parse_study_text(get_model("howitzer").default_study_text(), source=DEFAULT_SOURCE)


def parse_study_text(text: str, *, source: str) -> Study:
    """Validate study TOML ``text``; ``source`` names it in errors (a path or a label)."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise StudyError(f"{source}: not valid TOML: {exc}") from None
    from jaxvib.study_toml import StudyParser

    return StudyParser(source).study(raw)
