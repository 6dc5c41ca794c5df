"""Sobol sensitivity of a study of your own, written as a SALib problem.

    python examples/custom_sensitivity.py [N] [FIGURE.png]   (default: 256, sobol.png)

jaxvib.study.salib.from_salib turns SALib's problem dict into a validated jaxvib Study
(uniform bounds -> uniform inputs; names are model parameters or named inputs such as K_S,
the tied rear suspension springs). study_sensitivity gives Sobol indices with bootstrap
intervals, DGSM and linear shares; to_salib hands the indices back to SALib's tools.
"""

import sys

import jaxvib
from jaxvib.analysis.salib_export import to_salib
from jaxvib.report.sobol_chart import sobol_png
from jaxvib.study.salib import from_salib

n = int(sys.argv[1]) if len(sys.argv) > 1 else 256
figure = sys.argv[2] if len(sys.argv) > 2 else "sobol.png"

problem = {
    "num_vars": 3,
    "names": ["K_S", "K_t", "m_dv"],
    "bounds": [[5.0e3, 5.0e5], [5.0e4, 5.0e5], [500.0, 1500.0]],
}
study = from_salib(problem, seed=7)
print(f"study of {', '.join(study.varied_names)}; rule {study.rule}, {study.formulation}")

sens = jaxvib.study_sensitivity(study, n=n)
for row in sens.rows():
    print(f"{row['parameter']:>5}: S1 {row['S1']:.3f} [{row['S1_lo']:.3f}, {row['S1_hi']:.3f}]"
          f"  ST {row['ST']:.3f} [{row['ST_lo']:.3f}, {row['ST_hi']:.3f}]")  # fmt: skip
print(f"{sens.n_evaluations} evaluations, {sens.n_failed} not ok")

total, first = to_salib(sens, problem).to_df()  # SALib's own table layout
print(total)
print(f"wrote {sobol_png(sens, figure)}")
