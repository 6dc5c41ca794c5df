"""The 23-DOF truck-mounted howitzer of "Spatial Free Vibration Analysis for Truck-Mounted
Howitzer" (IJMO 2016, DOI 10.7763/IJMO.2016.V6.512): DOF names and the energies of its eq. (1)
and (2).

Sign conventions (docs/model.md): roll ``th`` positive lifts the left side (a point on the
right moves by ``-psi*th``), pitch ``ph`` positive lifts the front (a point ahead of the Tg
centre moves by ``+zeta*ph``). Every distance parameter is a positive number; the signs below say
the side.

Two formulations of the kinetic energy:

``paper``
    eq. (1) read literally: the mounted blocks' hop coordinates are relative to Tg, so the
    mass matrix is not diagonal.
``absolute``
    every coordinate absolute, as eq. (2) already measures the springs; M is diagonal.

The potential energy, eq. (2), is the same in both.
"""

from __future__ import annotations

from collections.abc import Mapping

from jaxvib.models.base import Model, NamedInput, Preset
from jaxvib.models.forms import Energies, Square, SquaredForms

# eq. (5), in the paper's order.
DOF_NAMES = (
    "y_tFR", "y_tFL", "y_tMR", "y_tML", "y_tBR", "y_tBL",
    "y_Tg", "th_Tg", "ph_Tg",
    "y_dv", "th_dv", "ph_dv",
    "y_fp", "th_fp", "ph_fp",
    "y_rp", "th_rp", "ph_rp",
    "y_feR", "y_feL", "y_feB", "y_f", "y_o",
)  # fmt: skip

_BODY_TEXT = {
    "tFR": "tyre FR", "tFL": "tyre FL", "tMR": "tyre MR", "tML": "tyre ML",
    "tBR": "tyre BR", "tBL": "tyre BL", "Tg": "Tg", "dv": "cab dv", "fp": "front depot fp",
    "rp": "rear depot rp", "feR": "foot FR", "feL": "foot FL", "feB": "foot B",
    "f": "fuel tank", "o": "oil tank",
}  # fmt: skip
_MOTION_TEXT = {"y": "bounce", "th": "roll", "ph": "pitch"}


def _dof_label(dof: str) -> str:
    motion, body = dof.split("_", 1)
    if body.startswith("t") and body != "Tg" or body in ("feR", "feL", "feB", "f", "o"):
        return f"{_BODY_TEXT[body]} hop"
    return f"{_BODY_TEXT[body]} {_MOTION_TEXT[motion]}"


TYRES = ("tFR", "tFL", "tMR", "tML", "tBR", "tBL")
BLOCKS = ("dv", "fp", "rp")  # blocks with their own bounce, roll and pitch
HOPPERS = ("feR", "feL", "feB", "f", "o")  # hop-only blocks that turn with Tg
BODIES = TYRES + ("Tg",) + BLOCKS + HOPPERS
DOF_LABELS = tuple(_dof_label(d) for d in DOF_NAMES)
BODY_OF_DOF = tuple(d.split("_", 1)[1] for d in DOF_NAMES)
_I = {name: i for i, name in enumerate(DOF_NAMES)}

RIGHT, LEFT = -1.0, 1.0  # roll sign of a point on that side
AHEAD, BEHIND = 1.0, -1.0  # pitch sign of a point ahead of / behind the Tg centre
_AXLE_SIDE = {"F": AHEAD, "M": AHEAD, "B": BEHIND}
_BLOCK_SIDE = {"dv": AHEAD, "fp": AHEAD, "rp": BEHIND}
# (roll sign, pitch sign) of each hop-only block's attachment, as in eq. (1) and (2).
_HOPPER_SIGNS = {
    "feR": (RIGHT, AHEAD),
    "feL": (LEFT, AHEAD),
    "feB": (LEFT, BEHIND),
    "f": (RIGHT, AHEAD),
    "o": (RIGHT, BEHIND),
}
_MOUNTS = (("F", 1.0), ("B", -1.0))  # front mount +a*ph_block, back mount -a*ph_block
_SIDES = (("R", RIGHT), ("L", LEFT))


def _tg_point(roll: float, psi: str, pitch: float, zeta: str) -> tuple:
    """Terms of the vertical motion of a point of Tg at lateral ``psi``, longitudinal ``zeta``."""
    return (("y_Tg", 1.0, None), ("th_Tg", roll, psi), ("ph_Tg", pitch, zeta))


def _minus(terms: tuple) -> tuple:
    return tuple((dof, -sign, arm) for dof, sign, arm in terms)


def _springs() -> tuple[Square, ...]:
    """The springs of eq. (2), each its stiffness and its deflection."""
    springs = [Square("K_t", (("y_" + t, 1.0, None),)) for t in TYRES]  # tyres to ground
    for tyre in TYRES:  # suspension: Tg above the axle end minus the axle end
        axle, side = tyre[1], tyre[2]
        roll = RIGHT if side == "R" else LEFT
        tg = _tg_point(roll, "psi_t" + side, _AXLE_SIDE[axle], "zeta_t" + axle)
        springs.append(Square("K_S" + axle, tg + (("y_" + tyre, -1.0, None),)))
    for block in BLOCKS:  # four mounts per block: block point minus Tg point
        for mount, fore in _MOUNTS:
            for side, roll in _SIDES:
                point = (
                    ("y_" + block, 1.0, None),
                    ("th_" + block, roll, f"b_{block}{side}"),
                    ("ph_" + block, fore, f"a_{block}{mount}"),
                )
                tg = _tg_point(
                    roll, f"psi_{block}{side}", _BLOCK_SIDE[block], f"zeta_{block}{mount}"
                )
                springs.append(Square("K_" + block, point + _minus(tg)))
    for hopper in HOPPERS:
        roll, pitch = _HOPPER_SIGNS[hopper]
        tg = _tg_point(roll, "psi_" + hopper, pitch, "zeta_" + hopper)
        springs.append(Square("K_" + hopper, tg + (("y_" + hopper, -1.0, None),)))
    return tuple(springs)


def _riding(body: str) -> tuple[Square, Square]:
    """A block's inertia about the Tg axes, which rides on Tg."""
    return (
        Square("I_X" + body, (("th_Tg", 1.0, None),), body),
        Square("I_Z" + body, (("ph_Tg", 1.0, None),), body),
    )


def _motions(formulation: str) -> tuple[Square, ...]:
    """The kinetic energy of eq. (1), each mass or inertia with its velocity and body."""
    paper = formulation == "paper"
    own = [Square("m_t", (("y_" + t, 1.0, None),), t) for t in TYRES]
    own += [
        Square("m_Tg", (("y_Tg", 1.0, None),), "Tg"),
        Square("I_XTg", (("th_Tg", 1.0, None),), "Tg"),
        Square("I_ZTg", (("ph_Tg", 1.0, None),), "Tg"),
    ]
    for block in BLOCKS:
        hop = (("y_" + block, 1.0, None),)
        if paper:  # block hop relative to Tg
            hop += (("y_Tg", 1.0, None), ("ph_Tg", _BLOCK_SIDE[block], "zeta_" + block))
        own.append(Square("m_" + block, hop, block))
        own.append(Square("i_x" + block, (("th_" + block, 1.0, None),), block))
        own.append(Square("i_z" + block, (("ph_" + block, 1.0, None),), block))
        if paper:
            own += _riding(block)
    for hopper in HOPPERS:
        hop = (("y_" + hopper, 1.0, None),)
        if paper:
            roll, pitch = _HOPPER_SIGNS[hopper]
            hop += _tg_point(roll, "psi_" + hopper, pitch, "zeta_" + hopper)
        own.append(Square("m_" + hopper, hop, hopper))
        own += _riding(hopper)
    return tuple(own)


FORMS = Energies(
    kinetic={f: SquaredForms(_motions(f), DOF_NAMES, BODIES) for f in ("paper", "absolute")},
    potential=SquaredForms(_springs(), DOF_NAMES),
)


def potential_energy(q, p: Mapping):
    """Potential energy, eq. (2), in joules for displacements ``q`` (23,) in m and rad."""
    return FORMS.potential_energy(q, p)


def kinetic_terms(qd, p: Mapping, formulation: str):
    """Kinetic energy of each body (``BODIES`` order) in joules, eq. (1); ``qd`` (23,)."""
    return FORMS.kinetic_terms(qd, p, formulation)


# Body groups usable in share rules (``share:rear_tyres>=0.5``).
GROUPS = {
    "tyres": TYRES,
    "front_tyres": ("tFR", "tFL"),
    "rear_tyres": ("tMR", "tML", "tBR", "tBL"),
    "blocks": BLOCKS,
    "feet": ("feR", "feL", "feB"),
    "tanks": ("f", "o"),
}
# Near-degenerate clusters are named by axle group: left/right and middle/back tyre modes differ
# by < 0.5 %, so which single tyre leads such a mode is decided by rounding, not by physics.
LABEL_GROUPS = {
    "tFR": "front tyres", "tFL": "front tyres",
    "tMR": "rear tyres", "tML": "rear tyres", "tBR": "rear tyres", "tBL": "rear tyres",
}  # fmt: skip
# The paper's Table III inputs that set several parameters at once.
INPUTS = {
    "K_S": NamedInput(
        "K_S", "same", ("K_SM", "K_SB"), "rear suspension springs K_SM and K_SB tied, N/m"
    ),
    "zeta_fp": NamedInput(
        "zeta_fp",
        "shift",
        ("zeta_fp", "zeta_fpF", "zeta_fpB"),
        "front depot centre moved with both its mounts, m",
    ),
    "zeta_rp": NamedInput(
        "zeta_rp",
        "shift",
        ("zeta_rp", "zeta_rpF", "zeta_rpB"),
        "rear depot centre moved with both its mounts, m",
    ),
}
PRESETS = {
    "longitudinal": Preset(
        "longitudinal",
        "compliance:ph_Tg",
        "the paper's MLRF read physically: the mode that carries the largest part of the frame "
        "Tg's static pitch compliance, i.e. the resonance the firing moment on the frame excites "
        "most; decided in each design from its own modes (mixed where it holds half or less)",
    ),
    "longitudinal-mac": Preset(
        "longitudinal-mac",
        "mac:share:ph_Tg>=0.3",
        "jaxvib 0.2's default: the lowest nominal mode with >= 30 % of its kinetic energy in Tg "
        "pitch, followed into every other design by MAC tracking with a continuation fallback",
    ),
    "paper-number": Preset(
        "paper-number",
        "share:rear_tyres>=0.5",
        "the lowest mode with >= 50 % of its kinetic energy in the middle and back tyres: the "
        "rear wheel-hop cluster, whose 10.908 Hz matches the paper's 10.86 Hz; the frame does "
        "not move in it, so no layout variable moves it",
    ),
}

MODEL = Model(
    name="howitzer",
    dof_names=DOF_NAMES,
    dof_labels=DOF_LABELS,
    bodies=BODIES,
    body_labels=tuple(_BODY_TEXT[b] for b in BODIES),
    body_of_dof=BODY_OF_DOF,
    formulations=("paper", "absolute"),
    kinetic_terms=kinetic_terms,
    potential=potential_energy,
    reference_file="howitzer_appendix.toml",
    groups=GROUPS,
    label_groups=LABEL_GROUPS,
    inputs=INPUTS,
    presets=PRESETS,
    default_preset="longitudinal",  # argued in the README, "Which mode is the MLRF"
    default_formulation="absolute",
    diagonal_mass=("absolute",),  # generalised mass of the rigid bounce = total mass
    frame_bodies=("Tg",),
    default_study_file="howitzer_study.toml",
    reference_data={"table3": "howitzer_table3.toml"},
    # at the appendix design the paper-number mode (10.9080 Hz) has a neighbour 1.4e-4 apart
    # relative (10.9095 Hz), which makes C large for the springs that couple the pair (for
    # K_SB the relative FD error is 5.4e-5, 5.4e-7, 5.6e-9, 2.6e-9, 4.8e-8 at delta = 1e-3 ..
    # 1e-7, C ~ 54): 1e-5 keeps both errors below 1e-8 and the step (delta e f ~ 5e-5 Hz) far
    # inside the 1.5e-3 Hz gap, so the pair neither crosses nor switches within the stencil
    fd_rel_step=1e-5,
    forms=FORMS,
)
