"""OpenPose per-frame JSON keypoints (``--write_json``) as 2D joint ``Tracks``.

OpenPose writes one file per frame, ``<name>_<frame>_keypoints.json``, holding
``{"people": [{"pose_keypoints_2d": [x0, y0, c0, x1, y1, c1, ...]}, ...]}``: pixel coordinates
(origin top-left, y down, the ``core.tracks`` convention) and a confidence per keypoint, with
``0, 0, 0`` for a keypoint that was not found. The body model is told apart by the keypoint count:
BODY_25 (25 keypoints) or COCO (18). Their orders, from OpenPose's ``doc/02_output.md``:

- BODY_25: 0 Nose, 1 Neck, 2 RShoulder, 3 RElbow, 4 RWrist, 5 LShoulder, 6 LElbow, 7 LWrist,
  8 MidHip, 9 RHip, 10 RKnee, 11 RAnkle, 12 LHip, 13 LKnee, 14 LAnkle, 15 REye, 16 LEye, 17 REar,
  18 LEar, 19 LBigToe, 20 LSmallToe, 21 LHeel, 22 RBigToe, 23 RSmallToe, 24 RHeel;
- COCO: 0 Nose, 1 Neck, 2 RShoulder, 3 RElbow, 4 RWrist, 5 LShoulder, 6 LElbow, 7 LWrist, 8 RHip,
  9 RKnee, 10 RAnkle, 11 LHip, 12 LKnee, 13 LAnkle, 14 REye, 15 LEye, 16 REar, 17 LEar.

The nose stands in for the canonical head, BODY_25's mid-hip for the pelvis and the big toes for
the feet; keypoints without a canonical joint (eyes, ears, small toes, heels) are dropped.

One person is followed through the video: in the first frame with people, the one with the
highest mean keypoint confidence; in every later frame, the one nearest to the last choice (mean
distance over the joints both see, confident enough), or the most confident one if no joint is
shared (``keypoints.choose_person``). Frames without people have every joint missing. Each point's
confidence becomes its weight in the track file.
"""

import json
import os
import re
from pathlib import Path

import numpy as np

from .. import checks
from ..errors import InputError
from .keypoints import (
    DEFAULT_MIN_CONFIDENCE,
    KeypointLayout,
    check_keypoints,
    check_min_confidence,
    tracks_from_people,
)
from .tracks import Tracks, check_fps, check_image_size

BODY_25 = {
    0: "head",
    1: "neck",
    2: "right_shoulder",
    3: "right_elbow",
    4: "right_wrist",
    5: "left_shoulder",
    6: "left_elbow",
    7: "left_wrist",
    8: "pelvis",
    9: "right_hip",
    10: "right_knee",
    11: "right_ankle",
    12: "left_hip",
    13: "left_knee",
    14: "left_ankle",
    19: "left_foot",
    22: "right_foot",
}
"""BODY_25 keypoint index -> canonical joint."""

COCO_18 = {
    0: "head",
    1: "neck",
    2: "right_shoulder",
    3: "right_elbow",
    4: "right_wrist",
    5: "left_shoulder",
    6: "left_elbow",
    7: "left_wrist",
    8: "right_hip",
    9: "right_knee",
    10: "right_ankle",
    11: "left_hip",
    12: "left_knee",
    13: "left_ankle",
}
"""COCO (18 keypoints) index -> canonical joint."""

LAYOUTS = {
    25: KeypointLayout("BODY_25", 25, BODY_25),
    18: KeypointLayout("COCO", 18, COCO_18),
}
"""Keypoint count -> its layout (model name, index -> canonical joint)."""

PATTERN = "*_keypoints.json"


def openpose_files(folder: str | os.PathLike) -> list[Path]:
    """The ``*_keypoints.json`` files of ``folder`` in frame order.

    Names are compared with their digit runs as numbers, so ``f_2`` comes before ``f_10`` and
    OpenPose's zero-padded names keep their plain order.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{folder}: expected a folder of OpenPose {PATTERN} files, got none")
    files = sorted(folder.glob(PATTERN), key=_natural_key)
    if not files:
        raise InputError(f"{folder}: expected OpenPose {PATTERN} files, got none")
    if len(files) > checks.MAX_FRAMES:
        raise InputError(
            f"{folder}: expected at most {checks.MAX_FRAMES} OpenPose files, got {len(files)}"
        )
    return files


def read_openpose(
    folder: str | os.PathLike,
    image_size: tuple[int, int],
    fps: float = 30.0,
    min_confidence: float = DEFAULT_MIN_CONFIDENCE,
) -> Tracks:
    """Read a folder of OpenPose per-frame JSON files as the tracks of one person.

    Parameters
    ----------
    folder : holds one ``*_keypoints.json`` per frame (``openpose_files`` gives their order).
    image_size : (width, height) pixels of the video (OpenPose's JSON does not store it).
    fps : frames per second of the video.
    min_confidence : keypoints with a confidence below this (or of 0) are missing (NaN).

    Returns
    -------
    Tracks of shape (n_files, n_joints, 2), joints in canonical order (14 for COCO, 17 for
    BODY_25), ``weights`` the keypoints' confidences (``keypoints.tracks_from_people``),
    ``meta`` = {"source": "openpose", "model": "BODY_25" or "COCO", "people": (n_files,)
    number of people per frame, "person": (n_files,) index of the chosen person or -1}.

    Raises
    ------
    InputError naming the file, for files that are not JSON, have no ``people`` list, or hold a
    person whose ``pose_keypoints_2d`` is not 25 x 3 or 18 x 3 numbers (or differs in count from
    the other files).
    """
    files = openpose_files(folder)
    min_confidence = check_min_confidence(min_confidence)
    try:  # the caller's image size and frame rate, before reading every file
        check_image_size(image_size)
        check_fps(fps)
    except InputError as e:
        raise InputError(f"{Path(folder)}: {e}") from None
    frames = [_read_people(path) for path in files]
    n_keypoints = _layout_count(frames, files)
    if n_keypoints is None:
        raise InputError(
            f"{Path(folder)}: expected a person in some of {len(files)} files, got none"
        )
    layout = LAYOUTS[n_keypoints]
    return tracks_from_people(
        frames, layout, image_size, fps, min_confidence, "openpose", str(Path(folder))
    )


def _read_people(path: Path) -> np.ndarray:
    """(n_people, n_keypoints, 3) keypoints of one file (n_keypoints 0 when nobody is in it)."""
    data = checks.read_json_file(path, "OpenPose", syntax_error=_syntax_error)
    people = data.get("people") if isinstance(data, dict) else None
    if not isinstance(people, list):
        raise InputError(f"{path.name}: expected a JSON object with a 'people' list, got none")
    rows = []
    for i, person in enumerate(people):
        values = person.get("pose_keypoints_2d") if isinstance(person, dict) else None
        if not isinstance(values, list) or len(values) // 3 not in LAYOUTS or len(values) % 3:
            got = len(values) if isinstance(values, list) else type(values).__name__
            raise InputError(
                f"{path.name}: person {i}: expected 'pose_keypoints_2d' of 25 x 3 (BODY_25) or "
                f"18 x 3 (COCO) numbers, got {got}"
            )
        k = checks.first_non_number(values, checks.MAX_PIXELS)
        if k is not None:
            raise InputError(
                f"{path.name}: person {i}: expected numbers in 'pose_keypoints_2d', got "
                f"{checks.show(values[k])} at index {k}"
            )
        row = np.asarray(values, dtype=np.float64).reshape(-1, 3)
        if not np.isfinite(row).all():
            raise InputError(f"{path.name}: person {i}: expected finite keypoint values")
        check_keypoints(row, f"{path.name}: person {i}")
        rows.append(row)
    if rows and len({r.shape[0] for r in rows}) > 1:
        raise InputError(f"{path.name}: expected one keypoint count for every person, got mixed")
    return np.stack(rows) if rows else np.zeros((0, 0, 3))


def _layout_count(frames: list[np.ndarray], files: list[Path]) -> int | None:
    """The keypoint count every person in every file shares (None if nobody is anywhere)."""
    first = None
    for people, path in zip(frames, files, strict=True):
        if not people.shape[0]:
            continue
        if first is None:
            first = (people.shape[1], path)
        elif people.shape[1] != first[0]:
            raise InputError(
                f"{path.name}: expected {first[0]} keypoints per person like {first[1].name}, "
                f"got {people.shape[1]}"
            )
    return None if first is None else first[0]


def _syntax_error(path: Path, e: json.JSONDecodeError) -> str:
    return f"{path.name}: expected OpenPose JSON, got unreadable text: {e}"


def _natural_key(path: Path) -> list:
    # ASCII digits only: str.isdigit and re's \d also take other scripts' digits ('²' breaks int)
    parts = re.split(r"([0-9]+)", path.name)
    return [int(s) if s.isascii() and s.isdigit() else s for s in parts]
