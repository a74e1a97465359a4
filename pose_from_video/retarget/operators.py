"""Retarget a result onto the animator's own armature.

- ``pose_from_video.retarget_detect``: fill the bone map rows of the target (preset by name, the
  detected preset, or name patterns); the user may then fix any row.
- ``pose_from_video.retarget``: bake the source's motion onto the target as a new action.
- ``pose_from_video.retarget_save_preset``: save the rows as a user rig preset.
"""

from dataclasses import dataclass

import bpy
from bpy.props import StringProperty

from ...core.errors import InputError
from ...core.retarget.rig_map import BoneMap
from ...core.retarget.transfer import RetargetConfig, RetargetResult, TargetRig, retarget
from .. import armature
from ..quadruped import armature as quadruped_armature
from ..quadruped import retarget as quadruped_retarget
from . import bake, bridge, properties


def _is_source(obj: bpy.types.Object | None) -> bool:
    return armature.is_result_armature(obj) or quadruped_armature.is_quadruped_armature(obj)


def _settings(context: bpy.types.Context):
    return context.scene.pose_from_video_retarget


def target_of(context: bpy.types.Context) -> bpy.types.Object | None:
    """The chosen target, else the active armature if it is not a result."""
    settings = _settings(context)
    if settings.target is not None:
        return settings.target
    obj = context.active_object
    if obj is not None and obj.type == "ARMATURE" and not _is_source(obj):
        return obj
    return None


def source_of(context: bpy.types.Context) -> bpy.types.Object | None:
    """The chosen source, else the active result armature (human or quadruped), else the
    scene's last result."""
    if _settings(context).source is not None:
        return _settings(context).source
    for obj in (
        context.active_object,
        bpy.data.objects.get(context.scene.pose_from_video.result_name),
    ):
        if _is_source(obj):
            return obj
    return None


def ensure_mapping(
    context: bpy.types.Context, obj: bpy.types.Object, preset: str | None = None
) -> BoneMap:
    """The rows' bone map for ``obj``, filling the rows first if they belong to another rig (or
    ``preset`` asks for a fresh map)."""
    settings = _settings(context)
    if preset is not None or settings.mapping_target != obj.name or not settings.mapping:
        bone_map = bridge.bone_map_for(obj, preset or settings.preset)
        properties.fill_mapping(settings, obj, bone_map)
    return properties.bone_map_from_settings(settings, obj.data.bones.keys())


@dataclass
class RetargetRequest:
    """Everything a retarget needs, read from Blender; ``run`` touches core only."""

    source: bridge.SourceMotion
    rig: TargetRig
    bone_map: BoneMap
    config: RetargetConfig

    def run(self) -> RetargetResult:
        return retarget(
            self.source.positions, self.source.fps, self.rig, self.bone_map, self.config
        )


def summary(result: RetargetResult, source_name: str, target_name: str, action_name: str) -> str:
    """One line for the report: the new action, the root scale and the foot skate."""
    skate = ", ".join(
        f"{side[0].upper()} {before:.1f} -> {after:.1f} cm"
        for side, (before, after) in result.skate_cm.items()
    )
    return (
        f"Retargeted '{source_name}' onto '{target_name}' as action '{action_name}' "
        f"({result.rotations.shape[0]} frames, root scale {result.scale:.2f}); foot skate {skate}"
    )


class POSE_FROM_VIDEO_OT_retarget_detect(bpy.types.Operator):
    """Map the target armature's bones to the canonical joints (preset, detected or by name)"""

    bl_idname = "pose_from_video.retarget_detect"
    bl_label = "Detect Bone Map"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        if target_of(context) is None:
            cls.poll_message_set("Pick a target armature")
            return False
        return True

    def execute(self, context: bpy.types.Context) -> set[str]:
        obj = target_of(context)
        if quadruped_armature.is_quadruped_armature(source_of(context)):
            return self._detect_quadruped(context, obj)
        try:
            bridge.check_target(obj)
            bone_map = ensure_mapping(context, obj, preset=_settings(context).preset)
        except InputError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        _settings(context).target = obj
        missing = bone_map.unmapped_joints()
        self.report(
            {"WARNING"} if missing else {"INFO"},
            f"Bone map of '{obj.name}' from {bone_map.preset}: {len(bone_map.bones)} bones"
            + (f"; unmapped joints: {', '.join(missing)}" if missing else ""),
        )
        return {"FINISHED"}

    def _detect_quadruped(self, context: bpy.types.Context, obj: bpy.types.Object) -> set[str]:
        try:
            bone_map = quadruped_retarget.quadruped_bone_map_for(
                obj, _settings(context).quadruped_preset
            )
        except InputError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        _settings(context).target = obj
        missing = bone_map.unmapped_parts()
        self.report(
            {"WARNING"} if missing else {"INFO"},
            f"Quadruped bone map of '{obj.name}' from {bone_map.preset}: "
            f"{len(bone_map.bones)} bones, hips '{bone_map.hips}'"
            + (f"; unmapped: {', '.join(missing)}" if missing else ""),
        )
        return {"FINISHED"}


class POSE_FROM_VIDEO_OT_retarget(bpy.types.Operator):
    """Transfer the result's motion onto the target armature as a new action (the target's own
    action is kept)"""

    bl_idname = "pose_from_video.retarget"
    bl_label = "Retarget"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        if source_of(context) is None:
            cls.poll_message_set("Pick a result armature as the source")
            return False
        if target_of(context) is None:
            cls.poll_message_set("Pick a target armature")
            return False
        return True

    def execute(self, context: bpy.types.Context) -> set[str]:
        settings = _settings(context)
        source_obj, target = source_of(context), target_of(context)
        if quadruped_armature.is_quadruped_armature(source_obj):
            return self._quadruped(context, source_obj, target)
        try:
            request = RetargetRequest(
                source=bridge.source_from_result_armature(source_obj),
                rig=bridge.target_rig_from_armature(target, world=True),
                bone_map=ensure_mapping(context, target),
                config=properties.retarget_config_from_settings(settings),
            )
            result = request.run()
        except InputError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        action = bake.bake_retarget(target, result, request.source, request.bone_map)
        settings.source, settings.target = source_obj, target
        settings.last_report = summary(result, source_obj.name, target.name, action.name)
        self.report({"INFO"}, settings.last_report)
        off = action[bake.RETARGET_PROP].get("constraint_error")
        if off is not None and off["rotation_deg"] > 1.0:
            self.report(
                {"WARNING"},
                f"Constraints keep the mapped bones up to {off['rotation_deg']:.1f} degrees off "
                "the motion: map the rig's controls (e.g. preset 'rigify'), not deform bones",
            )
        if result.unmapped_joints:
            self.report(
                {"WARNING"},
                "Unmapped canonical joints (no bone follows them): "
                + ", ".join(result.unmapped_joints),
            )
        return {"FINISHED"}

    def _quadruped(self, context, source_obj, target) -> set[str]:
        """A quadruped result onto an animal rig (its quadruped preset, detected or by names)."""
        settings = _settings(context)
        try:
            bridge.check_target(target)
            action, result, bone_map = quadruped_retarget.retarget_quadruped_onto(
                quadruped_retarget.quadruped_source(source_obj, context.scene),
                target,
                properties.retarget_config_from_settings(settings),
                settings.quadruped_preset,
            )
        except InputError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        settings.source, settings.target = source_obj, target
        settings.last_report = quadruped_retarget.summary(
            result, source_obj.name, target.name, action.name
        )
        self.report({"INFO"}, settings.last_report)
        off = action[bake.RETARGET_PROP].get("constraint_error")
        if off is not None and off["rotation_deg"] > 1.0:
            self.report(
                {"WARNING"},
                f"Constraints keep the mapped bones up to {off['rotation_deg']:.1f} degrees off "
                "the motion: map the rig's controls (e.g. preset 'rigify_wolf_generated')",
            )
        if result.unmapped_joints:
            self.report({"WARNING"}, "No bones follow the " + ", ".join(result.unmapped_joints))
        return {"FINISHED"}


class POSE_FROM_VIDEO_OT_retarget_save_preset(bpy.types.Operator):
    """Save the bone map rows as a rig preset of your own (in the add-on's user folder)"""

    bl_idname = "pose_from_video.retarget_save_preset"
    bl_label = "Save Bone Map as Preset"
    bl_options = {"REGISTER"}

    name: StringProperty(name="Name", description="Preset name (letters, digits, '_', '-', '.')")

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        settings = _settings(context)
        if not settings.mapping:
            cls.poll_message_set("Detect a bone map first")
            return False
        return True

    def execute(self, context: bpy.types.Context) -> set[str]:
        settings = _settings(context)
        name = self.name or settings.preset_name
        try:
            bone_map = properties.bone_map_from_settings(
                settings, [row.bone for row in settings.mapping]
            )
            preset = bridge.save_user_rig_preset(
                bone_map, name, f"saved from '{settings.mapping_target}'"
            )
        except InputError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        self.report({"INFO"}, f"Saved rig preset '{preset.name}' to {preset.path}")
        return {"FINISHED"}


CLASSES = (
    POSE_FROM_VIDEO_OT_retarget_detect,
    POSE_FROM_VIDEO_OT_retarget,
    POSE_FROM_VIDEO_OT_retarget_save_preset,
)
