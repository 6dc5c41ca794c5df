"""An independent construction of the howitzer's M and K, written straight from docs/model.md.

Nothing here uses jaxvib's energy code: each spring contributes k a a^T, where a is the row of
coefficients of its deflection in the 23 coordinates; each kinetic term m (c . qd)^2 / 2
contributes m c c^T. Plain numpy, plain loops, one term per energy term of the model.
"""

from __future__ import annotations

import numpy as np

DOFS = [
    "y_tFR", "y_tFL", "y_tMR", "y_tML", "y_tBR", "y_tBL",
    "y_Tg", "th_Tg", "ph_Tg", "y_dv", "th_dv", "ph_dv", "y_fp", "th_fp", "ph_fp",
    "y_rp", "th_rp", "ph_rp", "y_feR", "y_feL", "y_feB", "y_f", "y_o",
]  # fmt: skip
IX = {d: i for i, d in enumerate(DOFS)}


def _vec(**coef):
    a = np.zeros(len(DOFS))
    for name, value in coef.items():
        a[IX[name]] += value
    return a


def stiffness(p) -> np.ndarray:
    k = np.zeros((23, 23))

    def spring(stiff, a):
        k[:] += stiff * np.outer(a, a)

    for t in ("tFR", "tFL", "tMR", "tML", "tBR", "tBL"):
        spring(p["K_t"], _vec(**{"y_" + t: 1.0}))
    # suspension: y_Tg - y_t + s_psi psi th_Tg + a_zeta zeta ph_Tg
    for axle, a_zeta in (("F", 1.0), ("M", 1.0), ("B", -1.0)):
        for side, s_psi in (("R", -1.0), ("L", 1.0)):
            a = _vec(y_Tg=1.0)
            a[IX[f"y_t{axle}{side}"]] -= 1.0
            a[IX["th_Tg"]] += s_psi * p["psi_t" + side]
            a[IX["ph_Tg"]] += a_zeta * p["zeta_t" + axle]
            spring(p["K_S" + axle], a)
    # block mounts: y_B + s b th_B + l a ph_B - y_Tg - s psi th_Tg - Bz zeta ph_Tg
    for blk, bz in (("dv", 1.0), ("fp", 1.0), ("rp", -1.0)):
        for mount, l_a in (("F", 1.0), ("B", -1.0)):
            for side, s in (("R", -1.0), ("L", 1.0)):
                a = np.zeros(23)
                a[IX["y_" + blk]] = 1.0
                a[IX["th_" + blk]] = s * p[f"b_{blk}{side}"]
                a[IX["ph_" + blk]] = l_a * p[f"a_{blk}{mount}"]
                a[IX["y_Tg"]] = -1.0
                a[IX["th_Tg"]] = -s * p[f"psi_{blk}{side}"]
                a[IX["ph_Tg"]] = -bz * p[f"zeta_{blk}{mount}"]
                spring(p["K_" + blk], a)
    # hop-only blocks: y_Tg - y_H + H_psi psi th_Tg + H_zeta zeta ph_Tg
    signs = {"feR": (-1, 1), "feL": (1, 1), "feB": (1, -1), "f": (-1, 1), "o": (-1, -1)}
    for h, (sp, sz) in signs.items():
        a = _vec(y_Tg=1.0)
        a[IX["y_" + h]] -= 1.0
        a[IX["th_Tg"]] += sp * p["psi_" + h]
        a[IX["ph_Tg"]] += sz * p["zeta_" + h]
        spring(p["K_" + h], a)
    return k


def mass(p, formulation: str) -> np.ndarray:
    hoppers = {"feR": (-1, 1), "feL": (1, 1), "feB": (1, -1), "f": (-1, 1), "o": (-1, -1)}
    if formulation == "absolute":
        diag = [p["m_t"]] * 6 + [
            p["m_Tg"],
            p["I_XTg"] + sum(p["I_X" + h] for h in hoppers),
            p["I_ZTg"] + sum(p["I_Z" + h] for h in hoppers),
            p["m_dv"], p["i_xdv"], p["i_zdv"],
            p["m_fp"], p["i_xfp"], p["i_zfp"],
            p["m_rp"], p["i_xrp"], p["i_zrp"],
            p["m_feR"], p["m_feL"], p["m_feB"], p["m_f"], p["m_o"],
        ]  # fmt: skip
        return np.diag(diag)
    m = np.zeros((23, 23))

    def term(value, c):
        m[:] += value * np.outer(c, c)

    for t in ("tFR", "tFL", "tMR", "tML", "tBR", "tBL"):
        term(p["m_t"], _vec(**{"y_" + t: 1.0}))
    for h, (sp, sz) in hoppers.items():
        c = _vec(y_Tg=1.0)
        c[IX["y_" + h]] += 1.0
        c[IX["th_Tg"]] += sp * p["psi_" + h]
        c[IX["ph_Tg"]] += sz * p["zeta_" + h]
        term(p["m_" + h], c)
    term(p["m_Tg"], _vec(y_Tg=1.0))
    term(p["I_XTg"], _vec(th_Tg=1.0))
    term(p["I_ZTg"], _vec(ph_Tg=1.0))
    for blk, bz in (("dv", 1.0), ("fp", 1.0), ("rp", -1.0)):
        c = _vec(y_Tg=1.0)
        c[IX["y_" + blk]] += 1.0
        c[IX["ph_Tg"]] += bz * p["zeta_" + blk]
        term(p["m_" + blk], c)
        term(p["i_x" + blk], _vec(**{"th_" + blk: 1.0}))
        term(p["i_z" + blk], _vec(**{"ph_" + blk: 1.0}))
    for h in ("f", "o", "feR", "feL", "feB", "dv", "fp", "rp"):
        term(p["I_X" + h], _vec(th_Tg=1.0))
        term(p["I_Z" + h], _vec(ph_Tg=1.0))
    return m


def frequencies(p, formulation) -> np.ndarray:
    """All natural frequencies (Hz, ascending) by scipy from this independent construction."""
    import scipy.linalg as sla

    w = sla.eigh(stiffness(p), mass(p, formulation), eigvals_only=True)
    return np.sqrt(np.abs(w)) * np.sign(w) / (2 * np.pi)


def roundoff_hz(p, formulation, f_hz: float) -> float:
    """Round-off of one computed frequency: eps * lambda_max in the eigenvalue (backward
    stability of the symmetric solve), in Hz via d f = d lambda / (8 pi^2 f)."""
    lam_max = (2 * np.pi * frequencies(p, formulation)[-1]) ** 2
    return 4 * len(DOFS) * np.finfo(float).eps * lam_max / (8 * np.pi**2 * abs(f_hz))


def halfcar_matrices(p) -> tuple[np.ndarray, np.ndarray]:
    """The half-car's M and K written directly from its energies (jaxvib.models.halfcar's
    docstring): each spring k a a^T with a its deflection's coefficients in (y_b, ph_b, y_wf,
    y_wr)."""
    m = np.diag([p["m_b"], p["I_b"], p["m_wf"], p["m_wr"]])
    k = np.zeros((4, 4))
    for stiff, a in (
        (p["k_f"], [1.0, p["a"], -1.0, 0.0]),
        (p["k_r"], [1.0, -p["b"], 0.0, -1.0]),
        (p["k_tf"], [0.0, 0.0, 1.0, 0.0]),
        (p["k_tr"], [0.0, 0.0, 0.0, 1.0]),
    ):
        a = np.asarray(a)
        k += stiff * np.outer(a, a)
    return m, k
