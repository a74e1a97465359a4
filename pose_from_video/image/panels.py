"""The Clip Editor sidebar panel "Pose from Image": detect a photo's joints or click them in
order (the next one is named), skip hidden ones, then pose the armature at the current frame.
Detected joints are listed with their confidence (relative to the image's most confident one);
a marker the user moved is listed as moved (full confidence)."""

import bpy

from ...core.errors import InputError
from ..overlay import confidence_labels
from ..video.markers import clip_from_context
from . import bridge
from .operators import alternative_hint, guidance, target_hint


class POSE_FROM_VIDEO_PT_image(bpy.types.Panel):
    """Joints of one image and the pose at the current frame"""

    bl_idname = "POSE_FROM_VIDEO_PT_image"
    bl_label = "Pose from Image"
    bl_space_type = "CLIP_EDITOR"
    bl_region_type = "UI"
    bl_category = "Pose from Video"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context: bpy.types.Context) -> None:
        layout = self.layout
        clip = clip_from_context(context)
        if clip is None:
            layout.label(text="Open a photo or drawing as a Movie Clip", icon="INFO")
            return
        layout.operator("pose_from_video.detect_joints", icon="VIEWZOOM")
        layout.label(text=guidance(context), icon="RESTRICT_SELECT_OFF")
        row = layout.row(align=True)
        row.operator("pose_from_video.image_click_joints", icon="MOUSE_LMB")
        row.operator("pose_from_video.image_skip_joint", text="Skip", icon="FORWARD")
        frame = context.scene.frame_current - clip.frame_start + 1
        states = bridge.joint_states(clip, frame)
        placed = sum(s == "placed" for s in states.values())
        skipped = sum(s == "skipped" for s in states.values())
        layout.label(text=f"{placed} placed, {skipped} skipped of {len(states)}")
        _draw_confidences(layout, clip, frame)
        layout.operator("pose_from_video.pose_from_image", icon="ARMATURE_DATA")
        layout.label(text=target_hint(context))
        hint = alternative_hint(context)
        if hint is not None:
            active = context.view_layer.objects.active
            posed = bridge.posed_with_alternative(context.scene, clip.name, active)
            entry = bridge.alternative_at(posed, context.scene.frame_current)
            box = layout.box()
            box.label(text=hint, icon="MOD_MIRROR")
            keyed = "mirrored alternative" if entry["alternative_keyed"] else "first reading"
            box.label(text=f"{posed.name}: {keyed} keyed")
            text = (
                "Back to First Reading"
                if entry["alternative_keyed"]
                else "Use Mirrored Alternative"
            )
            box.operator(
                "pose_from_video.use_mirrored_alternative", text=text, icon="ARROW_LEFTRIGHT"
            )


def _draw_confidences(layout, clip, frame: int) -> None:
    """A box listing the detected joints at the frame: confidence in %, or "moved"."""
    try:
        labels = confidence_labels(clip, frame)
    except InputError as e:
        layout.label(text=str(e), icon="ERROR")
        return
    if not labels:
        return
    box = layout.box()
    box.label(text="Detected (best joint = 100%)", icon="VIEWZOOM")
    grid = box.grid_flow(columns=2, even_columns=True)
    for name, text, _ in labels:
        grid.label(text=f"{name.replace('_', ' ')}: {text}")


CLASSES = (POSE_FROM_VIDEO_PT_image,)
