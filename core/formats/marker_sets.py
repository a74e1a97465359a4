"""Which point names a track or marker file may carry: its *marker set*.

A file names its marker set in an optional ``"marker_set"`` field: ``"human"`` (the default, so
files written before quadrupeds read unchanged) means the 19 canonical human joints
(``core.body.canonical.CANONICAL_JOINTS``); any other value names a quadruped marker set,
``presets/quadruped/<name>.toml`` (``"dog"``, ``"horse"``), whose ``markers`` list is then the
allowed names. Only that list is read here (``core.quadruped.markers`` checks the rest of the
file); formats stay below the quadruped package in the import graph.
"""

import re
from functools import lru_cache

from .. import checks
from ..body.canonical import CANONICAL_JOINTS
from ..errors import InputError
from ..presets import PRESETS_DIR, read_toml

HUMAN = "human"
"""The marker set of the canonical human joints, the default of every file."""

QUADRUPED_DIR = PRESETS_DIR / "quadruped"
QUADRUPED_FORMAT = "pose_from_video.quadruped_markers/1"


def marker_set_names() -> tuple[str, ...]:
    """Every marker set a file may name: ``"human"`` and the quadruped presets, sorted."""
    found = sorted(p.stem for p in QUADRUPED_DIR.glob("*.toml"))
    return (HUMAN, *found)


def check_marker_set(value: object) -> str:
    """``value`` as a marker-set name: a string naming an existing set, else InputError."""
    known = marker_set_names()
    ok = isinstance(value, str) and re.fullmatch(r"[A-Za-z0-9_-]{1,64}", value) is not None
    if not ok or value not in known:
        raise InputError(f"expected marker_set one of {list(known)}, got {checks.show(value)}")
    return value


def marker_names(marker_set: str = HUMAN) -> tuple[str, ...]:
    """The point names of ``marker_set`` in its order, e.g. 17 for ``"dog"``; InputError if
    the set is unknown or its preset has no list of marker names."""
    return _names(check_marker_set(marker_set))


@lru_cache(maxsize=16)
def _names(marker_set: str) -> tuple[str, ...]:
    if marker_set == HUMAN:
        return tuple(CANONICAL_JOINTS)
    path = QUADRUPED_DIR / f"{marker_set}.toml"
    data = read_toml(path, "marker set")
    if data.get("format") != QUADRUPED_FORMAT:
        raise InputError(
            f"{path.name}: expected format {QUADRUPED_FORMAT!r}, got {data.get('format')!r}"
        )
    names = data.get("markers")
    if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
        raise InputError(
            f"{path.name}: expected markers a non-empty list of names, got {checks.show(names)}"
        )
    return tuple(names)


def check_point_names(names: tuple[str, ...], marker_set: str = HUMAN, noun: str = "joint") -> None:
    """InputError unless ``names`` are one or more distinct names of ``marker_set``.

    A name of another marker set (a dog's ``withers`` in a human file) is named as such, so the
    message says which ``marker_set`` the file should declare. ``noun`` words the empty case
    ("expected at least one joint of [...]").
    """
    allowed = marker_names(marker_set)
    label = "joint names of" if marker_set == HUMAN else f"marker names of set {marker_set!r},"
    if not names:
        of = "of" if marker_set == HUMAN else f"of set {marker_set!r},"
        raise InputError(f"expected at least one {noun} {of} {list(allowed)}, got none")
    unknown = [x for x in names if x not in allowed]
    if unknown:
        hint = _other_set(unknown, marker_set)
        raise InputError(f"expected {label} {list(allowed)}, got unknown {unknown}{hint}")
    if len(set(names)) != len(names):
        dup = sorted({x for x in names if names.count(x) > 1})
        what = "joint names" if marker_set == HUMAN else "marker names"
        raise InputError(f"expected unique {what}, got duplicates {dup}")


def _other_set(unknown: list[str], marker_set: str) -> str:
    """' (names of marker set 'dog': declare "marker_set": "dog")' or '' if none fits."""
    for other in marker_set_names():
        if other == marker_set:
            continue
        try:
            names = _names(other)
        except InputError:  # a broken preset does not hide the user's error
            continue
        if all(x in names for x in unknown):
            return f' (names of marker set {other!r}: the file should say "marker_set": "{other}")'
    return ""
