"""Bone maps: which bones of an animator's rig follow which canonical joint.

A rig preset (``presets/rigs/NAME.toml``) is data: the bone names of one rig family mapped to
canonical joints, the bones that must exist for the preset to be detected, and where the root
motion goes (onto the hips bone, or onto a separate root bone as Mixamo-to-engine and Unreal
rigs expect). A bone maps to the canonical joint whose *bone* it follows: the joint's segment
towards its primary child (``LeftArm`` -> ``left_shoulder``, the upper arm), so several rig bones
may share one canonical joint (``Hips`` and ``Spine`` -> ``pelvis``; a clavicle -> ``chest``;
twist bones -> their limb's joint). Rigs no preset fits get a fuzzy map from name patterns
(``.L/_L/Left/l_`` sides, ``mixamorig:``-style prefixes, keywords such as ``forearm``/``calf``).

Example preset::

    name = "mixamo"
    detect = ["Hips", "LeftUpLeg", "LeftForeArm"]
    hips = "Hips"
    root = ""                 # a bone name: root motion goes there instead of the hips
    priority = 0              # breaks ties between presets that all fit (higher wins)
    [bones]
    Hips = "pelvis"
    LeftArm = "left_shoulder"
    [properties]              # custom properties the bake keys (e.g. Rigify's IK/FK switch)
    "upper_arm_parent.L" = { IK_FK = 1.0 }
"""

import re
from dataclasses import dataclass, field
from pathlib import Path

from ..body.canonical import CANONICAL_JOINTS, CANONICAL_PARENTS
from ..checks import show
from ..errors import InputError
from ..presets import (
    PRESETS_DIR,
    STRING,
    STRINGS,
    Table,
    integer,
    load_preset,
    number,
    preset_error,
)

RIG_PRESET_DIR = PRESETS_DIR / "rigs"


@dataclass(frozen=True)
class RigPreset:
    """One rig family's bone map (presets/rigs/NAME.toml); bone names without namespace."""

    name: str
    description: str
    detect: tuple[str, ...]
    bones: dict[str, str]
    hips: str
    root: str = ""
    priority: int = 0
    properties: dict[str, dict[str, float]] = field(default_factory=dict)
    path: Path | None = field(default=None, compare=False)


@dataclass(frozen=True)
class BoneMap:
    """A rig's bone map: actual rig bone names -> canonical joints, and the root-motion bones.

    ``preset`` names the preset it came from (``"fuzzy"`` for name patterns, ``"user"`` for an
    edited map). ``hips`` carries the pelvis translation; ``root`` (or "") the ground path.
    ``properties``: bone -> {custom property: value} the bake keys (its preset's).
    """

    bones: dict[str, str]
    hips: str
    root: str = ""
    preset: str = "user"
    properties: dict[str, dict[str, float]] = field(default_factory=dict)

    def unmapped_joints(self) -> tuple[str, ...]:
        """Canonical joints no bone follows, in canonical order."""
        used = set(self.bones.values())
        return tuple(j for j in CANONICAL_JOINTS if j not in used)


def strip_prefix(name: str) -> str:
    """'mixamorig:Hips' -> 'Hips', 'mixamorig1:Hips' -> 'Hips': namespaces never matter."""
    return name.rsplit(":", 1)[-1]


def _check_joints(bones: dict, where: str) -> None:
    bad = {b: j for b, j in bones.items() if j not in CANONICAL_JOINTS}
    if bad:
        raise InputError(
            f"{where}: expected canonical joints {list(CANONICAL_JOINTS)} as bone targets, "
            f"got {bad}"
        )


RIG_SCHEMA = Table(
    keys={
        "name": STRING,
        "description": STRING,
        "detect": STRINGS,
        "hips": STRING,
        "root": STRING,
        "priority": integer(-1000, 1000),
        "bones": Table(values=STRING, expected="a non-empty table of bone = joint", non_empty=True),
        "properties": Table(
            values=Table(values=number(-1e6, 1e6), expected="a table of custom property = number")
        ),
    },
    required=("name", "bones"),
)
"""A rig preset (presets/rigs/NAME.toml), fields as :class:`RigPreset`."""


def load_rig_presets(folders=None) -> dict[str, RigPreset]:
    """Rig presets by name from ``folders`` (default presets/rigs); later folders override."""
    folders = [RIG_PRESET_DIR] if folders is None else [Path(f) for f in folders]
    presets = {}
    for folder in folders:
        for path in sorted(folder.glob("*.toml")):
            d = load_preset(path, RIG_SCHEMA, "rig preset")
            bones = dict(d["bones"])
            _check_joints(bones, path.name)
            hips = d.get("hips", "")
            if hips not in bones:
                raise preset_error(path, "hips", "a bone of [bones]", hips)
            properties = d.get("properties", {})
            presets[d["name"]] = RigPreset(
                name=d["name"],
                description=d.get("description", ""),
                detect=tuple(d.get("detect", ())),
                bones=bones,
                hips=hips,
                root=d.get("root", ""),
                priority=d.get("priority", 0),
                properties={b: {k: float(v) for k, v in p.items()} for b, p in properties.items()},
                path=path,
            )
    return presets


def _toml_key(name: str) -> str:
    return name if re.fullmatch(r"[A-Za-z0-9_-]+", name) else _toml_string(name)


def _toml_string(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def save_rig_preset(bone_map: BoneMap, path: Path, name: str, description: str = "") -> RigPreset:
    """Write ``bone_map`` as a rig preset TOML at ``path`` (atomically); namespaces are dropped.

    The detection list is the map's hips and limb bones, so the preset recognises this rig.
    """
    path = Path(path)
    if not re.fullmatch(r"[A-Za-z0-9_.-]{1,64}", name) or set(name) == {"."}:
        raise InputError(
            f"expected a preset name of 1 to 64 letters, digits, '_', '-' or '.', got {show(name)}"
        )
    if not bone_map.bones:
        raise InputError("expected a bone map with at least one mapped bone, got none")
    _check_joints(bone_map.bones, name)
    bones = {strip_prefix(b): j for b, j in bone_map.bones.items()}
    firsts = {}
    for b, j in bones.items():
        firsts.setdefault(j, b)
    detect = [
        firsts[j] for j in ("left_hip", "left_knee", "left_elbow", "right_wrist") if j in firsts
    ]
    lines = [
        f"name = {_toml_string(name)}",
        f"description = {_toml_string(description)}",
        "detect = [" + ", ".join(_toml_string(b) for b in detect) + "]",
        f"hips = {_toml_string(strip_prefix(bone_map.hips))}",
        f"root = {_toml_string(strip_prefix(bone_map.root))}",
        "",
        "[bones]",
        *(f"{_toml_key(b)} = {_toml_string(j)}" for b, j in bones.items()),
    ]
    if bone_map.properties:
        lines += ["", "[properties]"]
        for b, props in bone_map.properties.items():
            values = ", ".join(f"{_toml_key(k)} = {float(v)!r}" for k, v in props.items())
            lines.append(f"{_toml_key(strip_prefix(b))} = {{ {values} }}")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".part")
    try:
        tmp.write_text("\n".join(lines) + "\n", encoding="utf-8")
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)
    return load_rig_presets([path.parent])[name]


def detect_rig_preset(bone_names, presets: dict[str, RigPreset]) -> RigPreset | None:
    """The preset whose detection bones all exist: the highest priority, then the one that maps
    the most of the rig's bones."""
    names = {strip_prefix(n) for n in bone_names}
    fits = [p for p in presets.values() if p.detect and set(p.detect) <= names]
    if not fits:
        return None
    return max(fits, key=lambda p: (p.priority, len(set(p.bones) & names), len(p.detect)))


def map_from_preset(bone_names, preset: RigPreset) -> BoneMap:
    """The rig's own bone names mapped by ``preset`` (namespaced names match their bare form)."""
    actual = {strip_prefix(n): n for n in bone_names}
    bones = {actual[b]: j for b, j in preset.bones.items() if b in actual}
    if preset.hips not in actual:
        raise InputError(
            f"expected the hips bone {preset.hips!r} of preset {preset.name!r} in the rig, "
            f"got bones {sorted(actual)[:12]}"
        )
    root = actual.get(preset.root, "")
    properties = {actual[b]: dict(p) for b, p in preset.properties.items() if b in actual}
    return BoneMap(bones, actual[preset.hips], root, preset.name, properties)


# Fuzzy matching: (keyword pattern on the side-less lower-case name, canonical joint stem).
# Order matters: the first matching rule wins ("forearm" before "arm", "upleg" before "leg").
_SKIP = re.compile(r"(^|[^a-z])(end|ik|pole|target|mch|org|tweak|twist|roll|null|nub)([^a-z]|$)")
_FUZZY_RULES = (
    (r"clavicle|collar|shoulder", "chest"),
    (r"forearm|lowerarm|lower_arm|elbow", "elbow"),
    (r"upperarm|upper_arm|shldr|^arm$|(^|[^a-z])arm", "shoulder"),
    (r"hand|wrist", "wrist"),
    (r"thigh|upleg|upperleg|up_leg|upper_leg", "hip"),
    (r"shin|calf|knee|lowerleg|lower_leg|^leg$|(^|[^a-z])leg", "knee"),
    (r"toe|ball", "foot"),
    (r"foot|ankle", "ankle"),
)
_CENTRE_RULES = (
    (r"^(hips?|pelvis)$", "pelvis"),
    (r"neck", "neck"),
    (r"^head$", "head"),
    (r"spine|abdomen|chest|torso|back", "spine"),
)
_SIDE_PATTERNS = (
    re.compile(r"(?i)(left|right)"),  # LeftArm, upperarm_left
    re.compile(r"^([LlRr])[_.\-\s]"),  # L_arm, l.arm
    re.compile(r"[_.\-\s]([LlRr])(?=$|[_.\-\s])"),  # thigh.L, upperarm_l, DEF-upper_arm.L.001
    re.compile(r"^([lr])(?=[A-Z])"),  # lShldr (Daz)
)


def side_and_stem(name: str) -> tuple[str, str]:
    """('left' | 'right' | '', the lower-case name without namespace, DEF- and side token)."""
    bare = re.sub(r"^(DEF|def)[-_]", "", strip_prefix(name))
    for pattern in _SIDE_PATTERNS:
        m = pattern.search(bare)
        if m:
            side = "left" if m.group(1)[0] in "Ll" else "right"
            stem = bare[: m.start(1)] + bare[m.end(1) :]
            return side, stem.strip(" ._-").lower()
    return "", bare.lower()


def fuzzy_bone_map(bone_names, parents) -> BoneMap:
    """A bone map from name patterns alone, for rigs no preset detects.

    Parameters
    ----------
    bone_names : the rig's bone names.
    parents : parent index per bone (-1 for roots), same order.

    The spine chain (spine/abdomen/chest/back bones, root to tip) maps its last bone to ``chest``
    and the others to ``spine``; a bone whose side-less name is hips/pelvis is the pelvis.
    """
    names = list(bone_names)
    depth = _depths(parents)
    bones: dict[str, str] = {}
    spine = []
    for i in sorted(range(len(names)), key=lambda i: depth[i]):
        side, stem = side_and_stem(names[i])
        if _SKIP.search(stem):
            continue
        if side:
            for pattern, joint in _FUZZY_RULES:
                if re.search(pattern, stem):
                    target = joint if joint == "chest" else f"{side}_{joint}"
                    if target == "chest" or target not in bones.values():
                        bones[names[i]] = target
                    break
        else:
            for pattern, joint in _CENTRE_RULES:
                if re.search(pattern, stem):
                    if joint == "spine":
                        spine.append(names[i])
                    elif joint not in bones.values():
                        bones[names[i]] = joint
                    break
    for k, b in enumerate(spine):
        bones[b] = "chest" if k == len(spine) - 1 and len(spine) > 1 else "spine"
    pelvis = [b for b, j in bones.items() if j == "pelvis"]
    if not pelvis and spine:
        bones[spine[0]] = "pelvis"
        pelvis = [spine[0]]
    if not pelvis:
        raise InputError(
            f"expected a hips or pelvis bone to carry the root motion, got bones {names[:12]}"
        )
    return BoneMap(bones, pelvis[0], "", "fuzzy")


def auto_bone_map(bone_names, parents, presets: dict[str, RigPreset], preset: str = "auto"):
    """The rig's bone map: ``preset`` by name, or (``"auto"``) the detected one, else fuzzy."""
    if preset != "auto":
        if preset not in presets:
            raise InputError(
                f"expected a rig preset of {['auto', *sorted(presets)]}, got {preset!r}"
            )
        return map_from_preset(bone_names, presets[preset])
    found = detect_rig_preset(bone_names, presets)
    if found is not None:
        return map_from_preset(bone_names, found)
    return fuzzy_bone_map(bone_names, parents)


def _depths(parents) -> list[int]:
    depth = []
    for p in parents:
        depth.append(0 if p < 0 else -1)
    changed = True
    while changed:
        changed = False
        for i, p in enumerate(parents):
            if depth[i] < 0 and depth[p] >= 0:
                depth[i] = depth[p] + 1
                changed = True
    return [d if d >= 0 else 0 for d in depth]


def primary_child(joint: str) -> str | None:
    """The canonical joint a joint's bone points to (None for leaves)."""
    from ..body.canonical import _FRAMES

    return _FRAMES[joint][0] if joint in _FRAMES else None


def canonical_parent(joint: str) -> str | None:
    p = CANONICAL_PARENTS[CANONICAL_JOINTS.index(joint)]
    return None if p < 0 else CANONICAL_JOINTS[p]
