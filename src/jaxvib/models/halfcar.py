"""A 4-DOF half-car ride model: body bounce and pitch on two suspensions, two wheel hops.

DOFs ``y_b`` (body bounce, m, up), ``ph_b`` (body pitch, rad, positive lifts the front),
``y_wf``/``y_wr`` (front/rear wheel hop, m). The body's centre of mass is ``a`` behind the
front axle and ``b`` ahead of the rear one. Energies::

    T = (m_b yd_b^2 + I_b phd_b^2 + m_wf yd_wf^2 + m_wr yd_wr^2) / 2
    V = (k_f (y_b + a ph_b - y_wf)^2 + k_r (y_b - b ph_b - y_wr)^2
         + k_tf y_wf^2 + k_tr y_wr^2) / 2

Every coordinate is absolute, so M is diagonal and there is one formulation. With rigid
tyres and ``a k_f = b k_r`` bounce and pitch decouple: f = sqrt((k_f + k_r) / m_b) / 2 pi and
sqrt((k_f a^2 + k_r b^2) / I_b) / 2 pi (tests/test_halfcar.py).
"""

from __future__ import annotations

from collections.abc import Mapping

from jaxvib.models.base import Model, NamedInput, Preset

DOF_NAMES = ("y_b", "ph_b", "y_wf", "y_wr")
DOF_LABELS = ("body bounce", "body pitch", "front wheel hop", "rear wheel hop")
BODIES = ("body", "wf", "wr")
BODY_LABELS = ("body", "front wheel", "rear wheel")
BODY_OF_DOF = ("body", "body", "wf", "wr")


def kinetic_terms(qd, p: Mapping, formulation: str):
    """Kinetic energy of the body and each wheel (``BODIES`` order), J."""
    import jax.numpy as jnp  # energies are traced by JAX; the model's names load without it

    return 0.5 * jnp.stack(
        [
            p["m_b"] * qd[0] ** 2 + p["I_b"] * qd[1] ** 2,
            p["m_wf"] * qd[2] ** 2,
            p["m_wr"] * qd[3] ** 2,
        ]
    )


def potential_energy(q, p: Mapping):
    """Suspension and tyre spring energy, J, for displacements ``q`` (4,) in m and rad."""
    front = q[0] + p["a"] * q[1] - q[2]
    rear = q[0] - p["b"] * q[1] - q[3]
    return 0.5 * (
        p["k_f"] * front**2 + p["k_r"] * rear**2 + p["k_tf"] * q[2] ** 2 + p["k_tr"] * q[3] ** 2
    )


GROUPS = {"wheels": ("wf", "wr")}
INPUTS = {
    "k_t": NamedInput("k_t", "same", ("k_tf", "k_tr"), "front and rear tyre stiffness tied, N/m")
}
PRESETS = {
    "body-pitch": Preset(
        "body-pitch",
        "compliance:ph_b",
        "the mode carrying the largest part of the body's static pitch compliance (the pitch "
        "resonance a pitch moment on the body excites most), decided in each design",
    ),
    "body-bounce": Preset(
        "body-bounce",
        "compliance:y_b",
        "the mode carrying the largest part of the body's static bounce compliance",
    ),
    "body-pitch-mac": Preset(
        "body-pitch-mac",
        "mac:share:ph_b>=0.5",
        "jaxvib 0.2's body pitch: >= 50 % of its kinetic energy in pitch at the nominal design, "
        "tracked by MAC",
    ),
    "wheel-hop": Preset(
        "wheel-hop", "share:wheels>=0.5", "the lowest mode with >= 50 % of its energy in a wheel"
    ),
}

MODEL = Model(
    name="halfcar",
    dof_names=DOF_NAMES,
    dof_labels=DOF_LABELS,
    bodies=BODIES,
    body_labels=BODY_LABELS,
    body_of_dof=BODY_OF_DOF,
    formulations=("absolute",),
    kinetic_terms=kinetic_terms,
    potential=potential_energy,
    reference_file="halfcar.toml",
    groups=GROUPS,
    inputs=INPUTS,
    presets=PRESETS,
    default_preset="body-pitch",
    default_formulation="absolute",
    diagonal_mass=("absolute",),
    frame_bodies=("body",),
    default_study_file="halfcar_study.toml",
)
