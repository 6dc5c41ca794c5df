"""Compiled batch evaluators, cached per process: ``compiled_batch(model, ...)``.

One compiled function per (model, formulation, rule, inputs, n_frequencies, gradients):
:func:`jaxvib.evaluate.analyse`, the study's :class:`~jaxvib.evaluate.BatchEvaluator` and
sweeps all get theirs here, so a second call with the same key compiles nothing. Inputs are
evaluated in pieces of a fixed batch size (the last one padded by repeating its first row), so
a call never recompiles for a new length either.
"""

from __future__ import annotations

from collections.abc import Mapping

import jax
import jax.numpy as jnp
import numpy as np

from jaxvib.evaluate.devices import Mapped
from jaxvib.evaluate.one import apply_inputs, make_evaluator
from jaxvib.evaluate.tracking import follow_step, path_start, path_times, resolve
from jaxvib.mlrf import MlrfRule, bind, parse_rule, select_mode
from jaxvib.modal import (
    Modes,
    assemble_and_solve,
    body_shares,
    frequencies_hz,
    label_from_top,
    names_second,
)
from jaxvib.models import Model
from jaxvib.store.status import Status, usable

# Per-design diagnostics of the selected mode, passed through as the compiled pass gives them.
DIAGNOSTICS = ("mlrf_frame_share", "mlrf_gap", "mlrf_cluster")
# A compliance rule's confidence, NaN where the row carries no number.
CONFIDENCE = ("mlrf_dominance", "mlrf_runner_up_hz", "mlrf_runner_up_share")

# Largest batch compiled: a chunk of 4096 with gradients evaluated in one call peaked at
# 1.63 GB RSS, in pieces of 1024 at 0.88 GB (measured, 2-core CPU), and was not slower.
MAX_BATCH = 1024
# Continuation paths per compiled call (each path solves CONTINUATION_STEPS designs): a
# 4096-design chunk of the default study sends about 600 paths, so padding stays small.
PATH_BATCH = 128
_CACHE: dict = {}


def compiled_batch(
    model: Model,
    *,
    formulation: str,
    rule: str | MlrfRule,
    inputs: Mapping[str, Mapping[str, float]],
    n_frequencies: int,
    gradients: bool,
    nominal: Mapping[str, float],
    details: bool = False,
    batch_size: int | None = None,
) -> CompiledBatch:
    """The cached compiled evaluator: ``fn(x: {input: (n,) array}, p: {name: float}) -> dict``.

    Output keys as :class:`~jaxvib.evaluate.BatchEvaluator`'s (numpy arrays); ``rule`` is a
    rule string, preset name or :class:`~jaxvib.mlrf.MlrfRule`; a ``mac`` rule is bound at
    ``nominal`` (which must hold every parameter). ``details=True`` adds the full per-design
    ``modes`` and ``mass`` for one-design reports. ``batch_size`` fixes the compiled batch
    shape (part of the key, so each caller's ``compilations`` counts its own shapes); without
    it a call pads to the next power of two up to ``MAX_BATCH``.
    """
    if isinstance(rule, str):
        rule = parse_rule(rule, model)
    frozen_inputs = tuple(sorted((n, tuple(sorted(t.items()))) for n, t in inputs.items()))
    tracked = rule.kind == "mac" and rule.reference is None
    nominal_key = tuple(sorted((k, float(v)) for k, v in nominal.items())) if tracked else ()
    key = (
        model.name, id(model), formulation, rule.text, hash(rule.reference), frozen_inputs,
        int(n_frequencies), bool(gradients), bool(details), nominal_key, batch_size,
    )  # fmt: skip
    if key not in _CACHE:
        bound = bind(rule, model, nominal, formulation=formulation)
        _CACHE[key] = CompiledBatch(
            model, formulation, bound, inputs, n_frequencies, gradients, details, nominal
        )
        _CACHE[key].batch_size = batch_size
    return _CACHE[key]


def cache_size() -> int:
    """How many compiled evaluators this process holds (tests assert it does not grow)."""
    return len(_CACHE)


class CompiledBatch:
    """A jit(vmap(evaluate_one)) with its host post-processing; see :func:`compiled_batch`."""

    def __init__(self, model, formulation, rule, inputs, n_frequencies, gradients, details, nom):
        self.model, self.formulation, self.rule = model, formulation, rule
        self.inputs = {n: dict(t) for n, t in inputs.items()}
        self.names = tuple(self.inputs)
        self.gradients, self.details = bool(gradients), bool(details)
        evaluate_one = make_evaluator(
            model,
            formulation=formulation,
            rule=rule,
            n_frequencies=n_frequencies,
            inputs=self.inputs,
            gradients=gradients,
            details=details,
        )
        self._fn = Mapped(evaluate_one, (0, None, 0))
        self.batch_size: int | None = None
        self._paths = None  # the continuation step, compiled on the first ambiguous row
        self._tangent = None
        self._select = None
        # input values at the nominal design (the start of a continuation path)
        self.x_nominal = {
            n: float(nom[next(iter(t))]) - next(iter(t.values())) for n, t in self.inputs.items()
        }

    @property
    def compilations(self) -> int:
        """How many times the batch function has been compiled."""
        return int(self._fn._cache_size())

    def _run(self, fn, x, p, batch, extra=None):
        """``fn`` over ``x`` in padded pieces of ``batch`` (:meth:`_dispatch`, then
        :meth:`_collect`)."""
        return _collect(self._dispatch(fn, x, p, batch, extra))

    def _dispatch(self, fn, x, p, batch, extra=None) -> list:
        """Start ``fn`` on every padded piece of ``x`` (JAX dispatches asynchronously, so the
        devices never wait for the host between pieces); :func:`_collect` fetches them."""
        n = len(next(iter(x.values()))) if x else 1
        if not x:
            x = {}
        p = fn.shared(p)
        pending = []
        for lo in range(0, n, batch):
            size = min(batch, n - lo)
            piece = _padded({k: v[lo : lo + size] for k, v in x.items()}, batch)
            args = (piece, p)
            if extra is not None:
                args += (_padded({"f": extra[lo : lo + size]}, batch)["f"],)
            pending.append((fn(*args), size))
        return pending

    def _follow_step(self):
        """jit(vmap) of :func:`~jaxvib.evaluate.tracking.follow_step` from the nominal
        design: (inputs, previous columns, t, p) -> (columns, index, mac, margin)."""
        if self._paths is None:

            def one(xi, ref, t, p):
                def solve(design):
                    m, _, modes = assemble_and_solve(
                        self.model, apply_inputs(self.inputs, design, p),
                        formulation=self.formulation,
                    )  # fmt: skip
                    return modes.shapes, m

                return follow_step(self.rule, solve, self.x_nominal, xi, ref, t)

            self._paths = Mapped(one, (0, 0, None, None))
        return self._paths

    def _follow_paths(self, x: Mapping, p) -> tuple:
        """(index, mac, margin) of continuation paths to the designs ``x``: in pieces of
        PATH_BATCH, each step's columns feeding the next on the device; every piece's steps
        are dispatched before the first result is fetched."""
        fn = self._follow_step()
        p = fn.shared(p)
        start = path_start(self.rule)
        n = len(next(iter(x.values())))
        pending = []
        for lo in range(0, n, PATH_BATCH):
            size = min(PATH_BATCH, n - lo)
            piece = _padded({k: v[lo : lo + size] for k, v in x.items()}, PATH_BATCH)
            ref = fn.placed(np.broadcast_to(start, (PATH_BATCH, *start.shape)), PATH_BATCH)
            for t in path_times():
                ref, index, mac, margin = fn(piece, ref, np.float64(t), p)
            pending.append(((index, mac, margin), size))
        pieces = [_trim(jax.device_get(out), size) for out, size in pending]
        return tuple(np.concatenate(parts) for parts in zip(*pieces, strict=True))

    def __call__(self, x: Mapping, p: Mapping, *, batch_size: int | None = None) -> dict:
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
        batch = int(batch or min(MAX_BATCH, 1 << max(n - 1, 0).bit_length()))
        # host float64 scalars: each call places them once (``Mapped.shared``), not twice
        pj = {k: np.float64(v) for k, v in p.items()}
        force = np.full(n, -1, dtype=np.int32)
        return x, pj, batch, self._dispatch(self._fn, x, pj, batch, force)

    def finish(self, submitted: tuple) -> dict:
        """The outputs of a :meth:`submit`: see :class:`~jaxvib.evaluate.BatchEvaluator`."""
        x, pj, batch, pending = submitted
        raw = _collect(pending)
        status = np.asarray(raw["status"], dtype=np.int8).copy()
        mac = np.asarray(raw["mlrf_mac"], dtype=np.float64).copy()
        margin = np.asarray(raw["mlrf_mac_margin"], dtype=np.float64).copy()
        unsure = np.flatnonzero(status == Status.AMBIGUOUS)
        if unsure.size and self.rule.kind == "mac":
            raw, status, mac, margin = self._track(raw, x, pj, unsure, mac, margin, batch)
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
        if self.details:
            out.update(modes=raw["modes"], mass=raw["mass"])
        if self.gradients:
            for name in self.names:
                out[f"grad_{name}"] = np.asarray(raw["grad"][name], dtype=np.float64)
        return out

    def _track(self, raw, x, pj, unsure, mac, margin, batch):
        """Assignment and continuation for the AMBIGUOUS rows; the rows whose chosen mode
        differs from the compiled match are re-evaluated at it (so frequency, label and
        gradient belong to it). A row whose match is confirmed keeps its compiled numbers:
        forcing the same index computes the same values bit for bit."""

        def follow_paths(xb):
            return self._follow_paths(xb, pj)

        sub = {k: v[unsure] for k, v in x.items()}
        raw = dict(raw)
        scores = np.asarray(raw.pop("track_scores"))  # the AMBIGUOUS rows' only (_run)
        injective = np.asarray(raw.pop("track_injective"), dtype=bool)[unsure]
        index, mac_u, margin_u, resolved = resolve(self.rule, scores, follow_paths, sub, injective)
        raw = jax.tree_util.tree_map(lambda a: np.asarray(a).copy(), raw)
        status = np.asarray(raw["status"], dtype=np.int8).copy()
        # the compiled pass flags AMBIGUOUS only where the solve is fine and stable at its
        # match, so the confirmed rows are OK
        status[unsure] = Status.OK
        moved = np.flatnonzero(index != raw["mlrf_mode"][unsure])
        if moved.size:
            rows = unsure[moved]
            redo = self._run(self._fn, {k: v[rows] for k, v in x.items()}, pj, batch, index[moved])
            del redo["track_scores"], redo["track_injective"]

            def put(full, part):
                full[rows] = part

            jax.tree_util.tree_map(put, raw, redo)
            status[rows] = redo["status"]
        status[unsure[(status[unsure] == Status.OK) & ~resolved]] = Status.AMBIGUOUS
        mac[unsure], margin[unsure] = mac_u, margin_u
        return raw, status, mac, margin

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


def _collect(pending: list) -> dict:
    """Fetch dispatched pieces, trim their padding and join them; only the AMBIGUOUS rows
    keep their ``track_scores`` (the rest never read them: 2.9 kB a design)."""
    pieces = []
    for out, size in pending:
        out = _trim(jax.device_get(out), size)
        if isinstance(out, dict) and "track_scores" in out:
            out["track_scores"] = out["track_scores"][out["status"] == Status.AMBIGUOUS]
        pieces.append(out)
    return _concat(pieces)


def _padded(x: dict, size: int) -> dict:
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
