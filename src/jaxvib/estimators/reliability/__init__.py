"""Reliability estimators, one module a method; the methods' entry points are re-exported here.

- ``form``: FORM (iHL-RF), importance sampling at its design point and inverse FORM.
- ``sorm``: SORM (Breitung, Tvedt) from the curvatures at a FORM design point.
- ``series``: multi-start FORM and the Ditlevsen series bounds of its design points.
- ``subset``: subset simulation (conditional-sampling and modified-Metropolis kernels).
- ``nais``: non-parametric adaptive importance sampling.
- ``regions``: the failure regions a sampler's failed points cover.
- ``results``: what the results share (one-row frame, interval columns, regions, caveats).
"""

from jaxvib.estimators.reliability.form import (
    FormResult,
    ImportanceSampling,
    form_ihlrf,
    importance_sampling,
    inverse_form,
)
from jaxvib.estimators.reliability.nais import NaisResult, nais
from jaxvib.estimators.reliability.regions import Region, failure_regions
from jaxvib.estimators.reliability.series import MultiFormResult, multi_start_form, series_bounds
from jaxvib.estimators.reliability.sorm import SormResult, series_sorm, sorm
from jaxvib.estimators.reliability.subset import SubsetResult, subset_simulation

__all__ = [
    "FormResult", "ImportanceSampling", "MultiFormResult", "NaisResult", "Region",
    "SormResult", "SubsetResult", "failure_regions", "form_ihlrf", "importance_sampling",
    "inverse_form", "multi_start_form", "nais", "series_bounds", "series_sorm", "sorm",
    "subset_simulation",
]  # fmt: skip
