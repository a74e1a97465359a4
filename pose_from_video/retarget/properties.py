"""Scene settings of the retarget (``scene.pose_from_video_retarget``): source and target
armatures, the rig preset, the editable bone map and the options, and their one conversion to
core's ``RetargetConfig`` (``retarget_config_from_settings``).

The settings class adds and removes its scene pointer itself (``register`` / ``unregister``
class methods), so it is registered like any class in ``retarget.CLASSES``.
"""

import bpy
from bpy.props import (
    BoolProperty,
    CollectionProperty,
    EnumProperty,
    IntProperty,
    PointerProperty,
    StringProperty,
)

from ...core.body.canonical import CANONICAL_JOINTS
from ...core.errors import InputError
from ...core.retarget.rig_map import BoneMap, load_rig_presets, strip_prefix
from ...core.retarget.transfer import RetargetConfig
from .. import armature
from ..quadruped import armature as quadruped_armature
from ..quadruped import retarget as quadruped_retarget
from . import bridge

NO_JOINT = "NONE"
JOINT_ITEMS = [(NO_JOINT, "-", "Not mapped: the bone keeps its rest pose")] + [
    (name, name.replace("_", " ").title(), f"Follows the canonical {name} joint's bone")
    for name in CANONICAL_JOINTS
]

_preset_items_cache: list = []  # Blender needs the strings of dynamic enum items kept alive


def _preset_items(self, context):
    try:
        presets = bridge.rig_presets()
    except ValueError:  # a broken user preset: the built-in ones still work
        presets = load_rig_presets()
    items = [("auto", "Auto-Detect", "The preset whose bones the rig has, else name patterns")]
    items += [(name, name, p.description or name) for name, p in sorted(presets.items())]
    _preset_items_cache[:] = items
    return _preset_items_cache


_quadruped_items_cache: list = []


def _quadruped_preset_items(self, context):
    items = [("auto", "Auto-Detect", "The preset whose bones the rig has, else name patterns")]
    items += [(n, n, n) for n in quadruped_retarget.quadruped_preset_names()]
    _quadruped_items_cache[:] = items
    return _quadruped_items_cache


def _is_result(self, obj: bpy.types.Object) -> bool:
    return armature.is_result_armature(obj) or quadruped_armature.is_quadruped_armature(obj)


def _is_armature(self, obj: bpy.types.Object) -> bool:
    return obj.type == "ARMATURE"


def _row_edited(self, context) -> None:
    context.scene.pose_from_video_retarget.mapping_edited = True


class PoseFromVideoRigMapRow(bpy.types.PropertyGroup):
    """One row of the bone map: a target bone and the canonical joint it follows."""

    bone: StringProperty(name="Bone", description="Bone of the target armature")
    joint: EnumProperty(
        name="Joint",
        description="Canonical joint whose bone this bone follows",
        items=JOINT_ITEMS,
        default=NO_JOINT,
        update=_row_edited,
    )


class PoseFromVideoRetargetSettings(bpy.types.PropertyGroup):
    """Per-scene retarget settings: what onto what, with which bone map and options."""

    source: PointerProperty(
        name="Source",
        description="Result armature whose motion is transferred (human or quadruped)",
        type=bpy.types.Object,
        poll=_is_result,
    )
    target: PointerProperty(
        name="Target",
        description="The animator's armature that receives the motion as a new action",
        type=bpy.types.Object,
        poll=_is_armature,
    )
    preset: EnumProperty(
        name="Rig Preset",
        description="Bone map preset (presets/rigs and the user's presets)",
        items=_preset_items,
    )
    quadruped_preset: EnumProperty(
        name="Quadruped Rig Preset",
        description="Bone map of an animal rig, for a quadruped source (presets/quadruped/rigs)",
        items=_quadruped_preset_items,
    )
    mapping: CollectionProperty(type=PoseFromVideoRigMapRow)
    mapping_index: IntProperty(name="Active Row", default=0)
    mapping_target: StringProperty(
        name="Mapped Armature", description="The armature the bone map rows belong to"
    )
    mapping_preset: StringProperty(
        name="Mapped With", description="The preset (or 'fuzzy') that filled the rows"
    )
    mapping_edited: BoolProperty(name="Edited", description="A row was changed by hand")
    hips_bone: StringProperty(name="Hips", description="Bone that carries the pelvis translation")
    root_bone: StringProperty(
        name="Root",
        description="Bone that carries the ground path (Unreal/engine rigs); empty: the hips",
    )
    foot_lock: BoolProperty(
        name="Foot Locking",
        description="Pin feet during ground contacts (leg IK), against foot skate",
        default=True,
    )
    keep_source_scale: BoolProperty(
        name="Keep Source Scale",
        description="Move the root as far as the source did, instead of scaling the path by "
        "the ratio of leg lengths",
        default=False,
    )
    in_place: BoolProperty(
        name="In Place", description="Drop the horizontal root motion", default=False
    )
    preset_name: StringProperty(
        name="Preset Name", description="Name of the user preset to save the bone map as"
    )
    last_report: StringProperty(name="Last Retarget", description="Summary of the last retarget")

    @classmethod
    def register(cls) -> None:
        bpy.types.Scene.pose_from_video_retarget = PointerProperty(type=cls)

    @classmethod
    def unregister(cls) -> None:
        if hasattr(bpy.types.Scene, "pose_from_video_retarget"):
            del bpy.types.Scene.pose_from_video_retarget


def retarget_config_from_settings(settings: PoseFromVideoRetargetSettings) -> RetargetConfig:
    """The core RetargetConfig for these settings (the one place they are converted)."""
    return RetargetConfig(
        keep_source_scale=settings.keep_source_scale,
        in_place=settings.in_place,
        foot_lock=settings.foot_lock,
    )


def fill_mapping(
    settings: PoseFromVideoRetargetSettings, obj: bpy.types.Object, bone_map: BoneMap
) -> None:
    """Rows for every bone of ``obj``, with the joints of ``bone_map`` (a core BoneMap)."""
    settings.mapping.clear()
    for name in obj.data.bones.keys():
        row = settings.mapping.add()
        row.bone = name
        row["joint"] = JOINT_INDEX[bone_map.bones.get(name, NO_JOINT)]  # no update callback
    settings.mapping_target = obj.name
    settings.mapping_preset = bone_map.preset
    settings.mapping_edited = False
    settings.hips_bone = bone_map.hips
    settings.root_bone = bone_map.root
    settings.mapping_index = 0


def bone_map_from_settings(settings: PoseFromVideoRetargetSettings, bone_names) -> BoneMap:
    """The core BoneMap of the rows (for an armature with ``bone_names``)."""
    names = set(bone_names)
    bones = {
        row.bone: row.joint
        for row in settings.mapping
        if row.joint != NO_JOINT and row.bone in names
    }
    if settings.hips_bone not in bones:
        raise InputError(
            f"expected the hips bone {settings.hips_bone!r} among the mapped bones, got "
            f"{sorted(bones)[:12]}: map it or pick another hips bone"
        )
    if settings.root_bone and settings.root_bone not in names:
        raise InputError(
            f"expected the root bone {settings.root_bone!r} in the armature, got no such bone"
        )
    preset = "user" if settings.mapping_edited else settings.mapping_preset or "user"
    origin = bridge.rig_presets().get(settings.mapping_preset)
    properties = {} if origin is None else dict(origin.properties)
    properties = {
        actual: props
        for actual in names
        for bare, props in properties.items()
        if strip_prefix(actual) == bare
    }
    return BoneMap(bones, settings.hips_bone, settings.root_bone, preset, properties)


JOINT_INDEX = {item[0]: i for i, item in enumerate(JOINT_ITEMS)}

CLASSES = (PoseFromVideoRigMapRow, PoseFromVideoRetargetSettings)
