"""A check for the tests of every analysis command: the folder it wrote holds a record that
reads back, names only files that are there, and every table and figure it names is readable
with the columns the record gives (what ``jaxvib report`` will show)."""

from __future__ import annotations

from pathlib import Path


def assert_recorded(folder: Path, command: str):
    from jaxvib.report.html_analysis import PNG_MAGIC, read_frame
    from jaxvib.report.record import read_inside, read_record

    record = read_record(folder)
    assert record.command == command
    assert record.headline and record.jaxvib_version and record.date
    assert record.tables, "an analysis records at least one table"
    for table in record.tables:
        assert len(read_frame(folder, table)) > 0, table.file
    for figure in record.figures:
        assert read_inside(folder, figure.file).startswith(PNG_MAGIC), figure.file
    return record
