"""Compiled batch functions over this process's devices (one CPU device per core, see
:mod:`jaxvib`): ``Mapped(one, in_axes)``."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxvib.evaluate.programs import Program, part_key


class Split:
    """The output of one call split over the devices: ``parts[d]`` holds device d's rows (the
    d-th slice of the batch), still on that device. :func:`fetch` joins them on the host; a
    later call of the same :class:`Mapped` takes a Split as a batched argument as it is."""

    def __init__(self, parts: list):
        self.parts = parts

    def __getitem__(self, key):
        """The split of one field (an index or slice of tuple outputs, a key of dict ones)."""
        return Split([part[key] for part in self.parts])


class Shared:
    """An unbatched argument placed on every device once (``Mapped.shared``)."""

    def __init__(self, on: list):
        self.on = on


def fetch(out):
    """A call's output as host arrays, a :class:`Split`'s parts joined row-wise."""
    if isinstance(out, Split):
        parts = [jax.device_get(part) for part in out.parts]
        return jax.tree_util.tree_map(lambda *a: np.concatenate(a), *parts)
    return jax.device_get(out)


class Mapped:
    """``jit(vmap(one))`` over a batch, split over this process's devices where it can be.

    With several local devices a batch whose length they divide is split into one slice per
    device, and every slice runs through the same single-device program, dispatched to its
    device without waiting: one call keeps every core busy. Every row, whichever device,
    process or executor computes it, comes from that one program (compiled once per device
    it runs on), never from a program partitioned over several devices: XLA compiles such a
    program differently (it ordered a matrix product's terms otherwise, and the gradients'
    last bits differed). Rows do not depend on the batch they are evaluated in either (the
    chunk-size and executor tests hold it), so splitting changes no bit.
    """

    def __init__(self, one, in_axes, key: str | None = None):
        """``key`` names what ``one`` closes over (see :class:`~jaxvib.evaluate.programs.Program`;
        None: its traced programs are not stored)."""
        self._program = Program(jax.jit(jax.vmap(one, in_axes=in_axes)), part_key(key, "plain"))
        self._in_axes = tuple(in_axes)
        self._devices = tuple(jax.local_devices())
        self.devices = len(self._devices)
        self._placed = None  # (p's treedef and bytes, its Shared placement): see shared

    def __call__(self, *args):
        rows = next(a for a, axis in zip(args, self._in_axes, strict=True) if axis is not None)
        if isinstance(rows, Split):
            n = None
        else:
            n = len(jax.tree_util.tree_leaves(rows)[0])
        if not self._splits(n):
            return self.plain(*args)
        parts = []
        for d, device in enumerate(self._devices):
            axes = zip(args, self._in_axes, strict=True)
            part = [self._part(a, axis, d, device, n) for a, axis in axes]
            parts.append(self._program(*part))
        return Split(parts)

    def plain(self, *args):
        """The batch on one device (the default one) in one call: the split's reference."""
        return self._program(*(a.on[0] if isinstance(a, Shared) else a for a in args))

    @property
    def split(self) -> bool:
        """Whether a batch the devices divide runs split over them."""
        return self.devices > 1

    def compilations(self) -> int:
        """Argument signatures compiled (each once per device it ran on)."""
        return self._program.compilations()

    def shared(self, p):
        """``p`` (an unbatched argument) placed on every device once, not once per piece:
        every parameter is a scalar of its own, so placing them is a transfer each (about
        100 us a scalar and device, more than a chunk's dispatch). The last placement is
        kept and reused while ``p`` holds the same values, as a study's fixed parameters do
        for every chunk; the placed arrays are read-only, and no program donates them."""
        leaves, tree = jax.tree_util.tree_flatten(p)
        values = [np.asarray(v) for v in leaves]
        key = (tree, tuple((v.dtype.str, v.tobytes()) for v in values))
        if self._placed is None or self._placed[0] != key:
            self._placed = (key, Shared([jax.device_put(p, device) for device in self._devices]))
        return self._placed[1]

    def placed(self, a: np.ndarray, n: int):
        """A batched argument of ``n`` rows placed as a split call's own outputs are, so a
        call can be fed its previous call's output."""
        if not self._splits(n):
            return jnp.asarray(a)
        size = n // self.devices
        return Split(
            [
                jax.device_put(a[d * size : (d + 1) * size], dev)
                for d, dev in enumerate(self._devices)
            ]
        )

    def _splits(self, n: int | None) -> bool:
        return self.devices > 1 and (n is None or (n >= self.devices and n % self.devices == 0))

    def _part(self, a, axis, d: int, device, n: int | None):
        """Device d's share of one argument: its slice of a batched one, placed there."""
        if isinstance(a, Shared):
            return a.on[d]
        if isinstance(a, Split):
            return a.parts[d]
        if axis is None:
            return jax.device_put(a, device)
        size = n // self.devices
        rows = jax.tree_util.tree_map(lambda v: np.asarray(v)[d * size : (d + 1) * size], a)
        return jax.device_put(rows, device)
