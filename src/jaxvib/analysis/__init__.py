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
"""

from jaxvib.analysis.dgsm import DgsmResult, dgsm, poincare_constant
from jaxvib.analysis.local import (
    DEFAULT_REL_STEP,
    LocalRow,
    LocalSensitivity,
    central_differences,
    local_sensitivity,
)
from jaxvib.analysis.sobol import (
    SobolResult,
    adaptive_sobol,
    saltelli_design,
    saltelli_unit,
    sobol_indices,
    split_outputs,
    stack_design,
)
from jaxvib.analysis.study_sensitivity import StudySensitivity, study_sensitivity

__all__ = [
    "DEFAULT_REL_STEP",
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
