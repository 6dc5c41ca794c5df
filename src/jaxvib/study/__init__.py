"""Study files (TOML) -> a frozen, validated :class:`Study`.

The file format, its defaults and its rules are documented in ``docs/studies.md`` ("Study
files"; ``jaxvib docs`` prints where it is installed). :mod:`jaxvib.study.spec` holds the frozen
types and :func:`validate`, the one check of a study's values; :mod:`jaxvib.study.toml_io`
reads files, :mod:`jaxvib.study.toml_write` writes them, :mod:`jaxvib.study.salib` reads a
SALib problem. A bad field raises :class:`StudyError` naming the file, the key and the value.
"""

from __future__ import annotations

from pathlib import Path

from jaxvib.models import DEFAULT_MODEL, get_model
from jaxvib.params import read_input_text
from jaxvib.study.spec import DEFAULT_SOURCE, Study, StudyError, VariedParameter, validate
from jaxvib.study.toml_io import parse_study_text

__all__ = [
    "DEFAULT_SOURCE", "Study", "StudyError", "VariedParameter", "default_study", "load_study",
    "parse_study_text", "validate",
]  # fmt: skip


def load_study(path: str | Path | None = None) -> Study:
    """Read and validate a study file; ``None`` gives :func:`default_study`."""
    if path is None:
        return default_study()
    path = Path(path)
    text = read_input_text(path, "study file", StudyError)  # bounded: size, depth, regular
    return parse_study_text(text, source=str(path))


def default_study(model: str | None = None) -> Study:
    """The model's built-in study (its ``default_study_text()``; default: DEFAULT_MODEL)."""
    model = model or DEFAULT_MODEL
    try:
        m = get_model(model)
    except ValueError as exc:
        raise StudyError(f"{DEFAULT_SOURCE}: {exc}") from None
    text = m.default_study_text()
    if not text:
        raise StudyError(f"{DEFAULT_SOURCE}: model {m.name!r} has no default study")
    return parse_study_text(text, source=DEFAULT_SOURCE)
