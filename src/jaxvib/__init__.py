"""jaxvib: spatial free vibration of rigid bodies on springs (default: the paper's 23-DOF
truck-mounted howitzer), in JAX and float64.

The public API, for a Python user::

    import jaxvib

    model = jaxvib.get_model(jaxvib.DEFAULT_MODEL)
    report = jaxvib.analyse(model, model.reference_parameters().values,
                            formulation=model.formulation, rule=model.default_preset,
                            gradient=True)          # one design: modes, MLRF, dMLRF/dp
    study = jaxvib.default_study()                  # or jaxvib.load_study("my.toml")
    info = jaxvib.run_study(study, "runs/mine")     # chunked, resumable, both cores
    rows = jaxvib.read_results("runs/mine")         # verified read (checksums, metadata)
    sens = jaxvib.study_sensitivity(study, n=4096)  # Sobol, DGSM, linear shares
    sweep = jaxvib.run_sweep(model, model.reference_parameters().values, "K_t",
                             [1e5, 2e5], formulation=model.formulation,
                             rule=model.default_preset)

Also ``local_sensitivity``, ``reliability``, ``analyse_run`` (active subspaces of a finished
run), ``optimise`` (robust design) and ``update`` (model updating), each returning a typed,
frozen result. Everything not named here is an implementation detail.

float64: this package switches on ``jax_enable_x64`` below, the one place it is set;
importing any jaxvib module imports this package first, so every array jaxvib builds is
float64 (eigenvalues of springs from 3e2 to 4e6 N/m need it).

Cores: XLA runs one batch on one CPU device and so on about one core. Unless told otherwise,
importing jaxvib before any JAX computation has run gives JAX one CPU device per core this
process may use (``jax_num_cpu_devices``), and the batch evaluators split each batch over
them; ``JAXVIB_CPU_DEVICES=1`` (or a JAX computation run first, or the user's own
``jax_num_cpu_devices`` / ``--xla_force_host_platform_device_count``) keeps one device. Process
pool and Dask workers keep one each.

Bits: every jaxvib process computes with the same XLA flags (:data:`XLA_FLAGS`, put in the
environment at import), so rows do not depend on the executor that computed them.
"""

from __future__ import annotations

import importlib
import os

import jax  # noqa: I001 - x64 must be on before any jaxvib module builds an array

jax.config.update("jax_enable_x64", True)


def _host_devices() -> None:
    """One CPU device per core (see the package doc), where nobody chose otherwise."""
    text = os.environ.get("JAXVIB_CPU_DEVICES", "").strip()
    if text:
        try:
            wanted = int(text)
        except ValueError:
            wanted = 0
        if wanted < 1:
            raise ValueError(f"environment variable JAXVIB_CPU_DEVICES must be an integer >= 1;"
                             f" got {text!r}")  # fmt: skip
    else:
        try:
            wanted = len(os.sched_getaffinity(0))
        except AttributeError:  # pragma: no cover - platforms without affinity masks
            wanted = os.cpu_count() or 1
    chosen = "xla_force_host_platform_device_count" in os.environ.get("XLA_FLAGS", "")
    if wanted > 1 and not chosen and jax.config.jax_num_cpu_devices == -1:
        try:
            jax.config.update("jax_num_cpu_devices", wanted)
        except RuntimeError:  # JAX already ran a computation: its devices stay as they are
            pass


# The XLA flags every jaxvib process computes with: in-process runs, pool workers (which
# inherit this environment) and Dask workers (which import jaxvib too). XLA's multi-threaded
# Eigen kernels do not give the single-threaded kernels' last bits: with the flag in the
# workers only, their rows differed from in-process rows in mlrf_frame_share and gradients.
XLA_FLAGS = "--xla_cpu_multi_thread_eigen=false"


def _xla_flags() -> None:
    """Add :data:`XLA_FLAGS` to the environment unless the user set the flag or this process
    has started JAX's backend already (too late for it: its workers then inherit the
    environment unchanged and compute as it does)."""
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_cpu_multi_thread_eigen" in flags:
        return
    try:
        from jax._src import xla_bridge

        started = xla_bridge.backends_are_initialized()
    except (ImportError, AttributeError):  # pragma: no cover - another JAX layout: unknown
        started = True
    if not started:
        os.environ["XLA_FLAGS"] = f"{flags} {XLA_FLAGS}".strip()


_xla_flags()
_host_devices()

from jaxvib._version import __version__  # noqa: E402
from jaxvib.assemble import mass_stiffness  # noqa: E402
from jaxvib.evaluate import (  # noqa: E402
    ClusterDerivatives,
    DesignReport,
    UnstableDesignError,
    analyse,
    compiled_batch,
    make_evaluator,
)
from jaxvib.mlrf import MlrfRule, RuleError, parse_rule  # noqa: E402
from jaxvib.modal import Modes, NotPositiveDefiniteError, solve_modes  # noqa: E402
from jaxvib.models import DEFAULT_MODEL, MODELS, Model, get_model  # noqa: E402
from jaxvib.params import ParameterError, ParameterSet  # noqa: E402
from jaxvib.store.status import Status  # noqa: E402

# Heavier parts (pandas, pyarrow, scipy.optimize, matplotlib) load on first use.
_LAZY = {
    "Study": "jaxvib.study",
    "StudyError": "jaxvib.study",
    "default_study": "jaxvib.study",
    "load_study": "jaxvib.study",
    "run_study": "jaxvib.driver",
    "read_results": "jaxvib.store",
    "load_results": "jaxvib.store",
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
}


def __getattr__(name: str):
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'jaxvib' has no attribute {name!r}")


__all__ = [
    "ClusterDerivatives", "DEFAULT_MODEL", "DesignReport", "MODELS", "MlrfRule", "Model",
    "Modes", "NotPositiveDefiniteError", "ParameterError", "ParameterSet", "RuleError",
    "Status", "UnstableDesignError", "analyse", "compiled_batch", "get_model",
    "make_evaluator", "mass_stiffness", "parse_rule", "solve_modes", "__version__", *_LAZY,
]  # fmt: skip
