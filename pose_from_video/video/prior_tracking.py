"""The pose-prior tracker (``core.tracking``) on a Movie Clip's joint markers.

*Track Joint Markers* with the method "Pose-prior tracker" runs ``POSE_FROM_VIDEO_OT_track_prior``:
from the current frame, whose joint markers must all be placed (a fixed key frame), forwards to
the clip's end, in a background job (progress bar, Esc stops with nothing changed). Only the
frames after the start frame are rewritten: each becomes an ordinary Blender marker (disabled
where the joint is lost) and the track's ``weight`` is keyed per frame with the tracker's
confidence, which the reconstruction reads as each point's weight. Re-tracking from a later key
frame leaves every frame up to it as it was.

``PriorTrackRequest`` is what the job needs, read from Blender on the main thread; its ``run``
touches core only.
"""

from dataclasses import dataclass
from pathlib import Path

import bpy
import numpy as np

from ...core.errors import InputError
from ...core.knowledge.knowledge_base import KBSettings
from ...core.solve.config import SolverConfig
from ...core.tracking.frames import read_frames
from ...core.tracking.tracker import TrackResult, track_frames
from ..jobs import JobOperator, Progress, scaled
from . import bridge, kb, marker_sets, properties
from .markers import clip_from_context, poll_clip_with_markers, start_points


@dataclass
class PriorTrackRequest:
    """The clip's video, the start frame and its points, the knowledge base and settings."""

    video: Path
    clip_name: str
    start: int  # 0-based clip frame of the start points
    stop: int  # one past the last frame to track
    joint_names: tuple[str, ...]
    points: np.ndarray  # (n, 2) pixels, y down, on ``start``
    config: SolverConfig
    kb_location: tuple[list[Path] | None, Path, KBSettings | None]

    def run(self, progress: Progress | None = None) -> TrackResult:
        dirs, folder, settings = self.kb_location
        knowledge = kb.knowledge_base(dirs, folder, settings, progress=scaled(progress, 0.0, 0.2))
        total = max(self.stop - self.start - 1, 1)
        tracking = scaled(progress, 0.2, 1.0)

        def step(t: int, _points) -> None:
            if tracking is not None:
                tracking(t / total, f"frame {t}/{total}")

        frames = read_frames(self.video, self.start, self.stop)
        return track_frames(
            frames, self.points, self.joint_names, knowledge, self.config, None, step
        )


def prior_track_request(context: bpy.types.Context, clip: bpy.types.MovieClip) -> PriorTrackRequest:
    """The request to track ``clip`` from the scene's current frame; InputError if a joint has
    no enabled marker there or the clip has no readable file."""
    marker_set = marker_sets.clip_marker_set(clip)
    if marker_set != marker_sets.HUMAN:
        raise InputError(
            f"expected human joint markers for the pose-prior tracker (its prior is the human "
            f"knowledge base), got {marker_set} markers on clip {clip.name!r}: track them with "
            "Blender's tracker"
        )
    start, names, points = start_points(clip, context.scene.frame_current)
    bridge.check_clip_file(clip)
    video = Path(bpy.path.abspath(clip.filepath))
    return PriorTrackRequest(
        video=video,
        clip_name=clip.name,
        start=start,
        stop=int(clip.frame_duration),
        joint_names=names,
        points=points,
        config=properties.solver_config_from_settings(context.scene.pose_from_video),
        kb_location=kb.kb_location(context, names),
    )


def write_after(
    clip: bpy.types.MovieClip, names: tuple[str, ...], start: int, result: TrackResult
) -> None:
    """The result's frames after ``start`` (its first row is the start frame itself) into the
    clip's joint tracks: a marker per frame (disabled where lost, at the prior's position for
    display) and the track weight keyed with the confidence (0 where lost). The start frame's
    weight is keyed as it was, so that the first new key does not reach back to it."""
    width, height = int(clip.size[0]), int(clip.size[1])
    for j, name in enumerate(names):
        track = clip.tracking.tracks[name]
        track.weight = bridge.track_weight_at(clip, name, start + 1)
        track.keyframe_insert("weight", frame=start + 1)
        for i in range(1, len(result.points)):
            frame = start + i + 1  # clip frames count from 1
            p, lost = result.points[i, j], result.lost[i, j]
            shown = result.prior[i, j] if lost else p
            marker = track.markers.find_frame(frame, exact=True) or track.markers.insert_frame(
                frame
            )
            if np.all(np.isfinite(shown)):
                marker.co = (shown[0] / width, 1.0 - shown[1] / height)
            marker.mute = bool(lost)
            track.weight = 0.0 if lost else float(result.confidence[i, j])
            track.keyframe_insert("weight", frame=frame)


class POSE_FROM_VIDEO_OT_track_prior(JobOperator, bpy.types.Operator):
    """Track the joint markers with the pose-prior tracker (MoCap priors, seed ch. 5.2) from the
    current frame to the end of the clip; only the frames after this one change"""

    bl_idname = "pose_from_video.track_prior"
    bl_label = "Track Joint Markers (Pose Prior)"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return poll_clip_with_markers(cls, context)

    def prepare(self, context):
        self.request = prior_track_request(context, clip_from_context(context))
        return self.request.run

    def finish(self, context, value: TrackResult) -> set[str]:
        request = self.request
        clip = bpy.data.movieclips.get(request.clip_name)
        if clip is None:
            raise InputError(f"expected clip {request.clip_name!r}, got it removed")
        write_after(clip, request.joint_names, request.start, value)
        lost = value.lost[1:].mean(axis=0)
        note = ", ".join(
            f"{n} {100 * f:.0f}%" for n, f in zip(request.joint_names, lost, strict=True) if f > 0
        )
        frames = len(value.points) - 1
        self.report({"INFO"}, f"Tracked {frames} frames" + (f"; lost: {note}" if note else ""))
        return {"FINISHED"}


CLASSES = (POSE_FROM_VIDEO_OT_track_prior,)
