"""Sensitivity analysis of the MLRF: one-at-a-time sweeps, local gradients, Sobol, DGSM.

- `sweep`: one-at-a-time sweeps (import it as `jaxvib.analysis.sweep`).
- `table3`: the paper's Table III as data and its six sweeps re-run, scored and bounded.
- `local`: dMLRF/dp and elasticities d ln f / d ln p of every parameter at one design,
  ranked, with a central finite-difference check (the tornado chart is in
  `jaxvib.report.tornado`).
- `table3_search`: every fixed mode index and share rule scored against Table III.
- `sobol`: Saltelli A, B, AB_i design; Saltelli 2010 first-order and Jansen total-order
  indices; row-bootstrap percentile CIs; adaptive doubling of N to a CI half-width target;
  the memory estimate of a design.
- `study_sensitivity`: Sobol, DGSM and linear shares of a study's MLRF through the batch
  evaluator, with the rule for samples at repeated eigenvalues.
- `dgsm`: nu_i = E[(df/dx_i)^2], the Sobol-Kucherenko upper bounds on ST_i, linear shares.

The names of ``local`` and ``study_sensitivity`` load on first use, so importing one module of
this package (the summary statistics of ``jaxvib summary``, say) loads no JAX. Once the
``study_sensitivity`` module has loaded, ``jaxvib.analysis.study_sensitivity`` is that module
(Python binds a package's submodule to its name); the function is
``jaxvib.study_sensitivity``.
"""

from __future__ import annotations

import importlib

from jaxvib.analysis.dgsm import DgsmResult, dgsm, poincare_constant
from jaxvib.analysis.sobol import (
    SobolResult,
    adaptive_sobol,
    saltelli_design,
    saltelli_unit,
    sobol_indices,
    split_outputs,
    stack_design,
)

# these load the evaluators (and so JAX) on first use
_LAZY = {
    "LocalRow": "local",
    "LocalSensitivity": "local",
    "central_differences": "local",
    "local_sensitivity": "local",
    "StudySensitivity": "study_sensitivity",
    "study_sensitivity": "study_sensitivity",
}


def __getattr__(name: str):
    if name in _LAZY:
        value = getattr(importlib.import_module(f"jaxvib.analysis.{_LAZY[name]}"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'jaxvib.analysis' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *_LAZY})


__all__ = [
    "DgsmResult",
    "LocalRow",
    "LocalSensitivity",
    "SobolResult",
    "StudySensitivity",
    "adaptive_sobol",
    "central_differences",
    "dgsm",
    "local_sensitivity",
    "poincare_constant",
    "saltelli_design",
    "saltelli_unit",
    "sobol_indices",
    "split_outputs",
    "stack_design",
    "study_sensitivity",
]
