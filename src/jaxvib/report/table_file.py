"""A report's table written as Parquet or CSV: the one writer every analysis report uses, and
the metadata a result's table carries."""

from __future__ import annotations

import io
from pathlib import Path


def result_metadata(res, *extra: str) -> dict:
    """The key-value metadata a result's table carries: its model, formulation, rule and study
    hash, then the attributes of ``res`` named in ``extra``."""
    keys = ("model", "formulation", "rule", "study_hash", *extra)
    return {key: getattr(res, key) for key in keys}


def write_rows(rows: list[dict], path: Path, metadata: dict | None = None) -> Path:
    """Write rows as Parquet (``.parquet``) or CSV (``.csv``), atomically."""
    import pyarrow as pa

    from jaxvib.store.atomic import write_table, write_text

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    table = pa.Table.from_pylist(rows)
    if path.suffix == ".csv":
        import pyarrow.csv as pcsv

        buf = io.BytesIO()
        pcsv.write_csv(table, buf)
        return write_text(path, buf.getvalue().decode())
    if path.suffix != ".parquet":
        raise ValueError(f"{path}: table output must end in .parquet or .csv")
    return write_table(path, table, metadata={k: str(v) for k, v in (metadata or {}).items()})
