"""The evaluate path: one design (``make_evaluator``), a compiled batch (``BatchEvaluator``)
and an eager, checked report of one design (``analyse``)."""

from jaxvib.evaluate.batch import BatchEvaluator
from jaxvib.evaluate.design import DesignReport, analyse
from jaxvib.evaluate.one import apply_inputs, make_evaluator

__all__ = ["BatchEvaluator", "DesignReport", "analyse", "apply_inputs", "make_evaluator"]
