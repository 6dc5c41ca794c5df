"""The evaluate path: one design (``make_evaluator``, the only place assemble -> solve ->
select is written), cached compiled batches (``compiled_batch``), a study's batch evaluator
(``BatchEvaluator``), the rows they return (``EvaluatedRows``) and an eager, checked report of
one design (``analyse``)."""

from jaxvib.evaluate.batch import BatchEvaluator
from jaxvib.evaluate.cache import cache_size, compiled_batch
from jaxvib.evaluate.cluster import ClusterDerivatives
from jaxvib.evaluate.compiled import CompiledBatch
from jaxvib.evaluate.design import DesignReport, UnstableDesignError, analyse
from jaxvib.evaluate.one import CLUSTER_RTOL, make_evaluator
from jaxvib.evaluate.rows import EvaluatedRows

__all__ = [
    "BatchEvaluator", "CLUSTER_RTOL", "ClusterDerivatives", "CompiledBatch", "DesignReport",
    "EvaluatedRows", "UnstableDesignError", "analyse", "cache_size", "compiled_batch",
    "make_evaluator",
]  # fmt: skip
