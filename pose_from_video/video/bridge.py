"""Blender data <-> numpy for the video feature: a Movie Clip's joint tracks as core ``Tracks``
and back (the key frames and known 3D poses ``Tracks`` carry are stored by ``keyframes``).
What a result armature keeps of its clip (the link, the projected joints the Clip Editor overlay
draws, the per-frame residuals) is ``result_link``'s.

Bulk data moves with ``foreach_get`` / ``foreach_set``, never per-key Python loops. Core works
with 0-based frames; this module adds and removes the clip's or scene's ``frame_start``. The
result armature itself (a SolveResult as an armature and an action) is ``armature.py``'s.
"""

import re
from dataclasses import dataclass, field
from pathlib import Path

import bpy
import numpy as np

from ...core import checks
from ...core.body.canonical import canonical_rest_skeleton
from ...core.errors import InputError
from ...core.formats.marker_sets import marker_names
from ...core.formats.tracks import Tracks
from ..armature import (
    fps_from_scene,
    rest_heads_from_offsets,
)
from . import marker_sets
from .keyframes import keyframes_of_clip, known_3d_of_clip, set_keyframes, set_known_3d
from .marker_sets import HUMAN, clip_marker_set

# --- markers and tracks ------------------------------------------------------------------------
#
# Frames: core's 0-based frame t is scene frame ``clip.frame_start + t`` and clip frame ``t + 1``
# (marker.frame counts the clip's own frames from 1, whatever its frame_start).
# Positions: marker.co is normalised to the frame, origin bottom-left, y up; core pixels are
# (x * width, (1 - y) * height) with y down (``core.formats.tracks``).
# Missing points are disabled ("muted") markers, or frames without a marker.
# Names: a clip's tracks are named by one marker set (``marker_sets.clip_marker_set``): the
# canonical joints, or a quadruped set's markers (``clip["pose_from_video_marker_set"]``).
# The clip's key frames and known 3D poses (custom properties): ``keyframes``.
# A result armature's link to its clip, projection and residuals: ``result_link``.


def clip_frame_index(clip: bpy.types.MovieClip, scene_frame: int) -> int:
    """Core's 0-based frame of ``scene_frame`` (may fall outside the clip)."""
    return int(scene_frame) - int(clip.frame_start)


def scene_frame_of(clip: bpy.types.MovieClip, frame: int) -> int:
    """The scene frame of core's 0-based ``frame``."""
    return int(clip.frame_start) + int(frame)


def joint_tracks(
    clip: bpy.types.MovieClip, joint_names: tuple[str, ...] | list[str] | None = None
) -> dict[str, bpy.types.MovieTrackingTrack]:
    """The clip's camera tracks named by its marker set's joints (canonical joints, or a
    quadruped set's markers), in the set's order (``joint_names`` given: only those that
    exist, in that order)."""
    tracks = clip.tracking.tracks
    names = marker_names(clip_marker_set(clip)) if joint_names is None else tuple(joint_names)
    return {name: tracks[name] for name in names if name in tracks}


def tracks_from_clip(
    clip: bpy.types.MovieClip,
    joint_names: tuple[str, ...] | list[str] | None = None,
    fps: float | None = None,
) -> Tracks:
    """The clip's joint tracks as core ``Tracks`` over the clip's frames.

    Parameters
    ----------
    clip : a loaded Movie Clip with tracks named by canonical joints.
    joint_names : the joints to read, in this order (each must have a track); None reads every
        joint track, in canonical order.
    fps : frames per second if the clip has none (image sequences); None takes the context
        scene's frame rate then.

    Returns
    -------
    Tracks with points (clip.frame_duration, n_joints, 2) pixels y down, NaN where a marker is
    disabled or absent; weights from the tracks' keyed ``weight`` (the pose-prior tracker's
    confidences, ``track_weights_of_clip``) or None when no track's weight is keyed;
    keyframes from ``clip["pose_from_video_keyframes"]``; known 3D poses from
    ``clip["pose_from_video_known_3d"]`` (those inside the clip); meta {"clip": clip.name}.
    """
    width, height = _clip_size(clip)
    found = joint_tracks(clip, joint_names)
    if joint_names is not None:
        missing = [name for name in joint_names if name not in found]
        if missing:
            raise InputError(
                f"expected tracks named {list(joint_names)} in clip {clip.name!r}, "
                f"got none for {missing}"
            )
    marker_set = clip_marker_set(clip)
    if not found:
        what = "canonical joints" if marker_set == HUMAN else f"the {marker_set} markers"
        raise InputError(
            f"expected tracks named by {what} in clip {clip.name!r} "
            "(add joint markers first), got none"
        )
    n_frames = int(clip.frame_duration)
    points = np.full((n_frames, len(found), 2), np.nan)
    for j, track in enumerate(found.values()):
        co, frames, mute = _markers(track)
        t = frames - 1
        keep = (t >= 0) & (t < n_frames) & ~mute
        points[t[keep], j, 0] = co[keep, 0] * width
        points[t[keep], j, 1] = (1.0 - co[keep, 1]) * height
    if fps is None:
        fps = clip.fps if clip.fps > 0 else fps_from_scene(bpy.context.scene)
    keys = [k for k in keyframes_of_clip(clip) if k < n_frames]
    known_frames, known_points = known_3d_of_clip(clip, n_frames)
    weights = track_weights_of_clip(clip, tuple(found), n_frames)
    if weights is not None:
        weights = np.where(np.isnan(points[..., 0]), np.nan, np.clip(weights, 0.0, 1.0))
    return Tracks(
        points,
        tuple(found),
        float(fps),
        (width, height),
        tuple(keys),
        {"clip": clip.name},
        known_frames,
        known_points,
        weights,
        marker_set,
    )


def weight_path(clip: bpy.types.MovieClip, name: str) -> str:
    """The data path of joint track ``name``'s weight on its clip (animatable per frame; the
    tracks live on the tracking camera object: ``tracking.objects["Camera"].tracks[...]``)."""
    return clip.tracking.tracks[name].path_from_id("weight")


def track_weights_of_clip(
    clip: bpy.types.MovieClip, names: tuple[str, ...], n_frames: int
) -> np.ndarray | None:
    """(n_frames, n) the tracks' keyed weights at clip frames 1..n_frames (a track without keys:
    its constant weight), or None when no track's weight is keyed."""
    curves = _weight_fcurves(clip)
    if not any(weight_path(clip, n) in curves for n in names):
        return None
    frames = np.arange(1, n_frames + 1)
    out = np.empty((n_frames, len(names)))
    for j, name in enumerate(names):
        fc = curves.get(weight_path(clip, name))
        if fc is None:
            out[:, j] = clip.tracking.tracks[name].weight
        else:
            out[:, j] = [fc.evaluate(float(f)) for f in frames]
    return out


def track_weight_at(clip: bpy.types.MovieClip, name: str, frame: int) -> float:
    """The joint track's weight at a clip frame: its keyed curve there, or its constant weight
    without keys."""
    fc = _weight_fcurves(clip).get(weight_path(clip, name))
    return float(clip.tracking.tracks[name].weight if fc is None else fc.evaluate(float(frame)))


def _weight_fcurves(clip: bpy.types.MovieClip) -> dict:
    """{data path: F-Curve} of the clip's action (layered actions), {} without one."""
    anim = clip.animation_data
    if anim is None or anim.action is None or anim.action_slot is None:
        return {}
    out = {}
    for layer in anim.action.layers:
        for strip in layer.strips:
            bag = strip.channelbag(anim.action_slot)
            if bag is not None:
                out.update({fc.data_path: fc for fc in bag.fcurves})
    return out


def clip_from_tracks(
    clip: bpy.types.MovieClip, tracks: Tracks, replace_keyframes: bool = True
) -> list[bpy.types.MovieTrackingTrack]:
    """Write core ``Tracks`` into the clip: one camera track per joint, a marker per frame.

    A track of the same name is replaced (its markers are rewritten, its settings kept); a new
    track gets the default marker sizes of ``marker_sizes``. Frames whose point is NaN get a
    disabled marker. Positions are normalised by ``tracks.image_size``, so tracks fit a clip of
    another resolution with the same aspect. With ``replace_keyframes`` the clip's key frames
    become ``tracks.keyframes`` and its known 3D poses ``tracks``' (removed when there are
    none). Frame t of the tracks lands on clip frame t + 1. ``tracks.weights`` (a detector's
    confidences) are keyed as the tracks' weights (``key_track_weights``).

    The clip's marker set becomes ``tracks.marker_set`` (InputError if it has joint tracks of
    another set: a dog's ``head`` is not a person's). Returns the tracks written, in
    ``tracks.joint_names`` order.
    """
    _clip_size(clip)
    marker_sets.set_clip_marker_set(clip, tracks.marker_set)
    width, height = tracks.image_size
    n_frames = tracks.n_frames
    frames = np.arange(1, n_frames + 1)
    written = []
    for j, name in enumerate(tracks.joint_names):
        track = clip.tracking.tracks.get(name)
        if track is None:
            track = clip.tracking.tracks.new(name=name, frame=1)
            _colour_track(track, tracks.marker_set)
            shape = _marker_shape(clip)
        else:
            shape = _marker_shape_of(track)
        for f in frames:  # no bulk insertion in the API: one call per new marker
            track.markers.insert_frame(int(f))
        _, have, _ = _markers(track)
        for f in have[(have < 1) | (have > n_frames)]:
            track.markers.delete_frame(int(f))
        p = tracks.points[:, j]
        valid = ~np.isnan(p).any(axis=1)
        co = np.column_stack([p[:, 0] / width, 1.0 - p[:, 1] / height])
        # Disabled markers keep the last known position, so the UI shows them where they were lost.
        last = np.maximum.accumulate(np.where(valid, np.arange(n_frames), 0))
        co = np.where(valid[:, None], co, co[last])
        co = np.where(np.isnan(co), 0.5, co)
        corners, search_min, search_max = shape
        track.markers.foreach_set("co", co.astype(np.float32).ravel())
        track.markers.foreach_set("mute", ~valid)
        track.markers.foreach_set("pattern_corners", np.tile(corners, n_frames))
        track.markers.foreach_set("search_min", np.tile(search_min, n_frames))
        track.markers.foreach_set("search_max", np.tile(search_max, n_frames))
        written.append(track)
    if tracks.weights is not None:
        for track, w in zip(written, tracks.point_weights().T, strict=True):
            key_track_weights(clip, track, w)
    if replace_keyframes:
        set_keyframes(clip, tracks.keyframes)
        set_known_3d(clip, tracks)
    return written


def key_track_weights(
    clip: bpy.types.MovieClip, track: bpy.types.MovieTrackingTrack, weights: np.ndarray
) -> None:
    """Key ``track``'s weight at clip frames 1..n with ``weights`` (n,) in [0, 1] (a detector's
    confidences; ``track_weights_of_clip`` reads them back), linear between keys, replacing the
    keys it had."""
    w = np.clip(np.nan_to_num(np.asarray(weights, dtype=np.float64)), 0.0, 1.0)
    track.weight = float(w[0])
    track.keyframe_insert("weight", frame=1)
    fc = _weight_fcurves(clip)[weight_path(clip, track.name)]
    fc.keyframe_points.clear()
    fc.keyframe_points.add(len(w))
    co = np.column_stack([np.arange(1, len(w) + 1), w]).astype(np.float32).ravel()
    fc.keyframe_points.foreach_set("co", co)
    linear = fc.keyframe_points[0].bl_rna.properties["interpolation"].enum_items["LINEAR"].value
    fc.keyframe_points.foreach_set("interpolation", [linear] * len(w))
    fc.update()


def marker_sizes(
    clip: bpy.types.MovieClip, pattern_size: int = 0, search_size: int = 0
) -> tuple[int, int]:
    """Pattern and search sizes in pixels: the given ones, or for 0 a pattern of about 3% of the
    frame height (odd, at least 15 px) and a search area three times as wide."""
    _, height = _clip_size(clip)
    pattern = int(pattern_size) or max(15, int(round(0.03 * height)) | 1)
    search = int(search_size) or 3 * pattern
    if search <= pattern:
        raise InputError(
            f"expected a search size larger than the pattern size {pattern}, got {search}"
        )
    return pattern, search


@dataclass(frozen=True)
class TrackerSettings:
    """How Blender's tracker is set up on a new joint track.

    Attributes
    ----------
    pattern_size, search_size : pixels; 0 picks them from the clip's resolution
        (``marker_sizes``).
    channels : joint name -> the colour channels its tracker uses ("R", "GB", ...); joints not
        in it use all three (Blender's default).
    """

    pattern_size: int = 0
    search_size: int = 0
    channels: dict[str, str] = field(default_factory=dict)


def add_joint_tracks(
    clip: bpy.types.MovieClip,
    joint_names: tuple[str, ...] | list[str],
    frame: int,
    positions_px: np.ndarray | None = None,
    tracker: TrackerSettings | None = None,
    marker_set: str = HUMAN,
) -> list[bpy.types.MovieTrackingTrack]:
    """Create a track per joint with one marker at core's 0-based ``frame``.

    Parameters
    ----------
    clip : a loaded Movie Clip.
    joint_names : joint names of ``marker_set`` (canonical joints for "human", a quadruped
        set's markers otherwise); joints that already have a track are skipped.
    frame : 0-based frame of the clip (clip frame ``frame + 1``).
    positions_px : (n_joints, 2) pixels y down, one row per name of ``joint_names``; None places
        the markers in a T-pose in the middle of the frame, for the user to drag into place.
    tracker : marker sizes and colour channels (default ``TrackerSettings()``).
    marker_set : whose joints these are; recorded on the clip (InputError if it has joint
        tracks of another set). A quadruped's tracks get their preset's colours.

    Returns
    -------
    The new tracks (selected), in ``joint_names`` order.
    """
    names = tuple(joint_names)
    positions_px = _new_marker_positions(clip, names, frame, positions_px, marker_set)
    tracker = tracker or TrackerSettings()
    width, height = _clip_size(clip)
    corners, search_min, search_max = _marker_shape(clip, tracker.pattern_size, tracker.search_size)
    marker_sets.set_clip_marker_set(clip, marker_set)  # only once every check has passed
    created = []
    for name, (x, y) in zip(names, positions_px, strict=True):
        if name in clip.tracking.tracks:
            continue
        track = clip.tracking.tracks.new(name=name, frame=int(frame) + 1)
        marker = track.markers.find_frame(int(frame) + 1, exact=True)
        marker.co = (x / width, 1.0 - y / height)
        marker.pattern_corners = corners.reshape(4, 2)
        marker.search_min = search_min
        marker.search_max = search_max
        use = tracker.channels.get(name, "RGB")
        track.use_red_channel, track.use_green_channel, track.use_blue_channel = (
            c in use for c in "RGB"
        )
        _colour_track(track, marker_set)
        track.select = True
        created.append(track)
    return created


def _colour_track(track: bpy.types.MovieTrackingTrack, marker_set: str) -> None:
    """Give a new track its marker's preset colour, if the marker set has one."""
    colour = marker_sets.track_colour(marker_set, track.name)
    if colour is not None:
        track.color = colour
        track.use_custom_color = True


def _new_marker_positions(
    clip: bpy.types.MovieClip, names: tuple[str, ...], frame: int, positions_px, marker_set
) -> np.ndarray:
    """``add_joint_tracks``' inputs checked: its (n_joints, 2) pixel positions (the T-pose
    layout, or a quadruped's side-view layout, for None)."""
    allowed = marker_sets.trackable_names(marker_set)
    unknown = [n for n in names if n not in allowed]
    if unknown:
        what = "canonical joint" if marker_set == HUMAN else f"{marker_set} marker"
        raise InputError(f"expected {what} names {list(allowed)}, got {unknown}")
    width, height = _clip_size(clip)
    if not 0 <= frame < clip.frame_duration:
        raise InputError(f"expected a frame in 0..{clip.frame_duration - 1}, got {frame}")
    if positions_px is None and marker_set != HUMAN:
        positions_px = marker_sets.layout_px(marker_set, names, (width, height))
    elif positions_px is None:
        positions_px = tpose_layout_px(names, (width, height))
    positions_px = np.asarray(positions_px, dtype=np.float64)
    if positions_px.shape != (len(names), 2) or not np.isfinite(positions_px).all():
        raise InputError(
            f"expected finite positions_px of shape ({len(names)}, 2), got {positions_px.shape}"
        )
    return positions_px


def tpose_layout_px(joint_names: tuple[str, ...], image_size: tuple[int, int]) -> np.ndarray:
    """(n_joints, 2) pixels y down of a front-facing canonical T-pose filling 60% of the frame
    height, centred: default marker positions for the user to drag onto the person."""
    skeleton = canonical_rest_skeleton()
    rest = rest_heads_from_offsets(skeleton.parents, skeleton.offsets)
    # Seen from the front (camera at -Y): the figure's left (+X) is the image's right.
    x, z = rest[:, 0], rest[:, 2]
    width, height = image_size
    scale = 0.6 * height / max(np.ptp(z), 1e-9)
    px = width / 2 + scale * (x - x.mean())
    py = height / 2 - scale * (z - 0.5 * (z.min() + z.max()))
    idx = [skeleton.names.index(n) for n in joint_names]
    return np.column_stack([px[idx], py[idx]])


def _markers(track: bpy.types.MovieTrackingTrack) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """co (n, 2) normalised, frame (n,) clip frames, mute (n,) of all markers of ``track``."""
    markers = track.markers
    n = len(markers)
    co = np.empty(2 * n, dtype=np.float32)
    frames = np.empty(n, dtype=np.int32)
    mute = np.empty(n, dtype=bool)
    markers.foreach_get("co", co)
    markers.foreach_get("frame", frames)
    markers.foreach_get("mute", mute)
    return co.reshape(n, 2).astype(np.float64), frames, mute


def _marker_shape(
    clip: bpy.types.MovieClip, pattern_size: int = 0, search_size: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pattern corners (8,) and search min/max (2,) relative to the marker, normalised."""
    width, height = _clip_size(clip)
    pattern, search = marker_sizes(clip, pattern_size, search_size)
    half = np.array([0.5 * pattern / width, 0.5 * pattern / height])
    # Blender's corner order: bottom-left, bottom-right, top-right, top-left.
    corners = (np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * half).ravel()
    s = np.array([0.5 * search / width, 0.5 * search / height])
    return corners.astype(np.float32), (-s).astype(np.float32), s.astype(np.float32)


def _marker_shape_of(track: bpy.types.MovieTrackingTrack):
    marker = track.markers[0]
    corners = np.array([c for corner in marker.pattern_corners for c in corner], np.float32)
    return corners, np.array(marker.search_min, np.float32), np.array(marker.search_max, np.float32)


def check_clip_file(clip: bpy.types.MovieClip) -> None:
    """InputError unless the clip's movie file, or every image of its sequence, is a readable
    file on disk: Blender's tracker reads the frames, and crashes on one that is missing."""
    first = Path(bpy.path.abspath(clip.filepath, library=clip.library))
    files = [first]
    if clip.source == "SEQUENCE":
        files = _sequence_files(first, int(clip.frame_duration))
    for path in files:
        problem = checks.file_problem(path)
        if problem:
            raise InputError(
                f"{path}: expected the file of clip {clip.name!r} (a frame to track), got {problem}"
            )


def _sequence_files(first: Path, n_frames: int) -> list[Path]:
    """The images of a sequence starting at ``first`` (frame_0001.png: its number's last digits
    count up), ``n_frames`` of them."""
    match = re.search(r"(\d+)(?=\D*$)", first.name)
    if match is None:
        return [first]
    digits, start = match.group(1), int(match.group(1))
    head, tail = first.name[: match.start()], first.name[match.end() :]
    return [first.with_name(f"{head}{start + i:0{len(digits)}d}{tail}") for i in range(n_frames)]


def _clip_size(clip: bpy.types.MovieClip) -> tuple[int, int]:
    width, height = int(clip.size[0]), int(clip.size[1])
    if width <= 0 or height <= 0:
        raise InputError(
            f"expected a Movie Clip with frames, got {clip.name!r} of size {width} x {height} "
            f"(is {clip.filepath!r} missing?)"
        )
    return width, height
