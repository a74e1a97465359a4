"""BlazePose's 33 landmarks (MediaPipe Pose) per frame, JSON or CSV, as 2D joint ``Tracks``.

MediaPipe gives each landmark x, y normalised to the image ([0, 1], origin top-left, y down;
a landmark outside the frame is a little below 0 or above 1), a depth z, and a ``visibility``
in [0, 1]. Coordinates are taken as normalised when every one lies in [-1, 2], else as pixels;
normalised ones need the image size, from the file (``image_size`` or ``width`` and ``height``)
or from the caller.

JSON: a list of frames, or ``{"frames": [...], "image_size": [w, h], "fps": 30}``. A frame is
null or ``[]`` (nobody), one pose (a list of 33 landmarks), several poses (a list of such lists,
one person is followed), or an object holding them under ``"landmarks"`` or
``"pose_landmarks"``. A landmark is ``{"x", "y", "z", "visibility"}`` (``z``, ``visibility`` and
``presence`` optional) or a list ``[x, y, visibility]`` / ``[x, y, z, visibility]``.

CSV, with a header row, one of two layouts:

- long, one row per landmark: columns ``frame``, ``landmark`` (or ``landmark_id``, ``id``,
  ``index``: 0-32), ``x``, ``y`` and optionally ``z``, ``visibility``;
- wide, one row per frame: an optional ``frame`` column and ``x0, y0, z0, visibility0, ...``
  (also ``x_0`` or ``nose_x``, ``left_shoulder_visibility``: MediaPipe's landmark names); empty
  cells where there is nobody.

Frame numbers of a CSV start at its first frame; a gap is frames without a person. A landmark's
confidence is its visibility (else its presence, else 1). The mapping onto the 14 F14 joints:
the nose stands in for the head (as in the OpenPose import), the neck is the midpoint of the
shoulders (11, 12), then shoulders 11/12, elbows 13/14, wrists 15/16, hips 23/24, knees 25/26,
ankles 27/28 (left/right: the person's).
"""

import csv
import io
import os
import re
from pathlib import Path

import numpy as np

from .. import checks
from ..errors import InputError
from .keypoints import (
    DEFAULT_MIN_CONFIDENCE,
    KeypointLayout,
    check_min_confidence,
    people_array,
    tracks_from_people,
)
from .tracks import Tracks, check_fps, check_image_size

LANDMARKS = (
    "nose", "left_eye_inner", "left_eye", "left_eye_outer", "right_eye_inner", "right_eye",
    "right_eye_outer", "left_ear", "right_ear", "mouth_left", "mouth_right", "left_shoulder",
    "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_pinky",
    "right_pinky", "left_index", "right_index", "left_thumb", "right_thumb", "left_hip",
    "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle", "left_heel",
    "right_heel", "left_foot_index", "right_foot_index",
)  # fmt: skip
"""MediaPipe's 33 pose landmarks, in their order."""

BLAZEPOSE_33 = {0: "head"} | {
    LANDMARKS.index(n): n
    for n in (
        "left_shoulder",
        "right_shoulder",
        "left_elbow",
        "right_elbow",
        "left_wrist",
        "right_wrist",
        "left_hip",
        "right_hip",
        "left_knee",
        "right_knee",
        "left_ankle",
        "right_ankle",
    )  # fmt: skip
}
"""BlazePose landmark index -> canonical joint."""

LAYOUT = KeypointLayout("BlazePose-33", 33, BLAZEPOSE_33, {"neck": (11, 12)})
NORMALISED_RANGE = (-1.0, 2.0)
"""Coordinates all within this range are normalised to the image."""
_ID_COLUMNS = ("landmark", "landmark_id", "id", "index")
_AXES = {"x": 0, "y": 1, "visibility": 2, "v": 2, "presence": 3, "z": None}


def read_blazepose(
    path: str | os.PathLike,
    image_size: tuple[int, int] | None = None,
    fps: float = 30.0,
    min_confidence: float = DEFAULT_MIN_CONFIDENCE,
) -> Tracks:
    """Read BlazePose landmarks (a ``.json`` or ``.csv`` file) as the tracks of one person.

    Parameters
    ----------
    path : the file (module docstring); ``.csv`` is read as CSV, anything else as JSON.
    image_size : (width, height) pixels; None takes the file's, which normalised coordinates
        then need.
    fps : frames per second (a JSON object's ``fps`` wins).
    min_confidence : landmarks less visible than this (or of visibility 0) are missing.

    Returns
    -------
    Tracks (n_frames, 14, 2), F14 in canonical order, ``weights`` the visibilities, ``meta`` =
    {"source": "blazepose", "model": "BlazePose-33", "people", "person", "normalised"}.
    """
    path = Path(path)
    min_confidence = check_min_confidence(min_confidence)
    if path.suffix.lower() == ".csv":
        frames, size = _csv_frames(path), None
    else:
        frames, size, fps = _json_frames(checks.read_json_file(path, "BlazePose"), path, fps)
    size = image_size if image_size is not None else size
    try:
        fps = check_fps(fps)
        size = None if size is None else check_image_size(size)
    except InputError as e:
        raise InputError(f"{path}: {e}") from None
    if not any(len(f) for f in frames):
        raise InputError(f"{path}: expected a pose in some of {len(frames)} frames, got none")
    normalised = _normalised(frames)
    if normalised and size is None:
        raise InputError(
            f"{path}: expected the image size for normalised BlazePose coordinates (x, y in "
            "[0, 1]): give image_size (--image-size W H) or put 'image_size' in the file, got none"
        )
    if size is None:
        raise InputError(
            f"{path}: expected the image size (an image_size argument, --image-size W H), got "
            "none in the file"
        )
    people = []
    for t, rows in enumerate(frames):
        rows = [_pixels(r, size) if normalised else r for r in rows]
        people.append(people_array(rows, LAYOUT, f"{path.name}: frame {t}"))
    meta = {"normalised": bool(normalised)}
    label = str(path)
    return tracks_from_people(people, LAYOUT, size, fps, min_confidence, "blazepose", label, meta)


def _pixels(row: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    out = np.array(row)
    out[:, :2] *= np.asarray(size, dtype=np.float64)
    return out


def _normalised(frames: list[list[np.ndarray]]) -> bool:
    xy = np.concatenate([r[:, :2].ravel() for f in frames for r in f])
    xy = xy[np.isfinite(xy)]
    lo, hi = NORMALISED_RANGE
    return bool(xy.size and xy.min() >= lo and xy.max() <= hi)


# --- JSON --------------------------------------------------------------------------------------


def _json_frames(data: object, path: Path, fps: float):
    """([per frame [(33, 3) x, y, confidence]], image size or None, fps)."""
    size = None
    if isinstance(data, dict):
        if "frames" not in data:
            raise InputError(
                f"{path}: expected a list of frames or an object with 'frames', got keys "
                f"{checks.show(sorted(map(str, data)))}"
            )
        size = data.get("image_size")
        if size is None and ("width" in data or "height" in data):
            size = [data.get("width"), data.get("height")]
        fps = data.get("fps", fps)
        data = data["frames"]
    if not isinstance(data, list) or not data:
        got = "an empty list" if isinstance(data, list) else type(data).__name__
        raise InputError(f"{path}: expected 'frames' as a list of frames, got {got}")
    if len(data) > checks.MAX_FRAMES:
        raise InputError(f"{path}: expected at most {checks.MAX_FRAMES} frames, got {len(data)}")
    return [_json_poses(f, f"{path.name}: frame {t}") for t, f in enumerate(data)], size, fps


def _json_poses(frame: object, label: str) -> list[np.ndarray]:
    """The poses of one JSON frame, each (33, 3)."""
    if isinstance(frame, dict):
        key = next((k for k in ("pose_landmarks", "landmarks") if k in frame), None)
        if key is None:
            raise InputError(
                f"{label}: expected 'landmarks' or 'pose_landmarks', got keys "
                f"{checks.show(sorted(map(str, frame)))}"
            )
        frame = frame[key]
    if frame is None or frame == []:
        return []
    if not isinstance(frame, list):
        raise InputError(f"{label}: expected a list of 33 landmarks, got {type(frame).__name__}")
    poses = frame if isinstance(frame[0], list) and _is_pose(frame[0]) else [frame]
    return [_json_pose(p, f"{label}, pose {i}") for i, p in enumerate(poses)]


def _is_pose(item: list) -> bool:
    """A list of landmarks (its items lists or objects), not one landmark's numbers."""
    return bool(item) and isinstance(item[0], list | dict)


def _json_pose(pose: object, label: str) -> np.ndarray:
    if not isinstance(pose, list) or len(pose) != len(LANDMARKS):
        got = len(pose) if isinstance(pose, list) else type(pose).__name__
        raise InputError(f"{label}: expected {len(LANDMARKS)} landmarks, got {got}")
    row = np.empty((len(LANDMARKS), 3))
    for k, mark in enumerate(pose):
        row[k] = _json_landmark(mark, f"{label}, landmark {k} ({LANDMARKS[k]})")
    return row


def _json_landmark(mark: object, label: str) -> tuple[float, float, float]:
    if isinstance(mark, dict):
        values = {a: mark.get(a) for a in ("x", "y", "visibility", "presence") if a in mark}
        if "x" not in values or "y" not in values:
            raise InputError(f"{label}: expected 'x' and 'y', got keys {sorted(map(str, mark))}")
    elif isinstance(mark, list) and len(mark) in (3, 4):
        values = {"x": mark[0], "y": mark[1], "visibility": mark[-1]}
    else:
        raise InputError(
            f"{label}: expected {{'x', 'y', 'z', 'visibility'}} or [x, y, (z,) visibility], got "
            f"{checks.show(mark)}"
        )
    for axis, v in values.items():
        checks.finite_number(v, f"{label}: {axis!r}", -checks.MAX_PIXELS, checks.MAX_PIXELS)
    c = values.get("visibility", values.get("presence", 1.0))
    return float(values["x"]), float(values["y"]), float(c)


# --- CSV ---------------------------------------------------------------------------------------


def _csv_frames(path: Path) -> list[list[np.ndarray]]:
    """[per frame [(33, 3)]] of a long or wide BlazePose CSV."""
    checks.existing_file(path, "BlazePose CSV")
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as e:
        raise InputError(f"{path}: expected UTF-8 CSV text, got undecodable bytes ({e})") from None
    try:
        rows = list(csv.reader(io.StringIO(text)))
    except csv.Error as e:  # a field over the csv module's limit, a NUL byte
        raise InputError(f"{path}: expected CSV text, got {e}") from None
    rows = [r for r in rows if any(c.strip() for c in r)]
    if len(rows) < 2:
        raise InputError(f"{path}: expected a header row and data rows, got {len(rows)} rows")
    header = [c.strip().lower() for c in rows[0]]
    if len(rows) > checks.MAX_FRAMES * len(LANDMARKS):
        raise InputError(f"{path}: expected at most {checks.MAX_FRAMES} frames, got more rows")
    idc = next((header.index(c) for c in _ID_COLUMNS if c in header), None)
    if idc is not None:
        return _long_frames(path, header, rows[1:], idc)
    return _wide_frames(path, header, rows[1:])


def _cell(path: Path, row: list[str], i: int, r: int, name: str) -> float:
    """The number in column ``i`` of data row ``r`` (NaN for an empty cell)."""
    text = row[i].strip() if i < len(row) else ""
    if not text:
        return float("nan")
    try:
        value = float(text)
    except ValueError:
        value = None
    if value is None or not -checks.MAX_PIXELS <= value <= checks.MAX_PIXELS:
        raise InputError(
            f"{path}: row {r + 2}, column {name!r}: expected a finite number, got "
            f"{checks.show(text)}"
        )
    return value


def _frame_index(path: Path, value: float, r: int) -> int:
    if not (np.isfinite(value) and value == int(value) and 0 <= value <= 10 * checks.MAX_FRAMES):
        raise InputError(
            f"{path}: row {r + 2}, column 'frame': expected a whole frame number, got {value!r}"
        )
    return int(value)


def _long_frames(path: Path, header, rows, idc) -> list[list[np.ndarray]]:
    need = [c for c in ("frame", "x", "y") if c not in header]
    if need:
        raise InputError(f"{path}: expected columns frame, landmark, x, y, got no {need}")
    fc, xc, yc = (header.index(c) for c in ("frame", "x", "y"))
    vc = next((header.index(c) for c in ("visibility", "presence") if c in header), None)
    poses: dict[int, np.ndarray] = {}
    for r, row in enumerate(rows):
        frame = _frame_index(path, _cell(path, row, fc, r, "frame"), r)
        k = _cell(path, row, idc, r, header[idc])
        if not (0 <= k < len(LANDMARKS) and k == int(k)):  # NaN (an empty cell) too
            raise InputError(
                f"{path}: row {r + 2}, column {header[idc]!r}: expected a landmark 0-32, got {k!r}"
            )
        pose = poses.setdefault(frame, np.column_stack([np.full((33, 2), np.nan), np.zeros(33)]))
        c = 1.0 if vc is None else _cell(path, row, vc, r, header[vc])
        pose[int(k)] = (_cell(path, row, xc, r, "x"), _cell(path, row, yc, r, "y"), c)
    return _frames_in_order(path, poses)


def _wide_column(name: str) -> tuple[int, int | None] | None:
    """(landmark, slot: 0 x, 1 y, 2 visibility, 3 presence, None z) of a wide column name."""
    m = re.fullmatch(r"(x|y|z|v|visibility|presence)_?([0-9]+)", name)
    if m:
        k = int(m.group(2))
        return (k, _AXES[m.group(1)]) if k < len(LANDMARKS) else None
    m = re.fullmatch(r"([a-z_]+)_(x|y|z|v|visibility|presence)", name)
    if m and m.group(1) in LANDMARKS:
        return LANDMARKS.index(m.group(1)), _AXES[m.group(2)]
    return None


def _wide_frames(path: Path, header, rows) -> list[list[np.ndarray]]:
    columns = {i: _wide_column(c) for i, c in enumerate(header)}
    columns = {i: c for i, c in columns.items() if c is not None and c[1] is not None}
    have = {(k, s) for k, s in columns.values()}
    missing = [
        f"{axis}{k}"
        for k in range(len(LANDMARKS))
        for axis, slot in (("x", 0), ("y", 1))
        if (k, slot) not in have
    ]
    if missing:
        raise InputError(
            f"{path}: expected a long CSV (frame, landmark, x, y, visibility) or a wide one "
            f"(x0, y0, visibility0, ... for the 33 landmarks), got no columns {missing[:4]}"
        )
    fc = header.index("frame") if "frame" in header else None
    poses: dict[int, np.ndarray] = {}
    for r, row in enumerate(rows):
        frame = r if fc is None else _frame_index(path, _cell(path, row, fc, r, "frame"), r)
        pose = np.column_stack([np.full((33, 2), np.nan), np.ones(33), np.full(33, np.nan)])
        for i, (k, slot) in columns.items():
            pose[k, slot] = _cell(path, row, i, r, header[i])
        c = np.where(np.isnan(pose[:, 2]), pose[:, 3], pose[:, 2])
        poses[frame] = np.column_stack([pose[:, :2], np.where(np.isnan(c), 1.0, c)])
    return _frames_in_order(path, poses)


def _frames_in_order(path: Path, poses: dict[int, np.ndarray]) -> list[list[np.ndarray]]:
    """Frames from the first to the last number, a frame without a (complete) pose empty; a
    landmark without x and y is not found (confidence 0)."""
    first, last = min(poses), max(poses)
    if last - first + 1 > checks.MAX_FRAMES:
        raise InputError(
            f"{path}: expected at most {checks.MAX_FRAMES} frames, got frames {first}-{last}"
        )
    out = []
    for t in range(first, last + 1):
        pose = poses.get(t)
        if pose is None or np.isnan(pose[:, :2]).all():
            out.append([])
            continue
        lost = np.isnan(pose[:, :2]).any(axis=1)
        pose = np.where(lost[:, None], [0.0, 0.0, 0.0], pose)
        out.append([pose])
    return out
