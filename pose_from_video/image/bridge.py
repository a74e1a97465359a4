"""Blender data <-> numpy for the single-image workflow (photo or sketch -> pose at one frame).

The joints of an image are tracks of a Movie Clip (a photo or a rendered drawing loaded as a
one-frame clip, or any frame of a video) named with canonical joint names, as everywhere in
Pose from Video. A joint the user clicked has an enabled marker at the frame; a joint the user
skipped has a muted one. ``next_joint`` is the first joint of ``CLICK_ORDER`` with neither.

The pose goes onto an armature made by Pose from Video at one scene frame only: a new one
(``armature.create_result_armature`` with a one-frame result) or the active result armature,
whose other keys stay as they were.
"""

import json
from pathlib import Path

import bpy
import numpy as np

from ...core import checks
from ...core.detect.joints import DEFAULT_MAX_SIDE, detect_canonical
from ...core.errors import InputError
from ...core.knowledge.knowledge_base import KnowledgeBase
from ...core.solve.image import ImagePose
from ...core.solve.result import SolveResult
from .. import armature
from ..video import bridge as video_bridge

# The order the user is asked to click in: top down, the figure's right side first (on a photo
# of a person facing the camera that is the image's left).
CLICK_ORDER = (
    "head",
    "neck",
    "right_shoulder",
    "right_elbow",
    "right_wrist",
    "left_shoulder",
    "left_elbow",
    "left_wrist",
    "right_hip",
    "right_knee",
    "right_ankle",
    "left_hip",
    "left_knee",
    "left_ankle",
)


def _marker_at(track: bpy.types.MovieTrackingTrack, frame: int):
    marker = track.markers.find_frame(frame, exact=True)
    return marker


def joint_states(clip: bpy.types.MovieClip, clip_frame: int) -> dict[str, str]:
    """'placed', 'skipped' or 'open' for each joint of ``CLICK_ORDER`` at a clip frame (1-based,
    as Blender's markers)."""
    tracks = clip.tracking.tracks
    states = {}
    for name in CLICK_ORDER:
        marker = _marker_at(tracks[name], clip_frame) if name in tracks else None
        states[name] = "open" if marker is None else ("skipped" if marker.mute else "placed")
    return states


def next_joint(clip: bpy.types.MovieClip, clip_frame: int) -> str | None:
    """The first joint of ``CLICK_ORDER`` neither placed nor skipped at the frame (None: done)."""
    states = joint_states(clip, clip_frame)
    return next((n for n in CLICK_ORDER if states[n] == "open"), None)


def place_joint(
    clip: bpy.types.MovieClip, name: str, clip_frame: int, co, mute: bool = False
) -> bpy.types.MovieTrackingMarker:
    """A marker of joint ``name`` at a clip frame, at normalised clip coordinates ``co``
    ((0, 0) bottom-left, (1, 1) top-right); the track is made if missing, other frames' markers
    are kept. ``mute`` marks the joint as skipped at this frame. InputError for a position that
    is not finite or more than one frame size outside the frame (``checks.finite_number``)."""
    co = [
        checks.finite_number(c, f"the {name} marker's {a} (normalised)", -1.0, 2.0)
        for a, c in zip("xy", co, strict=True)
    ]
    tracks = clip.tracking.tracks
    track = tracks.get(name) or tracks.new(name=name, frame=clip_frame)
    marker = track.markers.insert_frame(clip_frame, co=(float(co[0]), float(co[1])))
    marker.mute = bool(mute)
    return marker


def adopt_marker(clip: bpy.types.MovieClip, track: bpy.types.MovieTrackingTrack, name: str, frame):
    """Give a freshly added track (Blender's ``clip.add_marker``) the joint ``name``: renamed, or
    its marker moved into the joint's existing track and the fresh track deleted.

    Tracks have no RNA ``remove``: the fresh track is deleted by Blender's own operator, so this
    runs in a Clip Editor context (the Click Joints modal's)."""
    tracks = clip.tracking.tracks
    if name not in tracks:
        track.name = name
        return track
    co = tuple(track.markers.find_frame(frame).co)
    for other in tracks:
        other.select = False
    track.select = True
    bpy.ops.clip.delete_track(confirm=False)
    place_joint(clip, name, frame, co)
    return tracks[name]


def image_points(clip: bpy.types.MovieClip, scene_frame: int) -> tuple[np.ndarray, tuple]:
    """The placed joints at a scene frame: image (right, up) pixels (n, 2), NaN for skipped or
    missing joints, and their names (canonical order)."""
    tracks = video_bridge.tracks_from_clip(clip)
    t = video_bridge.clip_frame_index(clip, scene_frame)
    if not 0 <= t < tracks.n_frames:
        raise InputError(
            f"expected the current frame inside clip {clip.name!r} (frames "
            f"{clip.frame_start}-{clip.frame_start + tracks.n_frames - 1}), got {scene_frame}"
        )
    return tracks.image_up()[t], tracks.joint_names


def one_frame_result(pose: ImagePose, kb: KnowledgeBase, fps: float) -> SolveResult:
    """A core SolveResult of one frame from an ImagePose, standing on the ground (Z = 0)."""
    cam = pose.camera
    return _standing_result(
        pose.rotations,
        pose.positions,
        pose.normalised,
        kb,
        fps,
        camera=np.array([cam.azimuth, cam.elevation, cam.scale, *pose.root_px]),
        residual_px=pose.residual_px,
        seconds=pose.seconds,
    )


def _standing_result(
    rotations, positions, normalised, kb: KnowledgeBase, fps, camera, residual_px, seconds
) -> SolveResult:
    """A one-frame SolveResult of a root-relative pose (J, 3) and its rotations (J, 4), lifted
    so that its lowest joint is on the ground; camera (5,) as SolveResult.camera."""
    positions = np.asarray(positions, dtype=np.float64)
    lift = np.array([0.0, 0.0, -float(positions[:, 2].min())])
    return SolveResult(
        positions=(positions + lift)[None],
        rotations=np.asarray(rotations, dtype=np.float64)[None],
        root_relative=positions[None],
        normalised=np.asarray(normalised, dtype=np.float64)[None],
        root_trajectory=lift[None],
        joint_names=tuple(kb.joint_names),
        parents=np.asarray(kb.parents),
        offsets=np.asarray(kb.offsets),
        fps=float(fps),
        residual_px=np.array([residual_px]),
        camera=np.asarray(camera, dtype=np.float64)[None],
        seconds={"total": seconds},
    )


# --- the left/right alternative of a near tie ----------------------------------------------
# An object posed from an ambiguous image remembers, per scene frame, the reading it was not
# keyed with (and the one it was, to swap back) as a custom property: it is saved with the
# file and undone with the keys. Frames are keys as strings (IDProperty group keys).
ALTERNATIVE_PROP = "pose_from_video_image_alternatives"


def remember_alternative(
    obj: bpy.types.Object, pose: ImagePose, scene_frame: int, clip_name: str
) -> bool:
    """Record on ``obj`` the left/right alternative of ``pose`` keyed at ``scene_frame``, or
    forget the frame's record when the image was not a near tie. True if one is recorded."""
    key = str(int(scene_frame))
    store = obj.get(ALTERNATIVE_PROP)
    if not pose.ambiguous:
        if store is not None and key in store:
            del store[key]
        return False
    if store is None:
        obj[ALTERNATIVE_PROP] = {}
        store = obj[ALTERNATIVE_PROP]
    store[key] = {
        "clip": clip_name,
        "alternative_keyed": False,
        "keyed_rotations": np.asarray(pose.rotations, np.float64).ravel().tolist(),
        "keyed_positions": np.asarray(pose.positions, np.float64).ravel().tolist(),
        "offered_rotations": np.asarray(pose.alternative_rotations, np.float64).ravel().tolist(),
        "offered_positions": np.asarray(pose.alternative_positions, np.float64).ravel().tolist(),
        "camera": [pose.camera.azimuth, pose.camera.elevation, pose.camera.scale, *pose.root_px],
    }
    return True


def alternative_at(obj: bpy.types.Object | None, scene_frame: int, clip_name: str | None = None):
    """The alternative ``obj`` remembers for ``scene_frame`` (of clip ``clip_name`` if given),
    or None."""
    store = None if obj is None else obj.get(ALTERNATIVE_PROP)
    entry = None if store is None else store.get(str(int(scene_frame)))
    if entry is None or (clip_name is not None and entry["clip"] != clip_name):
        return None
    return entry


def posed_with_alternative(scene, clip_name: str, active=None) -> bpy.types.Object | None:
    """The object posed from clip ``clip_name`` at the scene's current frame with a left/right
    alternative remembered: ``active`` if it is one, else the first in the scene."""
    frame = scene.frame_current
    for obj in (active, *scene.objects):
        if alternative_at(obj, frame, clip_name) is not None:
            return obj
    return None


def offered_result(entry, kb: KnowledgeBase, fps: float) -> SolveResult:
    """The one-frame SolveResult of the reading an alternative record offers (not the keyed
    one). Core gives the alternative's pose only: its ``normalised`` is its root-relative pose
    and its camera the chosen reading's (neither is used to key it)."""
    n = len(kb.joint_names)
    what = f"property {ALTERNATIVE_PROP!r}"
    try:
        rotations = np.array(entry["offered_rotations"], np.float64).reshape(n, 4)
        positions = np.array(entry["offered_positions"], np.float64).reshape(n, 3)
        camera = np.array(entry["camera"], np.float64).reshape(5)
    except (KeyError, TypeError, ValueError) as e:
        raise InputError(
            f"expected {what} to hold the offered reading ({n} joints) and a camera of 5 "
            f"numbers, got {type(e).__name__}: {e}"
        ) from None
    checks.finite_array(rotations, f"{what} 'offered_rotations'", 1.0 + 1e-6)
    checks.finite_array(positions, f"{what} 'offered_positions' (metres)", checks.MAX_METRES)
    checks.finite_array(camera, f"{what} 'camera'", checks.MAX_PIXELS)
    return _standing_result(rotations, positions, positions, kb, fps, camera, np.nan, 0.0)


def swap_alternative(entry) -> None:
    """After the offered reading was keyed: it becomes the keyed one, the other is offered."""
    for part in ("rotations", "positions"):
        keyed, offered = list(entry[f"keyed_{part}"]), list(entry[f"offered_{part}"])
        entry[f"keyed_{part}"], entry[f"offered_{part}"] = offered, keyed
    entry["alternative_keyed"] = not entry["alternative_keyed"]


def key_pose(obj: bpy.types.Object, result: SolveResult, scene_frame: float) -> None:
    """Pose a result armature with a one-frame result and key that frame only.

    Every joint's quaternion and the root's location get a key at ``scene_frame`` (replacing a
    key there); keys on other frames are untouched.
    """
    names = list(result.joint_names)
    missing = [n for n in names if n not in obj.pose.bones]
    if missing:
        raise InputError(
            f"expected an armature with the canonical bones, got {obj.name!r} without {missing}"
        )
    root_head = np.asarray(obj.data.bones[names[0]].head_local, dtype=np.float64)
    bone_rest = armature.bone_rest_rotations(obj.data, names)
    quats, location = armature.pose_from_canonical(
        result.rotations, result.root_trajectory, bone_rest, root_head
    )
    for j, name in enumerate(names):
        bone = obj.pose.bones[name]
        bone.rotation_mode = "QUATERNION"
        bone.rotation_quaternion = quats[0, j]
        bone.keyframe_insert("rotation_quaternion", frame=scene_frame, group=name)
        if j == 0:
            bone.location = location[0]
            bone.keyframe_insert("location", frame=scene_frame, group=name)


# --- joints found by the 2D detector ---------------------------------------------------------
# Detect Joints remembers, per clip frame, where it put each joint and how confident it was, as
# a JSON text on the clip (saved with the file, undone with the markers):
#   clip["pose_from_video_detected"] = {"<clip frame>": {joint: [x, y, confidence, relative,
#                                                                scale]}}
# with x, y the marker's normalised clip coordinates and scale the factor the frame was resized
# by for the detector (absent in files saved before it was kept: the default size). A marker
# still there keeps that confidence; one the user moved, or clicked, is full confidence.
DETECTED_PROP = "pose_from_video_detected"
MOVED_PX = 0.5
"""A marker further than this (pixels) from where the detector put it was moved by the user."""


def frame_image(clip: bpy.types.MovieClip, clip_frame: int) -> np.ndarray:
    """(h, w, 3) BGR uint8 pixels of a clip frame (1-based), read from the clip's file (a movie,
    an image sequence or one image); InputError naming the clip if it cannot be read."""
    from ...core.tracking.frames import read_frames

    path = Path(bpy.path.abspath(clip.filepath))
    try:
        frames = list(read_frames(path, clip_frame - 1, clip_frame))
    except InputError as e:
        raise InputError(f"clip {clip.name!r}: {e}") from None
    if not frames:
        raise InputError(
            f"clip {clip.name!r}: expected frame {clip_frame} in {str(path)!r}, got none"
        )
    return frames[0]


def detect_on_frame(clip: bpy.types.MovieClip, clip_frame: int, max_side: int = DEFAULT_MAX_SIDE):
    """The detector's joints (``CanonicalJoints``) on a clip frame; InputError naming the clip for
    an unreadable, tiny or uniform image or no person found."""
    image = frame_image(clip, clip_frame)
    try:
        return detect_canonical(image, max_side=max_side)
    except InputError as e:
        raise InputError(f"clip {clip.name!r} frame {clip_frame}: {e}") from None


def detected_at(clip: bpy.types.MovieClip, clip_frame: int) -> dict:
    """{joint: [x, y, confidence, relative]} Detect Joints placed at a clip frame ({} if none)."""
    text = clip.get(DETECTED_PROP)
    if not text:
        return {}
    try:
        return dict(json.loads(text).get(str(int(clip_frame)), {}))
    except (TypeError, ValueError, AttributeError):
        raise InputError(
            f"expected clip {clip.name!r} property {DETECTED_PROP!r} as JSON of detected joints, "
            "got something else"
        ) from None


def _set_detected(clip: bpy.types.MovieClip, clip_frame: int, joints: dict) -> None:
    text = clip.get(DETECTED_PROP)
    store = json.loads(text) if text else {}
    if joints:
        store[str(int(clip_frame))] = joints
    else:
        store.pop(str(int(clip_frame)), None)
    clip[DETECTED_PROP] = json.dumps(store)


def confidence_colour(relative: float) -> tuple[float, float, float]:
    """A marker's colour for a relative confidence in [0, 1]: red (low), yellow, green (high)."""
    c = float(np.clip(relative, 0.0, 1.0))
    return (min(1.0, 2.0 * (1.0 - c)), min(1.0, 2.0 * c), 0.1)


def place_detected(
    clip: bpy.types.MovieClip, clip_frame: int, found, replace: bool = False
) -> tuple[list[str], list[str]]:
    """Markers of the detected joints (``core.detect.joints.CanonicalJoints``) at a clip frame,
    coloured by confidence, and the detection remembered (``DETECTED_PROP``).

    Joints the user placed or skipped at this frame are kept unless ``replace``. Returns the
    joints placed and the joints kept."""
    width, height = int(clip.size[0]), int(clip.size[1])
    states = joint_states(clip, clip_frame)
    record = {} if replace else detected_at(clip, clip_frame)
    placed, kept = [], []
    for name, (x, y), c, rel in zip(
        found.joint_names, found.positions, found.confidence, found.relative, strict=True
    ):
        if not replace and states.get(name, "open") != "open" and name not in record:
            kept.append(name)
            continue
        co = (float(x) / width, 1.0 - float(y) / height)
        place_joint(clip, name, clip_frame, co)
        track = clip.tracking.tracks[name]
        track.use_custom_color = True
        track.color = confidence_colour(rel)
        record[name] = [co[0], co[1], float(c), float(rel), float(found.scale)]
        placed.append(name)
    _set_detected(clip, clip_frame, record)
    return placed, kept


def detected_states(clip: bpy.types.MovieClip, clip_frame: int) -> dict[str, tuple[float, bool]]:
    """{joint: (relative confidence, moved)} of the markers Detect Joints placed at a clip frame
    that are still there: moved when the user dragged it more than ``MOVED_PX``."""
    record = detected_at(clip, clip_frame)
    width, height = int(clip.size[0]), int(clip.size[1])
    out = {}
    for name, entry in record.items():
        track = clip.tracking.tracks.get(name)
        marker = None if track is None else track.markers.find_frame(clip_frame, exact=True)
        if marker is None or marker.mute:
            continue
        moved = np.hypot((marker.co[0] - entry[0]) * width, (marker.co[1] - entry[1]) * height)
        out[name] = (float(entry[3]), bool(moved > MOVED_PX))
    return out


def joint_confidences(clip: bpy.types.MovieClip, clip_frame: int, names) -> np.ndarray | None:
    """(n,) the confidence of each joint of ``names`` at a clip frame: the detector's relative
    one for a marker still where Detect Joints put it, 1 for one the user moved or clicked; None
    when no joint at this frame was detected."""
    if not detected_at(clip, clip_frame):
        return None
    states = detected_states(clip, clip_frame)
    out = np.ones(len(names))
    for j, name in enumerate(names):
        if name in states and not states[name][1]:
            out[j] = states[name][0]
    return out


def redetection_inputs(clip: bpy.types.MovieClip, clip_frame: int, points, names):
    """What re-detection (``core.solve.redetection``) needs at a clip frame Detect Joints ran on:
    the detection again (its heat maps; the frame resized as Detect Joints resized it), and the
    joints now, in its joint order: pixels (x, y down; NaN where none), confidences, and which
    the user placed (moved or clicked: held where they are).

    points : (n, 2) the frame's joints, image (right, up) pixels (``image_points``); names :
    their n canonical names.
    """
    record = detected_at(clip, clip_frame)
    width, height = int(clip.size[0]), int(clip.size[1])
    scale = next((e[4] for e in record.values() if len(e) > 4), None)
    side = DEFAULT_MAX_SIDE if scale is None else max(1, round(scale * max(width, height)))
    found = detect_on_frame(clip, clip_frame, side)
    states = detected_states(clip, clip_frame)
    col = {n: i for i, n in enumerate(names)}
    px = np.full((len(found.joint_names), 2), np.nan)
    conf = np.zeros(len(found.joint_names))
    clicked = np.zeros(len(found.joint_names), bool)
    for j, name in enumerate(found.joint_names):
        if name not in col or not np.isfinite(points[col[name]]).all():
            continue
        x, up = points[col[name]]
        px[j] = x, height - up
        detected = name in states and not states[name][1]
        conf[j] = states[name][0] if detected else 1.0
        clicked[j] = not detected
    return found, px, conf, clicked
