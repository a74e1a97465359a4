"""Whose markers a Movie Clip carries: the human joints or a quadruped marker set.

A clip's joint tracks are named by one *marker set* (``core.formats.marker_sets``): ``"human"``,
the 19 canonical joints, or a quadruped set of ``presets/quadruped/`` (``"dog"``, ``"horse"``),
whose preset also gives each marker's track colour, its default place on a side view (for
*Add Joint Markers*) and the bones the overlay draws between markers. *Add Joint Markers* and
*Import Tracks* record the set on the clip (``clip["pose_from_video_marker_set"]``); a clip
without the property is human unless its tracks carry names only a quadruped set has. The
species of a saved knowledge-base folder comes from its ``meta.json``.
"""

import json
from functools import lru_cache
from pathlib import Path

import bpy
import numpy as np

from ...core.body.canonical import CANONICAL_JOINTS, CANONICAL_PARENTS
from ...core.errors import InputError
from ...core.formats.marker_sets import HUMAN, marker_names, marker_set_names
from ...core.knowledge.features import load_feature_sets
from ...core.quadruped.knowledge_base import FORMAT as QUADRUPED_KB_FORMAT
from ...core.quadruped.markers import MarkerSet, load_marker_set

CLIP_PROP = "pose_from_video_marker_set"

SPECIES_ITEMS = [
    (
        name,
        name.capitalize(),
        "The 19 canonical joints of a person"
        if name == HUMAN
        else f"The {name} markers of presets/quadruped/{name}.toml",
    )
    for name in marker_set_names()
]


def is_quadruped(marker_set: str) -> bool:
    return marker_set != HUMAN


@lru_cache(maxsize=8)
def quadruped(marker_set: str) -> MarkerSet:
    """The quadruped MarkerSet ``marker_set`` (presets/quadruped/NAME.toml)."""
    return load_marker_set(marker_set)


def trackable_names(marker_set: str, choice: str = "ALL") -> tuple[str, ...]:
    """The names *Add Joint Markers* creates: for humans the joints of ``choice`` (F5, F14 or
    ALL); for a quadruped its F5 (head and paws) for "F5", else every marker a camera can see
    (all but the virtual ones, which are computed from others)."""
    if not is_quadruped(marker_set):
        return CANONICAL_JOINTS if choice == "ALL" else load_feature_sets()[choice]
    ms = quadruped(marker_set)
    if choice == "F5":
        return tuple(m for m in ms.features["F5"] if m not in ms.virtual)
    return ms.physical


def clip_marker_set(clip: bpy.types.MovieClip) -> str:
    """The clip's marker set: its property, else a quadruped set if the clip has tracks named
    only by that set's markers (a dog's ``withers``), else human."""
    value = clip.get(CLIP_PROP)
    if isinstance(value, str) and value in marker_set_names():
        return value
    names = {t.name for t in clip.tracking.tracks}
    if names and not names & set(CANONICAL_JOINTS) - {"head"}:
        for other in marker_set_names():
            if is_quadruped(other) and names & set(marker_names(other)) - {"head"}:
                return other
    return HUMAN


def set_clip_marker_set(clip: bpy.types.MovieClip, marker_set: str) -> None:
    """Record the clip's marker set; InputError if it has joint tracks of another set."""
    current = clip_marker_set(clip)
    if current != marker_set:
        tracks = clip.tracking.tracks
        taken = [n for n in marker_names(current) if n in tracks]
        if taken:
            raise InputError(
                f"expected clip {clip.name!r} without joint tracks of another marker set for "
                f"{marker_set!r} markers, got {current!r} tracks {taken[:5]} (delete them or "
                "use another clip)"
            )
    clip[CLIP_PROP] = marker_set


def kb_marker_set(folder: str | Path) -> str:
    """The marker set of a saved knowledge-base folder (``python -m core kb build``): a
    quadruped knowledge base's set, else human; InputError if it is not a knowledge base."""
    path = Path(folder) / "meta.json"
    try:
        meta = json.loads(path.read_text())
    except FileNotFoundError:
        raise InputError(f"expected a knowledge-base folder with meta.json, got {folder}") from None
    except (OSError, json.JSONDecodeError) as e:
        raise InputError(f"{path}: expected a readable JSON file, got {e}") from None
    if not isinstance(meta, dict):
        raise InputError(f"{path}: expected a JSON object, got {type(meta).__name__}")
    if meta.get("format") != QUADRUPED_KB_FORMAT:
        return HUMAN
    species = meta.get("species") or Path(str(meta.get("marker_set", ""))).stem
    if species not in marker_set_names():
        raise InputError(
            f"{path}: expected the species of a quadruped knowledge base, one of "
            f"{list(marker_set_names())[1:]}, got {species!r}"
        )
    return species


def track_colour(marker_set: str, name: str) -> tuple[float, float, float] | None:
    """The preset's colour of marker ``name`` (None for humans or a marker without one)."""
    if not is_quadruped(marker_set):
        return None
    return quadruped(marker_set).colours.get(name)


def layout_px(marker_set: str, names, image_size: tuple[int, int]) -> np.ndarray:
    """(n, 2) pixels y down of the preset's side-view layout of a quadruped (``layout``),
    filling half the frame's width, centred: default marker places to drag onto the animal."""
    ms = quadruped(marker_set)
    missing = [n for n in names if n not in ms.layout]
    if missing:
        raise InputError(f"{ms.path or ms.name}: expected a [layout] entry for {missing}")
    xy = np.array([ms.layout[n] for n in ms.physical if n in ms.layout])
    width, height = image_size
    scale = min(
        0.5 * width / max(np.ptp(xy[:, 0]), 1e-9), 0.6 * height / max(np.ptp(xy[:, 1]), 1e-9)
    )
    centre = 0.5 * (xy.min(axis=0) + xy.max(axis=0))
    p = np.array([ms.layout[n] for n in names], dtype=np.float64).reshape(-1, 2)
    return np.column_stack(
        [width / 2 + scale * (p[:, 0] - centre[0]), height / 2 - scale * (p[:, 1] - centre[1])]
    )


def segment_pairs(names) -> list[tuple[str, str]]:
    """The (parent, child) name pairs a skeleton of points ``names`` is drawn with: canonical
    parents for human joints, the bones of the quadruped set that has every name otherwise."""
    names = tuple(names)
    if set(names) <= set(CANONICAL_JOINTS):
        return [
            (CANONICAL_JOINTS[p], child)
            for child, p in zip(CANONICAL_JOINTS, CANONICAL_PARENTS, strict=True)
            if p >= 0
        ]
    for other in marker_set_names():
        if is_quadruped(other) and set(names) <= set(marker_names(other)):
            return [(b.head, b.tail) for b in quadruped(other).bones]
    return []
