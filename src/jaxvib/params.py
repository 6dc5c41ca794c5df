"""Parameter sets as data: load, validate and override the model's named parameters.

A parameter file is TOML with one table per parameter::

    [k_f]
    value = 4.0e4
    unit = "N/m"
    kind = "stiffness"      # mass | inertia | stiffness | length
    source = "where the value comes from"

The model's reference file (``Model.reference_file`` under ``jaxvib.data``) fixes the schema:
the set of names, their units and kinds. A user's own file must give every name; an entry may
be a bare number (``k_f = 6e4``) or a table with ``value`` (and, if given, the same ``unit``
and ``kind``). Every value lies in its kind's :data:`PHYSICAL_RANGE`.
"""

from __future__ import annotations

import difflib
import math
import os
import stat
import tomllib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

KINDS = ("mass", "inertia", "stiffness", "length")
POSITIVE_KINDS = ("mass", "inertia", "stiffness")

# The values a part of a vehicle on springs can take, per kind (SI): a gram to a million
# tonnes, a spring from 1 mN/m to 1 TN/m, lengths up to a kilometre. Outside these a value is
# a unit slip or a typo, not a design (1e-300 kg is > 0 and gives NaN); inside them a kind
# spans at most 1e12, so float64 (n * eps * 1e12 ~ 2e-4 n for n DOF) still resolves the modes.
# The one owner of this rule (:func:`physical_problem`): parameter files, --set and studies
# (fixed values and each varied input's range) all check it here.
PHYSICAL_RANGE = {
    "mass": (1e-3, 1e9),
    "inertia": (1e-6, 1e12),
    "stiffness": (1e-3, 1e12),
    "length": (0.0, 1e3),
}


def physical_problem(key: str, kind: str, unit: str, value: float) -> str | None:
    """What is wrong with ``value`` (a number, possibly infinite) for parameter ``key`` of
    ``kind`` (None if it lies in :data:`PHYSICAL_RANGE`); the caller adds where the value came
    from. A value of the wrong sign is named as such: masses, inertias and stiffnesses are
    > 0, lengths >= 0 (distances: the model's signs say the side)."""
    low, high = PHYSICAL_RANGE[kind]
    if low <= value <= high:
        return None
    what = {"length": "a distance", "inertia": "an inertia"}.get(kind, f"a {kind}")
    if kind in POSITIVE_KINDS and value <= 0:
        return f"{key} is {what} and must be > 0 {unit}"
    if kind == "length" and value < 0:
        return f"{key} is {what} and must be >= 0 {unit} (the model's signs say the side)"
    return f"{key} is {what} and must lie in [{low:g}, {high:g}] {unit}"


class ParameterError(ValueError):
    """A parameter file or override is invalid; the message names file, key and value."""


@dataclass(frozen=True)
class ParameterSpec:
    """What one parameter is: its unit, kind, source and a one-line description."""

    name: str
    unit: str
    kind: str
    source: str
    description: str = ""


@dataclass(frozen=True)
class ParameterSet:
    """A validated, complete set of parameter values (SI) with their specs and origin."""

    values: Mapping[str, float]
    specs: Mapping[str, ParameterSpec]
    origin: str = "<built-in>"
    overrides: Mapping[str, float] = field(default_factory=dict)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self.values)

    def __getitem__(self, name: str) -> float:
        return self.values[name]

    def as_dict(self) -> dict[str, float]:
        return dict(self.values)

    def replace(self, changes: Mapping[str, float], *, where: str = "override") -> ParameterSet:
        """A new set with ``changes`` applied and validated (``where`` names them in errors)."""
        vals = dict(self.values)
        for key, value in changes.items():
            _check_known(key, self.specs, where)
            vals[key] = _check_value(key, value, self.specs[key], where)
        return ParameterSet(vals, self.specs, self.origin, {**self.overrides, **changes})


def _check_known(key: str, specs: Mapping[str, ParameterSpec], where: str) -> None:
    if key not in specs:
        close = _close_names(key, specs)
        hint = f"; did you mean {', '.join(close)}?" if close else ""
        raise ParameterError(f"{where}: unknown parameter {key!r}{hint}")


def _close_names(key: str, names: Iterable[str]) -> list[str]:
    return difflib.get_close_matches(key, list(names), n=3, cutoff=0.6)


def _check_value(key: str, value: object, spec: ParameterSpec, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ParameterError(f"{where}: [{key}] value must be a number; got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ParameterError(f"{where}: [{key}] value must be finite; got {value!r}")
    problem = physical_problem(key, spec.kind, spec.unit, value)
    if problem is not None:
        raise ParameterError(f"{where}: [{key}] {problem}; got {value!r}")
    return value


def _read_toml(path: Path) -> dict:
    text = read_input_text(path, "parameter file", ParameterError)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"{path}: not valid TOML: {exc}") from None


# Bounds on an input file (a study, a parameter file): a real one is a few kB and nested three
# deep (a correlation matrix); beyond these a file is a mistake (/dev/zero) or an attack, and
# reading it whole or parsing it (tomllib recurses once per level) would fail with a
# MemoryError or RecursionError instead of one line.
MAX_INPUT_BYTES = 1 << 20
MAX_INPUT_DEPTH = 16
_READ_FLAGS = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0)  # a FIFO must not block the open
_KINDS = ((stat.S_ISDIR, "a directory"), (stat.S_ISCHR, "a character device"),
          (stat.S_ISFIFO, "a FIFO"), (stat.S_ISBLK, "a block device"),
          (stat.S_ISSOCK, "a socket"))  # fmt: skip


def read_input_text(path: Path, what: str, error: type[ValueError]) -> str:
    """The text of input file ``path`` (``what`` names it: "study file"), refused with one
    ``error`` line unless it is a regular UTF-8 file of at most :data:`MAX_INPUT_BYTES` whose
    TOML nests at most :data:`MAX_INPUT_DEPTH` deep (:func:`check_input_text`)."""
    try:
        fd = os.open(path, _READ_FLAGS)
    except FileNotFoundError:
        raise error(f"{path}: {what} not found") from None
    except OSError as exc:
        raise error(f"{path}: cannot read the {what} ({exc.strerror})") from None
    mode = os.fstat(fd).st_mode
    if not stat.S_ISREG(mode):
        os.close(fd)
        kind = next((name for test, name in _KINDS if test(mode)), stat.filemode(mode))
        raise error(f"{path}: cannot read the {what} (it is {kind}, not a regular file)")
    with os.fdopen(fd, "rb") as handle:
        data = handle.read(MAX_INPUT_BYTES + 1)  # never more, whatever the file claims
    if len(data) > MAX_INPUT_BYTES:
        raise error(f"{path}: larger than {MAX_INPUT_BYTES} bytes (1 MiB); a {what} is TOML text")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(
            f"{path}: not a text file (byte {exc.object[exc.start]:#04x} at offset {exc.start} "
            f"is not UTF-8); a {what} is TOML"
        ) from None
    check_input_text(text, str(path), error)
    return text


def check_input_text(text: str, source: str, error: type[ValueError]) -> None:
    """Refuse TOML ``text`` longer than :data:`MAX_INPUT_BYTES` or whose arrays and inline
    tables nest deeper than :data:`MAX_INPUT_DEPTH`, before a parser sees it."""
    if len(text) > MAX_INPUT_BYTES:
        raise error(f"{source}: larger than {MAX_INPUT_BYTES} characters (1 MiB)")
    depth = toml_depth(text)
    if depth > MAX_INPUT_DEPTH:
        raise error(
            f"{source}: arrays or inline tables nested {depth} deep; at most "
            f"{MAX_INPUT_DEPTH} are read"
        )


def toml_depth(text: str) -> int:
    """The deepest nesting of ``[``/``{`` in TOML ``text`` outside strings and comments (a
    table header counts too: at most 2). An unterminated string ends the scan (the parser
    refuses the file then)."""
    depth = deepest = i = 0
    while i < len(text):
        c = text[i]
        if c == "#":
            i = text.find("\n", i)
            if i < 0:
                break
        elif c in "\"'":
            i = _string_end(text, i)
            if i < 0:
                break
            continue
        elif c in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif c in "]}":
            depth = max(depth - 1, 0)
        i += 1
    return deepest


def _string_end(text: str, i: int) -> int:
    """Index just past the TOML string that opens at ``i`` (-1 if it never closes)."""
    quote = text[i] * 3 if text.startswith(text[i] * 3, i) else text[i]
    j = i + len(quote)
    while (k := text.find(quote, j)) >= 0:
        escapes = len(text[j:k]) - len(text[j:k].rstrip("\\"))
        if quote[0] == '"' and escapes % 2:  # an escaped quote inside a basic string
            j = k + 1
            continue
        return k + len(quote)
    return -1


def read_reference(path: Path) -> ParameterSet:
    """Read a model's reference parameter file, which defines names, units and kinds."""
    raw = _read_toml(path)
    specs: dict[str, ParameterSpec] = {}
    values: dict[str, float] = {}
    for key, entry in raw.items():
        if not isinstance(entry, dict):
            raise ParameterError(f"{path}: [{key}] must be a table with value/unit/kind/source")
        for needed in ("value", "unit", "kind", "source"):
            if needed not in entry:
                raise ParameterError(f"{path}: [{key}] is missing {needed!r}")
        if entry["kind"] not in KINDS:
            raise ParameterError(
                f"{path}: [{key}] kind must be one of {', '.join(KINDS)}; got {entry['kind']!r}"
            )
        spec = ParameterSpec(
            key, entry["unit"], entry["kind"], entry["source"], entry.get("description", "")
        )
        specs[key] = spec
        values[key] = _check_value(key, entry["value"], spec, str(path))
    return ParameterSet(values, specs, str(path))


def read_user_file(path: Path, reference: ParameterSet) -> ParameterSet:
    """Read a user's complete parameter file against the reference schema."""
    raw = _read_toml(Path(path))
    where = str(path)
    values: dict[str, float] = {}
    for key, entry in raw.items():
        _check_known(key, reference.specs, where)
        spec = reference.specs[key]
        if isinstance(entry, dict):
            if "value" not in entry:
                raise ParameterError(f"{where}: [{key}] has no 'value'")
            unit = entry.get("unit", spec.unit)
            if unit != spec.unit:
                raise ParameterError(
                    f"{where}: [{key}] unit must be {spec.unit!r} (values are SI); got {unit!r}"
                )
            kind = entry.get("kind", spec.kind)
            if kind != spec.kind:
                raise ParameterError(
                    f"{where}: [{key}] kind must be {spec.kind!r} (the model's); got {kind!r}"
                )
            entry = entry["value"]
        values[key] = _check_value(key, entry, spec, where)
    missing = [k for k in reference.specs if k not in values]
    if missing:
        shown = ", ".join(missing[:8]) + (" ..." if len(missing) > 8 else "")
        raise ParameterError(f"{where}: missing {len(missing)} parameter(s): {shown}")
    ordered = {k: values[k] for k in reference.specs}
    return ParameterSet(ordered, reference.specs, where)


def parse_assignments(items: Iterable[str], *, where: str = "--set") -> dict[str, float]:
    """Parse ``NAME=VALUE`` strings (the CLI's ``--set``) into a mapping of floats."""
    out: dict[str, float] = {}
    for item in items:
        name, sep, text = item.partition("=")
        name = name.strip()
        if not sep or not name:
            raise ParameterError(f"{where}: expected NAME=VALUE; got {item!r}")
        try:
            out[name] = float(text)
        except ValueError:
            raise ParameterError(
                f"{where}: [{name}] value must be a number; got {text!r}"
            ) from None
    return out
