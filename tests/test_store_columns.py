"""``store.schema.column_values`` (the summary's pandas-free column reader) against pyarrow's
own ``to_numpy`` (``to_pylist`` for labels) on every column type of the row schema: nulls,
slices, several chunks."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pytest

from jaxvib.store.schema import column_values


def _same(got: np.ndarray, want: np.ndarray) -> bool:
    if want.dtype == object:
        return got.dtype == object and list(got) == list(want)
    return got.dtype == want.dtype and np.array_equal(got, want, equal_nan=True)


COLUMNS = {
    "float64": pa.array([0.5, None, 2.25, float("nan"), -1.0, None, 7.0], pa.float64()),
    "int64": pa.array(np.arange(7, dtype=np.int64) + 10**12, pa.int64()),
    "int32 with nulls": pa.array([1, None, 3, 4, None, 6, 7], pa.int32()),
    "int8": pa.array([1, 2, 1, 1, 3, 2, 1], pa.int8()),
    "labels": pa.array(["ok", "mixed", None, "ok", "no_mode", "ok", None]).dictionary_encode(),
}


@pytest.mark.parametrize("name", list(COLUMNS))
def test_column_values_are_pyarrows(name):
    array = COLUMNS[name]
    pieces = [array, array.slice(2, 4), pa.chunked_array([array.slice(0, 3), array.slice(3)])]
    for piece in pieces:
        if pa.types.is_dictionary(piece.type):  # to_numpy of a chunked one maps nulls wrongly
            want = np.array(piece.to_pylist(), dtype=object)
        else:
            want = piece.to_numpy(zero_copy_only=False)
        if want.dtype != object and piece.null_count:
            want = want.astype(np.float64)  # pyarrow gives NaN for a null in a float too
        assert _same(column_values(piece), want), (name, piece)


def test_an_unknown_type_is_refused():
    with pytest.raises(TypeError, match="string"):
        column_values(pa.array(["a", "b"]))
