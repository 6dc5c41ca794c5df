"""The analysis sections of the HTML report: one per record found in ``DIR_analyses/*/``.

Only what a record names is read, each file through :func:`jaxvib.report.record.read_inside`
(a plain name, no link followed, a size bound); a file that cannot be read or parsed (a
list-column Parquet, a malformed or binary CSV, a PNG that is not one) is listed as skipped
and the page goes on. Everything shown is escaped: names in a folder received from someone
else are text, never markup.
"""

from __future__ import annotations

import base64
import html
import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from jaxvib.report.record import Record, RecordError, Table, read_inside, read_record
from jaxvib.store.layout import RECORD_NAME, analyses_dir

MAX_TABLE_ROWS = 60  # a longer table is cut, with the number of rows left out said
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
# the order of the sections (by the command that wrote the record) and their headings
SECTIONS = {
    "sensitivity": "Sensitivity: Sobol indices and DGSM",
    "reliability": "Reliability",
    "morris": "Morris screening",
    "shapley": "Shapley effects",
    "optimise": "Robust design",
    "update": "Model updating",
    "table3": "Table III and Fig. 4 of the paper",
    "analyse": "Given-data indices and active subspace of the run",
}


@dataclass(frozen=True)
class Found:
    """The records found beside a run (folder, record) in section order, and what was
    skipped (``"path: reason"``)."""

    records: tuple[tuple[Path, Record], ...]
    skipped: tuple[str, ...]


def find_records(run_dir: Path) -> Found:
    """Every readable ``DIR_analyses/<name>/record.json``; links are not followed."""
    root = analyses_dir(run_dir)
    if root.is_symlink():
        return Found((), (f"{root}: is a symbolic link; the report follows none",))
    if not root.is_dir():
        return Found((), ())
    records, skipped = [], []
    for folder in sorted(root.iterdir()):
        if folder.is_symlink():
            skipped.append(f"{folder}: is a symbolic link; the report follows none")
            continue
        if not folder.is_dir():
            continue
        if not (folder / RECORD_NAME).exists() and not (folder / RECORD_NAME).is_symlink():
            skipped.append(f"{folder}: no {RECORD_NAME}, so nothing in it is shown")
            continue
        try:
            records.append((folder, read_record(folder)))
        except RecordError as exc:
            skipped.append(str(exc))
    rank = {name: i for i, name in enumerate(SECTIONS)}
    records.sort(key=lambda fr: (rank.get(fr[1].command, len(rank)), fr[1].command, fr[0].name))
    return Found(tuple(records), tuple(skipped))


def png_tag(data: bytes, alt: str) -> str:
    encoded = base64.b64encode(data).decode("ascii")
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{encoded}">'


def number(value, spec: str = ".6g") -> str:
    """A cell's text: numbers to 6 significant digits, NaN as n/a, everything else escaped."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    if isinstance(value, bool | np.bool_ | str):
        return html.escape(str(value))
    if isinstance(value, int | np.integer):
        return str(int(value))
    if isinstance(value, float | np.floating):
        return format(float(value), spec)
    return html.escape(str(value))


def read_frame(folder: Path, table: Table):
    """The table's columns the record names (and their CI bounds) as a DataFrame; RecordError
    says why a file cannot be shown."""
    import pandas as pd
    import pyarrow as pa
    import pyarrow.parquet as pq

    raw = read_inside(folder, table.file)
    wanted = [c.name for c in table.columns] + [b for c in table.columns for b in (c.ci or ())]
    where = Path(folder) / table.file
    if table.file.endswith(".parquet"):
        try:
            arrow = pq.read_table(io.BytesIO(raw))
        except (pa.ArrowException, OSError) as exc:
            raise RecordError(f"{where}: not a readable Parquet table ({exc})") from None
        _check_columns(where, wanted, arrow.column_names)
        nested = [n for n in wanted if pa.types.is_nested(arrow.schema.field(n).type)]
        if nested:
            raise RecordError(f"{where}: column {', '.join(nested)} holds lists, not numbers")
        return arrow.select(wanted).to_pandas()
    if table.file.endswith(".csv"):
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError:
            raise RecordError(f"{where}: not UTF-8 text (a binary file?)") from None
        if "\0" in text:
            raise RecordError(f"{where}: holds NUL bytes (a binary file?)")
        try:
            frame = pd.read_csv(io.StringIO(text))
        except (pd.errors.ParserError, pd.errors.EmptyDataError, ValueError) as exc:
            raise RecordError(f"{where}: not a readable CSV table ({exc})") from None
        _check_columns(where, wanted, list(frame.columns))
        return frame[wanted]
    raise RecordError(f"{where}: a table must be .parquet or .csv")


def _check_columns(where: Path, wanted: list[str], have: list[str]) -> None:
    missing = [n for n in wanted if n not in have]
    if missing:
        raise RecordError(f"{where}: has no column {', '.join(missing)} the record names")


def table_html(frame, table: Table) -> str:
    """One table: a header per shown column with its unit (``name [unit]``), an estimate
    and its interval in one cell (``value [low, high]``)."""
    cut = len(frame) - MAX_TABLE_ROWS
    frame = frame.head(MAX_TABLE_ROWS)
    head = []
    for c in table.columns:
        label = c.name + (f" [{c.unit}]" if c.unit else "") + (" (CI)" if c.ci else "")
        head.append(f"<th>{html.escape(label)}</th>")
    body = []
    at = {name: i for i, name in enumerate(frame.columns)}
    for row in frame.itertuples(index=False, name=None):  # each column keeps its own type
        cells = []
        for c in table.columns:
            text = number(row[at[c.name]])
            bounds = [number(row[at[b]], ".3g") for b in c.ci or ()]
            if bounds and bounds != ["n/a", "n/a"]:  # a method without an interval: none
                text += f" <span class=ci>[{bounds[0]}, {bounds[1]}]</span>"
            cells.append(f"<td>{text}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    note = f"<p class=note>{cut} more rows in {html.escape(table.file)}</p>" if cut > 0 else ""
    return (
        f"<div class=tablewrap><table><caption>{html.escape(table.title)} "
        f"<span class=file>({html.escape(table.file)})</span></caption>"
        f"<tr>{''.join(head)}</tr>{''.join(body)}</table></div>{note}"
    )


def record_section(folder: Path, record: Record, run_hash: str | None) -> tuple[str, list[str]]:
    """The section of one record and the files of it that were skipped."""
    skipped: list[str] = []
    title = SECTIONS.get(record.command, f"jaxvib {record.command}")
    parts = [
        f'<section class=analysis data-command="{html.escape(record.command)}">'
        f"<h2>{html.escape(title)}</h2>",
        f"<p class=headline>{html.escape(record.headline)}</p>",
        f"<p class=note>jaxvib {html.escape(record.command)}, {html.escape(record.date)}, "
        f"jaxvib {html.escape(record.jaxvib_version)}; folder "
        f"{html.escape(folder.name)}</p>",
    ]
    if record.study_hash and run_hash and record.study_hash != run_hash:
        parts.append(
            f"<p class=warn>this analysis was made for study hash "
            f"{html.escape(record.study_hash[:12])}, the run's is {html.escape(run_hash[:12])}: "
            "it is of another study (or another sample size)</p>"
        )
    for fig in record.figures:
        try:
            data = read_inside(folder, fig.file)
            if not data.startswith(PNG_MAGIC):
                raise RecordError(f"{folder / fig.file}: not a PNG image")
        except RecordError as exc:
            skipped.append(str(exc))
            continue
        parts.append(f"<figure>{png_tag(data, fig.caption)}<figcaption>"
                     f"{html.escape(fig.caption)}</figcaption></figure>")  # fmt: skip
    shown = None
    for table in record.tables:
        try:
            parts.append(table_html(read_frame(folder, table), table))
        except RecordError as exc:
            skipped.append(str(exc))
            continue
        shown = table
        break
    others = record.tables[record.tables.index(shown) + 1 :] if shown is not None else ()
    if others:
        items = "; ".join(f"{html.escape(t.file)}: {html.escape(t.title)}" for t in others)
        parts.append(f"<p class=note>also written: {items}</p>")
    parts += [f"<p class=note>{html.escape(n)}</p>" for n in record.notes]
    parts.append("</section>")
    return "".join(parts), skipped
