"""One study's compiled batch evaluator: ``jit(vmap(evaluate_one))`` over arrays of inputs."""

from __future__ import annotations

from collections.abc import Mapping

import jax
import jax.numpy as jnp
import numpy as np

from jaxvib.assemble import mass_stiffness
from jaxvib.evaluate.one import apply_inputs, make_evaluator
from jaxvib.mlrf import bind, parse_rule
from jaxvib.modal import label_from_top
from jaxvib.models import get_model
from jaxvib.store.status import Status

MASS_CHECK_BATCH = 256  # failed samples re-assembled on the host in pieces of this size
# Largest batch compiled: a chunk of 4096 with gradients evaluated in one call peaked at
# 1.63 GB RSS, in pieces of 1024 at 0.88 GB (measured, 2-core CPU), and was not slower.
MAX_BATCH = 1024


class BatchEvaluator:
    """One study's compiled batch evaluator: inputs (n,) per varied name -> numpy outputs.

    Compiles ``jit(vmap(evaluate_one, in_axes=(0, None)))`` once, for batches of
    ``batch_size`` (default min(study.chunk_size, MAX_BATCH)); any n is evaluated in pieces of
    that size, the last one padded by repeating its first row, so a call never recompiles.
    Fixed parameters (``study.parameters``) go in as float64 scalars, so new fixed values
    would not recompile either.

    Returns ``mlrf_hz`` (n,) Hz, ``mlrf_mode`` (n,) 0-based (-1 where status is not ok),
    ``mlrf_label`` (n,) str ("" where not ok), ``status`` (n,) int8 (a Status),
    ``frequencies_hz`` (n, k) Hz and ``grad_<name>`` (n,) Hz per SI unit if study.gradients.
    The label names the selected mode by the DOF(s) holding most of its kinetic energy
    (:func:`jaxvib.modal.label_from_top`, from the evaluator's ``mlrf_top_dofs/shares``).
    """

    def __init__(self, study, *, batch_size: int | None = None):
        self.study = study
        self.model = get_model(study.model)
        self.names = tuple(study.varied_names)
        self.batch = int(batch_size or min(study.chunk_size, MAX_BATCH))
        self.targets = {v.name: dict(v.targets) for v in study.varied}
        rule = bind(
            parse_rule(study.rule, self.model),
            self.model,
            study.parameters,
            formulation=study.formulation,
        )
        self._evaluate_one = make_evaluator(
            self.model,
            formulation=study.formulation,
            rule=rule,
            n_frequencies=study.n_frequencies,
            inputs=self.targets,
            gradients=study.gradients,
        )
        self._p = {k: jnp.asarray(float(v), dtype=jnp.float64) for k, v in study.parameters.items()}
        self._fn = jax.jit(jax.vmap(self._evaluate_one, in_axes=(0, None)))
        self._mass_fn = None

    @property
    def compilations(self) -> int:
        """How many times the batch function has been compiled (1 after any number of calls)."""
        return int(self._fn._cache_size())

    def _mass_matrices(self, x: dict[str, np.ndarray]) -> np.ndarray:
        """(n, n_dof, n_dof) mass matrices of the designs ``x`` (for failed samples only)."""
        if self._mass_fn is None:

            def mass_one(xi, p):
                full = apply_inputs(self.targets, xi, p)
                return mass_stiffness(self.model, full, formulation=self.study.formulation)[0]

            self._mass_fn = jax.jit(jax.vmap(mass_one, in_axes=(0, None)))
        n = len(next(iter(x.values())))
        out = []
        for lo in range(0, n, MASS_CHECK_BATCH):
            piece = _padded(
                {k: v[lo : lo + MASS_CHECK_BATCH] for k, v in x.items()}, MASS_CHECK_BATCH
            )
            m = np.asarray(self._mass_fn(piece, self._p))
            out.append(m[: min(MASS_CHECK_BATCH, n - lo)])
        return np.concatenate(out)

    def _labels(self, dofs: np.ndarray, shares: np.ndarray, ok: np.ndarray) -> np.ndarray:
        """Mode labels ("" where not ok), one :func:`label_from_top` call per distinct case."""
        n_dof = self.model.n_dof
        second = (shares[:, 0] < 0.5) & (shares[:, 1] > 0.15)
        code = np.where(second, dofs[:, 0] * n_dof + dofs[:, 1], n_dof * n_dof + dofs[:, 0])
        code = np.where(ok, code, -1)
        labels = np.empty(len(code), dtype=object)
        for c in np.unique(code):
            if c < 0:
                text = ""
            elif c >= n_dof * n_dof:
                text = self.model.dof_labels[c - n_dof * n_dof]
            else:
                text = label_from_top(self.model, c // n_dof, c % n_dof, 0.0, 1.0)
            labels[code == c] = text
        return labels

    def __call__(self, inputs: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        missing = [n for n in self.names if n not in inputs]
        if missing:
            raise ValueError(f"inputs lack the varied parameters {missing}")
        x = {n: np.asarray(inputs[n], dtype=np.float64) for n in self.names}
        n = len(x[self.names[0]]) if self.names else 0
        pieces = []
        for lo in range(0, n, self.batch):
            size = min(self.batch, n - lo)
            piece = _padded({k: v[lo : lo + size] for k, v in x.items()}, self.batch)
            out = jax.device_get(self._fn(piece, self._p))
            pieces.append(_trim(out, size))
        raw = _concat(pieces)
        status = np.asarray(raw["status"], dtype=np.int8).copy()
        failed = np.flatnonzero(status == Status.SOLVE_FAILED)
        if failed.size:
            m = self._mass_matrices({k: v[failed] for k, v in x.items()})
            sym = 0.5 * (m + np.swapaxes(m, 1, 2))
            finite = np.all(np.isfinite(sym), axis=(1, 2))
            smallest = np.full(len(failed), -np.inf)
            if finite.any():
                smallest[finite] = np.linalg.eigvalsh(sym[finite])[:, 0]
            status[failed[smallest <= 0.0]] = Status.MASS_NOT_PD
        ok = status == Status.OK
        result = {
            "mlrf_hz": np.asarray(raw["mlrf_hz"], dtype=np.float64),
            "mlrf_mode": np.where(ok, raw["mlrf_mode"], -1).astype(np.int32),
            "mlrf_label": self._labels(raw["mlrf_top_dofs"], raw["mlrf_top_shares"], ok),
            "mlrf_frame_share": np.asarray(raw["mlrf_frame_share"], dtype=np.float64),
            "mlrf_gap": np.asarray(raw["mlrf_gap"], dtype=np.float64),
            "mlrf_cluster": np.asarray(raw["mlrf_cluster"], dtype=np.int8),
            "mlrf_mac": np.asarray(raw["mlrf_mac"], dtype=np.float64),
            "mlrf_mac_margin": np.asarray(raw["mlrf_mac_margin"], dtype=np.float64),
            "status": status,
            "frequencies_hz": np.asarray(raw["frequencies_hz"], dtype=np.float64),
        }
        if self.study.gradients:
            for name in self.names:
                result[f"grad_{name}"] = np.asarray(raw["grad"][name], dtype=np.float64)
        return result


def _padded(x: dict[str, np.ndarray], size: int) -> dict[str, np.ndarray]:
    """Pad each (m,) array to (size,) by repeating its first value (a valid design)."""
    out = {}
    for k, v in x.items():
        if len(v) < size:
            v = np.concatenate([v, np.full(size - len(v), v[0])])
        out[k] = v
    return out


def _trim(tree, size: int):
    return jax.tree_util.tree_map(lambda a: np.asarray(a)[:size], tree)


def _concat(pieces: list):
    if len(pieces) == 1:
        return pieces[0]
    return jax.tree_util.tree_map(lambda *a: np.concatenate(a), *pieces)
