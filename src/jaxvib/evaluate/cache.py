"""Compiled batch evaluators, cached per process: ``compiled_batch(model, ...)``.

One compiled function per (model, formulation, rule, inputs, n_frequencies, gradients):
:func:`jaxvib.evaluate.analyse`, the study's :class:`~jaxvib.evaluate.BatchEvaluator` and
sweeps all get theirs here, so a second call with the same key compiles nothing. Inputs are
evaluated in pieces of a fixed batch size (the last one padded by repeating its first row), so
a call never recompiles for a new length either.
"""

from __future__ import annotations

from collections.abc import Mapping

from jaxvib.core.mlrf import MlrfRule, parse_rule
from jaxvib.core.selection import bind
from jaxvib.evaluate.compiled import CompiledBatch
from jaxvib.jaxsetup import configure
from jaxvib.models import Model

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
    rule string, preset name or :class:`~jaxvib.core.mlrf.MlrfRule`; a ``mac`` rule is bound at
    ``nominal`` (which must hold every parameter). ``details=True`` adds the full per-design
    ``modes`` and ``mass`` for one-design reports. ``batch_size`` fixes the compiled batch
    shape (part of the key, so each caller's ``compilations`` counts its own shapes); without
    it a call pads to the next power of two up to ``max_batch()``.
    """
    configure()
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
