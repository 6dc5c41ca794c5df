"""jaxvib: spatial free vibration of rigid bodies on springs (default: the paper's 23-DOF
truck-mounted howitzer), in JAX and float64.

The public API, for a Python user::

    import jaxvib

    model = jaxvib.get_model(jaxvib.DEFAULT_MODEL)
    report = jaxvib.analyse(model, model.reference_parameters().values,
                            gradient=True)          # one design: modes, MLRF, dMLRF/dp
    study = jaxvib.default_study()                  # or jaxvib.load_study("my.toml")
    info = jaxvib.run_study(study, "runs/mine")     # chunked, resumable, both cores: a RunResult
    rows = jaxvib.read_results("runs/mine")         # verified rows (checksums, metadata)
    check = jaxvib.verify_results("runs/mine")      # what the verification found: complete?
    sens = jaxvib.study_sensitivity(study, n=4096)  # Sobol, DGSM, linear shares
    sweep = jaxvib.run_sweep(model, model.reference_parameters().values, "K_t", [1e5, 2e5])
    study = jaxvib.from_salib(problem)              # a SALib problem dict -> a Study

Also ``local_sensitivity``, ``reliability``, ``analyse_run`` (active subspaces of a finished
run), ``optimise`` (robust design) and ``update`` (model updating), each returning a typed,
frozen result. Everything not named here is an implementation detail.

JAX settings: importing jaxvib imports no JAX and changes none of its global defaults.
:func:`configure` (``jaxvib.configure()``) switches on float64, gives JAX one CPU device per
core where nobody chose otherwise, and turns on jaxvib's persistent compilation cache (see
:mod:`jaxvib.jaxsetup`); the CLI and every API entry point that computes call it, so a user
calls it only to apply the settings before their own JAX code runs. It also puts
:data:`XLA_FLAGS` in the environment before JAX starts, so every jaxvib process (in-process,
pool and Dask workers, which inherit it) computes the same bits. Every public name loads on
first use.
"""

from __future__ import annotations

import importlib

# name -> the module that owns it; each loads on first use (JAX, pandas, pyarrow, scipy)
_LAZY = {
    "__version__": "jaxvib._version",
    "configure": "jaxvib.jaxsetup",
    "XLA_FLAGS": "jaxvib.jaxsetup",
    "mass_stiffness": "jaxvib.core.assemble",
    "ClusterDerivatives": "jaxvib.evaluate",
    "DesignReport": "jaxvib.evaluate",
    "UnstableDesignError": "jaxvib.evaluate",
    "analyse": "jaxvib.evaluate",
    "compiled_batch": "jaxvib.evaluate",
    "make_evaluator": "jaxvib.evaluate",
    "MlrfRule": "jaxvib.core.mlrf",
    "RuleError": "jaxvib.core.mlrf",
    "parse_rule": "jaxvib.core.mlrf",
    "Modes": "jaxvib.core.modal",
    "NotPositiveDefiniteError": "jaxvib.core.modal",
    "solve_modes": "jaxvib.core.modal",
    "DEFAULT_MODEL": "jaxvib.models",
    "MODELS": "jaxvib.models",
    "Model": "jaxvib.models",
    "get_model": "jaxvib.models",
    "ParameterError": "jaxvib.params",
    "ParameterSet": "jaxvib.params",
    "Status": "jaxvib.status",
    "Study": "jaxvib.study",
    "StudyError": "jaxvib.study",
    "default_study": "jaxvib.study",
    "load_study": "jaxvib.study",
    "run_study": "jaxvib.driver",
    "RunResult": "jaxvib.driver",
    "read_results": "jaxvib.store",
    "verify_results": "jaxvib.store",
    "Verification": "jaxvib.store",
    "StoreError": "jaxvib.store",
    "run_sweep": "jaxvib.analysis.sweep",
    "SweepResult": "jaxvib.analysis.sweep",
    "local_sensitivity": "jaxvib.analysis.local",
    "LocalSensitivity": "jaxvib.analysis.local",
    "study_sensitivity": "jaxvib.analysis.study_sensitivity",
    "StudySensitivity": "jaxvib.analysis.study_sensitivity",
    "reliability": "jaxvib.analysis.reliability",
    "ReliabilityResult": "jaxvib.analysis.reliability",
    "analyse_run": "jaxvib.analysis.active",
    "RunAnalysis": "jaxvib.analysis.active",
    "optimise": "jaxvib.analysis.robust",
    "RobustResult": "jaxvib.analysis.robust",
    "update": "jaxvib.analysis.updating",
    "UpdateResult": "jaxvib.analysis.updating",
    "Target": "jaxvib.analysis.updating",
    "make_target": "jaxvib.analysis.updating",
    "problem_from_study": "jaxvib.analysis.robust",
    "RobustProblem": "jaxvib.analysis.robust",
    "Statistic": "jaxvib.analysis.robust",
    "from_salib": "jaxvib.study.salib",
    "to_salib": "jaxvib.analysis.salib_export",
    "write_report": "jaxvib.report.html",
    "HtmlReport": "jaxvib.report.html",
}


def __getattr__(name: str):
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'jaxvib' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *_LAZY})


__all__ = sorted(_LAZY)
