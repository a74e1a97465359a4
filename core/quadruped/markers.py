"""Quadruped marker sets and source presets, read from TOML and checked.

Seed ch. 8 works on markers, not on a skeleton (14 + 1 horse markers, Tab. 8.1). A *marker set*
(``presets/quadruped/<name>.toml``, format ``pose_from_video.quadruped_markers/1``) names the
markers, the root (withers), the heading marker (sacrum), the paws, left/right pairs, rigid
segments, virtual markers computed from others and the feature sets (F5: head and paws). A
*source preset* (``presets/quadruped/sources/<name>.toml``, ``pose_from_video.quadruped_source/1``)
maps one source's joints onto a marker set - a joint name, ``{between = [a, b], t = 0.5}`` or
``{mean = [a, b, ...]}`` as ``presets/skeletons/*.toml`` do for humans - and gives its reader,
units and up axis. Both are read by the project's one preset loader (``core.presets``): every
bad key or value raises one ``InputError`` naming the file and the field.

A marker set's ``[bones]`` table joins its markers into the bones of the marker armature a
solve becomes in Blender: ``name = {head = "marker", tail = "marker", parent = "bone"}``, parents
first, ``parent = ""`` (or none) for a child of the root bone at the root marker.
"""

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..presets import (
    INTEGER,
    NON_NEGATIVE,
    POSITIVE,
    PRESETS_DIR,
    STRING,
    STRINGS,
    Table,
    Value,
    check_preset,
    one_of,
    read_toml,
)

MARKER_SET_FORMAT = "pose_from_video.quadruped_markers/1"
SOURCE_FORMAT = "pose_from_video.quadruped_source/1"
PRESET_DIR = PRESETS_DIR / "quadruped"
SOURCE_DIR = PRESET_DIR / "sources"
READERS = ("bvh", "deepmimic_dog3d", "keypoint_csv", "marker_csv")
LEGS = ("left_front", "right_front", "left_hind", "right_hind")
"""The legs in the order of a marker set's ``paws``."""
CHAINS = ("neck", "tail", *LEGS)
"""The marker chains retargeting maps onto a rig's neck, tail and legs."""

_PAIRS = Value("a list of [a, b] pairs", lambda x: isinstance(x, list))
_SPEC_WORDS = "a joint name, {between = [a, b], t = 0.5} or {mean = [a, ...]}"
_SPEC = Value(_SPEC_WORDS, lambda x: isinstance(x, str | dict))
_NUMBERS = Value(
    "a list of numbers",
    lambda x: isinstance(x, list) and all(isinstance(v, int | float) for v in x),
)
_BONE = Table(
    keys={"head": STRING, "tail": STRING, "parent": STRING},
    required=("head", "tail"),
    expected='a table {head = "marker", tail = "marker", parent = "bone"}',
)
MARKER_SET_SCHEMA = Table(
    keys={
        "name": STRING,
        "description": STRING,
        "markers": STRINGS,
        "root": STRING,
        "heading": STRING,
        "paws": STRINGS,
        "mirror": _PAIRS,
        "segments": _PAIRS,
        "virtual": Table(values=_SPEC, expected="a table of marker = spec"),
        "features": Table(
            values=STRINGS, expected="a non-empty table of set = [markers]", non_empty=True
        ),
        "bones": Table(values=_BONE, expected="a non-empty table of bones", non_empty=True),
        "colours": Table(values=_NUMBERS, expected="a table of marker = [r, g, b]"),
        "layout": Table(values=_NUMBERS, expected="a table of marker = [forward, up]"),
        "chains": Table(keys={c: STRINGS for c in CHAINS}, required=LEGS),
    },
    required=("name", "markers", "root", "heading", "paws", "features"),
)
"""A marker set (presets/quadruped/NAME.toml), fields as :class:`MarkerSet`."""

SOURCE_SCHEMA = Table(
    keys={
        "name": STRING,
        "description": STRING,
        "reader": one_of(*READERS),
        "marker_set": STRING,
        "unit_scale": POSITIVE,
        "up_axis": one_of("y", "z"),
        "fps": NON_NEGATIVE,
        "points": STRINGS,
        "markers": Table(values=_SPEC, expected="a table of marker = spec", non_empty=True),
        "clips": Table(
            values=Table(
                keys={"clip_id": STRING, "first_frame": INTEGER},
                required=("clip_id", "first_frame"),
                expected='a table {clip_id = "...", first_frame = n >= 0}',
            )
        ),
    },
    required=("name", "reader", "marker_set", "unit_scale", "up_axis", "markers"),
)
"""A source preset (presets/quadruped/sources/NAME.toml), fields as :class:`SourcePreset`."""


@dataclass(frozen=True)
class MarkerBone:
    """One bone of a marker set's armature: from marker ``head`` to marker ``tail``, child of
    bone ``parent`` ("" for the armature's root bone, which sits at the root marker)."""

    name: str
    head: str
    tail: str
    parent: str = ""


@dataclass(frozen=True)
class MarkerSet:
    """The markers of one kind of animal.

    markers: names, the order of every (n_frames, n_markers, 3) array of this set.
    root, heading: the root marker (withers) and the marker the heading normalisation puts on
    the x-z plane (sacrum). paws: left front, right front, left hind, right hind.
    mirror: left/right pairs; segments: pairs on one rigid segment; virtual: marker -> spec
    computed from other markers of the set; features: set name -> markers.
    bones: the marker armature's bones (``pose_from_video/quadruped/armature.py``), parents
    first; every physical marker is the head or tail of one of them.
    colours: marker -> (r, g, b) in [0, 1], its track's colour in Blender (and its sphere in
    the demo); layout: marker -> (forward, up) metres from the root marker, where *Add Joint
    Markers* puts it on a side view of a standing animal.
    chains: ``CHAINS`` name -> markers from the body outwards, for retargeting: each leg from
    its root (withers / sacrum) to its paw (``paws`` order), the neck to the head, the tail.
    """

    name: str
    markers: tuple[str, ...]
    root: str
    heading: str
    paws: tuple[str, ...]
    features: dict
    mirror: tuple[tuple[str, str], ...] = ()
    segments: tuple[tuple[str, str], ...] = ()
    virtual: dict = field(default_factory=dict)
    bones: tuple[MarkerBone, ...] = ()
    colours: dict = field(default_factory=dict)
    layout: dict = field(default_factory=dict)
    chains: dict = field(default_factory=dict)
    description: str = ""
    path: str = ""

    @property
    def n_markers(self) -> int:
        return len(self.markers)

    def index(self, names) -> np.ndarray:
        """Indices (n,) of marker ``names``; InputError naming the unknown ones."""
        names = [names] if isinstance(names, str) else list(names)
        unknown = [n for n in names if n not in self.markers]
        if unknown:
            raise InputError(
                f"expected markers of set {self.name!r} {list(self.markers)}, got unknown {unknown}"
            )
        return np.array([self.markers.index(n) for n in names], dtype=np.int64)

    def mirror_index(self) -> np.ndarray:
        """(n_markers,) the index of each marker's mirror image (itself on the midline)."""
        out = np.arange(self.n_markers)
        for a, b in self.mirror:
            i, j = self.markers.index(a), self.markers.index(b)
            out[i], out[j] = j, i
        return out

    @property
    def physical(self) -> tuple[str, ...]:
        """Markers a source provides (all but the virtual ones)."""
        return tuple(m for m in self.markers if m not in self.virtual)


@dataclass(frozen=True)
class SourcePreset:
    """How one source maps onto a marker set.

    reader: one of ``READERS``; unit_scale: metres per source unit; up_axis: "y" or "z";
    fps: the frame rate of formats that do not store one (0 if the file says);
    points: column point names of a keypoint CSV; markers: marker -> spec (a name, between,
    mean); clips: file stem -> {"clip_id", "first_frame"} for files cut from another clip.
    """

    name: str
    reader: str
    marker_set: str
    unit_scale: float
    up_axis: str
    markers: dict
    fps: float = 0.0
    points: tuple[str, ...] = ()
    clips: dict = field(default_factory=dict)
    description: str = ""
    path: str = ""

    def source_names(self) -> set[str]:
        """The source joint / point names the ``[markers]`` table reads."""
        names: set[str] = set()
        for spec in self.markers.values():
            names.update([spec] if isinstance(spec, str) else spec.get("between", spec.get("mean")))
        return names


def _names(value: object, name: str, key: str, n: int | None = None) -> tuple[str, ...]:
    """A list of distinct strings (exactly ``n`` if given)."""
    ok = isinstance(value, list) and value and all(isinstance(v, str) and v for v in value)
    if not ok or len(set(value)) != len(value) or (n is not None and len(value) != n):
        size = f"{n} " if n is not None else ""
        raise InputError(f"{name}: expected {key} a list of {size}distinct names, got {value!r}")
    return tuple(value)


def _known(names, markers, name: str, key: str) -> None:
    unknown = [m for m in names if m not in markers]
    if unknown:
        raise InputError(f"{name}: expected {key} among the markers, got unknown {unknown}")


def check_spec(spec: object, name: str, key: str) -> None:
    """Raise InputError unless ``spec`` is a name, {between = [a, b], t} or {mean = [...]}."""
    if isinstance(spec, str) and spec:
        return
    if isinstance(spec, dict):
        if set(spec) <= {"between", "t"} and "between" in spec:
            _names(spec["between"], name, f"{key}.between", 2)
            t = spec.get("t", 0.5)
            if not isinstance(t, (int, float)) or isinstance(t, bool) or not 0.0 <= t <= 1.0:
                raise InputError(f"{name}: expected {key}.t a number in [0, 1], got {t!r}")
            return
        if set(spec) == {"mean"}:
            _names(spec["mean"], name, f"{key}.mean")
            return
    raise InputError(
        f"{name}: expected {key} a joint name, {{between = [a, b], t = 0.5}} or "
        f"{{mean = [a, ...]}}, got {spec!r}"
    )


def _pairs(value: object, markers, name: str, key: str) -> tuple[tuple[str, str], ...]:
    if not isinstance(value, list):
        raise InputError(f"{name}: expected {key} a list of [a, b] pairs, got {value!r}")
    out = []
    for pair in value:
        a, b = _names(pair, name, key, 2)
        _known((a, b), markers, name, key)
        out.append((a, b))
    return tuple(out)


def marker_set_from_dict(d: dict, name: str = "<dict>", path: str = "") -> MarkerSet:
    """A checked MarkerSet from a parsed TOML table; ``name`` labels errors (the file name)."""
    d = check_preset(name, d, MARKER_SET_SCHEMA, MARKER_SET_FORMAT)
    markers = _names(d["markers"], name, "markers")
    for key in ("root", "heading"):
        _known([d[key]], markers, name, key)
    paws = _names(d["paws"], name, "paws", 4)
    _known(paws, markers, name, "paws")
    mirror = _pairs(d.get("mirror", []), markers, name, "mirror")
    segments = _pairs(d.get("segments", []), markers, name, "segments")
    virtual = d.get("virtual", {})
    _known(virtual, markers, name, "virtual")
    for marker, spec in virtual.items():
        check_spec(spec, name, f"virtual.{marker}")
        parts = [spec] if isinstance(spec, str) else spec.get("between", spec.get("mean"))
        bad = [p for p in parts if p not in markers or p in virtual]
        if bad:
            raise InputError(
                f"{name}: expected virtual.{marker} to use non-virtual markers, got {bad}"
            )
    features = {}
    for fname, fmarkers in d["features"].items():
        features[fname] = _names(fmarkers, name, f"features.{fname}")
        _known(features[fname], markers, name, f"features.{fname}")
    physical = tuple(m for m in markers if m not in virtual)
    return MarkerSet(
        name=d["name"],
        markers=markers,
        root=d["root"],
        heading=d["heading"],
        paws=paws,
        features=features,
        mirror=mirror,
        segments=segments,
        virtual=dict(virtual),
        bones=_bones(d.get("bones", {}), physical, d["root"], name),
        colours=_vectors(d.get("colours", {}), markers, name, "colours", 3, (0.0, 1.0)),
        layout=_vectors(d.get("layout", {}), physical, name, "layout", 2, (-10.0, 10.0)),
        chains=_chains(d.get("chains", {}), markers, paws, name),
        description=d.get("description", ""),
        path=path,
    )


def _vectors(table: dict, markers, name: str, key: str, n: int, bounds) -> dict:
    """A table of marker = [n numbers within bounds], checked; marker -> tuple of floats."""
    _known(table, markers, name, key)
    out = {}
    lo, hi = bounds
    for marker, value in table.items():
        ok = len(value) == n and all(not isinstance(v, bool) and lo <= v <= hi for v in value)
        if not ok:
            raise InputError(
                f"{name}: expected {key}.{marker} {n} numbers in [{lo:g}, {hi:g}], got {value!r}"
            )
        out[marker] = tuple(float(v) for v in value)
    return out


def _bones(table: dict, physical: tuple[str, ...], root: str, name: str):
    """The ``[bones]`` table as MarkerBones, checked: physical markers, parents listed first,
    and every physical marker reached (the root marker is the root bone's head)."""
    bones: list[MarkerBone] = []
    for bone, row in table.items():
        for key in ("head", "tail"):
            if row[key] not in physical:
                raise InputError(
                    f"{name}: expected bones.{bone}.{key} one of the physical markers "
                    f"{list(physical)}, got {row[key]!r}"
                )
        if row["head"] == row["tail"]:
            raise InputError(
                f"{name}: expected bones.{bone} between two markers, got {row['head']!r} twice"
            )
        parent = row.get("parent", "")
        if parent and parent not in [b.name for b in bones]:
            raise InputError(
                f'{name}: expected bones.{bone}.parent a bone listed before it (or "" for the '
                f"root bone), got {parent!r}"
            )
        bones.append(MarkerBone(bone, row["head"], row["tail"], parent))
    if bones:
        reached = {root} | {b.head for b in bones} | {b.tail for b in bones}
        missing = [m for m in physical if m not in reached]
        if missing:
            raise InputError(
                f"{name}: expected [bones] to reach every physical marker, missing {missing}"
            )
    return tuple(bones)


def _chains(table: dict, markers, paws, name: str) -> dict:
    """The ``[chains]`` table: at least two known markers each, legs ending at their paws."""
    out = {}
    for chain, names in table.items():
        names = _names(names, name, f"chains.{chain}")
        _known(names, markers, name, f"chains.{chain}")
        if len(names) < 2:
            raise InputError(f"{name}: expected chains.{chain} of 2 markers or more, got {names}")
        out[chain] = names
    for leg, paw in zip(LEGS, paws, strict=True):
        if leg in out and out[leg][-1] != paw:
            raise InputError(
                f"{name}: expected chains.{leg} to end at its paw {paw!r}, got {out[leg][-1]!r}"
            )
    return out


def source_from_dict(d: dict, marker_set: MarkerSet, name: str = "<dict>", path: str = ""):
    """A checked SourcePreset from a parsed TOML table, against its ``marker_set``."""
    d = check_preset(name, d, SOURCE_SCHEMA, SOURCE_FORMAT)
    if d["marker_set"] != marker_set.name:
        raise InputError(
            f"{name}: expected marker_set {marker_set.name!r}, got {d['marker_set']!r}"
        )
    fps = float(d.get("fps", 0.0))
    if d["reader"] in ("keypoint_csv", "marker_csv") and not fps > 0:
        raise InputError(f"{name}: expected fps > 0 for reader {d['reader']!r}, got {fps}")
    points = _names(d["points"], name, "points") if "points" in d else ()
    if d["reader"] == "keypoint_csv" and not points:
        raise InputError(f"{name}: expected a points list for reader 'keypoint_csv', got none")
    markers = d["markers"]
    missing = [m for m in marker_set.physical if m not in markers]
    extra = [m for m in markers if m not in marker_set.physical]
    if missing or extra:
        raise InputError(
            f"{name}: expected [markers] for exactly the markers of set {marker_set.name!r} "
            f"{list(marker_set.physical)}, got missing {missing}, unknown {extra}"
        )
    for marker, spec in markers.items():
        check_spec(spec, name, f"markers.{marker}")
    preset = SourcePreset(
        name=d["name"],
        reader=d["reader"],
        marker_set=d["marker_set"],
        unit_scale=float(d["unit_scale"]),
        up_axis=d["up_axis"],
        markers=dict(markers),
        fps=fps,
        points=points,
        clips=_clips(d.get("clips", {}), name),
        description=d.get("description", ""),
        path=path,
    )
    if points:
        unknown = sorted(preset.source_names() - set(points))
        if unknown:
            raise InputError(f"{name}: expected [markers] to read names of points, got {unknown}")
    return preset


def _clips(clips: dict, name: str) -> dict:
    out = {}
    for stem, row in clips.items():
        if row["first_frame"] < 0:
            raise InputError(
                f"{name}: expected [clips.{stem}] first_frame an integer >= 0, "
                f"got {row['first_frame']!r}"
            )
        out[stem] = dict(row)
    return out


def _preset_path(name_or_path: str | Path, folder: Path) -> Path:
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.parent != Path("."):
        return p
    path = folder / f"{name_or_path}.toml"
    if not path.is_file():
        known = sorted(q.stem for q in folder.glob("*.toml"))
        raise InputError(f"expected a preset of {known} in {folder}, got {str(name_or_path)!r}")
    return path


def load_marker_set(name_or_path: str | Path = "dog") -> MarkerSet:
    """A marker set by name (``presets/quadruped/<name>.toml``) or from a TOML file."""
    path = _preset_path(name_or_path, PRESET_DIR)
    return marker_set_from_dict(read_toml(path, "marker set"), path.name, str(path))


def load_source_preset(name_or_path: str | Path) -> tuple[SourcePreset, MarkerSet]:
    """A source preset by name (``presets/quadruped/sources/<name>.toml``) or file, and the
    marker set it maps onto."""
    path = _preset_path(name_or_path, SOURCE_DIR)
    d = read_toml(path, "source preset")
    set_name = d.get("marker_set")
    if not isinstance(set_name, str):
        raise InputError(f"{path.name}: expected marker_set a marker set name, got {set_name!r}")
    marker_set = load_marker_set(set_name)
    return source_from_dict(d, marker_set, path.name, str(path)), marker_set


def mapped_positions(positions: np.ndarray, names, specs: dict, targets, label: str) -> np.ndarray:
    """Marker positions from source positions by the specs of a preset.

    Parameters
    ----------
    positions : (n_frames, n_source, 3) source joint or point positions.
    names : the n_source names of ``positions``' second axis.
    specs : target -> a name, {"between": [a, b], "t": t} or {"mean": [...]}.
    targets : the target names in output order.
    label : names the preset / file in errors.

    Returns
    -------
    (n_frames, len(targets), 3) float64.
    """
    index = {n: i for i, n in enumerate(names)}
    unknown = sorted({n for t in targets for n in _parts(specs[t])} - set(index))
    if unknown:
        raise InputError(f"{label}: expected source joints {unknown}, not found in {list(names)}")
    p = np.asarray(positions, dtype=np.float64)
    out = np.empty((p.shape[0], len(targets), 3))
    for j, target in enumerate(targets):
        spec = specs[target]
        if isinstance(spec, str):
            out[:, j] = p[:, index[spec]]
        elif "between" in spec:
            a, b = spec["between"]
            t = float(spec.get("t", 0.5))
            out[:, j] = (1.0 - t) * p[:, index[a]] + t * p[:, index[b]]
        else:
            out[:, j] = p[:, [index[n] for n in spec["mean"]]].mean(axis=1)
    return out


def _parts(spec) -> list[str]:
    return [spec] if isinstance(spec, str) else list(spec.get("between", spec.get("mean", [])))


def with_virtual(physical: np.ndarray, marker_set: MarkerSet) -> np.ndarray:
    """All markers (n_frames, n_markers, 3) from the physical ones (n_frames, n_physical, 3)
    (``marker_set.physical`` order), virtual markers computed by their specs."""
    physical = np.asarray(physical, dtype=np.float64)
    if not marker_set.virtual:
        return physical
    specs = {m: m for m in marker_set.physical} | marker_set.virtual
    return mapped_positions(
        physical, marker_set.physical, specs, marker_set.markers, marker_set.name
    )
