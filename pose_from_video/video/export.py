"""Export a result armature: BVH (the solve itself) and FBX (the armature as animated).

The BVH writer is core's: ``armature.result_from_armature`` rebuilds the SolveResult stored on the
object (custom properties, so it survives saving the .blend) and ``SolveResult.save_bvh`` writes
it (Y up, metres, the result's own frame rate). It writes the motion as solved; edits to the
action since are not in it. FBX goes through Blender's exporter, baking the armature's action
as it plays in the scene, edits included.
"""

import math

import addon_utils
import bpy
from bpy.props import StringProperty
from bpy_extras.io_utils import ExportHelper

from ...core.errors import InputError
from ...core.outputs import outputs
from .. import armature
from ..reports import run_exporter

FBX_ARMATURE_OPTIONS = {
    "use_selection": True,
    "object_types": {"ARMATURE"},
    "add_leaf_bones": False,
    "bake_anim": True,
    "bake_anim_use_all_actions": False,
    "bake_anim_use_nla_strips": False,
    "bake_anim_simplify_factor": 0.0,
}
"""Blender FBX exporter settings for one selected armature and its action, baked on every frame
(used by the Export FBX operator and the batch ``retarget --fbx``)."""


def _active_result(context: bpy.types.Context) -> bpy.types.Object | None:
    obj = context.active_object
    return obj if armature.is_result_armature(obj) else None


class _ResultExport(ExportHelper):
    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        if _active_result(context) is None:
            cls.poll_message_set("Select an armature made by Reconstruct Motion")
            return False
        return True


class POSE_FROM_VIDEO_OT_export_bvh(_ResultExport, bpy.types.Operator):
    """Write the active result's motion as a BVH file (Y up, metres)"""

    bl_idname = "pose_from_video.export_bvh"
    bl_label = "Export BVH"
    bl_options = {"REGISTER"}

    filename_ext = ".bvh"
    filter_glob: StringProperty(default="*.bvh", options={"HIDDEN"})

    def execute(self, context: bpy.types.Context) -> set[str]:
        obj = _active_result(context)
        try:
            result = armature.result_from_armature(obj)
            with outputs([bpy.path.abspath(self.filepath)], "BVH") as (tmp,):
                result.save_bvh(tmp)
        except InputError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        except OSError as e:
            self.report({"ERROR"}, f"{self.filepath}: expected to write the BVH file, got {e}")
            return {"CANCELLED"}
        self.report({"INFO"}, f"Wrote {len(result.rotations)} frames to {self.filepath}")
        return {"FINISHED"}


class POSE_FROM_VIDEO_OT_export_fbx(_ResultExport, bpy.types.Operator):
    """Write the active result armature and its baked animation as an FBX file"""

    bl_idname = "pose_from_video.export_fbx"
    bl_label = "Export FBX"
    bl_options = {"REGISTER"}

    filename_ext = ".fbx"
    filter_glob: StringProperty(default="*.fbx", options={"HIDDEN"})

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        if not hasattr(bpy.ops.export_scene, "fbx"):
            cls.poll_message_set("Enable the bundled FBX format add-on")
            return False
        return super().poll(context)

    def execute(self, context: bpy.types.Context) -> set[str]:
        obj = _active_result(context)
        try:
            with outputs([bpy.path.abspath(self.filepath)], "FBX") as (tmp,):
                export_fbx(context, obj, tmp, shown=self.filepath)
        except InputError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        self.report({"INFO"}, f"Wrote '{obj.name}' to {self.filepath}")
        return {"FINISHED"}


def ensure_fbx_exporter() -> None:
    """Enable Blender's bundled FBX add-on if it is not (batch commands); InputError if there is
    none."""
    if not hasattr(bpy.ops.export_scene, "fbx"):
        addon_utils.enable("io_scene_fbx", default_set=False)
    if not hasattr(bpy.ops.export_scene, "fbx"):
        raise InputError("expected Blender's bundled FBX exporter, got none (io_scene_fbx)")


def export_fbx(context: bpy.types.Context, obj: bpy.types.Object, path, shown=None) -> None:
    """Write the result armature ``obj`` and its action, baked over the result's frames, to
    ``path`` with Blender's FBX exporter; InputError (one line, naming ``shown``, default
    ``path``) if it fails. The scene's frame range is the result's during the export and
    restored after."""
    frames, _ = armature.residual_frames(obj)
    scene = context.scene
    before = scene.frame_start, scene.frame_end
    # The exporter bakes the scene's frame range: make it the result's for the export.
    scene.frame_start = math.floor(frames[0])
    scene.frame_end = math.ceil(frames[-1])
    try:
        with context.temp_override(selected_objects=[obj], active_object=obj, object=obj):
            run_exporter(bpy.ops.export_scene.fbx, path, shown, **FBX_ARMATURE_OPTIONS)
    finally:
        scene.frame_start, scene.frame_end = before


CLASSES = (POSE_FROM_VIDEO_OT_export_bvh, POSE_FROM_VIDEO_OT_export_fbx)
