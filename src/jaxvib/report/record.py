"""An analysis records itself: ``record.json`` beside its tables and figures.

The HTML report renders records, never a folder scan (a file no record names is not in the
page). One record per analysis folder (``DIR_analyses/<command>/record.json``)::

    {"schema": "jaxvib.record/1",
     "command": "sensitivity",                  # the jaxvib command that wrote the folder
     "study": {"file": "study.toml" | null,     # plain file name of the study file, if any
               "builtin": false,                # true: the model's built-in default study
               "hash": "<sha256>" | null,       # Study.content_hash(): the run's study_hash
               "model": "howitzer"},
     "jaxvib_version": "0.5.0", "date": "2026-12-23T16:00:00+00:00",
     "headline": "K_t explains most of Var(MLRF): ST = 0.61 [0.58, 0.64] (95 % CI)",
     "tables": [{"file": "sobol.parquet", "title": "...",
                 "columns": [{"name": "S1", "unit": "1", "ci": ["S1_lo", "S1_hi"]}, ...]}],
     "figures": [{"file": "sobol.png", "caption": "..."}]}

``tables[0]`` is the table the report shows; the others are named there as written. A column's
``ci`` names the two columns holding its interval's bounds. Reading a record checks every
field's type, that every name is a plain file name, and reads no link (:func:`read_inside`).
"""

from __future__ import annotations

import datetime
import json
import os
import stat
from dataclasses import dataclass, field
from pathlib import Path

from jaxvib.store.atomic import write_text
from jaxvib.store.layout import RECORD_NAME

SCHEMA = "jaxvib.record/1"
MAX_RECORD_BYTES = 1 << 20  # a record is a few kB: a larger file is not one
MAX_FILE_BYTES = 64 << 20  # a figure or table the page embeds or reads


class RecordError(ValueError):
    """A record (or a file it names) that cannot be used; the message says which and why."""


@dataclass(frozen=True)
class Column:
    """A column the report shows: its name, its unit ("1": dimensionless; "": no unit, a
    label) and, for an estimate, the two columns of its interval (low, high)."""

    name: str
    unit: str = ""
    ci: tuple[str, str] | None = None


@dataclass(frozen=True)
class Table:
    file: str
    title: str
    columns: tuple[Column, ...]


@dataclass(frozen=True)
class Figure:
    file: str
    caption: str


@dataclass(frozen=True)
class Record:
    """What one analysis wrote: see the module doc for its JSON form."""

    command: str
    headline: str
    tables: tuple[Table, ...] = ()
    figures: tuple[Figure, ...] = ()
    study_file: str | None = None
    study_hash: str | None = None
    model: str | None = None
    builtin: bool = False
    jaxvib_version: str = ""
    date: str = ""
    notes: tuple[str, ...] = field(default=())

    def to_dict(self) -> dict:
        return {
            "schema": SCHEMA,
            "command": self.command,
            "study": {
                "file": self.study_file,
                "builtin": self.builtin,
                "hash": self.study_hash,
                "model": self.model,
            },
            "jaxvib_version": self.jaxvib_version,
            "date": self.date,
            "headline": self.headline,
            "notes": list(self.notes),
            "tables": [
                {
                    "file": t.file,
                    "title": t.title,
                    "columns": [
                        {"name": c.name, "unit": c.unit, "ci": list(c.ci) if c.ci else None}
                        for c in t.columns
                    ],
                }
                for t in self.tables
            ],
            "figures": [{"file": f.file, "caption": f.caption} for f in self.figures],
        }


def study_fields(study) -> dict:
    """``study_file``, ``builtin``, ``study_hash`` and ``model`` of a
    :class:`jaxvib.study.Study` ({} for an analysis of no study). The file name only where
    the study was read from a file; a study read back from a run ("DIR (recorded study)") or
    made in memory ("<...>") has none."""
    from jaxvib.study import DEFAULT_SOURCE

    if study is None:
        return {}
    source = str(study.source)
    named = not (source.startswith("<") or source.endswith(" (recorded study)"))
    return {
        "study_file": Path(source).name if named else None,
        "builtin": source == DEFAULT_SOURCE,
        "study_hash": study.content_hash(),
        "model": study.model,
    }


def write_record(folder: Path, command: str, headline: str, *, study=None, tables=(),
                 figures=(), notes=(), model: str | None = None) -> Path:  # fmt: skip
    """Write ``folder/record.json`` (atomically) for the files just written there; every
    name must be a file of ``folder``, so a record never names what is not there."""
    from jaxvib._version import __version__

    folder = Path(folder)
    for name in [t.file for t in tables] + [f.file for f in figures]:
        _check_name(name, "file")
        if not (folder / name).is_file():
            raise RecordError(f"{folder / name}: the record would name a file not written")
    extra = study_fields(study)
    if model is not None:
        extra["model"] = model
    record = Record(
        command=command, headline=headline, tables=tuple(tables), figures=tuple(figures),
        jaxvib_version=__version__, notes=tuple(notes),
        date=datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"), **extra,
    )  # fmt: skip
    return write_text(folder / RECORD_NAME, json.dumps(record.to_dict(), indent=1) + "\n")


def read_inside(folder: Path, name: str, *, limit: int = MAX_FILE_BYTES) -> bytes:
    """The bytes of regular file ``folder/name``, read without following a link: ``name``
    must be a plain file name, the file no symbolic link (``O_NOFOLLOW``) and at most
    ``limit`` bytes. A folder received from someone else then cannot make the page carry a
    file of the reader's own (issue 28, G7)."""
    _check_name(name, "file")
    path = Path(folder) / name
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | getattr(os, "O_NONBLOCK", 0))
    except OSError as exc:
        if Path(path).is_symlink():
            raise RecordError(f"{path}: is a symbolic link; the report follows none") from None
        raise RecordError(f"{path}: cannot be read ({exc.strerror})") from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise RecordError(f"{path}: is not a regular file")
        if info.st_size > limit:
            raise RecordError(f"{path}: {info.st_size} bytes, over the bound of {limit}")
        with os.fdopen(fd, "rb", closefd=False) as handle:
            return handle.read(limit + 1)
    finally:
        os.close(fd)


def read_record(folder: Path) -> Record:
    """The checked record of analysis folder ``folder``; RecordError names what is wrong."""
    path = Path(folder) / RECORD_NAME
    try:
        obj = json.loads(read_inside(folder, RECORD_NAME, limit=MAX_RECORD_BYTES))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise RecordError(f"{path}: not a JSON record ({exc})") from None
    where = str(path)
    if not isinstance(obj, dict) or obj.get("schema") != SCHEMA:
        raise RecordError(f"{where}: schema must be {SCHEMA!r}")
    study = _get(obj, "study", dict, where)
    return Record(
        command=_text(obj, "command", where),
        headline=_text(obj, "headline", where),
        jaxvib_version=_text(obj, "jaxvib_version", where),
        date=_text(obj, "date", where),
        study_file=_optional_text(study, "file", f"{where}: study"),
        study_hash=_optional_text(study, "hash", f"{where}: study"),
        model=_optional_text(study, "model", f"{where}: study"),
        builtin=_get(study, "builtin", bool, f"{where}: study"),
        notes=tuple(_text({"n": n}, "n", f"{where}: notes") for n in _get(obj, "notes", list,
                                                                           where)),
        tables=tuple(_table(t, f"{where}: tables[{i}]") for i, t in
                     enumerate(_get(obj, "tables", list, where))),
        figures=tuple(_figure(f, f"{where}: figures[{i}]") for i, f in
                      enumerate(_get(obj, "figures", list, where))),
    )  # fmt: skip


def _check_name(name, where: str) -> None:
    bad = (
        not isinstance(name, str) or name in ("", ".", "..") or "/" in name or "\\" in name
        or "\0" in name or len(name) > 255
    )  # fmt: skip
    if bad:
        raise RecordError(f"{where}: {name!r} is not a plain file name inside the folder")


def _get(obj: dict, key: str, kind: type, where: str):
    value = obj.get(key)
    if not isinstance(value, kind):
        raise RecordError(f"{where}: {key} must be a {kind.__name__}; got {value!r:.60}")
    return value


def _text(obj: dict, key: str, where: str) -> str:
    return _get(obj, key, str, where)


def _optional_text(obj: dict, key: str, where: str) -> str | None:
    return None if obj.get(key) is None else _text(obj, key, where)


def _table(obj, where: str) -> Table:
    if not isinstance(obj, dict):
        raise RecordError(f"{where}: must be an object")
    _check_name(obj.get("file"), f"{where}: file")
    columns = []
    for j, c in enumerate(_get(obj, "columns", list, where)):
        here = f"{where}: columns[{j}]"
        if not isinstance(c, dict):
            raise RecordError(f"{here}: must be an object")
        ci = c.get("ci")
        if ci is not None and not (
            isinstance(ci, list) and len(ci) == 2 and all(isinstance(b, str) for b in ci)
        ):
            raise RecordError(f"{here}: ci must be null or two column names; got {ci!r:.60}")
        columns.append(Column(_text(c, "name", here), _text(c, "unit", here),
                              tuple(ci) if ci else None))  # fmt: skip
    return Table(obj["file"], _text(obj, "title", where), tuple(columns))


def _figure(obj, where: str) -> Figure:
    if not isinstance(obj, dict):
        raise RecordError(f"{where}: must be an object")
    _check_name(obj.get("file"), f"{where}: file")
    return Figure(obj["file"], _text(obj, "caption", where))


def ranked_headline(names, values, ci, *, statistic: str, subject: str, confidence: float,
                    rows: str) -> str:  # fmt: skip
    """The headline of a ranking: which input has the largest ``statistic`` (with its
    interval), whether its interval clears the runner-up's, and the rows it comes from."""
    import numpy as np

    values = np.asarray(values, dtype=np.float64)
    ci = np.asarray(ci, dtype=np.float64).reshape(-1, 2)
    if values.size == 0 or not np.isfinite(values).any():
        return f"no finite {statistic} ({rows})"
    order = np.argsort(np.where(np.isfinite(values), -values, np.inf))
    i = int(order[0])
    pct = round(100 * confidence)
    line = (
        f"{names[i]} {subject}: {statistic} = {values[i]:.3g} "
        f"[{ci[i, 0]:.3g}, {ci[i, 1]:.3g}] ({pct} % CI; {rows})"
    )
    if values.size > 1:
        j = int(order[1])
        apart = ci[i, 0] > ci[j, 1]
        line += f"; next {names[j]} {values[j]:.3g} [{ci[j, 0]:.3g}, {ci[j, 1]:.3g}]" + (
            "" if apart else ": the two intervals overlap, the order is not resolved"
        )
    return line


def input_units(model_name: str) -> dict[str, str]:
    """SI unit of every parameter and named input of a registered model (a named input has
    the unit of the parameters it sets)."""
    from jaxvib.models import get_model

    model = get_model(model_name)
    specs = model.reference_parameters().specs
    units = {name: spec.unit for name, spec in specs.items()}
    for name, named in model.inputs.items():
        units.setdefault(name, specs[named.targets[0]].unit if named.targets else "")
    return units
