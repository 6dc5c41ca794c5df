"""The compiled batch evaluator of one (model, formulation, rule, inputs, outputs) key.

``submit`` dispatches the compiled pass (:func:`jaxvib.evaluate.one.make_evaluator`, vmapped
and split over the devices) on fixed-size pieces; ``finish`` collects it, hands a ``mac``
rule's AMBIGUOUS rows to its host stage (:class:`jaxvib.evaluate.tracking.MacTracking`) and
builds the output arrays and labels. Every other rule is complete after the compiled pass,
but for rows that depend on nothing but themselves: a clustered row's gradient (recomputed
from every mode) and, where the pass solved spectrally (``one.solve_spectral``), a row it
marked SOLVE_FAILED (recomputed whole by the full solve).
"""

from __future__ import annotations

from collections.abc import Mapping

import jax
import jax.numpy as jnp
import numpy as np

from jaxvib.core.modal import (
    Modes,
    assemble_and_solve,
    body_shares,
    frequencies_hz,
    label_from_top,
    names_second,
)
from jaxvib.core.selection import select_mode
from jaxvib.evaluate.devices import Mapped
from jaxvib.evaluate.one import evaluator_of, make_evaluator, make_plan
from jaxvib.evaluate.pieces import collect, dispatch, run
from jaxvib.evaluate.programs import part_key
from jaxvib.evaluate.rows import EvaluatedRows
from jaxvib.evaluate.tracking import MacTracking
from jaxvib.jaxsetup import configure
from jaxvib.models import MODELS, apply_inputs
from jaxvib.status import Status, usable

# Rows a device evaluates in one call, at most: a piece holds every design's matrices and
# gradients at once, and above this XLA CPU's rate per row falls (a one-device program ran
# 1024-row calls at 0.7x the rate of 512-row ones); pieces this size keep the devices busy.
ROWS_PER_DEVICE = 512


def max_batch() -> int:
    """The largest batch compiled: :data:`ROWS_PER_DEVICE` for each of this process's
    devices (a piece is split over them)."""
    configure()
    return ROWS_PER_DEVICE * jax.local_device_count()


# Per-design diagnostics of the selected mode, passed through as the compiled pass gives them.
DIAGNOSTICS = ("mlrf_frame_share", "mlrf_gap", "mlrf_cluster")
# A compliance rule's confidence, NaN where the row carries no number.
CONFIDENCE = (
    "mlrf_dominance", "mlrf_runner_up_hz", "mlrf_runner_up_share", "mlrf_participation",
)  # fmt: skip


class CompiledBatch:
    """A jit(vmap(evaluate_one)) with its host post-processing; see :func:`compiled_batch`."""

    def __init__(self, model, formulation, rule, inputs, n_frequencies, gradients, details, nom):
        self.model, self.formulation, self.rule = model, formulation, rule
        self.inputs = {n: dict(t) for n, t in inputs.items()}
        self.names = tuple(self.inputs)
        self.gradients, self.details = bool(gradients), bool(details)
        self._make = dict(
            formulation=formulation,
            rule=rule,
            n_frequencies=n_frequencies,
            inputs=self.inputs,
            gradients=gradients,
            details=details,
        )
        self.key = program_key(
            model, formulation, rule, self.inputs, n_frequencies, gradients, details
        )
        # the compiled pass itself, (x, p, force) -> raw outputs, one program from the inputs
        # to the selected mode and its gradient: the host stage (tracking, labels) and the
        # one-design report run it on rows of their own
        plan = make_plan(
            model, formulation=formulation, rule=rule, n_frequencies=n_frequencies,
            inputs=self.inputs, details=details, spectral=True,
        )  # fmt: skip
        evaluate_one = evaluator_of(plan, gradients)
        # the modes its gradient reads (a wider cluster's is recomputed by _wide_clusters),
        # and whether its solve leaves rows to the full one (``one.solve_spectral``)
        self.columns, self.spectral = plan.columns, plan.spectral
        self._full = None
        self.program = Mapped(evaluate_one, (0, None, 0), part_key(self.key, "evaluate"))
        self._wide = None
        self.batch_size: int | None = None
        self._tangent = None
        self._select = None
        # a mac rule's host stage: assignment and continuation of its AMBIGUOUS rows
        self.tracking = MacTracking(self, nom) if rule.kind == "mac" else None

    @property
    def compilations(self) -> int:
        """How many times the batch function has been compiled."""
        return int(self.program.compilations())

    def __call__(self, x: Mapping, p: Mapping, *, batch_size: int | None = None) -> EvaluatedRows:
        return self.finish(self.submit(x, p, batch_size=batch_size))

    def submit(self, x: Mapping, p: Mapping, *, batch_size: int | None = None) -> tuple:
        """Start the compiled pass over ``x`` and return at once; :meth:`finish` completes it
        (tracking, labels). Between the two the host may finish the previous batch while the
        devices compute this one: the in-process executor overlaps chunks so."""
        missing = [n for n in self.names if n not in x]
        if missing:
            raise ValueError(f"inputs lack the varied parameters {missing}")
        x = {n: np.atleast_1d(np.asarray(x[n], dtype=np.float64)) for n in self.names}
        n = len(x[self.names[0]]) if self.names else 1
        batch = batch_size or self.batch_size
        batch = int(batch or min(max_batch(), 1 << max(n - 1, 0).bit_length()))
        # host float64 scalars: each call places them once (``Mapped.shared``), not twice
        pj = {k: np.float64(v) for k, v in p.items()}
        force = np.full(n, -1, dtype=np.int32)
        return x, pj, batch, dispatch(self.program, x, pj, batch, force)

    def finish(self, submitted: tuple) -> EvaluatedRows:
        """The rows of a :meth:`submit`."""
        x, pj, batch, pending = submitted
        raw = collect(pending)
        if self.spectral:
            raw = self._unresolved(raw, x, pj, batch)
        status = np.asarray(raw["status"], dtype=np.int8).copy()
        mac = np.asarray(raw["mlrf_mac"], dtype=np.float64).copy()
        margin = np.asarray(raw["mlrf_mac_margin"], dtype=np.float64).copy()
        unsure = np.flatnonzero(status == Status.AMBIGUOUS)
        if unsure.size and self.tracking is not None:
            raw, status, mac, margin = self.tracking.track(raw, x, pj, unsure, mac, margin, batch)
        if self.gradients:
            raw = self._wide_clusters(raw, x, pj, status, batch)
        # statistics read mlrf_hz of usable rows only; anything else (an unresolved match
        # included) is NaN
        numbered = usable(status)
        raw["mlrf_hz"] = np.where(numbered, raw["mlrf_hz"], np.nan)
        out = {
            "mlrf_hz": np.asarray(raw["mlrf_hz"], dtype=np.float64),
            "mlrf_mode": np.where(numbered, raw["mlrf_mode"], -1).astype(np.int32),
            "mlrf_label": self._labels(raw["mlrf_top_dofs"], raw["mlrf_top_shares"], numbered),
            "status": status,
            "frequencies_hz": np.asarray(raw["frequencies_hz"], dtype=np.float64),
            "mlrf_mac": mac,
            "mlrf_mac_margin": margin,
        }
        for name in DIAGNOSTICS:
            out[name] = np.asarray(raw[name])
        for name in CONFIDENCE:
            out[name] = np.where(numbered, raw[name], np.nan)
        details = {"modes": raw["modes"], "mass": raw["mass"]} if self.details else {}
        if not self.gradients:
            return EvaluatedRows(out, **details)
        grad = [np.asarray(raw["grad"][name], dtype=np.float64) for name in self.names]
        gradient = np.stack(grad, axis=1) if grad else np.empty((len(status), 0))
        return EvaluatedRows(out, gradient, self.names, **details)

    def _unresolved(self, raw, x, pj, batch) -> dict:
        """The SOLVE_FAILED rows of a spectral pass (``one.solve_spectral``'s check failed,
        or the solve did) recomputed whole by the full eigensolve: a row gets the same numbers
        whatever batch or executor it came in."""
        redo = np.flatnonzero(np.asarray(raw["status"]) == Status.SOLVE_FAILED)
        if not redo.size:
            return raw
        if self._full is None:
            full = make_evaluator(self.model, **self._make)
            self._full = Mapped(full, (0, None, 0), part_key(self.key, "evaluate-full-solve"))
        rows = {k: v[redo] for k, v in x.items()}
        again = run(self._full, rows, pj, batch, np.full(redo.size, -1, dtype=np.int32))

        def put(old, new):
            old = np.array(old)
            old[redo] = new
            return old

        return jax.tree.map(put, dict(raw), dict(again))

    def _wide_clusters(self, raw, x, pj, status, batch) -> dict:
        """The gradient of the rows whose selected mode's cluster is wider than the compiled
        pass's gradient reads (its plan's ``columns``: :data:`~jaxvib.evaluate.one.
        GRADIENT_COLUMNS`, or 1 for ``solve_spectral``'s one shape), recomputed at
        the same mode by a pass that reads every mode. Which rows those are depends on the
        row alone, so a row's bits do not depend on its batch or executor."""
        carry = np.isin(status, [Status.OK, Status.MIXED, Status.AMBIGUOUS])
        wide = np.flatnonzero(carry & (np.asarray(raw["mlrf_cluster"]) > self.columns))
        if not wide.size:
            return raw
        if self._wide is None:
            every = make_evaluator(self.model, **self._make, gradient_columns=None)
            self._wide = Mapped(every, (0, None, 0), part_key(self.key, "evaluate-every-mode"))
        rows = {k: v[wide] for k, v in x.items()}
        index = np.asarray(raw["mlrf_mode"], dtype=np.int32)[wide]
        redo = run(self._wide, rows, pj, batch, index)
        grad = {name: np.array(g, dtype=np.float64) for name, g in raw["grad"].items()}
        for name in grad:
            grad[name][wide] = redo["grad"][name]
        return {**raw, "grad": grad}

    def matrix_derivatives(self, x: Mapping[str, float], p: Mapping) -> tuple[dict, dict]:
        """({input: dM/dx}, {input: dK/dx}) of one design, one compiled JVP per input."""
        if self._tangent is None:

            def tangent(xi, dx, p):
                def matrices(xx):
                    full = apply_inputs(self.inputs, xx, p)
                    return assemble_and_solve(self.model, full, formulation=self.formulation)[:2]

                return jax.jvp(matrices, (xi,), (dx,))[1]

            self._tangent = jax.jit(jax.vmap(tangent, in_axes=(None, 0, None)))
        xj = {k: jnp.float64(v) for k, v in x.items()}
        pj = {k: jnp.asarray(float(v), dtype=jnp.float64) for k, v in p.items()}
        eye = np.eye(len(self.names))
        dx = {k: eye[i] for i, k in enumerate(self.names)}
        dm, dk = jax.device_get(self._tangent(xj, dx, pj))
        dmass = {k: np.asarray(dm[i]) for i, k in enumerate(self.names)}
        dstiff = {k: np.asarray(dk[i]) for i, k in enumerate(self.names)}
        return dmass, dstiff

    def select(self, eigenvalues, shapes, m, p: Mapping) -> int:
        """The rule's mode index for a given full set of M-normalised ``shapes`` of one design
        (its eigenvalues and mass matrix ``m``); one compiled call."""
        if self._select is None:

            def one(lam, x, m, p):
                full = apply_inputs({}, {}, p)
                modes = Modes(
                    lam, frequencies_hz(lam), x, x * (m @ x),
                    body_shares(self.model, full, x, formulation=self.formulation),
                    jnp.all(jnp.isfinite(lam)),
                )  # fmt: skip
                return select_mode(self.rule, modes, m).index

            self._select = jax.jit(one)
        pj = {k: jnp.asarray(float(v), dtype=jnp.float64) for k, v in p.items()}
        return int(self._select(jnp.asarray(eigenvalues), jnp.asarray(shapes), jnp.asarray(m), pj))

    def _labels(self, dofs: np.ndarray, shares: np.ndarray, ok: np.ndarray) -> np.ndarray:
        """Mode labels ("" where not ok), one :func:`label_from_top` call per distinct case."""
        n_dof = self.model.n_dof
        second = names_second(shares[:, 0], shares[:, 1])
        code = np.where(second, dofs[:, 0] * n_dof + dofs[:, 1], n_dof * n_dof + dofs[:, 0])
        code = np.where(ok, code, -1)
        labels = np.empty(len(code), dtype=object)
        for c in np.unique(code):
            if c < 0:
                text = ""
            elif c >= n_dof * n_dof:
                text = self.model.dof_labels[c - n_dof * n_dof]
            else:  # shares that force the two-DOF label
                text = label_from_top(self.model, c // n_dof, c % n_dof, 0.0, 1.0)
            labels[code == c] = text
        return labels


def program_key(model, formulation, rule, inputs, n_frequencies, gradients, details) -> str | None:
    """What the batch functions close over, as text (:class:`~jaxvib.evaluate.programs.Program`
    stores their traced programs under it); None where that is not all text: a model that is not
    one of jaxvib's registered ones (its code is not in jaxvib's sources) or a mac rule (bound
    to reference shapes)."""
    if MODELS.get(model.name) is not model or rule.kind == "mac":
        return None
    targets = sorted((n, sorted(t.items())) for n, t in inputs.items())
    return (
        f"model={model.name}|formulation={formulation}|inputs={targets}|rule={rule.text}"
        f"|n_frequencies={int(n_frequencies)}|gradients={bool(gradients)}|details={bool(details)}"
    )
