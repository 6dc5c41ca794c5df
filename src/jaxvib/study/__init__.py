"""Study files (TOML) -> a frozen, validated :class:`Study`.

A study says which model to solve, how to pick the MLRF, which parameters vary and how (and how
they are correlated), the sample design and the outputs. Every field is checked on load; a bad
one raises :class:`StudyError` naming the file, the key and the value, e.g.
``my.toml: [vary.k_a] low must be < high; got low=5e5, high=5e3``.

Layout: :mod:`jaxvib.study.spec` holds the frozen types and :func:`validate`;
:mod:`jaxvib.study.toml_io` reads files (tomllib) and writes them (tomli-w).

File shape (all tables but ``[vary]`` optional; defaults shown; parameter names below are
placeholders for the model's own, see ``jaxvib modes --model NAME`` and the model's default
study in ``data/``)::

    [study]
    model = "NAME"                 # a registered model; default: jaxvib.models.DEFAULT_MODEL
    formulation = ...              # default: the model's default formulation
    rule = ...                     # MLRF rule or preset name; default: the model's preset
    design = "sobol"               # mc | lhs | sobol  (see jaxvib.sampling)
    n_samples = 20000              # 1..2**40 (mc, lhs) or 1..2**30 (sobol); 1e6 is accepted
    seed = 2016                    # integer, 0 <= seed < 2**63
    chunk_size = 4096              # > 0; does not change any row
    output_dir = "runs/default"    # the CLI's --out overrides it

    [outputs]
    n_frequencies = 6              # the k lowest frequencies stored, 1..n_dof
    gradients = true               # store d MLRF / d input for each varied input

    [fixed]                        # overrides of the model's nominal values, SI units
    k_c = 6.0e4

    [vary.k_ab]                    # one table per varied input, in sample-dimension order
    same = ["k_a", "k_b"]          # tied: each target takes the input's value
    distribution = "uniform"
    low = 5.0e3
    high = 5.0e5

    [vary.x_d]
    shift = ["x_d1", "x_d2"]       # move with it: target = x + (nominal[target] - nominal)
    distribution = "uniform"
    low = 0.5
    high = 4.0

    [correlation]                  # optional Gaussian copula over the varied inputs
    "k_ab,x_d" = 0.3               # pairs "A,B" = rho; pairs not given are 0
    # or:  names = ["k_ab", "x_d"]  and  matrix = [[1.0, 0.3], [0.3, 1.0]]

Inputs and targets. The table name is the input's name. If it is a model parameter it is its
own target (offset 0); ``same = [...]`` adds targets set to the input's value, ``shift = [...]``
adds targets that keep their nominal distance to it (offset = nominal[target] - nominal of the
input), ``offsets = {P = 0.1}`` adds targets with an explicit offset in SI units. A name that is
not a parameter (an alias) must give ``same``, ``shift`` or ``offsets``; its nominal, needed by
relative values and by ``shift``, is the common nominal of its ``same`` targets. A parameter may
be the target of only one input. ``[fixed]`` values change the nominal that relative values and
``shift`` offsets use. :meth:`Study.to_toml` writes each target the way it was given.

Distributions and their keys (``scipy.stats`` underneath, see :mod:`jaxvib.sampling`):
``uniform`` low, high; ``normal`` mean, sd; ``truncnormal`` mean, sd, low, high (mean and sd
of the parent normal); ``lognormal`` median, sigma (sigma = sd of ln X, a plain number; CV ~
sigma for small sigma); ``triangular`` low, mode, high. ``mean`` and ``median`` default to the
nominal value.

Relative values. ``relative = true`` makes every number of the entry relative to the input's
nominal value p0: ``low``, ``high``, ``mean``, ``mode``, ``median`` given as r mean
p0 * (1 + r); ``sd`` given as r means |p0| * r; ``sigma`` is always a plain number. Independently
of ``relative``, any of those keys may be a string ``"X %"`` (X a signed number, e.g.
``"-10 %"``, ``"+5%"``, ``"2.5 %"``), which means the fraction X/100 of p0 in the same way, and
``range = "+-10 %"`` (also ``"±10 %"`` or ``"+/-10 %"``) is short for ``low = "-10 %"``,
``high = "+10 %"``. Loaded studies hold the resolved absolute values; ``to_toml`` writes them
absolute.

Correlation. ``[correlation]`` defines a Gaussian copula: the normal scores
``z_j = Phi^-1(F_j(x_j))`` of the inputs have correlation matrix R (Spearman's rank correlation
is then (6/pi) asin(R/2), close to R). Give either pairs ``"A,B" = rho`` (A, B varied inputs;
unlisted pairs 0; a pair once) or ``names`` (some varied inputs) with their square ``matrix``.
R must be symmetric with unit diagonal (to 1e-12), entries in [-1, 1], and positive definite
(a Cholesky factorisation must succeed; so |rho| = 1 is refused). An identity R is the same
study as no block. Rows stay keyed by (seed, global index) for mc, lhs and sobol. Independence
is assumed by variance-based (Sobol) indices: :attr:`Study.independent` says which case holds.

Growing a study. mc and sobol rows are prefix-stable: row i is the same whatever n_samples, so
:meth:`Study.content_hash` leaves n_samples out and a run can be extended to more samples
(:attr:`Study.prefix_stable`). lhs rows all depend on n_samples: its hash includes it and
:attr:`Study.growth_refusal` gives the reason.

Sizes. n_samples is at most 2**40 for mc and lhs and 2**30 (the generator's bit depth) for
sobol; a larger value is refused on load.

Physical ranges. Every target of a mass, inertia or stiffness must stay > 0 over the whole
support of the distribution, and every length set with offset 0 must stay >= 0: an unbounded
``normal`` there is an error (use ``truncnormal`` with a positive ``low``, or ``lognormal``).
A length reached through a non-zero offset (``shift``) may cross zero: the model's lengths are
distances whose side is fixed by sign in the energies, and the formulas stay exact for a point
moved past the reference line.
"""

from __future__ import annotations

from pathlib import Path

from jaxvib.study.spec import DEFAULT_SOURCE, Study, StudyError, VariedParameter, validate
from jaxvib.study.toml_io import parse_study_text

__all__ = [
    "DEFAULT_SOURCE", "Study", "StudyError", "VariedParameter", "default_study", "load_study",
    "parse_study_text", "validate",
]  # fmt: skip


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


def default_study(model: str | None = None) -> Study:
    """The model's built-in study (its ``default_study_text()``; default: DEFAULT_MODEL)."""
    from jaxvib.models import DEFAULT_MODEL, get_model

    model = model or DEFAULT_MODEL

    try:
        m = get_model(model)
    except ValueError as exc:
        raise StudyError(f"{DEFAULT_SOURCE}: {exc}") from None
    text = m.default_study_text()
    if not text:
        raise StudyError(f"{DEFAULT_SOURCE}: model {m.name!r} has no default study")
    return parse_study_text(text, source=DEFAULT_SOURCE)
