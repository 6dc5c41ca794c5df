"""Active subspaces of the MLRF from the gradients a run already stored (no new solves).

C = E[grad f grad f^T] in normalised inputs (Constantine 2015, "Active Subspaces", SIAM):
a uniform input on [a, b] is mapped to [-1, 1] (x_n = (2x - a - b) / (b - a), so
df/dx_n = df/dx (b - a) / 2), any other input to (x - mean) / sd. For correlated inputs (a
Gaussian copula, ``study.correlation``) the normalised coordinates are the independent standard
normals u of the Nataf map (:mod:`jaxvib.analysis.reliability_transform`), with
grad_u f = J^T grad_x f, so that C's eigenvectors are directions of an isotropic input space.

C is estimated by the sample mean over the usable rows, its eigenpairs by ``numpy.linalg.eigh``,
and their uncertainty by a row bootstrap (Constantine 2015, section 3.3): percentile intervals
of each eigenvalue, of each weight of the first eigenvector (each replicate's sign aligned with
the full-sample vector), and of the subspace distance ||W_k W_k^T - W_k^b W_k^b^T||_2 for each
dimension k. The first direction is signed so that its largest weight is positive.

Usable rows: status usable (:func:`jaxvib.status.usable`: ``ok``, and ``mixed`` unless
``keep_mixed`` is False), finite MLRF and gradients, and (where the run has the column) a
simple selected mode, ``mlrf_cluster <= 1``: the lowest eigenvalue of a degenerate cluster is
not differentiable, so its gradient is one of several directional derivatives. How many rows
each rule excluded is reported. DGSM and linear shares are computed from the same rows by
:func:`jaxvib.analysis.dgsm.dgsm` (raw units, as ``jaxvib sensitivity`` reports them).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from jaxvib.analysis.dgsm import DgsmResult, dgsm, poincare_constant
from jaxvib.analysis.reliability_transform import NatafTransform, correlation_of
from jaxvib.jaxsetup import configure

DEFAULT_BOOT = 500


@dataclass(frozen=True)
class ActiveSubspace:
    """Eigen-decomposition of C (descending), bootstrap intervals and the summary data."""

    names: tuple[str, ...]
    scaling: tuple[str, ...]  # per input: "[-1, 1]", "sd" or "nataf u"
    eigenvalues: np.ndarray  # (d,)
    eigenvalue_ci: np.ndarray  # (d, 2)
    eigenvectors: np.ndarray  # (d, d), column k is w_{k+1}
    w1_ci: np.ndarray  # (d, 2)
    subspace_distance: np.ndarray  # (d - 1,) bootstrap mean for k = 1..d-1
    subspace_distance_ci: np.ndarray  # (d - 1, 2)
    summary_coordinate: np.ndarray  # (n,) w1^T x_n of each usable row
    mlrf_hz: np.ndarray  # (n,)
    n_boot: int
    confidence: float

    @property
    def w1(self) -> np.ndarray:
        return self.eigenvectors[:, 0]

    def to_frame(self):
        """One row per input: its weight in w1 with the interval, and the scaling used."""
        import pandas as pd

        return pd.DataFrame(
            {"w1": self.w1, "w1_lo": self.w1_ci[:, 0], "w1_hi": self.w1_ci[:, 1],
             "scaling": list(self.scaling)},
            index=pd.Index(self.names, name="parameter"),
        )  # fmt: skip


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


def active_subspace(
    x_n: np.ndarray,
    grad_n: np.ndarray,
    mlrf: np.ndarray,
    *,
    names,
    scaling,
    n_boot: int = DEFAULT_BOOT,
    confidence: float = 0.95,
    seed: int = 0,
) -> ActiveSubspace:
    """Active subspace from normalised inputs x_n (n, d) and gradients grad_n (n, d)."""
    g = np.asarray(grad_n, dtype=np.float64)
    n, d = g.shape
    if n < 2:
        raise ValueError(f"need at least 2 usable rows for an active subspace; got {n}")
    lam, w = _eig(g.T @ g / n)
    w = w * np.where(w[np.argmax(np.abs(w), axis=0), np.arange(d)] < 0, -1.0, 1.0)
    rng = np.random.default_rng(seed)
    lam_b = np.empty((n_boot, d))
    w1_b = np.empty((n_boot, d))
    dist_b = np.empty((n_boot, max(d - 1, 0)))
    for b in range(n_boot):
        gb = g[rng.integers(0, n, n)]
        lb, wb = _eig(gb.T @ gb / n)
        lam_b[b] = lb
        w1_b[b] = wb[:, 0] * (1.0 if wb[:, 0] @ w[:, 0] >= 0 else -1.0)
        for k in range(1, d):
            diff = w[:, :k] @ w[:, :k].T - wb[:, :k] @ wb[:, :k].T
            dist_b[b, k - 1] = np.linalg.norm(diff, 2)
    q = [50 * (1 - confidence), 50 * (1 + confidence)]
    pct = (
        (lambda a: np.percentile(a, q, axis=0).T)
        if n_boot
        else (lambda a: np.full((a.shape[1], 2), np.nan))
    )
    return ActiveSubspace(
        names=tuple(names),
        scaling=tuple(scaling),
        eigenvalues=lam,
        eigenvalue_ci=pct(lam_b),
        eigenvectors=w,
        w1_ci=pct(w1_b),
        subspace_distance=dist_b.mean(axis=0) if n_boot else np.full(d - 1, np.nan),
        subspace_distance_ci=pct(dist_b),
        summary_coordinate=np.asarray(x_n, dtype=np.float64) @ w[:, 0],
        mlrf_hz=np.asarray(mlrf, dtype=np.float64),
        n_boot=n_boot,
        confidence=confidence,
    )


def _eig(c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    lam, w = np.linalg.eigh(0.5 * (c + c.T))
    order = np.argsort(lam)[::-1]
    return np.clip(lam[order], 0.0, None), w[:, order]


def normalise(study, x: np.ndarray, grad_x: np.ndarray):
    """(x_n, grad_n, scaling labels) of raw inputs and gradients (n, d), as the module says."""
    if correlation_of(study) is not None:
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


def has_gradients(frame, study) -> bool:
    """Whether a results frame holds the gradient of every varied input."""
    return all(f"grad_{n}" in frame.columns for n in study.varied_names)


def analyse_frame(
    frame,
    study,
    *,
    directory: str = "",
    keep_clusters: bool = False,
    keep_mixed: bool = True,
    **kw,
):
    """:class:`RunAnalysis` of a results frame (the store's columns) of ``study``."""
    from jaxvib.status import Status, usable

    names = study.varied_names
    missing = [
        c
        for c in [*names, "mlrf_hz", "status", *(f"grad_{n}" for n in names)]
        if c not in frame.columns
    ]
    if missing:
        raise ValueError(
            f"{directory or 'results'}: no column(s) {', '.join(missing)}"
            + (
                " (the run stored no gradients: set [outputs] gradients = true)"
                if any(c.startswith("grad_") for c in missing)
                else ""
            )
        )
    x = np.column_stack([frame[n].to_numpy(dtype=np.float64) for n in names])
    gx = np.column_stack([frame[f"grad_{n}"].to_numpy(dtype=np.float64) for n in names])
    mlrf = frame["mlrf_hz"].to_numpy(dtype=np.float64)
    status = frame["status"].astype(str).to_numpy()
    ok = usable(status, keep_mixed=keep_mixed)
    finite = np.isfinite(mlrf) & np.all(np.isfinite(gx), axis=1) & np.all(np.isfinite(x), axis=1)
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
    if np.count_nonzero(use) < 2:
        raise ValueError(f"{directory or 'results'}: fewer than 2 usable rows ({excluded})")
    x_n, g_n, labels = normalise(study, x[use], gx[use])
    active = active_subspace(x_n, g_n, mlrf[use], names=names, scaling=labels, **kw)
    var = [vp.variance() for vp in study.varied]
    dg = dgsm(
        gx[use],
        input_variances=var,
        poincare=[
            poincare_constant(vp.distribution, v, vp.args)
            for vp, v in zip(study.varied, var, strict=True)
        ],
        output_variance=float(np.var(mlrf[use], ddof=1)),
        names=names,
    )
    return RunAnalysis(
        n_mixed=int(np.count_nonzero((status == Status.MIXED.label) & finite)),
        directory=directory,
        active=active,
        dgsm=dg,
        n_rows=len(frame),
        n_used=int(np.count_nonzero(use)),
        excluded=excluded,
        study_hash=study.content_hash(),
        model=study.model,
        formulation=study.formulation,
        rule=study.rule,
    )


def run_study(run_dir: Path):
    """The study a run directory was made with (from its manifest or ``_study.toml``)."""
    from jaxvib.study import parse_study_text

    run_dir = Path(run_dir)
    text = None
    try:
        from jaxvib.store import read_study_text

        text = read_study_text(run_dir)
    except ImportError:  # pragma: no cover - older store layout
        pass
    if text is None and (run_dir / "_study.toml").is_file():
        text = (run_dir / "_study.toml").read_text(encoding="utf-8")
    if text is None:
        raise ValueError(f"{run_dir}: no study recorded (not a directory written by jaxvib run)")
    return parse_study_text(text, source=f"{run_dir} (recorded study)")


def analyse_run(run_dir: Path, *, keep_clusters: bool = False, **kw) -> RunAnalysis:
    """:func:`analyse_frame` of the rows of ``run_dir`` (read with the store's reader)."""
    configure()  # float64 before any array: see jaxvib.jaxsetup
    from jaxvib.store import read_results

    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise ValueError(f"{run_dir}: no such run directory")
    study = run_study(run_dir)
    frame = read_results(run_dir)
    return analyse_frame(frame, study, directory=str(run_dir), keep_clusters=keep_clusters, **kw)
