"""The project's presets (``presets/`` beside ``core/``, data only) and the one TOML loader.

Every kind of TOML preset (feature sets, skeleton families, rig bone maps, video- and
image-solver settings) declares a schema, a :class:`Table` of keys whose values are
:class:`Value` checks or nested tables, and reads its files with :func:`load_preset`. A file
that does not fit raises :class:`~core.errors.InputError` with one line naming the file and
the field, what was expected and what arrived::

    pfv.toml: expected weight_power a number > 0, got 0
    pfv.toml: expected keys among ['name', 'variant', ...], got ['speed']
    image.toml: expected [weights] keys ['angles', 'positions', 'projection'], missing ['angles']
    features.toml: expected format 'pose_from_video.features/1', got None

Checks that need more than one value (a rig's ``hips`` must be one of its ``[bones]``) stay
with their preset kind and word their errors with :func:`preset_error`.
"""

import math
import re
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from . import checks
from .errors import InputError

PRESETS_DIR = Path(__file__).resolve().parent.parent / "presets"
"""``presets/`` of the checkout or of the installed extension."""
_MAX_TOML_BYTES = 16 << 20  # a preset is a few kilobytes


@dataclass(frozen=True)
class Value:
    """A check of one TOML value: ``accepts(value)`` and the words for what it wants."""

    expected: str
    accepts: Callable[[object], bool]


@dataclass(frozen=True)
class Table:
    """A TOML table's schema.

    keys : the known keys and their schemas; a key not among them is an error.
    values : instead of ``keys``, a schema for every key of a table whose keys are data
        (bone names, feature-set names).
    required : keys that must be present.
    expected : the words for the table as a value ("a table", "a non-empty table of ...").
    non_empty : at least one key.
    """

    keys: Mapping[str, "Value | Table"] = field(default_factory=dict)
    values: "Value | Table | None" = None
    required: tuple[str, ...] = ()
    expected: str = "a table"
    non_empty: bool = False


def _number(x: object) -> bool:
    """A finite int or float (not a bool): TOML's inf and nan are no settings."""
    return checks.is_number(x) and (isinstance(x, int) or math.isfinite(x))


def _integer(x: object) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _strings(x: object) -> bool:
    return isinstance(x, list) and all(isinstance(s, str) for s in x)


STRING = Value("a string", lambda x: isinstance(x, str))
BOOLEAN = Value("true or false", lambda x: isinstance(x, bool))
NUMBER = Value("a finite number", _number)
POSITIVE = Value("a number > 0", lambda x: _number(x) and x > 0)
NON_NEGATIVE = Value("a number >= 0", lambda x: _number(x) and x >= 0)
INTEGER = Value("an integer", _integer)
COUNT = Value("an integer > 0", lambda x: _integer(x) and x > 0)
STRINGS = Value("a list of strings", _strings)


def number(lo: float, hi: float, unit: str = "") -> Value:
    """A finite number within [lo, hi] ("a number in [0, 1e+06]"); integers are compared
    exactly, so one of 400 digits is refused, not overflowed."""
    words = f"a number in [{lo:g}, {hi:g}]" + (f" {unit}" if unit else "")
    return Value(words, lambda x: _number(x) and lo <= x <= hi)


def integer(lo: int, hi: int) -> Value:
    """An integer (not a bool or float) within [lo, hi] ("an integer in [1, 10000000]")."""
    return Value(f"an integer in [{lo}, {hi}]", lambda x: _integer(x) and lo <= x <= hi)


def one_of(*choices: object) -> Value:
    """A value equal to one of ``choices`` ("expected variant ch4 or ch5")."""
    words = ", ".join(map(str, choices[:-1])) + f" or {choices[-1]}" if len(choices) > 1 else ""
    return Value(words or str(choices[0]), lambda x: type(x) is not bool and x in choices)


def read_toml(path: str | Path, what: str = "preset") -> dict:
    """A TOML file's table; ``what`` names the file's kind in the error when it cannot be read.

    Raises
    ------
    InputError : "<path>: expected a readable <what> TOML file, got <what came>" for a path
        that is no readable file (none, a folder, a broken link, a device); "<name>: expected
        valid TOML, got ..." (or UTF-8 text, numbers Python can read, nesting at most
        ``checks.MAX_JSON_DEPTH`` deep).
    """
    path = Path(path)
    problem = checks.file_problem(path, _MAX_TOML_BYTES)
    if problem:
        raise InputError(f"{path}: expected a readable {what} TOML file, got {problem}")
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except OSError as exc:
        raise InputError(
            f"{path}: expected a readable {what} TOML file, got {exc.strerror}"
        ) from exc
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{path.name}: expected valid TOML, got {exc}") from exc
    except UnicodeDecodeError as exc:
        raise InputError(f"{path.name}: expected UTF-8 TOML text, got {exc.reason}") from None
    except RecursionError:
        raise InputError(
            f"{path.name}: expected TOML nested at most {checks.MAX_JSON_DEPTH} deep, got "
            "deeper than the parser can go"
        ) from None
    except ValueError as exc:  # an integer of more than 4300 digits
        raise InputError(f"{path.name}: expected TOML numbers Python can read, got {exc}") from None
    if checks.json_depth(data) > checks.MAX_JSON_DEPTH:
        raise InputError(
            f"{path.name}: expected tables and arrays nested at most {checks.MAX_JSON_DEPTH} "
            f"deep, got more"
        )
    return data


def load_preset(
    path: str | Path, schema: Table, what: str = "preset", format: str | None = None
) -> dict:
    """Read a TOML preset and check it against ``schema``.

    Parameters
    ----------
    path : the TOML file.
    schema : its top-level table.
    what : the preset's kind, for the error when the file cannot be read ("feature sets").
    format : the ``format`` value the file must declare (checked first: it says what the file
        is); None for preset kinds without one. The key is then part of the file, not of
        ``schema``.

    Returns
    -------
    The file's table, as read (defaults are the caller's).

    Raises
    ------
    InputError : one line naming the file and the field, expected vs got.
    """
    return check_preset(path, read_toml(path, what), schema, format)


def check_preset(path: str | Path, data: dict, schema: Table, format: str | None = None) -> dict:
    """Check a preset's parsed table against ``schema`` as :func:`load_preset` does; ``path``
    (a file or just its name) labels the errors. Returns ``data`` without its ``format`` key
    when ``format`` is given."""
    path = Path(path)
    if format is not None:
        if data.get("format") != format:
            raise InputError(f"{path.name}: expected format {format!r}, got {data.get('format')!r}")
        data = {k: v for k, v in data.items() if k != "format"}
    _check_table(path, (), data, schema)
    return data


def preset_error(path: str | Path, key: str, expected: str, got: object) -> InputError:
    """The error for a preset value that fails a check of its preset kind (raise it).

    ``key`` is the field as the messages show it: ``"hips"``, ``"[weights] prior"``.
    """
    return InputError(f"{Path(path).name}: expected {key} {expected}, got {checks.show(got)}")


def _label(parts: tuple[str, ...]) -> str:
    """'[weights] ' for keys of table weights, '' at the top level."""
    return f"[{'.'.join(map(_toml_key, parts))}] " if parts else ""


def _toml_key(key: str) -> str:
    return key if re.fullmatch(r"[A-Za-z0-9_-]+", key) else '"' + key.replace('"', '\\"') + '"'


def _check_table(path: Path, parts: tuple[str, ...], data: dict, schema: Table) -> None:
    label = _label(parts)
    absent = [k for k in schema.required if k not in data]
    # an absent required table is checked as empty: the error names the keys it lacks
    missing = [k for k in absent if not isinstance(schema.keys.get(k), Table)]
    if missing:
        raise InputError(
            f"{path.name}: expected {label}keys {list(schema.required)}, missing {missing}"
        )
    if schema.values is None:
        unknown = [k for k in data if k not in schema.keys]
        if unknown:
            raise InputError(
                f"{path.name}: expected {label}keys among {list(schema.keys)}, got {unknown}"
            )
    for key, value in [*data.items(), *((k, {}) for k in absent)]:
        sub = schema.values if schema.values is not None else schema.keys[key]
        where = label + _toml_key(key)
        if isinstance(sub, Table):
            if not isinstance(value, dict) or (sub.non_empty and not value):
                raise preset_error(path, where, sub.expected, value)
            _check_table(path, (*parts, key), value, sub)
        elif not sub.accepts(value):
            raise preset_error(path, where, sub.expected, value)
