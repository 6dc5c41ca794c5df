"""Add a model: a 2-DOF quarter car (body on a suspension, wheel on a tyre).

    python examples/add_a_model.py

A model is its energies: kinetic_terms (each body's kinetic energy) and potential, pure JAX
functions of the generalized coordinates and a parameter mapping, plus a parameter file
(value, unit, kind, source, description per parameter). Registered in jaxvib.models.MODELS it
works with every command and study of this process; a model shipped with jaxvib is a module
in jaxvib/models/ named in jaxvib/models/__init__.py, its parameter file in data/.
"""

import math
import tempfile
from pathlib import Path

import jax.numpy as jnp

import jaxvib
from jaxvib.models import MODELS, Model

PARAMETERS = """
[m_s]
value = 300.0
unit = "kg"
kind = "mass"
source = "assumption: a quarter of a 1200 kg body"
description = "sprung mass"

[m_u]
value = 40.0
unit = "kg"
kind = "mass"
source = "assumption"
description = "unsprung mass (wheel and axle share)"

[k_s]
value = 2.0e4
unit = "N/m"
kind = "stiffness"
source = "assumption"
description = "suspension spring"

[k_t]
value = 2.0e5
unit = "N/m"
kind = "stiffness"
source = "assumption"
description = "tyre"
"""


def kinetic_terms(qd, p, formulation):
    """Kinetic energy of the body and of the wheel, J (qd: body and wheel velocities)."""
    return 0.5 * jnp.stack([p["m_s"] * qd[0] ** 2, p["m_u"] * qd[1] ** 2])


def potential(q, p):
    """Spring energy, J: the suspension between body and wheel, the tyre under the wheel."""
    return 0.5 * (p["k_s"] * (q[0] - q[1]) ** 2 + p["k_t"] * q[1] ** 2)


folder = Path(tempfile.mkdtemp(prefix="quartercar-"))
(folder / "quartercar.toml").write_text(PARAMETERS)
model = Model(
    name="quartercar",
    dof_names=("y_s", "y_u"),
    dof_labels=("body bounce", "wheel hop"),
    bodies=("body", "wheel"),
    body_labels=("body", "wheel"),
    body_of_dof=("body", "wheel"),
    formulations=("absolute",),
    kinetic_terms=kinetic_terms,
    potential=potential,
    # a file name under jaxvib.data for a packaged model; a model of your own gives a full
    # path, which the package-data lookup keeps as it is
    reference_file=str(folder / "quartercar.toml"),
    default_preset="lowest",
    frame_bodies=("body",),
)
MODELS[model.name] = model

values = model.reference_parameters().values
report = jaxvib.analyse(model, values, formulation="absolute", rule="lowest", gradient=True)
print(f"frequencies (Hz): {[round(float(f), 4) for f in report.frequencies_hz]}")
print(f"MLRF {report.mlrf_hz:.4f} Hz ({report.mlrf_label}); status {report.status}")

# check against the closed form of a 2-DOF chain: the eigenvalues of M^-1 K
m_s, m_u, k_s, k_t = (values[k] for k in ("m_s", "m_u", "k_s", "k_t"))
a, b = k_s / m_s, (k_s + k_t) / m_u
mean, det = (a + b) / 2, (k_s * k_t) / (m_s * m_u)
low = math.sqrt(mean - math.sqrt(mean**2 - det)) / (2 * math.pi)
print(f"closed form, lowest: {low:.4f} Hz")
# the eigensolver's round-off is about eps * f2^2 / f1^2 (~2e-14 relative) here
assert abs(report.mlrf_hz - low) <= 1e-12 * low

sweep = jaxvib.run_sweep(model, values, "k_s", [1e4, 2e4, 4e4], formulation="absolute",
                         rule="lowest", n_frequencies=2)  # fmt: skip
print(sweep.to_frame()[["value", "mlrf_hz", "f1_hz", "f2_hz"]])
