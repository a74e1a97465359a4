"""Operators for joint markers on a Movie Clip: add them, track them, mark key frames, and jump
to frames the reconstruction fits badly.

Tracking runs Blender's own tracker (``clip.track_markers``) one frame at a time on the joint
tracks only. Interactively it steps from a timer, showing progress and stopping on Esc; from a
script or in background mode (``execute``) it loops in place. Blender disables a marker where
tracking fails; such a track stays lost (no positions are invented) until the user places it
again.
"""

import contextlib

import bpy
import numpy as np
from bpy.props import BoolProperty, EnumProperty, FloatProperty

from ...core.errors import InputError
from ..retarget import bridge as retarget_bridge
from . import bridge, keyframes, marker_sets, result_link
from .properties import TRACKING_METHODS, active_marker_set


def clip_from_context(context: bpy.types.Context) -> bpy.types.MovieClip | None:
    """The Clip Editor's clip, else the scene's active clip."""
    clip = getattr(context, "edit_movieclip", None)
    if clip is None and context.scene is not None:
        clip = context.scene.active_clip
    return clip


def poll_clip(cls, context: bpy.types.Context) -> bpy.types.MovieClip | None:
    """The context's clip (``clip_from_context``) for an operator's ``poll``; None with the
    operator's poll message set."""
    clip = clip_from_context(context)
    if clip is None:
        cls.poll_message_set("Open a Movie Clip in the Clip Editor (or set the scene's clip)")
    return clip


def poll_clip_with_markers(cls, context: bpy.types.Context) -> bool:
    """``poll`` of an operator that needs the context's clip and its joint markers; False with
    the operator's poll message set."""
    clip = poll_clip(cls, context)
    if clip is None:
        return False
    if not bridge.joint_tracks(clip):
        cls.poll_message_set("Add joint markers first")
        return False
    return True


def outside_message(clip: bpy.types.MovieClip, scene_frame: int) -> str:
    """The report for a current frame outside ``clip``: the frame and the clip's frames."""
    first = bridge.scene_frame_of(clip, 0)
    last = bridge.scene_frame_of(clip, clip.frame_duration - 1)
    return (
        f"Frame {scene_frame} is outside the clip: expected a scene frame of '{clip.name}' "
        f"({first}-{last}), got {scene_frame}"
    )


class POSE_FROM_VIDEO_OT_add_markers(bpy.types.Operator):
    """Add a track for each joint of the marker set at the current frame, laid out as a T-pose
    (a quadruped: standing, seen from its right; or, for a person, where the 2D joint detector
    finds them) for you to drag onto the person or animal (joints that already have a track are
    kept)"""

    bl_idname = "pose_from_video.add_markers"
    bl_label = "Add Joint Markers"
    bl_options = {"REGISTER", "UNDO"}

    detect: BoolProperty(
        name="Detect Joints",
        description="Place the markers where the 2D joint detector finds the person on this "
        "frame (head, hands and feet, or 14 joints) instead of a T-pose",
        default=False,
        options={"SKIP_SAVE"},
    )

    @classmethod
    def poll(cls, context):
        return poll_clip(cls, context) is not None

    def execute(self, context):
        clip = clip_from_context(context)
        settings = context.scene.pose_from_video
        frame = bridge.clip_frame_index(clip, context.scene.frame_current)
        try:
            species = active_marker_set(settings)
            names = marker_sets.trackable_names(species, settings.marker_set)
            if self.detect and marker_sets.is_quadruped(species):
                raise InputError(
                    f"expected a human marker set for Detect (the 2D joint detector finds "
                    f"people), got the {species} marker set"
                )
            positions = self._detected(clip, frame, names) if self.detect else None
            tracker = bridge.TrackerSettings(settings.pattern_size, settings.search_size)
            created = bridge.add_joint_tracks(
                clip, names, frame, positions, tracker=tracker, marker_set=species
            )
        except InputError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        kept = len(names) - len(created)
        how = " where the detector found them" if self.detect else ""
        self.report(
            {"INFO"},
            f"Added {len(created)} {species} joint markers{how} ({kept} existed already)",
        )
        return {"FINISHED"}

    def _detected(self, clip, frame: int, names) -> np.ndarray:
        """(n, 2) pixels of ``names`` the detector finds on 0-based ``frame``."""
        from ..image.bridge import detect_on_frame  # the image feature's, shared

        if not 0 <= frame < clip.frame_duration:
            raise InputError(f"expected a frame in 0..{clip.frame_duration - 1}, got {frame}")
        found = detect_on_frame(clip, frame + 1)
        missing = [n for n in names if n not in found.joint_names]
        if missing:
            raise InputError(
                f"expected a marker set the detector finds (head, hands and feet, or 14 "
                f"joints), got joints it has not: {missing}"
            )
        return found.positions[[found.joint_names.index(n) for n in names]]


class POSE_FROM_VIDEO_OT_track(bpy.types.Operator):
    """Track the joint markers from the current frame to the end of the clip (or back to its
    start) with Blender's tracker or the pose-prior tracker; Esc stops, lost markers stay lost"""

    bl_idname = "pose_from_video.track"
    bl_label = "Track Joint Markers"
    bl_options = {"REGISTER", "UNDO"}

    backwards: BoolProperty(
        name="Backwards",
        description="Track towards the clip's start (unset: the scene setting)",
        default=False,
        options={"SKIP_SAVE"},
    )
    method: EnumProperty(
        name="Method",
        description="The tracker (unset: the scene setting)",
        items=TRACKING_METHODS,
        options={"SKIP_SAVE"},
    )

    _timer = None

    @classmethod
    def poll(cls, context):
        return poll_clip_with_markers(cls, context)

    def _start(self, context) -> bool:
        """Select just the joint tracks and work out the frames to track; False if none."""
        if not self.properties.is_property_set("backwards"):
            self.backwards = context.scene.pose_from_video.track_backwards
        self.clip = clip_from_context(context)
        first = bridge.clip_frame_index(self.clip, context.scene.frame_current)
        if not 0 <= first < self.clip.frame_duration:
            self.report({"ERROR"}, outside_message(self.clip, context.scene.frame_current))
            return False
        try:
            bridge.check_clip_file(self.clip)
        except InputError as e:
            self.report({"ERROR"}, str(e))
            return False
        last = 0 if self.backwards else self.clip.frame_duration - 1
        self.total = abs(last - first)
        self.done = 0
        tracks = bridge.joint_tracks(self.clip)
        for track in self.clip.tracking.tracks:
            track.select = track.name in tracks
        self.names = tuple(tracks)
        return True

    def _step(self, context, editor) -> bool:
        """Track one frame; False when finished (clip end reached or every track lost)."""
        scene = context.scene
        frame = bridge.clip_frame_index(self.clip, scene.frame_current)
        if self.done >= self.total or not any(self._enabled_at(n, frame) for n in self.names):
            return False
        window, area, region, space = editor
        # The editor's own frame only follows the scene when it redraws, and the tracker reads it.
        space.clip_user.frame_current = scene.frame_current
        with context.temp_override(window=window, area=area, region=region, space_data=space):
            bpy.ops.clip.track_markers(backwards=self.backwards, sequence=False)
        # The tracker moves the scene to the frame it tracked to.
        self.done += 1
        return True

    def _finish(self, context, cancelled: bool = False) -> None:
        frame = bridge.clip_frame_index(self.clip, context.scene.frame_current)
        lost = [name for name in self.names if not self._enabled_at(name, frame)]
        what = "Stopped" if cancelled else "Tracked"
        message = f"{what} {self.done} of {self.total} frames"
        if lost:
            message += f"; lost: {', '.join(lost)}"
        self.report({"INFO"}, message)

    def _enabled_at(self, name: str, frame: int) -> bool:
        """Whether joint ``name`` has an enabled marker at 0-based ``frame`` (the tracker's test:
        the marker at or before the frame)."""
        marker = self.clip.tracking.tracks[name].markers.find_frame(frame + 1, exact=False)
        return marker is not None and not marker.mute

    def _prior(self, context, how: str):
        """Hand over to the pose-prior tracker's job operator (forwards only); None unless that
        is the method. Taken from the scene setting (the default), a method the clip cannot use
        falls back to Blender's tracker with an info line: quadruped markers, tracking
        backwards, or a frame without every joint marker; asked for by name, it is an error."""
        explicit = self.properties.is_property_set("method")
        if not explicit:
            self.method = context.scene.pose_from_video.tracking_method
        if self.method != "PRIOR":
            return None
        clip = clip_from_context(context)
        backwards = self.backwards
        if not self.properties.is_property_set("backwards"):
            backwards = context.scene.pose_from_video.track_backwards
        # asked for by name, a clip it cannot track is an error (the missing markers of the
        # start frame: the job operator's); from the scene setting, Blender's tracker takes over
        problem = _prior_problem(clip, context.scene.frame_current, backwards, not explicit)
        if problem is not None and explicit:
            self.report({"ERROR"}, problem)
            return {"CANCELLED"}
        if problem is not None:
            self.report({"INFO"}, f"Blender's tracker: {problem[0].lower()}{problem[1:]}")
            self.method = "BLENDER"
            return None
        result = bpy.ops.pose_from_video.track_prior(how)
        return {"FINISHED"} if result & {"FINISHED", "RUNNING_MODAL"} else {"CANCELLED"}

    def execute(self, context):
        prior = self._prior(context, "EXEC_DEFAULT")
        if prior is not None:
            return prior
        if not self._start(context):
            return {"CANCELLED"}
        with _clip_editor(context, self.clip) as editor:
            if editor is None:
                self.report({"ERROR"}, "Tracking needs a Clip Editor: open the clip in one")
                return {"CANCELLED"}
            while self._step(context, editor):
                pass
        self._finish(context)
        return {"FINISHED"}

    def invoke(self, context, event):
        prior = self._prior(context, "INVOKE_DEFAULT")
        if prior is not None:
            return prior
        if bpy.app.background or context.area is None or context.area.type != "CLIP_EDITOR":
            return self.execute(context)
        if not self._start(context):
            return {"CANCELLED"}
        # Called from the sidebar, the context's region is the sidebar; the tracker needs the frame.
        area = context.area
        self.editor = (context.window, area, _window_region(area), context.space_data)
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.01, window=context.window)
        wm.modal_handler_add(self)
        wm.progress_begin(0, max(self.total, 1))
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        if event.type == "ESC":
            self._stop(context)
            self._finish(context, cancelled=True)
            return {"FINISHED"}  # the frames tracked so far stay (and can be undone)
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        if not self._step(context, self.editor):
            self._stop(context)
            self._finish(context)
            return {"FINISHED"}
        context.window_manager.progress_update(self.done)
        self.editor[1].header_text_set(
            f"Tracking joint markers: {self.done} / {self.total} frames (Esc to stop)"
        )
        return {"RUNNING_MODAL"}

    def _stop(self, context) -> None:
        wm = context.window_manager
        wm.event_timer_remove(self._timer)
        wm.progress_end()
        self.editor[1].header_text_set(None)
        self.editor[1].tag_redraw()


def _window_region(area: bpy.types.Area) -> bpy.types.Region:
    return next(r for r in area.regions if r.type == "WINDOW")


@contextlib.contextmanager
def _clip_editor(context: bpy.types.Context, clip: bpy.types.MovieClip):
    """(window, area, region, space) of a Clip Editor showing ``clip``, or None if there is none.

    Uses the context's editor, else one in an open window. In background mode, with no editor
    anywhere, the largest area of the first window turns into one, and back afterwards.
    """
    window, area = context.window, context.area
    if area is None or area.type != "CLIP_EDITOR":
        found = [
            (win, a)
            for win in context.window_manager.windows
            for a in win.screen.areas
            if a.type == "CLIP_EDITOR"
        ]
        window, area = found[0] if found else (None, None)
    restore = None
    if area is None and bpy.app.background and context.window_manager.windows:
        window = context.window_manager.windows[0]
        area = max(window.screen.areas, key=lambda a: a.width * a.height)
        restore = area.type
        area.type = "CLIP_EDITOR"
    if area is None:
        yield None
        return
    space = area.spaces.active
    previous_clip = space.clip
    space.clip = clip
    try:
        yield window, area, _window_region(area), space
    finally:
        if restore is not None:
            space.clip = previous_clip
            area.type = restore


class POSE_FROM_VIDEO_OT_mark_keyframe(bpy.types.Operator):
    """Mark the current frame as verified by you (a key frame the solver trusts), or unmark it"""

    bl_idname = "pose_from_video.mark_keyframe"
    bl_label = "Toggle Key Frame"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return poll_clip(cls, context) is not None

    def execute(self, context):
        clip = clip_from_context(context)
        frame = bridge.clip_frame_index(clip, context.scene.frame_current)
        if not 0 <= frame < clip.frame_duration:
            self.report({"ERROR"}, outside_message(clip, context.scene.frame_current))
            return {"CANCELLED"}
        is_key = keyframes.toggle_keyframe(clip, frame)
        state = "is now a key frame" if is_key else "is no longer a key frame"
        self.report({"INFO"}, f"Frame {context.scene.frame_current} {state}")
        return {"FINISHED"}


class POSE_FROM_VIDEO_OT_mark_known_pose(bpy.types.Operator):
    """Use the active armature's pose on this frame as a known 3D pose of the person (the solver
    takes the camera and this frame's pose from it), or forget the known pose of this frame"""

    bl_idname = "pose_from_video.mark_known_pose"
    bl_label = "Toggle Known Pose"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        clip = poll_clip(cls, context)
        if clip is None:
            return False
        obj = context.active_object
        if obj is None or obj.type != "ARMATURE":
            cls.poll_message_set("Make the armature posed like the person the active object")
            return False
        return True

    def execute(self, context):
        clip = clip_from_context(context)
        scene = context.scene
        frame = bridge.clip_frame_index(clip, scene.frame_current)
        if not 0 <= frame < clip.frame_duration:
            self.report({"ERROR"}, outside_message(clip, scene.frame_current))
            return {"CANCELLED"}
        obj = context.active_object
        try:
            if keyframes.remove_known_pose(clip, frame):
                self.report({"INFO"}, f"Frame {scene.frame_current} has no known pose any more")
                return {"FINISHED"}
            joints, measured = retarget_bridge.canonical_joints_at(obj, scene.frame_current)
            keyframes.set_known_pose(clip, frame, joints)
        except InputError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        note = "" if measured.all() else f" ({int((~measured).sum())} joints filled in)"
        self.report({"INFO"}, f"Frame {scene.frame_current}: known pose from '{obj.name}'{note}")
        return {"FINISHED"}


class POSE_FROM_VIDEO_OT_next_residual_frame(bpy.types.Operator):
    """Jump to the next frame whose reconstruction residual is above the threshold"""

    bl_idname = "pose_from_video.next_residual_frame"
    bl_label = "Next Large Residual"
    bl_options = {"REGISTER"}  # moves the playhead only, like Blender's jump operators

    threshold: FloatProperty(
        name="Threshold",
        description="Residual in pixels above which a frame counts (0: twice the mean)",
        default=0.0,
        min=0.0,
        soft_max=100.0,
        subtype="PIXEL",
    )

    @classmethod
    def poll(cls, context):
        return poll_clip(cls, context) is not None

    def execute(self, context):
        clip = clip_from_context(context)
        scene = context.scene
        obj = result_link.result_for_clip(scene, clip, context.active_object)
        if obj is None or result_link.residuals_of(obj, clip) is None:
            self.report(
                {"ERROR"},
                f"Reconstruct first: expected a result armature of clip '{clip.name}' (with its "
                "residuals), got none",
            )
            return {"CANCELLED"}
        threshold = self.threshold or None
        frame = result_link.next_large_residual_frame(obj, clip, scene.frame_current, threshold)
        if frame is None:
            self.report({"INFO"}, f"No frame of '{obj.name}' has a residual above the threshold")
            return {"CANCELLED"}
        scene.frame_set(frame)
        return {"FINISHED"}


CLASSES = (
    POSE_FROM_VIDEO_OT_add_markers,
    POSE_FROM_VIDEO_OT_track,
    POSE_FROM_VIDEO_OT_mark_known_pose,
    POSE_FROM_VIDEO_OT_mark_keyframe,
    POSE_FROM_VIDEO_OT_next_residual_frame,
)


def _prior_problem(
    clip: bpy.types.MovieClip, scene_frame: int, backwards: bool, markers: bool
) -> str | None:
    """Why the pose-prior tracker cannot track ``clip`` from ``scene_frame``, or None; the start
    frame's markers are looked at only with ``markers``."""
    marker_set = marker_sets.clip_marker_set(clip)
    if marker_set != marker_sets.HUMAN:
        return (
            f"The pose-prior tracker is for human joint markers only (its prior is the human "
            f"knowledge base), got {marker_set} markers: use Blender's tracker"
        )
    if backwards:
        return "The pose-prior tracker tracks forwards only"
    if not markers:
        return None
    try:
        start_points(clip, scene_frame)
    except InputError as e:
        return str(e)
    return None


def start_points(
    clip: bpy.types.MovieClip, scene_frame: int
) -> tuple[int, tuple[str, ...], np.ndarray]:
    """Where the pose-prior tracker starts: the 0-based clip frame of ``scene_frame``, the
    clip's joint names and their (n, 2) pixels there; InputError unless the frame lies before
    the clip's last and every joint has an enabled marker on it."""
    start = bridge.clip_frame_index(clip, scene_frame)
    if not 0 <= start < int(clip.frame_duration) - 1:
        raise InputError(
            f"expected a start frame inside the clip before its last frame, got scene frame "
            f"{scene_frame}"
        )
    names = tuple(bridge.joint_tracks(clip))
    points = bridge.tracks_from_clip(clip, names).points[start]
    missing = [nm for nm, p in zip(names, points, strict=True) if not np.isfinite(p).all()]
    if missing:
        raise InputError(
            f"expected every joint marker placed on frame {scene_frame} (the tracker starts "
            f"there), got none for {missing}"
        )
    return start, names, points
