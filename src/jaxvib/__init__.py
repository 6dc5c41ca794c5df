"""jaxvib: spatial free vibration of a truck-mounted howitzer (23-DOF rigid blocks on springs).

Public API::

    from jaxvib import HOWITZER, analyse, mass_stiffness, solve_modes, parse_rule
    report = analyse(HOWITZER, HOWITZER.reference_parameters().values,
                     formulation="paper", rule="share:rear_tyres>=0.5")
"""

from __future__ import annotations

import jax  # noqa: I001 - x64 must be on before any jaxvib module builds an array

# The one place float64 is switched on (eigenproblems of springs spanning 5e3..4e6 N/m need
# it): importing any jaxvib module imports this package first.
jax.config.update("jax_enable_x64", True)

from jaxvib._version import __version__  # noqa: E402
from jaxvib.assemble import mass_stiffness  # noqa: E402
from jaxvib.evaluate import DesignReport, analyse, make_evaluator  # noqa: E402
from jaxvib.mlrf import DEFAULT_RULE, MlrfRule, bind, parse_rule, select_mode  # noqa: E402
from jaxvib.modal import (  # noqa: E402
    Modes,
    NotPositiveDefiniteError,
    generalized_eigh,
    solve_modes,
)
from jaxvib.models import HOWITZER, MODELS, Model, get_model  # noqa: E402
from jaxvib.params import ParameterError, ParameterSet  # noqa: E402


__all__ = [
    "DEFAULT_RULE", "DesignReport", "HOWITZER", "MODELS", "MlrfRule", "Model", "Modes",
    "NotPositiveDefiniteError", "ParameterError", "ParameterSet", "analyse", "bind",
    "generalized_eigh", "get_model", "make_evaluator", "mass_stiffness", "parse_rule",
    "select_mode", "solve_modes", "__version__",
]  # fmt: skip
