"""Active subspaces of the MLRF from the gradients a run already stored (no new solves).

C = E[grad f grad f^T] in normalised inputs (Constantine 2015, "Active Subspaces", SIAM):
a uniform input on [a, b] is mapped to [-1, 1] (x_n = (2x - a - b) / (b - a), so
df/dx_n = df/dx (b - a) / 2), any other input to (x - mean) / sd. For correlated inputs (a
Gaussian copula, ``study.correlation``) the normalised coordinates are the independent standard
normals u of the Nataf map (:mod:`jaxvib.analysis.reliability.transform`), with
grad_u f = J^T grad_x f, so that C's eigenvectors are directions of an isotropic input space.

The estimate of C, its eigenpairs and their bootstrap intervals are
:func:`jaxvib.estimators.active.active_subspace`; this module chooses the rows and normalises
them.

Usable rows: status usable (:func:`jaxvib.status.usable`: ``ok``, and ``mixed`` unless
``keep_mixed`` is False), finite MLRF and gradients, and (where the run has the column) a
simple selected mode, ``mlrf_cluster <= 1``: the lowest eigenvalue of a degenerate cluster is
not differentiable, so its gradient is one of several directional derivatives. How many rows
each rule excluded is reported. DGSM and linear shares are computed from the same rows by
:func:`jaxvib.estimators.dgsm.dgsm` (raw units, as ``jaxvib sensitivity`` reports them).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from jaxvib.analysis.frames import column_matrix, require_columns
from jaxvib.analysis.reliability.transform import NatafTransform
from jaxvib.estimators.active import ActiveSubspace, active_subspace
from jaxvib.estimators.dgsm import DgsmResult, dgsm, poincare_constant
from jaxvib.jaxsetup import configure
from jaxvib.status import Status, usable
from jaxvib.store import read_results, read_study_text
from jaxvib.study import Study, parse_study_text

if TYPE_CHECKING:
    import pandas as pd


@dataclass(frozen=True)
class RunAnalysis:
    """`jaxvib analyse`: the active subspace, DGSM and linear shares of a run's rows."""

    directory: str
    active: ActiveSubspace
    dgsm: DgsmResult
    n_rows: int
    n_used: int
    excluded: dict[str, int]  # reason -> rows
    study_hash: str
    model: str
    formulation: str
    rule: str
    n_mixed: int = 0  # usable rows with status mixed (used unless keep_mixed was False)

    def to_frame(self):
        """One row per input: the active direction's weights beside the DGSM measures."""
        return self.active.to_frame().join(self.dgsm.to_frame())


def normalise(study: Study, x: np.ndarray, grad_x: np.ndarray):
    """(x_n, grad_n, scaling labels) of raw inputs and gradients (n, d), as the module says."""
    if study.correlation is not None:
        t = NatafTransform.from_study(study)
        u = t.u_of_x(x)
        return u, t.grad_u(u, grad_x), ("nataf u",) * len(study.varied)
    xs, gs, labels = [], [], []
    for j, vp in enumerate(study.varied):
        if vp.distribution == "uniform":
            lo, hi = vp.args["low"], vp.args["high"]
            xs.append((2.0 * x[:, j] - lo - hi) / (hi - lo))
            gs.append(grad_x[:, j] * (hi - lo) / 2.0)
            labels.append("[-1, 1]")
        else:
            mean, sd = vp.mean(), float(np.sqrt(vp.variance()))
            xs.append((x[:, j] - mean) / sd)
            gs.append(grad_x[:, j] * sd)
            labels.append("sd")
    return np.column_stack(xs), np.column_stack(gs), tuple(labels)


def has_gradients(frame: pd.DataFrame, study: Study) -> bool:
    """Whether a results frame holds the gradient of every varied input."""
    return all(f"grad_{n}" in frame.columns for n in study.varied_names)


def analyse_frame(
    frame: pd.DataFrame,
    study: Study,
    *,
    directory: str = "",
    keep_clusters: bool = False,
    keep_mixed: bool = True,
    **kw,
) -> RunAnalysis:
    """:class:`RunAnalysis` of a results frame (the store's columns) of ``study``."""
    names = study.varied_names
    grad_names = [f"grad_{n}" for n in names]
    require_columns(frame, [*names, "mlrf_hz", "status", *grad_names], directory, gradients=True)
    x, gx = column_matrix(frame, names), column_matrix(frame, grad_names)
    mlrf = frame["mlrf_hz"].to_numpy(dtype=np.float64)
    status = frame["status"].astype(str).to_numpy()
    finite = np.isfinite(mlrf) & np.all(np.isfinite(gx), axis=1) & np.all(np.isfinite(x), axis=1)
    use, excluded = _rows_used(frame, status, finite, keep_mixed, keep_clusters)
    if np.count_nonzero(use) < 2:
        raise ValueError(f"{directory or 'results'}: fewer than 2 usable rows ({excluded})")
    x_n, g_n, labels = normalise(study, x[use], gx[use])
    active = active_subspace(x_n, g_n, mlrf[use], names=names, scaling=labels, **kw)
    return RunAnalysis(
        n_mixed=int(np.count_nonzero((status == Status.MIXED.label) & finite)),
        directory=directory,
        active=active,
        dgsm=_dgsm_of(study, gx[use], mlrf[use]),
        n_rows=len(frame),
        n_used=int(np.count_nonzero(use)),
        excluded=excluded,
        study_hash=study.content_hash(),
        model=study.model,
        formulation=study.formulation,
        rule=study.rule,
    )


def _rows_used(frame, status, finite, keep_mixed: bool, keep_clusters: bool):
    """(the rows used, rows excluded by each rule): usable status, finite values and
    (unless ``keep_clusters``) a simple selected mode, as the module says."""
    ok = usable(status, keep_mixed=keep_mixed)
    mixed = int(np.count_nonzero(status == Status.MIXED.label))
    excluded = {
        "not usable": int(np.count_nonzero(~ok)),
        "non-finite": int(np.count_nonzero(ok & ~finite)),
        "mixed" + (" (kept)" if keep_mixed else " (dropped)"): mixed,
    }
    use = ok & finite
    if "mlrf_cluster" in frame.columns:
        cluster = frame["mlrf_cluster"].to_numpy(dtype=np.float64) > 1
        excluded["cluster > 1" + (" (kept)" if keep_clusters else "")] = int(
            np.count_nonzero(use & cluster)
        )
        if not keep_clusters:
            use &= ~cluster
    return use, excluded


def _dgsm_of(study: Study, grads: np.ndarray, mlrf: np.ndarray) -> DgsmResult:
    """DGSM and linear shares of the used rows, in raw units."""
    var = [vp.variance() for vp in study.varied]
    return dgsm(
        grads,
        input_variances=var,
        poincare=[
            poincare_constant(vp.distribution, v, vp.args)
            for vp, v in zip(study.varied, var, strict=True)
        ],
        output_variance=float(np.var(mlrf, ddof=1)),
        names=study.varied_names,
    )


def run_study(run_dir: Path) -> Study:
    """The study a run directory was made with (the TOML its manifest records)."""
    run_dir = Path(run_dir)
    text = read_study_text(run_dir)
    if text is None:
        raise ValueError(f"{run_dir}: no study recorded (not a directory written by jaxvib run)")
    return parse_study_text(text, source=f"{run_dir} (recorded study)")


def analyse_run(run_dir: Path, *, keep_clusters: bool = False, **kw) -> RunAnalysis:
    """:func:`analyse_frame` of the rows of ``run_dir`` (read with the store's reader)."""
    configure()  # float64 before any array: see jaxvib.jaxsetup
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise ValueError(f"{run_dir}: no such run directory")
    study = run_study(run_dir)
    frame = read_results(run_dir)
    return analyse_frame(frame, study, directory=str(run_dir), keep_clusters=keep_clusters, **kw)
