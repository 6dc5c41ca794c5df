"""Energies as weighted squares of linear forms: E = sum_s w_s (c_s . q)^2 / 2.

A lumped model's energies have that shape: a spring's deflection and a body's absolute
velocity are linear combinations of the coordinates, with signed lever arms as coefficients,
and the weights are stiffnesses, masses and inertias. Written as one coefficient matrix C and
one product C q, an energy traces as a handful of array operations instead of one scalar
operation per term, so its Hessian (M, K, :mod:`jaxvib.core.assemble`) and every derivative
through it trace and compile in a fraction of the time. C does not depend on q, so the energy
is exactly quadratic and its Hessian is sum_s w_s c_s c_s^T.

The tables are plain tuples (no numpy or JAX at import): a model's names load without either.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property

# One coefficient of a form: (coordinate, sign, lever-arm parameter or None for 1).
Term = tuple[str, float, str | None]


@dataclass(frozen=True)
class Square:
    """One w (c . q)^2 / 2: ``weight`` names the parameter w, ``terms`` the coefficients of c,
    ``part`` what the energy belongs to (a body: :meth:`SquaredForms.by_part` sums per part)."""

    weight: str
    terms: tuple[Term, ...]
    part: str = ""


class WeightedSquares:
    """What every table of squares E = sum_s w_s (c_s . q)^2 / 2 answers, given its (C, w)
    for the parameters (``_coefficients_and_weights``) and each square's part
    (``_part_of_square``, ``n_parts``): the Hessian, the energies, their sum and their sum
    per part. :class:`SquaredForms` gathers C from lever-arm parameters; :class:`ComputedForms`
    takes C from a model's own function (a beam's shape functions)."""

    n_parts = 0
    _part_of_square = ()

    def _coefficients_and_weights(self, p: Mapping):
        raise NotImplementedError(f"{type(self).__name__} must give its (C, w)")

    def coefficients(self, p: Mapping):
        """C, (squares, coordinates): row s holds c_s for the parameters ``p``."""
        return self._coefficients_and_weights(p)[0]

    def hessian(self, p: Mapping):
        """The energy's Hessian, sum_s w_s c_s c_s^T, (coordinates, coordinates): exact, as the
        energy is quadratic. Written out, it is two small matrix products; differentiating the
        energy twice (jacfwd(jacfwd)) gives the same matrix to round-off (tests/test_model.py)
        but traces, compiles and runs several times slower. Symmetric bit for bit: the two
        triangles' products are rounded in different orders, and their mean is taken."""
        c, w = self._coefficients_and_weights(p)
        h = (c.T * w) @ c
        return 0.5 * (h + h.T)

    def energies(self, q, p: Mapping):
        """Each square's energy w_s (c_s . q)^2 / 2, (squares,)."""
        c, w = self._coefficients_and_weights(p)
        form = c @ q
        return 0.5 * w * form * form

    def total(self, q, p: Mapping):
        """The energy, sum over the squares."""
        import jax.numpy as jnp

        return jnp.sum(self.energies(q, p))

    def by_part(self, q, p: Mapping):
        """The energy of each part, (parts,) in ``parts`` order."""
        import jax.numpy as jnp

        energies = self.energies(q, p)
        # added square by square in a fixed order (a product with a 0/1 matrix would not be)
        part = jnp.asarray(self._part_of_square, dtype=jnp.int32)
        return jnp.zeros(self.n_parts, energies.dtype).at[part].add(energies)


class ComputedForms(WeightedSquares):
    """Squares whose coefficients a model computes itself: ``build(p) -> (C, w)`` (JAX
    arrays, (squares, coordinates) and (squares,)), ``part_of_square`` (ints, one per square)
    into ``n_parts`` parts. For energies whose coefficients are no single lever-arm parameter:
    a beam's shape functions at a station, its curvature at a quadrature point. The energy is
    still exactly quadratic in q, so its Hessian is written out as for :class:`SquaredForms`."""

    def __init__(self, build, part_of_square=(), n_parts: int = 0):
        self._build = build
        self._part_of_square = tuple(int(g) for g in part_of_square)
        self.n_parts = int(n_parts)
        if any(not 0 <= g < self.n_parts for g in self._part_of_square):
            raise ValueError(f"a square's part is outside 0..{self.n_parts - 1}")

    def _coefficients_and_weights(self, p: Mapping):
        c, w = self._build(p)
        if self.n_parts and c.shape[0] != len(self._part_of_square):
            raise ValueError(f"{c.shape[0]} squares but {len(self._part_of_square)} parts")
        return c, w


class SquaredForms(WeightedSquares):
    """The squares of one energy over the coordinates ``coordinates``, summed per ``parts``."""

    def __init__(self, squares: Sequence[Square], coordinates: Sequence[str], parts=()):
        column = {name: j for j, name in enumerate(coordinates)}
        for s in squares:
            for c, sign, _ in s.terms:
                if c not in column or sign not in (-1.0, 1.0):
                    raise ValueError(
                        f"square of {s.weight!r}: a term needs a known coordinate and a sign "
                        f"of +1 or -1 (lever arms are parameters); got ({c!r}, {sign!r})"
                    )
            coordinates_read = [c for c, _, _ in s.terms]
            if len(set(coordinates_read)) < len(coordinates_read):
                raise ValueError(f"square of {s.weight!r} lists a coordinate twice: {s.terms}")
            if parts and s.part not in parts:
                raise ValueError(f"square of {s.weight!r}: part {s.part!r} is not in {parts}")
        read = {s.weight for s in squares} | {a for s in squares for *_, a in s.terms if a}
        self.parameters = tuple(sorted(read))  # what the energy reads from p
        # slots of the vector v = (0, 1, parameters...) C and w are read from
        slot = {name: k + 2 for k, name in enumerate(self.parameters)}
        self.n_coordinates = len(coordinates)
        self.n_squares = len(squares)
        self.weights = tuple(s.weight for s in squares)  # each square's weight parameter
        # (slot, square, coordinate, sign) of every coefficient; (slot, square) of every weight
        self._entries = tuple(
            (1 if a is None else slot[a], i, column[c], float(sign))
            for i, s in enumerate(squares)
            for c, sign, a in s.terms
        )
        self._weights = tuple((slot[s.weight], i) for i, s in enumerate(squares))
        part = {name: g for g, name in enumerate(parts)}
        self.n_parts = len(parts)
        self._parts = tuple((part[s.part], i) for i, s in enumerate(squares)) if parts else ()
        self._part_of_square = tuple(g for g, _ in self._parts)

    @cached_property
    def _indices(self):
        """(slot (squares, coordinates) int32, sign (squares, coordinates) int8, weight slot
        (squares,) int32): C = sign * v[slot] and w = v[weight slot]
        for v = (0, 1, parameters...); an entry no term sets reads slot 0, the 0."""
        import numpy as np

        slot = np.zeros((self.n_squares, self.n_coordinates), dtype=np.int32)
        sign = np.zeros((self.n_squares, self.n_coordinates), dtype=np.int8)
        for k, i, j, s in self._entries:
            slot[i, j], sign[i, j] = k, int(s)
        weight = np.array([k for k, _ in self._weights], dtype=np.int32)
        return slot, sign, weight

    @cached_property
    def _products(self):
        """The Hessian's upper triangle as products of the vector v (see :meth:`_indices`):
        (flat index i n + j, sign, weight slot, slot of c_si, slot of c_sj) of every
        w_s c_si c_sj with i <= j of a square's own coordinates, sorted by flat index."""
        import numpy as np

        n, weight = self.n_coordinates, dict((i, k) for k, i in self._weights)
        terms: dict[int, list] = {}
        for k, i, j, sign in self._entries:
            terms.setdefault(i, []).append((j, sign, k))
        rows = sorted(
            (a * n + b, sa * sb, weight[i], ka, kb)
            for i, read in terms.items()
            for a, sa, ka in read
            for b, sb, kb in read
            if a <= b
        )
        flat, sign, w, first, second = (np.array(column) for column in zip(*rows, strict=True))
        return flat.astype(np.int32), sign, w.astype(np.int32), first, second

    def hessian(self, p: Mapping):
        """sum_s w_s c_s c_s^T, summed over each square's own coordinates only: a square reads
        one to six of them, so the product C^T W C of :class:`WeightedSquares` would be mostly
        zeros (for the howitzer 29 squares of 23 coordinates, four each on average; it took
        twice as long, experiments/perf/sparse_hessian.py). Each product of the upper
        triangle is summed into its entry (a scatter-add in a fixed order, as the gradient of
        the gathers of :meth:`_coefficients_and_weights` is) and mirrored, so the matrix is
        symmetric bit for bit; it equals the dense product to round-off (tests/test_model.py)."""
        import jax.numpy as jnp

        n = self.n_coordinates
        v = self._parameter_vector(p)
        flat, sign, w, first, second = self._products
        terms = jnp.asarray(sign, v.dtype) * v[w] * v[first] * v[second]
        upper = jnp.zeros(n * n, v.dtype).at[flat].add(terms).reshape(n, n)
        return jnp.triu(upper) + jnp.triu(upper, 1).T

    def _coefficients_and_weights(self, p: Mapping):
        """(C, w) for the parameters ``p``.

        Both are gathered from one vector of the parameters, so every entry is a parameter
        times a sign, exactly, and the gradient sums back into each parameter in a fixed
        order (a product with constant 0/1 tensors would sum in an order the matrix-product
        kernel picks by the batch's size, and rows would depend on the batch they are
        evaluated in). The vector passes an optimization barrier, because XLA otherwise
        rewrites what is read from a concatenation into one operation per parameter: a long
        chain of small operations, slower to compile and to run."""
        import jax.numpy as jnp  # traced by JAX; the tables load without it

        v = self._parameter_vector(p)
        slot, sign, weight = self._indices
        return jnp.asarray(sign).astype(v.dtype) * v[slot], v[weight]

    def _parameter_vector(self, p: Mapping):
        """v = (0, 1, parameters...), behind the barrier :meth:`_coefficients_and_weights`
        explains."""
        import jax
        import jax.numpy as jnp

        dtype = jnp.result_type(float)
        values = [jnp.asarray(p[name], dtype) for name in self.parameters]
        return jax.lax.optimization_barrier(
            jnp.stack([jnp.zeros((), dtype), jnp.ones((), dtype), *values])
        )


@dataclass(frozen=True)
class Energies:
    """A model's two energies as squares: ``kinetic`` per formulation (its parts the model's
    bodies), ``potential`` one. :meth:`kinetic_terms` and :meth:`potential_energy` are the
    model's ``kinetic_terms`` and ``potential``."""

    kinetic: Mapping[str, WeightedSquares]
    potential: WeightedSquares

    def kinetic_terms(self, qd, p: Mapping, formulation: str):
        return self.kinetic[formulation].by_part(qd, p)

    def potential_energy(self, q, p: Mapping):
        return self.potential.total(q, p)
