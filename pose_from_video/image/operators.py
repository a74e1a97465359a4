"""Operators for one image (a photo or a sketch loaded as a Movie Clip): click its joints in
order, then pose an armature at the current frame from them (seed ch. 6).

- ``pose_from_video.image_click_joints``: interactive; each left click in the Clip Editor
  places the next joint (the header says which), S skips it, Backspace takes the last one
  back, Enter or Esc ends.
- ``pose_from_video.image_place_joint``: place the next joint at a given position (scripts).
- ``pose_from_video.image_skip_joint``: the next joint is not visible; skip it.
- ``pose_from_video.detect_joints``: the shipped 2D detector (``core.detect``) finds the
  person's 14 joints on the current frame and puts them on it as markers, coloured by confidence
  (red low, green high); joints the user placed stay. An undo step takes them back.
- ``pose_from_video.pose_from_image``: solve the frame's joints and key the pose at the current
  frame only (the robust fit of seed ch. 7.4 with the joints' confidences when some were
  detected: a detected marker keeps its confidence, one the user moved or clicked is 1), on the
  active armature: a Pose from Video result armature directly; the
  animator's own rig through its Retarget bone map (``pose_rig``); with no armature active, a
  new result armature. A left/right near tie is reported and its mirrored reading remembered
  on the posed object for that frame (``bridge.remember_alternative``).
- ``pose_from_video.use_mirrored_alternative``: key the remembered reading at the current frame
  instead, the same way; again, and the first reading is back.
"""

import dataclasses

import bpy
import numpy as np
from bpy.props import BoolProperty, EnumProperty, FloatVectorProperty, IntProperty

from ...core.detect.joints import DEFAULT_MAX_SIDE
from ...core.errors import InputError
from ...core.knowledge.knowledge_base import KBSettings, KnowledgeBase
from ...core.retarget.transfer import STILL
from ...core.solve.config import load_robust_image_config
from ...core.solve.image import solve_image
from ...core.solve.redetection import solve_image_redetected
from ...core.solve.result import SolveResult
from ...core.solve.robust_image import solve_image_robust
from .. import armature, preferences
from ..retarget import bake
from ..retarget import bridge as retarget_bridge
from ..retarget.operators import RetargetRequest, ensure_mapping
from ..retarget.properties import mapping_kept_on_error
from ..video import bridge as video_bridge
from ..video import kb, result_link
from ..video.markers import clip_from_context, poll_clip
from . import bridge

IMAGE_FEATURES = ("F5", "F7", "F9", "F11", "F14", "upper14", "lower14", "left14", "right14")
"""The image knowledge base's feature sets: seed table 6.1 and the 14-joint ch. 7 joint sets."""
FIT_METHODS = [
    ("AUTO", "Auto", "Robust fit when some joints were detected, else the clicked-joints fit"),
    ("ROBUST", "Robust", "Retrieval on joint sets, weighted by the joints' confidences (ch. 7)"),
    ("CLICKED", "Clicked Joints", "Retrieval on all given joints (ch. 6)"),
]


def _clip_frame(context, clip) -> int:
    """Blender's 1-based clip frame of the scene's current frame."""
    return video_bridge.clip_frame_index(clip, context.scene.frame_current) + 1


def guidance(context) -> str:
    """The on-screen hint: which joint to click next at this frame."""
    clip = clip_from_context(context)
    if clip is None:
        return "Open a photo or drawing as a Movie Clip"
    name = bridge.next_joint(clip, _clip_frame(context, clip))
    if name is None:
        return "All joints placed or skipped: Pose from Image"
    return f"Click the {name.replace('_', ' ')}"


class POSE_FROM_VIDEO_OT_image_place_joint(bpy.types.Operator):
    """Place the next joint of the image at a position (normalised clip coordinates)"""

    bl_idname = "pose_from_video.image_place_joint"
    bl_label = "Place Next Joint"
    bl_options = {"REGISTER", "UNDO"}

    location: FloatVectorProperty(name="Location", size=2, default=(0.5, 0.5))

    @classmethod
    def poll(cls, context):
        return poll_clip(cls, context) is not None

    def execute(self, context):
        clip = clip_from_context(context)
        frame = _clip_frame(context, clip)
        name = bridge.next_joint(clip, frame)
        if name is None:
            self.report({"WARNING"}, "Every joint is placed or skipped at this frame")
            return {"CANCELLED"}
        try:
            bridge.place_joint(clip, name, frame, self.location)
        except InputError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        self.report({"INFO"}, f"Placed {name}; {guidance(context)}")
        return {"FINISHED"}


class POSE_FROM_VIDEO_OT_image_skip_joint(bpy.types.Operator):
    """The next joint is not visible in the image: skip it"""

    bl_idname = "pose_from_video.image_skip_joint"
    bl_label = "Skip Joint"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return poll_clip(cls, context) is not None

    def execute(self, context):
        clip = clip_from_context(context)
        frame = _clip_frame(context, clip)
        name = bridge.next_joint(clip, frame)
        if name is None:
            self.report({"WARNING"}, "Every joint is placed or skipped at this frame")
            return {"CANCELLED"}
        bridge.place_joint(clip, name, frame, (0.5, 0.5), mute=True)
        return {"FINISHED"}


class POSE_FROM_VIDEO_OT_image_click_joints(bpy.types.Operator):
    """Click the image's joints in order (the header names the next one); S skips a joint,
    Backspace takes the last back, Enter or Esc ends"""

    bl_idname = "pose_from_video.image_click_joints"
    bl_label = "Click Joints"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        if context.area is None or context.area.type != "CLIP_EDITOR":
            cls.poll_message_set("Start it from the Clip Editor showing the image")
            return False
        return poll_clip(cls, context) is not None

    def invoke(self, context, event):
        self.placed = []
        context.window_manager.modal_handler_add(self)
        context.area.header_text_set(guidance(context) + "  (S skip, Backspace back, Esc done)")
        return {"RUNNING_MODAL"}

    def _main_region(self, context):
        return next(r for r in context.area.regions if r.type == "WINDOW")

    def modal(self, context, event):
        clip = clip_from_context(context)
        frame = _clip_frame(context, clip)
        region = self._main_region(context)
        inside = 0 <= event.mouse_x - region.x < region.width
        inside = inside and 0 <= event.mouse_y - region.y < region.height
        if event.type in {"ESC", "RET", "NUMPAD_ENTER"} and event.value == "PRESS":
            context.area.header_text_set(None)
            return {"FINISHED"}
        if event.type == "LEFTMOUSE" and event.value == "PRESS" and inside:
            name = bridge.next_joint(clip, frame)
            if name is not None:
                # Blender's own add_marker turns the mouse into clip coordinates.
                with context.temp_override(region=region):
                    bpy.ops.clip.add_marker("INVOKE_DEFAULT")
                bridge.adopt_marker(clip, clip.tracking.tracks.active, name, frame)
                self.placed.append(name)
        elif event.type == "S" and event.value == "PRESS":
            name = bridge.next_joint(clip, frame)
            if name is not None:
                bridge.place_joint(clip, name, frame, (0.5, 0.5), mute=True)
                self.placed.append(name)
        elif event.type == "BACK_SPACE" and event.value == "PRESS" and self.placed:
            track = clip.tracking.tracks.get(self.placed.pop())
            if track is not None:
                track.markers.delete_frame(frame)
        else:
            return {"PASS_THROUGH"}
        context.area.header_text_set(guidance(context) + "  (S skip, Backspace back, Esc done)")
        context.area.tag_redraw()
        return {"RUNNING_MODAL"}


class POSE_FROM_VIDEO_OT_detect_joints(bpy.types.Operator):
    """Find the person's 14 joints on this frame with the 2D joint detector and place them as
    markers, coloured by confidence (red low, green high); joints you placed stay. Drag wrong
    ones, then Pose from Image"""

    bl_idname = "pose_from_video.detect_joints"
    bl_label = "Detect Joints"
    bl_options = {"REGISTER", "UNDO"}

    max_side: IntProperty(
        name="Detector Image Size",
        description="The image's longer side is shrunk to this many pixels for the detector "
        "(it expects a person 60-175 pixels tall: lower it for a large person)",
        default=DEFAULT_MAX_SIDE,
        min=64,
        soft_max=2048,
    )

    @classmethod
    def poll(cls, context):
        return poll_clip(cls, context) is not None

    def execute(self, context):
        clip = clip_from_context(context)
        frame = _clip_frame(context, clip)
        try:
            if not 1 <= frame <= clip.frame_duration:
                raise InputError(
                    f"expected the current frame inside clip {clip.name!r}, got scene frame "
                    f"{context.scene.frame_current}"
                )
            found = bridge.detect_on_frame(clip, frame, self.max_side)
        except InputError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        placed, kept = bridge.place_detected(clip, frame, found)
        worst = found.joint_names[int(np.argmin(found.relative))]
        note = f"; kept {len(kept)} you placed" if kept else ""
        self.report(
            {"INFO"},
            f"Detected {len(placed)} joints{note}; least sure: {worst.replace('_', ' ')} "
            f"({100 * found.relative.min():.0f}% of the best)",
        )
        return {"FINISHED"}


def image_kb_settings() -> KBSettings:
    """The build settings of the image knowledge base: the image feature sets, 24 x 7 views."""
    return dataclasses.replace(
        kb.kb_settings(), features=IMAGE_FEATURES, az_step=15.0, el_step=15.0
    )


def image_kb(context: bpy.types.Context) -> KnowledgeBase:
    """The add-on's knowledge base with the image feature sets (built once, then cached)."""
    dirs = kb.library_dirs(context)  # its own feature sets: never a scene's saved folder
    settings = image_kb_settings()
    cache = preferences.kb_cache_dir(preferences.get(context))
    return kb.knowledge_base(dirs, kb.kb_folder(cache, dirs, settings), settings)


def target_hint(context) -> str:
    """What Pose from Image will pose: the active armature, or a new result armature."""
    obj = context.view_layer.objects.active
    if armature.is_result_armature(obj):
        return f"Keys {obj.name}"
    if obj is not None and obj.type == "ARMATURE":
        return f"Keys {obj.name} through its Retarget bone map"
    return "Makes a new armature (or make one active)"


def alternative_hint(context) -> str | None:
    """The panel's note when the image at the current frame posed an object with a left/right
    near tie (None when it did not)."""
    clip = clip_from_context(context)
    if clip is None:
        return None
    active = context.view_layer.objects.active
    if bridge.posed_with_alternative(context.scene, clip.name, active) is None:
        return None
    return f"Ambiguous left/right at frame {context.scene.frame_current}"


def pose_rig(
    context: bpy.types.Context, rig: bpy.types.Object, result: SolveResult, name: str
) -> bpy.types.Action:
    """Pose the animator's ``rig`` as a one-frame ``result`` at the current frame, through the
    retarget (``core.retarget.transfer`` with its ``STILL`` setting: the rig stays where it stands).

    The bone map is the Retarget panel's rows (detected first when they belong to another rig).
    Keys go into the rig's action as ``retarget.bake.key_into_action`` says: into an action a
    retarget made, else into a new action (a copy of the user's, which stays as it was)."""
    frame = float(context.scene.frame_current)
    request = RetargetRequest(
        source=retarget_bridge.SourceMotion(result.positions, result.fps, np.array([frame]), name),
        rig=retarget_bridge.target_rig_from_armature(rig, world=True),
        bone_map=ensure_mapping(context, rig),
        config=STILL,
    )
    posed = request.run()
    info = {
        "source": name,
        "preset": request.bone_map.preset,
        "unmapped_joints": list(posed.unmapped_joints),
    }
    return bake.key_into_action(
        rig, posed, request.source.frames, f"{rig.name}_images", info, request.bone_map.properties
    )


def key_onto(
    context: bpy.types.Context, target: bpy.types.Object, result: SolveResult, name: str
) -> None:
    """Key a one-frame ``result`` at the current frame on an existing armature: a result
    armature directly, any other through its Retarget bone map."""
    if armature.is_result_armature(target):
        bridge.key_pose(target, result, context.scene.frame_current)
    else:
        pose_rig(context, target, result, name)


class POSE_FROM_VIDEO_OT_pose_from_image(bpy.types.Operator):
    """Pose the active armature (a result, or your rig through its Retarget bone map; else a new
    result armature) from the image's joints at the current frame and key that frame only"""

    bl_idname = "pose_from_video.pose_from_image"
    bl_label = "Pose from Image"
    bl_options = {"REGISTER", "UNDO"}

    method: EnumProperty(name="Fit", items=FIT_METHODS, default="AUTO")
    redetect: BoolProperty(
        name="Re-detect",
        description="Robust fit of detected joints: detect them again with the retrieved poses' "
        "layout, then fit again (seed ch. 7.4.3; your markers stay). Off by default: on sports "
        "photos it made the detector's joints worse",
        default=False,
    )

    @classmethod
    def poll(cls, context):
        return poll_clip(cls, context) is not None

    def execute(self, context):
        clip = clip_from_context(context)
        scene = context.scene
        target = context.view_layer.objects.active
        try:
            points, names = bridge.image_points(clip, scene.frame_current)
            knowledge = image_kb(context)
            pose = self._solve(knowledge, clip, _clip_frame(context, clip), points, names)
            result = bridge.one_frame_result(pose, knowledge, armature.fps_from_scene(scene))
            if target is not None and target.type == "ARMATURE":
                with mapping_kept_on_error(scene.pose_from_video_retarget):
                    key_onto(context, target, result, f"image {clip.name}")
            else:
                target = armature.create_result_armature(
                    context,
                    result,
                    name="PoseFromImage",
                    frame_start=scene.frame_current,
                    meta={"clip": clip.name, "image": True},
                )
                result_link.link_result(target, clip)
        except InputError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        tie = bridge.remember_alternative(target, pose, scene.frame_current, clip.name)
        note = (
            "; ambiguous left/right: the mirrored reading is nearly as good "
            "(Use Mirrored Alternative keys it)"
            if tie
            else ""
        )
        wrong = getattr(pose, "outliers", None)
        if wrong is not None and wrong.any():  # the robust fit
            judged = ", ".join(n.replace("_", " ") for n, w in zip(names, wrong, strict=True) if w)
            note += f"; judged wrong: {judged}"
        self.report(
            {"WARNING" if tie else "INFO"},
            f"Posed {target.name} at frame {scene.frame_current} from {pose.feature_set}, "
            f"view azimuth {pose.camera.azimuth:.0f}, elevation {pose.camera.elevation:.0f}{note}",
        )
        return {"FINISHED"}

    def _solve(self, knowledge, clip, clip_frame: int, points, names):
        """The frame's pose: the robust fit with the joints' confidences (detected markers),
        or the clicked-joints fit, as ``method`` says."""
        confidences = bridge.joint_confidences(clip, clip_frame, names)
        robust = self.method == "ROBUST" or (self.method == "AUTO" and confidences is not None)
        if not robust:
            return solve_image(knowledge, points, names)
        if confidences is None:
            confidences = np.ones(len(names))
        elif self.redetect:
            found, px, conf, clicked = bridge.redetection_inputs(clip, clip_frame, points, names)
            config = dataclasses.replace(load_robust_image_config(), redetections=1)
            return solve_image_redetected(knowledge, found, px, conf, clicked, config).pose
        confidences = np.where(np.isfinite(points).all(axis=1), confidences, 0.0)
        return solve_image_robust(knowledge, points, names, confidences)


class POSE_FROM_VIDEO_OT_use_mirrored_alternative(bpy.types.Operator):
    """Key the left/right-mirrored reading of this frame's image instead (Pose from Image found
    the two nearly as good); again, and the first reading is back"""

    bl_idname = "pose_from_video.use_mirrored_alternative"
    bl_label = "Use Mirrored Alternative"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        clip = poll_clip(cls, context)
        if clip is None:
            return False
        active = context.view_layer.objects.active
        if bridge.posed_with_alternative(context.scene, clip.name, active) is None:
            frame = context.scene.frame_current
            cls.poll_message_set(f"No ambiguous left/right pose from this image at frame {frame}")
            return False
        return True

    def execute(self, context):
        clip = clip_from_context(context)
        scene = context.scene
        active = context.view_layer.objects.active
        target = bridge.posed_with_alternative(scene, clip.name, active)
        entry = bridge.alternative_at(target, scene.frame_current)
        try:
            knowledge = image_kb(context)
            result = bridge.offered_result(entry, knowledge, armature.fps_from_scene(scene))
            with mapping_kept_on_error(scene.pose_from_video_retarget):
                key_onto(context, target, result, f"image {clip.name}")
        except InputError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        bridge.swap_alternative(entry)
        reading = "mirrored alternative" if entry["alternative_keyed"] else "first reading"
        self.report(
            {"INFO"}, f"Keyed the {reading} on {target.name} at frame {scene.frame_current}"
        )
        return {"FINISHED"}


CLASSES = (
    POSE_FROM_VIDEO_OT_detect_joints,
    POSE_FROM_VIDEO_OT_image_place_joint,
    POSE_FROM_VIDEO_OT_image_skip_joint,
    POSE_FROM_VIDEO_OT_image_click_joints,
    POSE_FROM_VIDEO_OT_pose_from_image,
    POSE_FROM_VIDEO_OT_use_mirrored_alternative,
)
