"""A study's compiled batch evaluator: the cached :func:`~jaxvib.evaluate.compiled_batch` of
its (model, formulation, rule, inputs, n_frequencies, gradients), at its fixed parameters."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from jaxvib.evaluate.cache import compiled_batch
from jaxvib.evaluate.compiled import max_batch
from jaxvib.evaluate.rows import EvaluatedRows
from jaxvib.models import get_model


class BatchEvaluator:
    """One study's compiled batch evaluator: inputs (n,) per varied name -> the rows.

    Compiles ``jit(vmap(evaluate_one))`` once per process for batches of ``batch_size``
    (default min(study.chunk_size, max_batch())); any n is evaluated in pieces of that size, the
    last one padded by repeating its first row, so a call never recompiles. Fixed parameters
    (``study.parameters``) go in as float64 scalars, so new fixed values would not recompile.

    The rows carry ``mlrf_hz``, ``mlrf_mode``, ``mlrf_label``, ``status``, ``frequencies_hz``
    and the selected mode's diagnostics, and with ``study.gradients`` the gradient (n, d) in
    ``study.varied_names`` order (see :class:`EvaluatedRows`, :mod:`jaxvib.evaluate.one`).
    """

    def __init__(self, study, *, batch_size: int | None = None):
        self.study = study
        self.model = get_model(study.model)
        self.names = tuple(study.varied_names)
        self.batch = int(batch_size or min(study.chunk_size, max_batch()))
        self.targets = {v.name: dict(v.targets) for v in study.varied}
        self._compiled = compiled_batch(
            self.model,
            formulation=study.formulation,
            rule=study.rule,
            inputs=self.targets,
            n_frequencies=study.n_frequencies,
            gradients=study.gradients,
            nominal=study.parameters,
            batch_size=self.batch,
        )
        self.rule = self._compiled.rule

    @property
    def compilations(self) -> int:
        """How many times the batch function has been compiled (1 after any number of calls)."""
        return self._compiled.compilations

    def __call__(self, inputs: Mapping[str, np.ndarray]) -> EvaluatedRows:
        return self.finish(self.submit(inputs))

    def submit(self, inputs: Mapping[str, np.ndarray]):
        """Start evaluating ``inputs`` and return a handle for :meth:`finish` at once (the
        compiled pass runs meanwhile)."""
        missing = [n for n in self.names if n not in inputs]
        if missing:
            raise ValueError(f"inputs lack the varied parameters {missing}")
        x = {n: np.asarray(inputs[n], dtype=np.float64) for n in self.names}
        return self._compiled.submit(x, self.study.parameters, batch_size=self.batch)

    def finish(self, handle) -> EvaluatedRows:
        """The rows of a :meth:`submit` (as :meth:`__call__` returns them)."""
        return self._compiled.finish(handle)
