"""Operators that move 2D joint tracks between a Movie Clip and files: the project's tracks JSON
(``pose_from_video.tracks/1``, both ways), any detector's keypoints (import: COCO keypoint JSON,
BlazePose landmarks JSON/CSV, an OpenPose file, told apart by ``core.formats.keypoint_files``)
and a folder of OpenPose's per-frame keypoint JSON (import). Imported confidences become the
tracks' keyed weights, which the reconstruction reads as the points' weights."""

import bpy
from bpy.props import FloatProperty, StringProperty
from bpy_extras.io_utils import ExportHelper, ImportHelper

from ...core.errors import InputError
from ...core.formats.keypoint_files import keypoint_kind, read_keypoint_file
from ...core.formats.openpose import read_openpose
from ...core.formats.tracks import Tracks, write_tracks
from .. import armature
from . import bridge
from .markers import clip_from_context, poll_clip


def _poll_clip(cls, context) -> bool:
    return poll_clip(cls, context) is not None


def _write_into_clip(
    operator: bpy.types.Operator,
    clip: bpy.types.MovieClip,
    tracks: Tracks,
    replace_keyframes: bool = True,
) -> None:
    """Write ``tracks`` into ``clip`` and report what happened, warning about a mismatch."""
    bridge.clip_from_tracks(clip, tracks, replace_keyframes=replace_keyframes)
    notes = []
    if tuple(tracks.image_size) != tuple(clip.size):
        notes.append(
            f"tracks are {tracks.image_size[0]} x {tracks.image_size[1]} px, "
            f"the clip {clip.size[0]} x {clip.size[1]}"
        )
    if tracks.n_frames != clip.frame_duration:
        notes.append(f"tracks have {tracks.n_frames} frames, the clip {clip.frame_duration}")
    if clip.fps > 0 and abs(tracks.fps - clip.fps) > 1e-6:
        notes.append(f"tracks at {tracks.fps:g} fps, the clip at {clip.fps:g} (the clip's is used)")
    message = f"Imported {tracks.n_joints} joint tracks over {tracks.n_frames} frames"
    if notes:
        operator.report({"WARNING"}, f"{message}; {'; '.join(notes)}")
    else:
        operator.report({"INFO"}, message)


class POSE_FROM_VIDEO_OT_import_tracks(bpy.types.Operator, ImportHelper):
    """Import 2D joint tracks into the clip, replacing tracks of the same joints: a
    pose_from_video.tracks/1 file, or a detector's keypoints (COCO keypoint JSON, BlazePose
    landmarks JSON or CSV, an OpenPose file), their confidences as the tracks' weights"""

    bl_idname = "pose_from_video.import_tracks"
    bl_label = "Import Tracks"
    bl_options = {"REGISTER", "UNDO"}

    filename_ext = ".json"
    filter_glob: StringProperty(default="*.json;*.csv", options={"HIDDEN"})
    min_confidence: FloatProperty(
        name="Minimum Confidence",
        description="A detector's keypoints less confident than this are missing",
        default=0.1,
        min=0.0,
        max=1.0,
    )

    @classmethod
    def poll(cls, context):
        return _poll_clip(cls, context)

    def execute(self, context):
        clip = clip_from_context(context)
        path = bpy.path.abspath(self.filepath)
        try:
            kind = keypoint_kind(path)
            fps = clip.fps if clip.fps > 0 else armature.fps_from_scene(context.scene)
            tracks = read_keypoint_file(path, tuple(clip.size), fps, self.min_confidence, kind)
            _write_into_clip(self, clip, tracks, replace_keyframes=kind == "tracks")
        except InputError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        return {"FINISHED"}


class POSE_FROM_VIDEO_OT_export_tracks(bpy.types.Operator, ExportHelper):
    """Export the clip's joint tracks and key frames as pose_from_video.tracks/1 JSON"""

    bl_idname = "pose_from_video.export_tracks"
    bl_label = "Export Tracks"
    bl_options = {"REGISTER"}  # writes a file, changes nothing in the scene

    filename_ext = ".json"
    filter_glob: StringProperty(default="*.json", options={"HIDDEN"})

    @classmethod
    def poll(cls, context):
        if not _poll_clip(cls, context):
            return False
        if not bridge.joint_tracks(clip_from_context(context)):
            cls.poll_message_set("The clip has no joint tracks")
            return False
        return True

    def execute(self, context):
        clip = clip_from_context(context)
        try:
            tracks = bridge.tracks_from_clip(clip)
            write_tracks(self.filepath, tracks)
        except InputError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        self.report({"INFO"}, f"Wrote {tracks.n_joints} joint tracks to {self.filepath}")
        return {"FINISHED"}


class POSE_FROM_VIDEO_OT_import_openpose(bpy.types.Operator):
    """Import OpenPose keypoints (a folder of *_keypoints.json files, one per frame, BODY_25 or
    COCO) as joint tracks of one person, replacing tracks of the same joints"""

    bl_idname = "pose_from_video.import_openpose"
    bl_label = "Import OpenPose"
    bl_options = {"REGISTER", "UNDO"}

    directory: StringProperty(
        name="Folder",
        description="Folder of OpenPose *_keypoints.json files",
        subtype="DIR_PATH",
    )
    filter_glob: StringProperty(default="*_keypoints.json", options={"HIDDEN"})
    min_confidence: FloatProperty(
        name="Minimum Confidence",
        description="Keypoints less confident than this are missing",
        default=0.1,
        min=0.0,
        max=1.0,
    )

    @classmethod
    def poll(cls, context):
        return _poll_clip(cls, context)

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def execute(self, context):
        clip = clip_from_context(context)
        try:
            fps = clip.fps if clip.fps > 0 else armature.fps_from_scene(context.scene)
            tracks = read_openpose(
                bpy.path.abspath(self.directory),
                image_size=tuple(clip.size),
                fps=fps,
                min_confidence=self.min_confidence,
            )
            _write_into_clip(self, clip, tracks, replace_keyframes=False)
        except InputError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        return {"FINISHED"}


CLASSES = (
    POSE_FROM_VIDEO_OT_import_tracks,
    POSE_FROM_VIDEO_OT_export_tracks,
    POSE_FROM_VIDEO_OT_import_openpose,
)
