"""Model updating: calibrate parameters to target frequencies of MAC-matched mode families.

Each target names a mode family by an MLRF rule (or preset) evaluated ONCE at the nominal
design; that mode's shape phi is the family's reference. At any other design the family's mode
is the one with the largest mass-weighted MAC, (phi^T M x_j)^2 / (phi^T M phi) for
M-normalised x_j, so the frequency followed is the same physical mode, not the same index.

Unknowns are log-ratios theta_i = ln(x_i / x0_i) (scaling: every unknown is O(1) whatever its
unit). Residuals are relative, r_j = (f_j(theta) - t_j) / t_j. The Jacobian is exact (forward
autodiff through the eigenvalue rule of :mod:`jaxvib.core.modal`). The search is scipy's bounded
trust-region reflective least squares (``least_squares(method="trf")``), a bounded
Levenberg-Marquardt-type method; bounds default to x0 / 10 .. 10 x0.

Statistics at the solution, from J = U S V^T: Cov(theta) = s^2 V S^-2 V^T with
s^2 = RSS / (m - n) when there are more targets m than unknowns n, else the stated measurement
error ``sigma`` (relative, default 1 %) squared. Singular values below ``RCOND`` x the largest
(and the n - m missing ones when m < n) span directions the data do not see: a parameter with
any loading > ``NULL_LOADING`` on them has an infinite standard error. A parameter is
``undetermined`` when its standard error in theta exceeds ln 2 (a factor 2 either way).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
from scipy import optimize

from jaxvib.analysis.steps import ProgressCallback, report
from jaxvib.core.assemble import mass_stiffness
from jaxvib.core.mlrf import parse_rule
from jaxvib.core.modal import modes_from_matrices
from jaxvib.core.selection import solve_and_select
from jaxvib.jaxsetup import configure
from jaxvib.models import Model, input_value, move_inputs

RCOND = 1e-8  # singular values below RCOND * s_max count as zero
NULL_LOADING = 1e-6  # squared loading on a zero direction that makes a parameter unseen
UNDETERMINED_SE = float(np.log(2.0))  # SE of ln(x) above this: the data do not fix x
DEFAULT_SIGMA = 0.01  # relative frequency error assumed when m <= n
DEFAULT_FACTOR = 10.0  # default bounds: x0 / factor .. x0 * factor
MAX_EVALUATIONS = 200  # residual evaluations of one least-squares fit at most


@dataclass(frozen=True)
class Target:
    """A mode family (rule text as given, and the resolved rule) and its target frequency."""

    name: str
    rule: str
    hz: float


@dataclass(frozen=True)
class UpdateResult:
    parameters: tuple[str, ...]
    targets: tuple[Target, ...]
    nominal: Mapping[str, float]
    estimate: Mapping[str, float]
    bounds: Mapping[str, tuple[float, float]]
    active_bounds: Mapping[str, str]
    se_log: Mapping[str, float]  # standard error of ln(x): relative SE of x
    correlation: np.ndarray  # (n, n), NaN where a variance is infinite
    singular_values: np.ndarray  # (min(m, n),) of J (relative residual / log parameter)
    right_vectors: np.ndarray  # (n, n) rows = directions in theta, by singular value
    undetermined: tuple[str, ...]
    nominal_hz: np.ndarray  # (m,) family frequencies at the nominal design
    fitted_hz: np.ndarray  # (m,) at the estimate
    residuals: np.ndarray  # (m,) relative
    mac: np.ndarray  # (m,) matched MAC at the estimate
    mac_margin: np.ndarray  # (m,) best minus second-best MAC at the estimate
    fitted_mode: np.ndarray  # (m,) 0-based index of the matched mode at the estimate
    s2: float
    s2_source: str  # "residuals" | "assumed sigma"
    success: bool
    message: str
    n_evaluations: int

    @property
    def ratio(self) -> dict[str, float]:
        return {k: self.estimate[k] / self.nominal[k] for k in self.parameters}

    def to_frame(self):
        """One row per calibrated parameter: nominal, estimate, ratio, relative standard error
        (SE of ln x), the bound it sits on and whether the targets determine it."""
        import pandas as pd

        return pd.DataFrame(
            [
                {
                    "parameter": n, "nominal": self.nominal[n], "estimate": self.estimate[n],
                    "ratio": self.ratio[n], "se_log": self.se_log[n],
                    "active_bound": self.active_bounds.get(n, ""),
                    "determined": n not in self.undetermined,
                }
                for n in self.parameters
            ]
        ).set_index("parameter")  # fmt: skip


def reference_mode(model, nominal, rule: str, *, formulation) -> tuple[np.ndarray, float]:
    """(M-normalised shape, Hz) of the mode ``rule`` picks at ``nominal`` (a ``mac:RULE``
    family is defined by its RULE there). Raises if M is not PD or no mode passes the rule."""
    parsed = parse_rule(rule, model)
    if parsed.kind == "mac":
        parsed = parsed.base
    p = {k: jnp.asarray(float(v), dtype=jnp.float64) for k, v in nominal.items()}
    _, _, modes, chosen = solve_and_select(model, p, parsed, formulation=formulation)
    if not bool(modes.ok):
        raise ValueError(f"{model.name}: the nominal design has no modal solution (M not PD)")
    if not bool(chosen.found):
        raise ValueError(f"rule {rule!r}: no mode of the nominal design passes it")
    index = int(chosen.index)
    return np.asarray(modes.shapes)[:, index], float(modes.frequencies_hz[index])


class FamilyModel:
    """theta (n,) -> matched frequencies (m,), MACs and margins; jitted, with exact Jacobian."""

    def __init__(self, model, nominal, names, targets, *, formulation):
        self.model, self.formulation = model, formulation
        self.nominal = {k: float(v) for k, v in nominal.items()}
        self.names = tuple(names)
        repeated = sorted({n for n in self.names if self.names.count(n) > 1})
        if repeated:  # each unknown is one column of theta: a repeat would never move
            raise ValueError(f"parameters to calibrate are repeated: {', '.join(repeated)}")
        self.inputs = {n: model.input_targets(n, self.nominal) for n in self.names}
        self.x0 = np.array([input_value(self.inputs[n], self.nominal) for n in self.names])
        for n, x0 in zip(self.names, self.x0, strict=True):
            for t, off in self.inputs[n].items():
                if not np.isclose(self.nominal[t], x0 + off, rtol=1e-12, atol=0.0):
                    raise ValueError(f"input {n!r}: target {t} = {self.nominal[t]:g} is not "
                                     f"{n} + offset at nominal ({x0:g} + {off:g})")  # fmt: skip
        if np.any(self.x0 <= 0):
            bad = [n for n, v in zip(self.names, self.x0, strict=True) if v <= 0]
            raise ValueError(f"log-parameter updating needs positive nominal values; got {bad}")
        refs, nom_hz = [], []
        for t in targets:
            shape, f = reference_mode(model, self.nominal, t.rule, formulation=formulation)
            refs.append(shape)
            nom_hz.append(f)
        self.refs = jnp.asarray(np.stack(refs))
        self.nominal_hz = np.array(nom_hz)
        self._p = {k: jnp.asarray(v, dtype=jnp.float64) for k, v in self.nominal.items()}
        self._x0 = jnp.asarray(self.x0)
        self._full = jax.jit(self._evaluate)
        self._jac = jax.jit(jax.jacfwd(lambda th, p: self._evaluate(th, p)[0]))
        self.n_evaluations = 0

    def _evaluate(self, theta, p):
        # moved, not set: two unknowns may share a target (models.move_inputs says why);
        # x0 expm1(theta) is x - x0 without the cancellation of x0 e^theta - x0
        moves = {n: self._x0[i] * jnp.expm1(theta[i]) for i, n in enumerate(self.names)}
        full = move_inputs(self.inputs, moves, p)
        m, k = mass_stiffness(self.model, full, formulation=self.formulation)
        modes = modes_from_matrices(self.model, full, m, k, formulation=self.formulation)
        ms = jax.lax.stop_gradient(m)
        mref = self.refs @ ms  # (m_targets, n_dof)
        mac = (mref @ modes.shapes) ** 2 / jnp.sum(mref * self.refs, axis=1, keepdims=True)
        index = jnp.argmax(mac, axis=1)
        top2 = jax.lax.top_k(mac, 2)[0]
        return modes.frequencies_hz[index], top2[:, 0], top2[:, 0] - top2[:, 1], index

    def frequencies(self, theta):
        self.n_evaluations += 1
        f, mac, margin, index = jax.device_get(self._full(jnp.asarray(theta), self._p))
        return np.asarray(f), np.asarray(mac), np.asarray(margin), np.asarray(index)

    def jacobian(self, theta) -> np.ndarray:
        """d f_j / d theta_i (m, n) in Hz per unit log-ratio."""
        return np.asarray(self._jac(jnp.asarray(theta), self._p))


def update(
    model: Model,
    nominal: Mapping[str, float],
    parameters: Sequence[str],
    targets: Sequence[Target] | Mapping[str, float],
    *,
    formulation: str,
    bounds: Mapping[str, tuple[float, float]] | None = None,
    sigma: float = DEFAULT_SIGMA,
    tol: float = 1e-12,
    family: FamilyModel | None = None,
    factor: float = DEFAULT_FACTOR,
    progress: ProgressCallback | None = None,
) -> UpdateResult:
    """Bounded least-squares calibration of ``parameters`` to ``targets`` (see module doc).

    ``targets``: :class:`Target` objects, ``(rule, hz)`` pairs or a ``{rule: hz}`` mapping
    (a rule is a rule text or a preset name of the model, as :func:`make_target` takes).
    ``family`` (a :class:`FamilyModel` over a superset of ``parameters`` for these targets)
    avoids a recompile: the parameters it has but ``parameters`` lacks stay at nominal.
    ``progress(phase, done, None)`` hears of each evaluation of the residuals (at most
    :data:`MAX_EVALUATIONS`, and usually far fewer: no total; :mod:`jaxvib.analysis.steps`).
    """
    configure()  # float64 before any array: see jaxvib.jaxsetup
    targets = _checked_targets(model, parameters, targets)
    report(progress, "compiling the family model")
    fm = family or FamilyModel(model, nominal, parameters, targets, formulation=formulation)
    names = tuple(parameters)
    fit = _Fit(fm, np.array([fm.names.index(p) for p in parameters]), targets, progress)
    x0 = fm.x0[fit.free]
    lo, hi = _log_bounds(names, x0, bounds, factor)
    sol = optimize.least_squares(
        fit.residuals, np.zeros(len(names)), jac=fit.jacobian,
        bounds=(np.array(lo), np.array(hi)), method="trf", xtol=tol, ftol=tol, gtol=tol,
        max_nfev=MAX_EVALUATIONS,
    )  # fmt: skip
    theta = sol.x
    f, mac, margin, index = fm.frequencies(fit.embed(theta))
    r = (f - fit.hz) / fit.hz
    stats = _Statistics.of(fit.jacobian(theta), r, sigma)
    est = x0 * np.exp(theta)
    return UpdateResult(
        parameters=names, targets=tuple(targets),
        nominal=dict(zip(names, x0.tolist(), strict=True)),
        estimate=dict(zip(names, est.tolist(), strict=True)),
        bounds={nm: (float(x0[i] * np.exp(lo[i])), float(x0[i] * np.exp(hi[i])))
                for i, nm in enumerate(names)},  # fmt: skip
        active_bounds=_active_bounds(names, theta, lo, hi),
        se_log=dict(zip(names, stats.se.tolist(), strict=True)),
        correlation=stats.corr, singular_values=stats.s_full, right_vectors=stats.vt,
        undetermined=tuple(nm for nm, e in zip(names, stats.se, strict=True)
                           if not e <= UNDETERMINED_SE),  # fmt: skip
        nominal_hz=fm.nominal_hz, fitted_hz=f, residuals=r, mac=mac, mac_margin=margin,
        fitted_mode=index, s2=stats.s2, s2_source=stats.source, success=bool(sol.success),
        message=str(sol.message), n_evaluations=int(sol.nfev),
    )  # fmt: skip


def _checked_targets(model: Model, parameters, targets) -> tuple[Target, ...]:
    """The targets as :class:`Target` objects; a ValueError for no parameter or target, or
    a target frequency that is not > 0."""
    targets = as_targets(model, targets)
    if not parameters or not targets:
        raise ValueError("give at least one parameter to fit and one target")
    for t in targets:
        if not (np.isfinite(t.hz) and t.hz > 0):
            raise ValueError(f"target {t.name}: frequency must be > 0 Hz; got {t.hz}")
    return targets


def _log_bounds(names, x0, bounds, factor) -> tuple[list, list]:
    """The bounds of theta = ln(x / x0), from ``bounds`` or x0 / factor .. x0 factor; a
    ValueError for bounds that do not hold x0 or name a parameter that is not fitted."""
    bounds = dict(bounds or {})
    lo, hi = [], []
    for name, x in zip(names, x0, strict=True):
        b = bounds.pop(name, (x / factor, x * factor))
        if not 0 < b[0] <= x <= b[1]:
            raise ValueError(f"bounds of {name}: need 0 < low <= nominal {x:g} <= high; got {b}")
        lo.append(np.log(b[0] / x))
        hi.append(np.log(b[1] / x))
    if bounds:
        raise ValueError(f"bounds given for {sorted(bounds)}, which are not fitted parameters")
    return lo, hi


class _Fit:
    """The least-squares problem in the fitted unknowns (``free``, indices into the family
    model's parameters; the others stay at 0, the nominal): relative residuals and their
    Jacobian, each residual evaluation reported to ``progress``."""

    def __init__(self, fm: FamilyModel, free: np.ndarray, targets, progress):
        self.fm, self.free, self.progress = fm, free, progress
        self.hz = np.array([t.hz for t in targets])
        self.calls = 0

    def embed(self, theta) -> np.ndarray:
        full = np.zeros(len(self.fm.names))
        full[self.free] = theta
        return full

    def residuals(self, theta) -> np.ndarray:
        phase = "compiling and calibrating" if not self.calls else "calibrating"
        report(self.progress, phase, self.calls)
        self.calls += 1
        return (self.fm.frequencies(self.embed(theta))[0] - self.hz) / self.hz

    def jacobian(self, theta) -> np.ndarray:
        return self.fm.jacobian(self.embed(theta))[:, self.free] / self.hz[:, None]


@dataclass(frozen=True)
class _Statistics:
    """The statistics at the solution (see the module doc): singular values (padded to n),
    right vectors, s^2 and its source, standard errors of theta and their correlations."""

    s_full: np.ndarray
    vt: np.ndarray
    s2: float
    source: str
    se: np.ndarray
    corr: np.ndarray

    @classmethod
    def of(cls, J: np.ndarray, r: np.ndarray, sigma: float) -> _Statistics:
        m, n = J.shape
        _, s, vt = np.linalg.svd(J, full_matrices=True)
        if m > n:
            s2, source = float(r @ r / (m - n)), "residuals"
        else:
            s2, source = float(sigma**2), "assumed sigma"
        s_full = np.zeros(n)
        s_full[: len(s)] = s
        keep = s_full > RCOND * max(s_full.max(), np.finfo(float).tiny)
        v = vt.T  # columns = directions
        cov = (v[:, keep] / s_full[keep] ** 2) @ v[:, keep].T * s2
        null_loading = np.sum(v[:, ~keep] ** 2, axis=1)
        var = np.where(null_loading > NULL_LOADING, np.inf, np.diag(cov))
        with np.errstate(invalid="ignore", divide="ignore"):
            corr = cov / np.sqrt(np.outer(np.diag(cov), np.diag(cov)))
        corr[~np.isfinite(np.outer(var, var))] = np.nan
        return cls(s_full, vt, s2, source, np.sqrt(var), corr)


def _active_bounds(names, theta, lo, hi) -> dict[str, str]:
    """The parameters whose estimate sits at a bound ("low" or "high")."""
    active = {}
    for i, name in enumerate(names):
        if theta[i] <= lo[i] + 1e-6:
            active[name] = "low"
        elif theta[i] >= hi[i] - 1e-6:
            active[name] = "high"
    return active


@dataclass(frozen=True)
class SingleChange:
    """One parameter alone calibrated to one target: how far it must move, and whether it can."""

    parameter: str
    elasticity: float  # d ln f / d ln x at nominal
    ratio: float  # x_fit / x0
    reached: bool  # |residual| below REACHED of the target
    residual: float
    at_bound: str
    mac: float  # matched MAC at the fit (low: the family's mode changed shape on the way)


REACHED = 1e-6  # relative residual under which a single-parameter fit hits its target


def positive_names(model, nominal, names) -> list[str]:
    """The ``names`` whose nominal value is > 0 (log-parameters need it)."""
    return [n for n in names if input_value(model.input_targets(n, nominal), nominal) > 0]


def elasticities(fm: FamilyModel) -> np.ndarray:
    """d ln f_j / d ln x_i (m, n) at the nominal design of a :class:`FamilyModel`."""
    return fm.jacobian(np.zeros(len(fm.names))) / fm.nominal_hz[:, None]


def single_changes(
    model, nominal, target: Target, names, *, formulation, min_elasticity: float = 1e-3,
    factor: float = DEFAULT_FACTOR,
) -> list[SingleChange]:  # fmt: skip
    """For each parameter whose elasticity exceeds ``min_elasticity``: the one-parameter fit
    (one compiled family model for all of them), largest elasticity first."""
    names = positive_names(model, nominal, names)
    fm = FamilyModel(model, nominal, names, [target], formulation=formulation)
    el = dict(zip(names, elasticities(fm)[0].tolist(), strict=True))
    out = []
    for name, e in sorted(el.items(), key=lambda kv: -abs(kv[1])):
        if abs(e) < min_elasticity:
            continue
        x0 = fm.x0[fm.names.index(name)]
        r = update(model, nominal, [name], [target], formulation=formulation,
                   bounds={name: (x0 / factor, x0 * factor)}, family=fm)  # fmt: skip
        out.append(SingleChange(name, e, r.ratio[name], bool(abs(r.residuals[0]) < REACHED),
                                float(r.residuals[0]), r.active_bounds.get(name, ""),
                                float(r.mac[0])))  # fmt: skip
    return out


def make_target(model: Model, text: str, hz: float) -> Target:
    """A target from a rule or preset name and a frequency in Hz."""
    return Target(text, parse_rule(text, model).text, float(hz))


def as_targets(model: Model, targets) -> tuple[Target, ...]:
    """Targets from :class:`Target` objects, ``(rule, hz)`` pairs or a ``{rule: hz}`` mapping."""
    items = targets.items() if isinstance(targets, Mapping) else targets
    out = []
    for item in items:
        if isinstance(item, Target):
            out.append(item)
            continue
        try:
            rule, hz = item
        except (TypeError, ValueError):
            raise ValueError(
                f"target {item!r}: expected a Target or a (rule, hz) pair, e.g. ('mode:1', 2.5)"
            ) from None
        out.append(make_target(model, str(rule), float(hz)))
    return tuple(out)
