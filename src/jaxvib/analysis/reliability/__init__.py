"""P(MLRF below or above F) of a study: the analysis (``study``, re-exported here) and its parts.

- ``study``: :func:`reliability` by MC, FORM, IS, SORM, multi-start FORM, subset simulation
  and NAIS at each threshold, and its :class:`ReliabilityResult`.
- ``problem``: the study as a limit state g(u) in standard-normal space, its solves counted.
- ``transform``: the Nataf map between standard-normal space and the study's inputs.
- ``hessian``: the limit state's exact Hessian (for SORM).
"""

from jaxvib.analysis.reliability.problem import ReliabilityProblem
from jaxvib.analysis.reliability.study import (
    TARGETS,
    MonteCarlo,
    ReliabilityResult,
    ThresholdResult,
    mc_estimate,
    reliability,
    threshold_seed,
)

__all__ = [
    "TARGETS", "MonteCarlo", "ReliabilityProblem", "ReliabilityResult", "ThresholdResult",
    "mc_estimate", "reliability", "threshold_seed",
]  # fmt: skip
