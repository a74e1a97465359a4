"""The video feature's sidebar panels, in the "Pose from Video" tab: the Clip Editor's (joint
markers, tracking, key frames, track files and the reconstruction) and the 3D View's (the
active result and the knowledge base)."""

import bpy

from ...core.errors import InputError
from .. import armature
from ..quadruped.armature import MARKERS_KEY, QUADRUPED_KEY, is_quadruped_armature
from . import bridge, kb, keyframes, marker_sets, properties
from .markers import clip_from_context


class POSE_FROM_VIDEO_PT_clip(bpy.types.Panel):
    """Markers, tracking and reconstruction of the clip's person"""

    bl_idname = "POSE_FROM_VIDEO_PT_clip"
    bl_label = "Pose from Video"
    bl_space_type = "CLIP_EDITOR"
    bl_region_type = "UI"
    bl_category = "Pose from Video"

    def draw(self, context: bpy.types.Context) -> None:
        layout = self.layout
        clip = clip_from_context(context)
        if clip is None:
            layout.label(text="Open a Movie Clip", icon="INFO")
            return
        settings = context.scene.pose_from_video

        col = layout.column(align=True)
        col.prop(settings, "species", text="")
        col.prop(settings, "kb_path", text="")
        col.label(text=_species_line(clip, settings), icon="INFO")
        col.prop(settings, "marker_set", text="")
        row = col.row(align=True)
        row.operator("pose_from_video.add_markers", icon="TRACKER")
        detected = row.operator("pose_from_video.add_markers", text="Detect", icon="VIEWZOOM")
        detected.detect = True
        sizes = layout.column(align=True)
        sizes.use_property_split = True
        sizes.prop(settings, "pattern_size")
        sizes.prop(settings, "search_size")

        layout.prop(settings, "tracking_method", text="")
        row = layout.row(align=True)
        row.operator(
            "pose_from_video.track", text="Backwards", icon="TRACKING_BACKWARDS"
        ).backwards = True
        row.operator(
            "pose_from_video.track", text="Forwards", icon="TRACKING_FORWARDS"
        ).backwards = False

        frame = bridge.clip_frame_index(clip, context.scene.frame_current)
        is_key = frame in keyframes.keyframes_of_clip(clip)
        row = layout.row(align=True)
        row.operator(
            "pose_from_video.mark_keyframe",
            text="Key Frame" if is_key else "Not a Key Frame",
            icon="KEYFRAME_HLT" if is_key else "KEYFRAME",
            depress=is_key,
        )
        row.operator(
            "pose_from_video.next_residual_frame", text="Next Large Residual", icon="NEXT_KEYFRAME"
        )
        is_known = frame in keyframes.known_pose_frames(clip)
        layout.operator(
            "pose_from_video.mark_known_pose",
            text="Known Pose" if is_known else "Pose Known from Armature",
            icon="ARMATURE_DATA",
            depress=is_known,
        )

        col = layout.column(align=True)
        row = col.row(align=True)
        row.operator("pose_from_video.import_tracks", text="Import", icon="IMPORT")
        row.operator("pose_from_video.export_tracks", text="Export", icon="EXPORT")
        col.operator("pose_from_video.import_openpose", icon="IMPORT")

        col = layout.column(align=True)
        col.operator("pose_from_video.reconstruct", icon="ARMATURE_DATA")
        col.operator("pose_from_video.resolve_around_frame", icon="FILE_REFRESH")
        col.operator("pose_from_video.build_kb", icon="FILE_REFRESH")


def _species_line(clip: bpy.types.MovieClip, settings) -> str:
    """Whose markers the clip has and which species the knowledge base is."""
    try:
        kb_set = properties.active_marker_set(settings)
    except InputError:
        kb_set = "?"
    clip_set = marker_sets.clip_marker_set(clip) if bridge.joint_tracks(clip) else "none"
    return f"Clip markers: {clip_set}, knowledge base: {kb_set}"


def active_result(context: bpy.types.Context) -> bpy.types.Object | None:
    """The active object if it is a result armature, else the scene's last result."""
    obj = context.active_object
    if armature.is_result_armature(obj):
        return obj
    settings = getattr(context.scene, "pose_from_video", None)
    last = bpy.data.objects.get(settings.result_name) if settings else None
    return last if armature.is_result_armature(last) else None


class POSE_FROM_VIDEO_PT_result(bpy.types.Panel):
    """Summary of the active reconstruction and its exports"""

    bl_idname = "POSE_FROM_VIDEO_PT_result"
    bl_label = "Result"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Pose from Video"

    def draw(self, context: bpy.types.Context) -> None:
        layout = self.layout
        obj = active_result(context)
        if obj is None and is_quadruped_armature(context.active_object):
            _draw_quadruped(layout, context.active_object)
            return
        if obj is None:
            layout.label(text="No result yet: Reconstruct in the Clip Editor", icon="INFO")
            return
        summary = armature.result_summary(obj)
        col = layout.column(align=True)
        col.label(text=obj.name, icon="ARMATURE_DATA")
        col.label(text=f"Clip: {summary.get('clip', '?')}")
        col.label(text=f"{summary['frames']} frames at {summary['fps']:g} fps")
        col.label(text=f"Mean residual: {summary['mean_residual_px']:.1f} px")
        col.label(text=f"Preset: {summary.get('preset', '?')}, k = {summary.get('k', '?')}")
        if obj is not context.active_object:
            layout.label(text="Select it to re-solve or export", icon="RESTRICT_SELECT_OFF")
        layout.operator("pose_from_video.next_residual_frame", icon="NEXT_KEYFRAME")
        layout.operator_menu_enum("pose_from_video.resolve", "preset", icon="FILE_REFRESH")
        row = layout.row(align=True)
        row.operator("pose_from_video.export_bvh", text="BVH", icon="EXPORT")
        row.operator("pose_from_video.export_fbx", text="FBX", icon="EXPORT")


def _draw_quadruped(layout: bpy.types.UILayout, obj: bpy.types.Object) -> None:
    """The summary of a quadruped result (its markers' meta)."""
    meta = obj[MARKERS_KEY].get("meta", {})
    col = layout.column(align=True)
    col.label(text=obj.name, icon="ARMATURE_DATA")
    col.label(text=f"Markers: {obj[QUADRUPED_KEY]}, clip: {meta.get('clip', '?')}")
    col.label(text=f"{meta.get('frames_solved', '?')} frames solved at {meta.get('fps', 0):g} fps")
    col.label(text=f"Mean residual: {meta.get('mean_residual_px', float('nan')):.1f} px")
    col.label(text=f"Knowledge base: {meta.get('kb_poses', '?')} poses")
    layout.operator("pose_from_video.next_residual_frame", icon="NEXT_KEYFRAME")


class POSE_FROM_VIDEO_PT_knowledge_base(bpy.types.Panel):
    """The MoCap knowledge base the solver retrieves poses from"""

    bl_idname = "POSE_FROM_VIDEO_PT_knowledge_base"
    bl_label = "Knowledge Base"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Pose from Video"

    def draw(self, context: bpy.types.Context) -> None:
        layout = self.layout
        settings = context.scene.pose_from_video
        layout.prop(settings, "species")
        layout.prop(settings, "kb_path")
        layout.label(text=kb.status(context))
        layout.operator("pose_from_video.build_kb", icon="FILE_REFRESH")


CLASSES = (POSE_FROM_VIDEO_PT_clip, POSE_FROM_VIDEO_PT_result, POSE_FROM_VIDEO_PT_knowledge_base)
