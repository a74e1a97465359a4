"""The 3D View sidebar's "Retarget" panel: source and target, the bone map, options, bake."""

import bpy

from ..quadruped.armature import is_quadruped_armature
from .operators import source_of, target_of


class POSE_FROM_VIDEO_UL_rig_map(bpy.types.UIList):
    """Bone map rows: a target bone and the canonical joint it follows (editable)"""

    bl_idname = "POSE_FROM_VIDEO_UL_rig_map"

    def draw_item(self, context, layout, data, item, icon, active_data, active_property, index):
        row = layout.row(align=True)
        mapped = item.joint != "NONE"
        row.label(text=item.bone, icon="BONE_DATA" if mapped else "BLANK1")
        row.prop(item, "joint", text="")

    def filter_items(self, context, data, propname):
        rows = getattr(data, propname)
        flags = [self.bitflag_filter_item] * len(rows)
        if self.filter_name:
            pattern = self.filter_name.lower()
            flags = [self.bitflag_filter_item if pattern in row.bone.lower() else 0 for row in rows]
        return flags, []


class POSE_FROM_VIDEO_PT_retarget(bpy.types.Panel):
    """Transfer a result's motion onto the animator's armature"""

    bl_idname = "POSE_FROM_VIDEO_PT_retarget"
    bl_label = "Retarget"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Pose from Video"

    def draw(self, context: bpy.types.Context) -> None:
        layout = self.layout
        settings = context.scene.pose_from_video_retarget
        col = layout.column(align=True)
        col.prop(settings, "source")
        col.prop(settings, "target")
        source, target = source_of(context), target_of(context)
        if settings.source is None and source is not None:
            col.label(text=f"Source: {source.name}", icon="INFO")
        if settings.target is None and target is not None:
            col.label(text=f"Target: {target.name} (active)", icon="INFO")

        row = layout.row(align=True)
        quadruped = is_quadruped_armature(source)
        row.prop(settings, "quadruped_preset" if quadruped else "preset", text="")
        row.operator("pose_from_video.retarget_detect", text="Detect", icon="VIEWZOOM")
        rows = settings.mapping and target is not None and settings.mapping_target == target.name
        if rows and not quadruped:
            edited = " (edited)" if settings.mapping_edited else ""
            layout.label(text=f"Bone map: {settings.mapping_preset}{edited}")
            layout.template_list(
                "POSE_FROM_VIDEO_UL_rig_map", "", settings, "mapping", settings, "mapping_index"
            )
            col = layout.column(align=True)
            col.prop_search(settings, "hips_bone", target.data, "bones")
            col.prop_search(settings, "root_bone", target.data, "bones")
            row = layout.row(align=True)
            row.prop(settings, "preset_name", text="")
            save = row.operator(
                "pose_from_video.retarget_save_preset", text="Save", icon="FILE_TICK"
            )
            save.name = settings.preset_name

        col = layout.column(align=True)
        col.prop(settings, "foot_lock")
        col.prop(settings, "keep_source_scale")
        col.prop(settings, "in_place")
        layout.operator("pose_from_video.retarget", icon="ARMATURE_DATA")
        if settings.last_report:
            box = layout.box()
            for part in settings.last_report.split("; "):
                box.label(text=part)


CLASSES = (POSE_FROM_VIDEO_UL_rig_map, POSE_FROM_VIDEO_PT_retarget)
