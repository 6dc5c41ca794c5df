"""Compiled batch functions split over this process's devices (one CPU device per core,
see :mod:`jaxvib`): ``Mapped(one, in_axes)``."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from jaxvib.evaluate.programs import Program, part_key


class Mapped:
    """``jit(vmap(one))`` over a batch, split over this process's devices where it can be.

    With several local devices (one CPU device per core, see :mod:`jaxvib`) a batch whose
    length they divide runs as a ``shard_map``: each device evaluates its slice, so one call
    keeps every core busy. Rows do not depend on the batch they are evaluated in (the
    chunk-size and executor tests hold it), so splitting changes no bit.
    """

    def __init__(self, one, in_axes, key: str | None = None):
        """``key`` names what ``one`` closes over (see :class:`~jaxvib.evaluate.programs.Program`;
        None: its traced programs are not stored)."""
        self._plain = Program(jax.jit(jax.vmap(one, in_axes=in_axes)), part_key(key, "plain"))
        devices = jax.local_devices()
        self.devices = len(devices)
        self._split = self._replicated = self._rows = None
        if self.devices > 1:
            mesh = Mesh(np.asarray(devices), ("d",))
            self._replicated = NamedSharding(mesh, PartitionSpec())
            self._rows = NamedSharding(mesh, PartitionSpec("d"))
            specs = tuple(PartitionSpec() if a is None else PartitionSpec("d") for a in in_axes)
            split = jax.jit(
                jax.shard_map(
                    jax.vmap(one, in_axes=in_axes),
                    mesh=mesh,
                    in_specs=specs,
                    out_specs=PartitionSpec("d"),
                    check_vma=False,  # each device's slice is independent: nothing to check
                )
            )
            ins = tuple(self._replicated if a is None else self._rows for a in in_axes)
            variant = part_key(key, f"split over {self.devices}")
            self._split = Program(split, variant, (ins, self._rows))

    def __call__(self, *args):
        n = len(jax.tree_util.tree_leaves(args[0])[0])
        if self._split is not None and n % self.devices == 0:
            return self._split(*args)
        return self._plain(*args)

    def plain(self, *args):
        """The plain ``jit(vmap)`` on one device (the split's reference)."""
        return self._plain(*args)

    @property
    def split(self) -> bool:
        """Whether a batch the devices divide runs split over them."""
        return self._split is not None

    def compilations(self) -> int:
        return self._plain.compilations() + (self._split.compilations() if self._split else 0)

    def shared(self, p):
        """``p`` (an unbatched argument) placed on every device once per call, not once per
        piece: every parameter is a scalar of its own, so placing them is a transfer each."""
        return jax.device_put(p, self._replicated)  # one device: its default placement

    def placed(self, a: np.ndarray, n: int):
        """A batched argument of ``n`` rows placed as a split call's own outputs are, so a
        call fed the previous call's output does not compile a second time."""
        if self._split is None or n % self.devices:
            return jnp.asarray(a)
        return jax.device_put(a, self._rows)
