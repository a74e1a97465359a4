"""Quadruped bone maps: which bones of an animal rig follow which marker chain.

A quadruped has two limb chains in front and two behind, plus spine, neck, head and tail. A
quadruped rig preset (``presets/quadruped/rigs/NAME.toml``, format
``pose_from_video.quadruped_rig/1``) names them, each as bone lists (root to tip)::

    name = "rigify_wolf"
    detect = ["front_thigh.L", "thigh.L", "spine.011"]   # all present: this preset fits
    hips = "spine.004"        # carries the body: root motion, heading and pitch
    root = ""                 # a ground bone for the horizontal path instead (or "")
    priority = 0              # breaks ties between presets that all fit (higher wins)
    [body]
    neck = ["spine.009", "spine.010"]
    head = ["spine.011"]
    tail = ["spine.003", "spine.002", "spine.001", "spine"]
    [legs.left_front]         # and right_front, left_hind, right_hind
    upper = ["front_thigh.L"]                 # shoulder joint -> elbow (hip -> stifle)
    middle = ["front_shin.L"]                 # elbow -> wrist (stifle -> hock)
    lower = ["front_foot.L", "front_toe.L"]   # wrist -> paw tip (hock -> paw tip)
    [properties]              # custom properties the bake keys (Rigify's IK/FK switches)
    "front_thigh_parent.L" = { IK_FK = 1.0 }

Each group turns as one piece (its first bone turns, the others keep their rest pose under it).
Bones no group names (shoulder blades, pelvis bones, toes' children, the face) keep their rest
pose relative to their parent. Rigs no preset fits get a fuzzy map from name patterns: side
tokens as for human rigs (``core.retarget.rig_map.side_and_stem``), front / hind by keywords
(``front_``, ``fore``, arm / hand words against thigh / shin / foot words).
"""

import re
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import InputError
from ..presets import (
    INTEGER,
    NUMBER,
    STRING,
    STRINGS,
    Table,
    load_preset,
    preset_error,
)
from ..retarget.rig_map import side_and_stem, strip_prefix
from .markers import LEGS, PRESET_DIR

QUADRUPED_RIG_FORMAT = "pose_from_video.quadruped_rig/1"
QUADRUPED_RIG_DIR = PRESET_DIR / "rigs"
SEGMENTS = ("upper", "middle", "lower")
"""The three groups of a leg: shoulder (hip) joint -> elbow (stifle) -> wrist (hock) -> paw."""
BODY = ("neck", "head", "tail")

_LEG = Table(
    keys={s: STRINGS for s in SEGMENTS},
    required=SEGMENTS,
    expected="a table of upper, middle, lower = [bones]",
)
QUADRUPED_RIG_SCHEMA = Table(
    keys={
        "name": STRING,
        "description": STRING,
        "detect": STRINGS,
        "hips": STRING,
        "root": STRING,
        "priority": INTEGER,
        "body": Table(keys={k: STRINGS for k in BODY}),
        "legs": Table(keys={leg: _LEG for leg in LEGS}, required=LEGS),
        "properties": Table(
            values=Table(values=NUMBER, expected="a table of custom property = number")
        ),
    },
    required=("name", "hips", "legs"),
)
"""A quadruped rig preset, fields as :class:`QuadrupedBoneMap`."""


@dataclass(frozen=True)
class QuadrupedBoneMap:
    """A rig's quadruped bone map (actual bone names).

    hips: the bone that carries the body (root motion, heading, pitch); root: a ground bone
    for the horizontal path, or "". body: "neck" / "head" / "tail" -> bone tuple (absent
    parts keep the rest pose). legs: ``LEGS`` name -> (upper, middle, lower) bone tuples.
    preset: the preset's name ("fuzzy" for name patterns). properties: bone -> {custom
    property: value} the bake keys. detect: the bones that make a preset fit.
    """

    hips: str
    legs: dict
    body: dict = field(default_factory=dict)
    root: str = ""
    preset: str = "user"
    properties: dict = field(default_factory=dict)
    detect: tuple[str, ...] = ()
    priority: int = 0
    description: str = ""

    @property
    def bones(self) -> dict[str, str]:
        """Every mapped bone -> its group ("left_front.upper", "neck", ...), for reports."""
        out = {self.hips: "hips"}
        for part, bones in self.body.items():
            out.update(dict.fromkeys(bones, part))
        for leg, groups in self.legs.items():
            for segment, bones in zip(SEGMENTS, groups, strict=True):
                out.update(dict.fromkeys(bones, f"{leg}.{segment}"))
        return out

    def unmapped_parts(self) -> tuple[str, ...]:
        """Body parts no bone follows (their bones, if any, keep the rest pose)."""
        return tuple(p for p in BODY if not self.body.get(p))


def load_quadruped_rig_presets(folders=None) -> dict[str, QuadrupedBoneMap]:
    """Quadruped rig presets by name from ``folders`` (default presets/quadruped/rigs), with
    the bone names as written (``map_from_preset`` fits them to a rig)."""
    folders = [QUADRUPED_RIG_DIR] if folders is None else [Path(f) for f in folders]
    presets = {}
    for folder in folders:
        for path in sorted(folder.glob("*.toml")):
            d = load_preset(path, QUADRUPED_RIG_SCHEMA, "quadruped rig", QUADRUPED_RIG_FORMAT)
            legs = {leg: tuple(tuple(d["legs"][leg][s]) for s in SEGMENTS) for leg in LEGS}
            for leg, groups in legs.items():
                for segment, bones in zip(SEGMENTS, groups, strict=True):
                    if not bones:
                        raise preset_error(path, f"[legs.{leg}] {segment}", "a bone or more", [])
            properties = d.get("properties", {})
            presets[d["name"]] = QuadrupedBoneMap(
                hips=d["hips"],
                legs=legs,
                body={k: tuple(v) for k, v in d.get("body", {}).items() if v},
                root=d.get("root", ""),
                preset=d["name"],
                properties={b: {k: float(v) for k, v in p.items()} for b, p in properties.items()},
                detect=tuple(d.get("detect", ())),
                priority=d.get("priority", 0),
                description=d.get("description", ""),
            )
    return presets


def detect_quadruped_preset(bone_names, presets: dict[str, QuadrupedBoneMap]):
    """The preset whose detection bones all exist (highest priority, then most bones mapped),
    or None."""
    names = {strip_prefix(n) for n in bone_names}
    fits = [p for p in presets.values() if p.detect and set(p.detect) <= names]
    if not fits:
        return None
    return max(fits, key=lambda p: (p.priority, len(set(p.bones) & names), len(p.detect)))


def map_from_preset(bone_names, preset: QuadrupedBoneMap) -> QuadrupedBoneMap:
    """``preset`` on the rig's own bone names (namespaced names match their bare form); bones
    the rig lacks drop out, and a leg group or the hips left without bones is an error."""
    actual = {strip_prefix(n): n for n in bone_names}

    def fit(bones) -> tuple[str, ...]:
        return tuple(actual[b] for b in bones if b in actual)

    if preset.hips not in actual:
        raise InputError(
            f"expected the hips bone {preset.hips!r} of quadruped preset {preset.preset!r} in "
            f"the rig, got bones {sorted(actual)[:12]}"
        )
    legs = {leg: tuple(fit(g) for g in groups) for leg, groups in preset.legs.items()}
    empty = [
        f"{leg}.{s}" for leg, gs in legs.items() for s, g in zip(SEGMENTS, gs, strict=True) if not g
    ]
    if empty:
        raise InputError(
            f"expected the leg bones of quadruped preset {preset.preset!r} in the rig, got "
            f"none for {empty}"
        )
    return QuadrupedBoneMap(
        hips=actual[preset.hips],
        legs=legs,
        body={k: fit(v) for k, v in preset.body.items() if fit(v)},
        root=actual.get(preset.root, ""),
        preset=preset.preset,
        properties={actual[b]: dict(p) for b, p in preset.properties.items() if b in actual},
    )


# Fuzzy matching on the side-less lower-case name. Front limbs first: "front_thigh" is a
# front upper leg, "forefoot" a front lower leg.
_SKIP = re.compile(
    r"(^|[^a-z])(end|ik|fk_?pole|pole|target|mch|org|tweak|twist|roll|null|nub|parent|socket"
    r"|ctrl|ctl|helper|ear|eye|lid|lip|jaw|brow|nose|tongue|teeth|palm|pinky|ring|index|middle"
    r"|thumb|claw|mane|breast|belly)([^a-z0-9]|$|[0-9])"
)
_FRONT = re.compile(r"front|fore|^f_|arm|hand|humerus|radius|carpus|carpal|wrist|elbow")
_LIMB_RULES = (  # (pattern, segment); the first match wins
    (
        r"upper_?arm|humerus|(^|[^a-z])arm($|[^a-z])|front_?thigh|thigh|up_?leg|upper_?leg|femur",
        "upper",
    ),
    (
        r"fore_?arm|radius|ulna|front_?shin|shin|calf|lower_?leg|low_?leg|tibia|(^|[^a-z])leg($|[^a-z])",
        "middle",
    ),
    (
        r"hand|wrist|carp|front_?foot|fore_?foot|foot|hock|ankle|tars|meta|paw|hoof|toe|digit|pastern",
        "lower",
    ),
)
_CENTRE_RULES = (
    (r"tail", "tail"),
    (r"neck|cervical", "neck"),
    (r"^head$|skull|^head[^a-z]", "head"),
    (r"^(hips?|pelvis|root_?spine)$|spine|back|chest|torso|lumbar|thorax|loin|hips?$", "spine"),
)


def fuzzy_quadruped_map(bone_names, parents, rig_name: str = "the rig") -> QuadrupedBoneMap:
    """A quadruped bone map from name patterns, for rigs no preset detects.

    Parameters
    ----------
    bone_names : the rig's bone names.
    parents : parent index per bone (-1 for roots), same order.
    rig_name : names the rig in the error.

    Legs: a sided bone is front or hind by its keywords, and upper / middle / lower by its
    limb keywords; within a group, bones are kept root first. The hips: the midline spine bone
    nearest the hierarchy's root. InputError (one line) when a leg group is not found.
    """
    names = list(bone_names)
    depth = _depths(parents)
    order = sorted(range(len(names)), key=lambda i: (depth[i], i))
    legs = {leg: {s: [] for s in SEGMENTS} for leg in LEGS}
    body: dict[str, list[str]] = {"spine": [], "neck": [], "head": [], "tail": []}
    for i in order:
        side, stem = _side_and_stem(names[i])
        if _SKIP.search(stem):
            continue
        if side:
            for pattern, segment in _LIMB_RULES:
                if re.search(pattern, stem):
                    end = "front" if _FRONT.search(stem) else "hind"
                    legs[f"{side}_{end}"][segment].append(names[i])
                    break
        else:
            for pattern, part in _CENTRE_RULES:
                if re.search(pattern, stem):
                    body[part].append(names[i])
                    break
    missing = [f"{leg}.{s}" for leg in LEGS for s in SEGMENTS if not legs[leg][s]]
    if missing:
        found = sorted({b for leg in legs.values() for g in leg.values() for b in g})
        raise InputError(
            f"expected the four legs of a quadruped (upper, middle and lower bones, front and "
            f"hind, left and right) in {rig_name}, got none for {missing}; found leg bones "
            f"{found[:8]}: pick a quadruped rig preset or rename the leg bones"
        )
    hips = (body["spine"] or body["tail"] or [names[order[0]]])[0]
    return QuadrupedBoneMap(
        hips=hips,
        legs={leg: tuple(tuple(legs[leg][s]) for s in SEGMENTS) for leg in LEGS},
        body={p: tuple(bones) for p, bones in body.items() if bones and p != "spine"},
        preset="fuzzy",
    )


_SUFFIX_SIDE = re.compile(r"[._\-]([LlRr])((\.\d+)?)$")


def _side_and_stem(name: str) -> tuple[str, str]:
    """As ``side_and_stem``, but a trailing side token wins: Rigify's "r_toe.L" (rear toe,
    left) is a left bone."""
    bare = re.sub(r"^(DEF|def)[-_]", "", strip_prefix(name))
    m = _SUFFIX_SIDE.search(bare)
    if m:
        side = "left" if m.group(1) in "Ll" else "right"
        return side, (bare[: m.start()] + m.group(2)).strip(" ._-").lower()
    return side_and_stem(name)


def auto_quadruped_map(bone_names, parents, presets, preset: str = "auto", rig_name="the rig"):
    """The rig's quadruped map: ``preset`` by name, or (``"auto"``) the detected one, else
    fuzzy names."""
    if preset != "auto":
        if preset not in presets:
            raise InputError(
                f"expected a quadruped rig preset of {['auto', *sorted(presets)]}, got {preset!r}"
            )
        return map_from_preset(bone_names, presets[preset])
    found = detect_quadruped_preset(bone_names, presets)
    if found is not None:
        return map_from_preset(bone_names, found)
    return fuzzy_quadruped_map(bone_names, parents, rig_name)


def _depths(parents) -> list[int]:
    depth = [0] * len(parents)
    for i in range(len(parents)):
        p, d = parents[i], 0
        while p >= 0 and d <= len(parents):
            p, d = parents[p], d + 1
        depth[i] = d
    return depth
