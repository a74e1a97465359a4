"""COCO keypoint JSON (17 joints, ``[x, y, v]`` triples) as 2D joint ``Tracks``.

Three forms of one JSON file are read (keypoints in pixels, origin top-left, y down):

- **results list**, what COCO's evaluation takes and most detectors write:
  ``[{"image_id": 1, "category_id": 1, "keypoints": [x0, y0, v0, ...51], "score": 0.97}, ...]``,
  any number of people per image;
- **annotations** (COCO's own ground-truth files): ``{"images": [{"id", "width", "height"},
  ...], "annotations": [{"image_id", "keypoints", ...}, ...]}``; the image size comes from
  ``images`` (one size for all);
- **per-frame list**: ``[[person, ...], [], ...]`` or ``{"frames": [...], "image_size": [w, h],
  "fps": 30}``, one list of people per frame, a person being ``{"keypoints": [...51]}`` or the 51
  numbers themselves.

Frames: in the per-frame list, its order. With image ids, each distinct id is a frame in the
ids' order; integer ids close together (spanning at most twice their count, a video's frame
numbers) keep their gaps as frames without a person, so the frames stay in time with the video.
``meta["image_ids"]`` lists each frame's id.

The third value ``v`` of a keypoint is a confidence: a detector's score in [0, 1], or COCO's
visibility flag when the file holds flags only (every ``v`` 0, 1 or 2, some 2): 0 not labelled
(missing), 1 labelled but hidden (confidence 0.5), 2 visible (1). The COCO order: 0 nose,
1 left eye, 2 right eye, 3 left ear, 4 right ear, 5 left shoulder, 6 right shoulder, 7 left elbow,
8 right elbow, 9 left wrist, 10 right wrist, 11 left hip, 12 right hip, 13 left knee, 14 right
knee, 15 left ankle, 16 right ankle. The nose stands in for the head (as in the OpenPose import),
the neck is the midpoint of the shoulders; eyes and ears are dropped: the 14 joints of F14.
"""

import os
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

COCO_17 = {
    0: "head",
    5: "left_shoulder",
    6: "right_shoulder",
    7: "left_elbow",
    8: "right_elbow",
    9: "left_wrist",
    10: "right_wrist",
    11: "left_hip",
    12: "right_hip",
    13: "left_knee",
    14: "right_knee",
    15: "left_ankle",
    16: "right_ankle",
}
"""COCO keypoint index -> canonical joint."""

LAYOUT = KeypointLayout("COCO-17", 17, COCO_17, {"neck": (5, 6)})
FLAG_CONFIDENCE = {0.0: 0.0, 1.0: 0.5, 2.0: 1.0}
"""COCO visibility flag -> confidence."""


def read_coco_keypoints(
    path: str | os.PathLike,
    image_size: tuple[int, int] | None = None,
    fps: float = 30.0,
    min_confidence: float = DEFAULT_MIN_CONFIDENCE,
) -> Tracks:
    """Read a COCO keypoint JSON file as the tracks of one person.

    Parameters
    ----------
    path : a results list, an annotations file or a per-frame list (module docstring).
    image_size : (width, height) pixels; None takes it from the file (``image_size`` of a
        per-frame object, ``images`` of an annotations file), which then must have it.
    fps : frames per second (a per-frame object's ``fps`` wins).
    min_confidence : keypoints less confident than this (or of confidence 0) are missing.

    Returns
    -------
    Tracks (n_frames, 14, 2), F14 in canonical order, ``weights`` the keypoints' confidences,
    ``meta`` = {"source": "coco", "model": "COCO-17", "people", "person", "image_ids"}.

    Raises
    ------
    InputError naming the file and the field: not JSON, none of the three forms, a person
    without 51 numbers, a ``v`` neither a score in [0, 1] nor a flag, no image size.
    """
    path = Path(path)
    min_confidence = check_min_confidence(min_confidence)
    data = checks.read_json_file(path, "COCO keypoint")
    people, ids, size, fps = _people_of(data, path, fps)
    size = image_size if image_size is not None else size
    if size is None:
        raise InputError(
            f"{path}: expected the image size (an image_size argument, --image-size W H), got "
            "none in the file (COCO results hold no image size)"
        )
    try:
        size = check_image_size(size)
        fps = check_fps(fps)
    except InputError as e:
        raise InputError(f"{path}: {e}") from None
    rows = [[_keypoints(p, path, where) for p, where in frame] for frame in people]
    if not any(rows):
        raise InputError(f"{path}: expected a person in some of {len(rows)} frames, got none")
    _confidences_from_flags(rows)
    frames = [people_array(r, LAYOUT, f"{path.name}: frame {t}") for t, r in enumerate(rows)]
    meta = {"image_ids": ids}
    return tracks_from_people(frames, LAYOUT, size, fps, min_confidence, "coco", str(path), meta)


def _people_of(data: object, path: Path, fps: float):
    """([per frame [(person, where)]], image ids or None, image size or None, fps)."""
    if isinstance(data, dict) and "annotations" in data:
        people, ids = _by_image_id(data["annotations"], path, "'annotations'")
        return people, ids, _annotation_size(data.get("images"), path), fps
    if isinstance(data, dict) and "frames" in data:
        frames = data["frames"]
        size = data.get("image_size")
        fps = data.get("fps", fps)
    else:
        frames, size = data, None
    if not isinstance(frames, list) or not frames:
        got = type(frames).__name__ if not isinstance(frames, list) else "an empty list"
        raise InputError(
            f"{path}: expected COCO keypoints: a results list, an object with 'annotations' "
            f"or a per-frame list, got {got}"
        )
    if all(isinstance(f, dict) for f in frames):
        people, ids = _by_image_id(frames, path, "results")
        return people, ids, size, fps
    if len(frames) > checks.MAX_FRAMES:
        raise InputError(f"{path}: expected at most {checks.MAX_FRAMES} frames, got {len(frames)}")
    people = []
    for t, frame in enumerate(frames):
        if not isinstance(frame, list):
            raise InputError(
                f"{path}: frame {t}: expected a list of people, got {type(frame).__name__}"
            )
        if frame and checks.is_number(frame[0]):  # one person as the bare 51 numbers
            frame = [frame]
        people.append([(p, f"frame {t}, person {i}") for i, p in enumerate(frame)])
    return people, None, size, fps


def _by_image_id(items: object, path: Path, what: str):
    """Results grouped into frames by ``image_id``: ([per frame [(person, where)]], ids)."""
    if not isinstance(items, list):
        raise InputError(f"{path}: expected {what} as a list, got {type(items).__name__}")
    groups: dict = {}
    for i, item in enumerate(items):
        image_id = _image_id(item.get("image_id") if isinstance(item, dict) else None)
        if image_id is None:
            got = item.get("image_id") if isinstance(item, dict) else item
            raise InputError(
                f"{path}: {what} item {i}: expected an 'image_id' (an integer in [0, 2^53] or a "
                f"name), got {checks.show(got)}"
            )
        groups.setdefault(image_id, []).append((item, f"{what} item {i}"))
    if not groups:
        raise InputError(f"{path}: expected keypoint results in {what}, got an empty list")
    ids = list(groups)
    if len({type(k) for k in ids}) > 1:
        raise InputError(f"{path}: expected 'image_id' all integers or all names, got both")
    ids.sort()
    if isinstance(ids[0], int) and ids[-1] - ids[0] + 1 <= 2 * len(ids):
        ids = list(range(ids[0], ids[-1] + 1))  # a video's frame numbers: gaps are frames
    if len(ids) > checks.MAX_FRAMES:
        raise InputError(f"{path}: expected at most {checks.MAX_FRAMES} images, got {len(ids)}")
    return [groups.get(k, []) for k in ids], ids


def _image_id(value: object) -> int | str | None:
    """An image id as an int (a whole number in [0, 2^53]) or a str; None for anything else."""
    if isinstance(value, str):
        return value
    if isinstance(value, int) and not isinstance(value, bool):
        return value if 0 <= value <= 2**53 else None
    if isinstance(value, float) and value.is_integer() and 0 <= value <= 2**53:
        return int(value)
    return None


def _annotation_size(images: object, path: Path) -> tuple[int, int] | None:
    """The one (width, height) of an annotations file's ``images``, None if it has none."""
    if images is None:
        return None
    if not isinstance(images, list) or not all(isinstance(im, dict) for im in images):
        got = checks.show(images)
        raise InputError(f"{path}: expected 'images' as a list of objects, got {got}")
    sizes = set()
    for i, im in enumerate(images):
        size = [im.get("width"), im.get("height")]
        try:
            sizes.add(check_image_size(size))
        except InputError:
            raise InputError(
                f"{path}: images {i}: expected 'width' and 'height' positive integers, got "
                f"{checks.show(size)}"
            ) from None
    if len(sizes) > 1:
        raise InputError(
            f"{path}: expected one width and height for every image in 'images' (one video), "
            f"got {len(sizes)} sizes"
        )
    return next(iter(sizes)) if sizes else None


def _keypoints(person: object, path: Path, where: str) -> np.ndarray:
    """(17, 3) x, y, v of one person (a dict with 'keypoints' or the 51 numbers)."""
    values = person.get("keypoints") if isinstance(person, dict) else person
    if not isinstance(values, list) or len(values) != 51:
        got = len(values) if isinstance(values, list) else type(values).__name__
        raise InputError(f"{path.name}: {where}: expected 'keypoints' of 17 x 3 numbers, got {got}")
    k = checks.first_non_number(values, checks.MAX_PIXELS)
    if k is not None:
        raise InputError(
            f"{path.name}: {where}: expected numbers in 'keypoints', got "
            f"{checks.show(values[k])} at index {k}"
        )
    row = np.asarray(values, dtype=np.float64).reshape(17, 3)
    if not np.isfinite(row).all():
        raise InputError(f"{path.name}: {where}: expected finite 'keypoints' values")
    v = row[:, 2]
    if ((v < 0) | (v > 2)).any():
        bad = float(v[(v < 0) | (v > 2)][0])
        raise InputError(
            f"{path.name}: {where}: expected each keypoint's v as a score in [0, 1] or a COCO "
            f"visibility flag 0, 1 or 2, got {bad!r}"
        )
    return row


def _confidences_from_flags(rows: list[list[np.ndarray]]) -> None:
    """Turn the file's ``v`` into confidences in place: flags (all 0/1/2, some 2) -> 0/0.5/1;
    scores stay, and must then be in [0, 1]."""
    v = np.concatenate([r[:, 2] for frame in rows for r in frame])
    flags = np.isin(v, (0.0, 1.0, 2.0)).all() and (v == 2.0).any()
    for frame in rows:
        for r in frame:
            if flags:
                r[:, 2] = [FLAG_CONFIDENCE[float(x)] for x in r[:, 2]]
            # scores above 1 are refused by keypoints.check_keypoints, naming the person
