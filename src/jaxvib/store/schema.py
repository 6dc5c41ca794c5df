"""The Parquet row schema of a study's results and the Arrow table of one chunk.

Columns, in order: ``sample_id`` int64, one float64 per varied input, ``mlrf_hz`` float64,
``mlrf_mode`` int32 (the mode's number as every table prints it: 1 = the lowest; null where
no mode is selected), ``mlrf_label`` dictionary<string>, ``mlrf_frame_share``, ``mlrf_gap``
float64, ``mlrf_cluster`` int8, ``mlrf_mac``, ``mlrf_mac_margin``, ``mlrf_dominance``,
``mlrf_runner_up_hz``, ``mlrf_runner_up_share``, ``mlrf_participation`` float64,
``f1_hz..fk_hz`` float64, ``grad_<input>`` float64 (if gradients) and ``status``
dictionary<string> (the :class:`~jaxvib.status.Status` label). A NaN from the evaluator is
written as a null.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pyarrow as pa

from jaxvib.status import STATUS_NAMES, usable
from jaxvib.store.spec import PartSpec

# The selected mode's diagnostics (evaluator keys = column names) and their Arrow types.
MLRF_DETAILS: tuple[tuple[str, pa.DataType], ...] = (
    ("mlrf_frame_share", pa.float64()),
    ("mlrf_gap", pa.float64()),
    ("mlrf_cluster", pa.int8()),
    ("mlrf_mac", pa.float64()),
    ("mlrf_mac_margin", pa.float64()),
    ("mlrf_dominance", pa.float64()),
    ("mlrf_runner_up_hz", pa.float64()),
    ("mlrf_runner_up_share", pa.float64()),
    ("mlrf_participation", pa.float64()),
)
_LABELS = pa.dictionary(pa.int32(), pa.string())


def result_schema(spec: PartSpec) -> pa.Schema:
    """The Arrow schema of a run's rows (no key-value metadata)."""
    fields = [pa.field("sample_id", pa.int64(), nullable=False)]
    fields += [pa.field(name, pa.float64()) for name in spec.inputs]
    fields += [
        pa.field("mlrf_hz", pa.float64()),
        pa.field("mlrf_mode", pa.int32()),
        pa.field("mlrf_label", _LABELS),
    ]
    fields += [pa.field(name, kind) for name, kind in MLRF_DETAILS]
    fields += [pa.field(f"f{j + 1}_hz", pa.float64()) for j in range(spec.n_frequencies)]
    if spec.gradients:
        fields += [pa.field(f"grad_{name}", pa.float64()) for name in spec.inputs]
    fields.append(pa.field("status", _LABELS))
    return pa.schema(fields)


def result_columns(spec: PartSpec) -> list[str]:
    """The Parquet column names of a run's rows, in order."""
    return result_schema(spec).names


# Columns are built from their buffers: ``pa.array`` imports pandas, which writing a part (and
# so a whole ``jaxvib run``) does not otherwise need.


def _column(kind: pa.DataType, values, null: np.ndarray | None = None) -> pa.Array:
    """An Arrow array of ``kind`` holding ``values``, null where ``null`` is True."""
    values = np.ascontiguousarray(values, dtype=np.dtype(kind.to_pandas_dtype()))
    missing = 0 if null is None else int(np.count_nonzero(null))
    bits = pa.py_buffer(np.packbits(~null, bitorder="little")) if missing else None
    return pa.Array.from_buffers(kind, len(values), [bits, pa.py_buffer(values)], missing)


def _floats(values) -> pa.Array:
    """A float64 column, NaN written as null."""
    values = np.asarray(values, dtype=np.float64)
    return _column(pa.float64(), values, np.isnan(values))


def _dictionary(text: np.ndarray) -> pa.DictionaryArray:
    """An object array of str as dictionary<int32, string>, its dictionary in order of first
    appearance (as ``dictionary_encode`` orders it)."""
    words, first, codes = np.unique(text, return_index=True, return_inverse=True)
    order = np.argsort(first)
    rank = np.empty(len(order), dtype=np.int32)
    rank[order] = np.arange(len(order), dtype=np.int32)
    encoded = [str(word).encode() for word in words[order]]
    offsets = np.cumsum([0, *map(len, encoded)], dtype=np.int32)
    buffers = [None, pa.py_buffer(offsets), pa.py_buffer(b"".join(encoded))]
    dictionary = pa.Array.from_buffers(pa.string(), len(encoded), buffers, 0)
    return pa.DictionaryArray.from_arrays(_column(pa.int32(), rank[codes.ravel()]), dictionary)


def rows_table(
    spec: PartSpec,
    start: int,
    inputs: Mapping[str, np.ndarray],
    outputs: Mapping[str, np.ndarray],
    gradient: np.ndarray | None = None,
) -> pa.Table:
    """One chunk's rows (sample ids ``start..``) from the evaluator's ``outputs``.

    ``gradient`` (n, len(spec.inputs)), columns in ``spec.inputs`` order, is required when
    ``spec.gradients``. A diagnostic key of :data:`MLRF_DETAILS` that the evaluator does not
    return is written as an all-null column (unknown, never a made-up value).
    """
    n = len(outputs["mlrf_hz"])
    schema = result_schema(spec)
    cols: dict[str, pa.Array] = {"sample_id": _column(pa.int64(), np.arange(start, start + n))}
    for name in spec.inputs:
        cols[name] = _floats(inputs[name])
    cols["mlrf_hz"] = _floats(outputs["mlrf_hz"])
    index = np.asarray(outputs["mlrf_mode"]).astype(np.int32)  # 0-based, -1 for none
    cols["mlrf_mode"] = _column(pa.int32(), index + 1, index < 0)
    cols["mlrf_label"] = _dictionary(np.asarray(outputs["mlrf_label"], dtype=object))
    for name, kind in MLRF_DETAILS:
        if name not in outputs:
            cols[name] = pa.nulls(n, type=kind)
        elif kind == pa.float64():
            cols[name] = _floats(outputs[name])
        else:
            cols[name] = _column(kind, np.asarray(outputs[name]))
    freqs = np.asarray(outputs["frequencies_hz"], dtype=np.float64)
    for j in range(spec.n_frequencies):
        cols[f"f{j + 1}_hz"] = _floats(freqs[:, j])
    if spec.gradients:
        grad = np.asarray(gradient, dtype=np.float64)
        if grad.shape != (n, len(spec.inputs)):
            raise ValueError(f"gradient has shape {grad.shape}, expected {(n, len(spec.inputs))}")
        for j, name in enumerate(spec.inputs):
            cols[f"grad_{name}"] = _floats(grad[:, j])
    names = np.array([STATUS_NAMES[s] for s in range(max(STATUS_NAMES) + 1)], dtype=object)
    cols["status"] = _dictionary(names[np.asarray(outputs["status"]).astype(np.int64)])
    return pa.table([cols[f.name] for f in schema], schema=schema)


def count_failed_rows(outputs: Mapping) -> int:
    """Samples of an evaluator output that failed: status neither ``ok`` nor ``mixed`` (a
    mixed row has its MLRF, only its dominance is weak: :func:`jaxvib.status.usable`)."""
    return int(np.count_nonzero(~usable(outputs["status"])))


def column_values(column: pa.ChunkedArray | pa.Array) -> np.ndarray:
    """A column of this schema as numpy: float64 with NaN for nulls, integers as stored,
    dictionary<string> as an object array of the labels (None for nulls).

    Read from the Arrow buffers because pyarrow's ``to_numpy`` imports pandas, which a
    summary of a run does not otherwise need."""
    chunks = column.chunks if isinstance(column, pa.ChunkedArray) else [column]
    if not chunks:
        labels = pa.types.is_dictionary(column.type)
        return np.empty(0, dtype=object if labels else np.dtype(column.type.to_pandas_dtype()))
    return np.concatenate([_chunk_values(chunk) for chunk in chunks])


def _chunk_values(chunk: pa.Array) -> np.ndarray:
    n, start = len(chunk), chunk.offset
    if pa.types.is_dictionary(chunk.type):
        labels = np.array([*chunk.dictionary.to_pylist(), None], dtype=object)
        codes = _chunk_values(chunk.indices)  # float64 with NaN where a label is null
        if codes.dtype.kind == "f":
            codes = np.where(np.isnan(codes), -1, codes).astype(np.int64)
        return labels[codes]
    if not (pa.types.is_integer(chunk.type) or pa.types.is_floating(chunk.type)):
        raise TypeError(f"column of type {chunk.type} is not one of the schema's")
    dtype = np.dtype(chunk.type.to_pandas_dtype())
    values = np.frombuffer(chunk.buffers()[1], dtype=dtype, count=start + n)[start:]
    if not chunk.null_count:
        return values.copy()
    bits = np.frombuffer(chunk.buffers()[0], dtype=np.uint8)
    valid = np.unpackbits(bits, bitorder="little")[start : start + n].astype(bool)
    return np.where(valid, values.astype(np.float64), np.nan)


def rows_differ(stored: pa.Table, fresh: pa.Table) -> str | None:
    """Where ``stored`` and ``fresh`` (the same rows, in the same order, of this schema)
    differ: "column C at sample_id I: stored X, recomputed Y"; None if every value is the
    same bit for bit (floats compared as their 64 bits, a null as a null)."""
    if stored.column_names != fresh.column_names or stored.num_rows != fresh.num_rows:
        return f"columns or rows differ ({stored.num_rows} stored, {fresh.num_rows} recomputed)"
    ids = column_values(fresh.column("sample_id"))
    for name in fresh.column_names:
        a, b = column_values(stored.column(name)), column_values(fresh.column(name))
        if "O" in (a.dtype.kind, b.dtype.kind):  # labels: strings or None
            same = np.array([x == y for x, y in zip(a, b, strict=True)], dtype=bool)
        else:  # an integer column with nulls reads as float64 with NaN: compare as float64
            same = a.astype(np.float64).view(np.uint64) == b.astype(np.float64).view(np.uint64)
        if not same.all():
            at = int(np.flatnonzero(~same)[0])
            shown = [x[at] if x.dtype.kind == "O" else float(x[at]) for x in (a, b)]
            return (
                f"column {name} at sample_id {int(ids[at])}: stored {shown[0]!r}, "
                f"recomputed {shown[1]!r}"
            )
    return None
