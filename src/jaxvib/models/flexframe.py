"""The howitzer with a flexible frame: Tg as an Euler-Bernoulli beam in vertical bending.

The rigid model (:mod:`jaxvib.models.howitzer`) is kept whole except its frame with the gun,
Tg, which becomes a beam of ``n`` Hermite-cubic finite elements along the longitudinal axis,
from ``zeta_Trear`` behind Tg's centre of gravity to ``zeta_Tfront`` ahead of it, with a node
at the centre. Every mounted block, foot, tank, suspension and tyre acts on the beam at its own
station through the element shape functions (docs/model.md, "The flexible frame").

Coordinates: the rigid model's ``y_Tg`` and ``ph_Tg`` are the deflection and slope of the
beam's centre node, and the other nodes carry their deflection ``u_Tg<k>`` and slope
``v_Tg<k>`` RELATIVE to that rigid line (node k from the rear end, 0..n): a node's absolute
deflection is y_Tg + x_k ph_Tg + u_Tg<k>, its slope ph_Tg + v_Tg<k>. The same space as the
nodal one (an invertible change of coordinates), but with the rigid motion named: the rigid
model is this one with every u, v held at 0, ``compliance:ph_Tg`` (the MLRF) is the pitch
compliance to a moment at Tg's centre as before, and ``compliance:u_Tg<n>`` the bending
compliance of the front end to a force there balanced at the centre. Roll ``th_Tg`` stays rigid
(no torsion) and there is no lateral bending: the rigid model has no lateral coordinate, and
the measured resonance to meet is vertical bending.

Mass: two rails of ``mu_Tg`` kg/m over the beam's length plus the rest of Tg's mass lumped at
the station that keeps the centre of gravity, with the rotary inertia that makes the pitch
inertia Tg's (:func:`frame_mass`). Only the ``absolute`` formulation (every coordinate
absolute, as eq. (2) measures the springs).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from jaxvib.models import howitzer as rigid
from jaxvib.models.base import Model, Preset
from jaxvib.models.forms import ComputedForms, Energies

DEFAULT_ELEMENTS = 4  # 31 DOF; the bending family 1 % above n = 32 (experiments/flexframe)
# elements behind Tg's centre: its share of the nominal frame length (3.2 m of 8.5 m), so the
# two parts' elements are about equally long
REAR_FRACTION = 3.2 / 8.5
# Gauss-Legendre points and weights on [0, 1]: 2 points integrate the squared curvature (a
# linear function) exactly, 4 the squared deflection (degree 6) exactly, so K and M are the
# consistent element matrices (tests/test_flexframe.py holds them to the closed forms)
GAUSS_2 = ((0.2113248654051871, 0.5), (0.7886751345948129, 0.5))
GAUSS_4 = (
    (0.0694318442029737, 0.1739274225687269), (0.3300094782075719, 0.3260725774312731),
    (0.6699905217924281, 0.3260725774312731), (0.9305681557970263, 0.1739274225687269),
)  # fmt: skip


def rear_elements(n: int) -> int:
    """How many of the ``n`` elements lie behind Tg's centre (at least one on each side)."""
    if n < 2:
        raise ValueError(f"flexframe needs at least 2 elements (one each side); got n={n}")
    return min(n - 1, max(1, round(n * REAR_FRACTION)))


@dataclass(frozen=True)
class Layout:
    """Where each coordinate of an ``n``-element flexible frame model sits."""

    n: int

    @property
    def centre(self) -> int:
        return rear_elements(self.n)  # the node at Tg's centre of gravity

    @property
    def dof_names(self) -> tuple[str, ...]:
        elastic = tuple(
            f"{c}_Tg{k}" for k in range(self.n + 1) if k != self.centre for c in ("u", "v")
        )
        return rigid.DOF_NAMES[:9] + elastic + rigid.DOF_NAMES[9:]

    @property
    def elastic(self) -> slice:
        """The columns of the relative nodal coordinates (after y_Tg, th_Tg, ph_Tg)."""
        return slice(9, 9 + 2 * self.n)

    @property
    def kept(self) -> tuple[int, ...]:
        """Entries of a nodal vector (w0, t0, w1, t1, ...) that are elastic coordinates."""
        c = self.centre
        return tuple(i for i in range(2 * self.n + 2) if i not in (2 * c, 2 * c + 1))


def hermite(xi, h):
    """The four cubic Hermite shape functions of an element of length ``h`` at ``xi`` in
    [0, 1], for the end values (w_a, t_a, w_b, t_b): (N, dN/dx, d2N/dx2), each (4,)."""
    import jax.numpy as jnp

    n = (1 - 3 * xi**2 + 2 * xi**3, h * (xi - 2 * xi**2 + xi**3),
         3 * xi**2 - 2 * xi**3, h * (xi**3 - xi**2))  # fmt: skip
    dn = ((6 * xi**2 - 6 * xi) / h, 1 - 4 * xi + 3 * xi**2,
          (6 * xi - 6 * xi**2) / h, 3 * xi**2 - 2 * xi)  # fmt: skip
    ddn = ((12 * xi - 6) / h**2, (6 * xi - 4) / h, (6 - 12 * xi) / h**2, (6 * xi - 2) / h)
    n, dn, ddn = (jnp.stack(jnp.broadcast_arrays(*f, xi, h)[:4]) for f in (n, dn, ddn))
    return n, dn, ddn


def nodes(layout: Layout, p: Mapping):
    """Node stations (n + 1,), m, signed (ahead of Tg's centre positive), rear end first."""
    import jax.numpy as jnp

    c, n = layout.centre, layout.n
    rear = jnp.linspace(-1.0, 0.0, c + 1) * p["zeta_Trear"]
    front = jnp.linspace(0.0, 1.0, n - c + 1)[1:] * p["zeta_Tfront"]
    return jnp.concatenate([rear, front])


def interpolation(x, xs):
    """(deflection, slope) rows (k, 2n + 2) over the nodal vector at the stations ``x`` (k,);
    NaN where a station lies off the beam (a block mounted past the frame's end is no design)."""
    import jax.numpy as jnp

    n = xs.shape[0] - 1
    e = jnp.clip(jnp.sum(x[:, None] >= xs[None, 1:n], axis=1), 0, n - 1)  # element holding x
    h = xs[e + 1] - xs[e]
    value, slope, _ = hermite((x - xs[e]) / h, h)  # (4, k) each
    on = ((x >= xs[0]) & (x <= xs[n]))[:, None]
    stations = jnp.arange(x.shape[0])[:, None]
    where = (stations, 2 * e[:, None] + jnp.arange(4)[None, :])
    zero = jnp.zeros((x.shape[0], 2 * n + 2))
    return (jnp.where(on, zero.at[where].set(value.T), jnp.nan),
            jnp.where(on, zero.at[where].set(slope.T), jnp.nan))  # fmt: skip


def beam_rows(xs, stiffness, mass_per_length):
    """The beam's own squares over the nodal vector: (curvature rows (2n, 2n + 2) with weights
    EI h w_g, deflection rows (4n, 2n + 2) with weights mu h w_g), one per Gauss point, so that
    V = sum w (row . q)^2 / 2 = int EI w''^2 / 2 dx and T likewise int mu w'^2 / 2 dx, exactly."""
    import jax.numpy as jnp

    n = xs.shape[0] - 1
    h = (xs[1:] - xs[:-1])[:, None]  # (n, 1)
    element = jnp.arange(n)[:, None, None]
    out = []
    for rule, which, weight in ((GAUSS_2, 2, stiffness), (GAUSS_4, 0, mass_per_length)):
        xi = jnp.asarray([r[0] for r in rule])[None, :]
        values = jnp.moveaxis(hermite(xi, h)[which], 0, -1)  # (n, points, 4)
        where = (element, jnp.arange(len(rule))[None, :, None],
                 2 * element + jnp.arange(4)[None, None, :])  # fmt: skip
        rows = jnp.zeros((n, len(rule), 2 * n + 2)).at[where].set(values)
        w = weight * h * jnp.asarray([r[1] for r in rule])[None, :]
        out += [rows.reshape(n * len(rule), 2 * n + 2), w.reshape(-1)]
    return tuple(out)


def beam_matrices(xs, stiffness, mass_per_length):
    """(M, K) of the free beam over the nodal vector (w0, t0, w1, t1, ...), from the squares
    of :func:`beam_rows` (the beam alone: the closed-form checks use it)."""
    bend, k_w, move, m_w = beam_rows(xs, stiffness, mass_per_length)
    return (move.T * m_w) @ move, (bend.T * k_w) @ bend


def frame_mass(p: Mapping):
    """(rail mass kg, lumped mass kg, its station m, its rotary inertia kg m^2).

    The rails (``mu_Tg`` over the length L) have their centre at c = (zeta_Tfront -
    zeta_Trear) / 2; the lumped rest m_g = m_Tg - mu L sits at x_g = -mu L c / m_g, so the
    centre of gravity stays at 0, and carries J = I_ZTg - mu L (L^2/12 + c^2) - m_g x_g^2, so
    the pitch inertia stays Tg's. A design whose rails outweigh Tg (m_g <= 0) or out-inertia it
    (J < 0) has no such frame: NaN, which the solve flags (status not ok)."""
    import jax.numpy as jnp

    length = p["zeta_Tfront"] + p["zeta_Trear"]
    c = 0.5 * (p["zeta_Tfront"] - p["zeta_Trear"])
    rails = p["mu_Tg"] * length
    lumped = p["m_Tg"] - rails
    x_g = -rails * c / lumped
    j = p["I_ZTg"] - rails * (length**2 / 12 + c**2) - lumped * x_g**2
    ok = (lumped > 0) & (j >= 0)
    nan = jnp.nan
    return rails, jnp.where(ok, lumped, nan), jnp.where(ok, x_g, nan), jnp.where(ok, j, nan)


class _Table:
    """The squares of one energy, written term by term and built in three array operations:
    each square's weight, its terms on single coordinates (a coefficient each), and the
    frame's deflection or slope at a station (through the shape functions, on the rigid line
    plus the relative nodes) entering it with a sign."""

    def __init__(self, layout: Layout, p: Mapping):
        self.layout, self.p = layout, p
        self.column = {name: j for j, name in enumerate(layout.dof_names)}
        self.weights, self.terms, self.points, self.slopes = [], [], [], []

    def square(self, weight, *terms):
        """A new square: ``weight``, then (coordinate, coefficient) terms."""
        self.weights.append(weight)
        self.terms += [(len(self.weights) - 1, self.column[d], c) for d, c in terms]

    def point(self, x, lateral=0.0, sign=-1.0):
        """The current square's frame point at station ``x`` (signed), lateral offset
        ``lateral`` (signed, left positive), entering with ``sign``."""
        self.points.append((len(self.weights) - 1, x, lateral, sign))

    def slope(self, x, sign=1.0):
        self.slopes.append((len(self.weights) - 1, x, sign))

    def build(self, extra_rows=None, extra_weights=None):
        """(C, w), ``extra_rows`` over the relative nodal coordinates appended (the beam's)."""
        import jax.numpy as jnp

        lay, col = self.layout, self.column
        xs = nodes(lay, self.p)
        kept = jnp.asarray(lay.kept)
        c = jnp.zeros((len(self.weights), len(col)))
        rows, cols, coef = zip(*self.terms, strict=True)
        c = c.at[jnp.asarray(rows), jnp.asarray(cols)].add(jnp.stack(
            [jnp.asarray(v, dtype=float) for v in coef]))  # fmt: skip
        for entries, deflection in ((self.points, True), (self.slopes, False)):
            if not entries:
                continue
            square = jnp.asarray([e[0] for e in entries])
            x = jnp.stack([jnp.asarray(e[1], dtype=float) for e in entries])
            sign = jnp.asarray([e[-1] for e in entries])[:, None]
            value, slope = interpolation(x, xs)
            rigid_part = jnp.zeros((len(entries), len(col))).at[:, col["ph_Tg"]].set(
                x if deflection else 1.0)  # fmt: skip
            if deflection:
                lateral = jnp.stack([jnp.asarray(e[2], dtype=float) for e in entries])
                rigid_part = rigid_part.at[:, col["y_Tg"]].set(1.0).at[:, col["th_Tg"]].set(lateral)
            nodal = value if deflection else slope
            rows = rigid_part.at[:, lay.elastic].set(nodal[:, kept])
            c = c.at[square].add(sign * rows)
        w = jnp.stack([jnp.asarray(v, dtype=float) for v in self.weights])
        if extra_rows is None:
            return c, w
        extra = jnp.zeros((extra_rows.shape[0], len(col))).at[:, lay.elastic].set(
            extra_rows[:, kept])  # fmt: skip
        return jnp.concatenate([c, extra]), jnp.concatenate([w, extra_weights])


def _frame_point(t: _Table, roll: float, psi: str, pitch: float, zeta: str, sign=-1.0):
    t.point(pitch * t.p[zeta], roll * t.p[psi], sign)


def _springs(layout: Layout, p: Mapping):
    """(C, w) of eq. (2) with the frame's points on the beam, then the beam's bending (the
    sign of a row is immaterial to its square: every row is own motion minus frame's)."""
    t = _Table(layout, p)
    for tyre in rigid.TYRES:
        t.square(p["K_t"], ("y_" + tyre, 1.0))
    for tyre in rigid.TYRES:  # suspension: the axle end minus the frame above it
        axle, side = tyre[1], tyre[2]
        roll = rigid.RIGHT if side == "R" else rigid.LEFT
        t.square(p["K_S" + axle], ("y_" + tyre, 1.0))
        _frame_point(t, roll, "psi_t" + side, rigid._AXLE_SIDE[axle], "zeta_t" + axle)
    for block in rigid.BLOCKS:  # four mounts per block: block point minus frame point
        for mount, fore in rigid._MOUNTS:
            for side, roll in rigid._SIDES:
                t.square(p["K_" + block], ("y_" + block, 1.0),
                         ("th_" + block, roll * p[f"b_{block}{side}"]),
                         ("ph_" + block, fore * p[f"a_{block}{mount}"]))  # fmt: skip
                _frame_point(t, roll, f"psi_{block}{side}", rigid._BLOCK_SIDE[block],
                             f"zeta_{block}{mount}")  # fmt: skip
    for hopper in rigid.HOPPERS:
        roll, pitch = rigid._HOPPER_SIGNS[hopper]
        t.square(p["K_" + hopper], ("y_" + hopper, 1.0))
        _frame_point(t, roll, "psi_" + hopper, pitch, "zeta_" + hopper)
    bend, k_w, _, _ = beam_rows(nodes(layout, p), p["EI_Tg"], 0.0)  # no rigid-line part
    return t.build(bend, k_w)


def _motions(layout: Layout, p: Mapping):
    """(C, w) of the kinetic energy, in :func:`kinetic_parts` order."""
    t = _Table(layout, p)
    for tyre in rigid.TYRES:
        t.square(p["m_t"], ("y_" + tyre, 1.0))
    xs = nodes(layout, p)
    _, _, _, m_w = beam_rows(xs, 0.0, p["mu_Tg"])
    h = xs[1:] - xs[:-1]
    for e in range(layout.n):  # the rails: each Gauss point's absolute deflection
        for g, (xi, _) in enumerate(GAUSS_4):
            t.square(m_w[4 * e + g])
            t.point(xs[e] + xi * h[e], sign=1.0)
    _, lumped, x_g, j = frame_mass(p)
    t.square(lumped)
    t.point(x_g, sign=1.0)
    t.square(j)
    t.slope(x_g)
    t.square(p["I_XTg"], ("th_Tg", 1.0))
    for block in rigid.BLOCKS:
        for dof, inertia in (("y_", "m_"), ("th_", "i_x"), ("ph_", "i_z")):
            t.square(p[inertia + block], (dof + block, 1.0))
    for hopper in rigid.HOPPERS:  # hop-only bodies turn with the frame at their station
        t.square(p["m_" + hopper], ("y_" + hopper, 1.0))
        t.square(p["I_X" + hopper], ("th_Tg", 1.0))
        t.square(p["I_Z" + hopper])
        t.slope(rigid._HOPPER_SIGNS[hopper][1] * p["zeta_" + hopper])
    return t.build()


def kinetic_parts(layout: Layout) -> tuple[str, ...]:
    """The body of each kinetic square, in :func:`_motions` order."""
    frame = ("Tg",) * (4 * layout.n + 3)
    blocks = tuple(b for b in rigid.BLOCKS for _ in range(3))
    hoppers = tuple(h for h in rigid.HOPPERS for _ in range(3))
    return rigid.TYRES + frame + blocks + hoppers


def _dof_label(name: str) -> str:
    if name[:4] in ("u_Tg", "v_Tg"):
        what = "deflection" if name[0] == "u" else "slope"
        return f"frame bending (node {name[4:]} {what})"
    return rigid.DOF_LABELS[rigid.DOF_NAMES.index(name)]


def flexframe_model(n: int = DEFAULT_ELEMENTS) -> Model:
    """The flexible-frame howitzer with ``n`` beam elements (23 + 2 n DOF)."""
    layout = Layout(n)
    names = layout.dof_names
    parts = kinetic_parts(layout)
    forms = Energies(
        kinetic={"absolute": ComputedForms(
            lambda p: _motions(layout, p), [rigid.BODIES.index(b) for b in parts],
            len(rigid.BODIES))},
        potential=ComputedForms(lambda p: _springs(layout, p)),
    )  # fmt: skip
    front = f"u_Tg{n}"
    presets = {
        **{k: rigid.PRESETS[k] for k in ("longitudinal", "longitudinal-mac", "paper-number")},
        "frame-bending": Preset(
            "frame-bending",
            # @0: a bending mode's kinetic energy is spread over every node of the beam, so
            # the share in the one deflection DOF says nothing of whether it bends; the lead
            # over the runner-up still flags ties
            f"compliance:{front}@0",
            "the mode carrying the largest part of the frame's bending compliance: the front "
            "end's deflection off Tg's rigid line under a force there balanced at Tg's centre "
            "(the first frame-bending family, the paper's measured 4.45 Hz); mixed unless it "
            "leads its runner-up, with no minimum energy share in that one DOF",
        ),
    }
    return Model(
        name="flexframe" if n == DEFAULT_ELEMENTS else f"flexframe{n}",
        dof_names=names,
        dof_labels=tuple(_dof_label(d) for d in names),
        bodies=rigid.BODIES,
        body_labels=rigid.MODEL.body_labels,
        body_of_dof=tuple(
            "Tg" if d[:4] in ("u_Tg", "v_Tg") else d.split("_", 1)[1] for d in names
        ),  # fmt: skip
        formulations=("absolute",),
        kinetic_terms=forms.kinetic_terms,
        potential=forms.potential_energy,
        reference_file="flexframe.toml",
        base_reference_file=rigid.MODEL.reference_file,
        groups=rigid.GROUPS,
        label_groups=rigid.LABEL_GROUPS,
        inputs=rigid.INPUTS,
        presets=presets,
        default_preset="longitudinal",
        default_formulation="absolute",
        frame_bodies=("Tg",),
        default_study_file="flexframe_study.toml" if n == DEFAULT_ELEMENTS else "",
        fd_rel_step=rigid.MODEL.fd_rel_step,
        forms=forms,
    )


MODEL = flexframe_model()
