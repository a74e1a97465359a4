"""Any 2D keypoint file as ``Tracks``, its kind told by its extension and content.

Kinds: ``tracks`` (the project's ``pose_from_video.tracks/1``), ``openpose`` (a folder of
``*_keypoints.json``, or one of its files), ``coco`` (COCO keypoint JSON, ``core.formats.coco``)
and ``blazepose`` (BlazePose landmarks, JSON or CSV, ``core.formats.blazepose``). The Blender
track import and ``python -m core tracks import`` both read through :func:`read_keypoint_file`.
"""

import os
from pathlib import Path

from .. import checks
from ..errors import InputError
from .blazepose import LANDMARKS, read_blazepose
from .coco import read_coco_keypoints
from .keypoints import DEFAULT_MIN_CONFIDENCE
from .openpose import read_openpose
from .tracks import FORMAT, Tracks, read_tracks

KINDS = ("tracks", "openpose", "coco", "blazepose")


def keypoint_kind(path: str | os.PathLike) -> str:
    """The kind (one of ``KINDS``) of a keypoint file or folder, from its extension and content.

    Raises
    ------
    InputError naming the path when it is none of them.
    """
    path = Path(path)
    if path.is_dir():
        return "openpose"
    if path.suffix.lower() == ".csv":
        return "blazepose"
    data = checks.read_json_file(path, "keypoint")
    if isinstance(data, dict):
        if "format" in data:  # ours, or another version: read_tracks says which it expects
            return "tracks"
        if "people" in data:
            return "openpose"
        if "annotations" in data:
            return "coco"
        if "frames" not in data:
            return "tracks"  # an object of none of them: the tracks reader names what is wrong
    kind = _kind_of_frames(data.get("frames") if isinstance(data, dict) else data)
    if kind is None:
        raise InputError(
            f"{path}: expected a keypoint file ({FORMAT} tracks, OpenPose, COCO keypoints or "
            "BlazePose landmarks), got JSON that is none of them"
        )
    return kind


def _kind_of_frames(frames: object) -> str | None:
    """'coco' or 'blazepose' from the first person found in a list of frames or results."""
    if not isinstance(frames, list):
        return None
    for item in frames[:1000]:
        if isinstance(item, dict):
            if "keypoints" in item or "image_id" in item:
                return "coco"
            if "landmarks" in item or "pose_landmarks" in item:
                return "blazepose"
            continue
        if not isinstance(item, list) or not item:
            continue
        first = item[0]
        if isinstance(first, dict):
            return "coco" if "keypoints" in first else "blazepose"
        if len(item) == 51 or (isinstance(first, list) and len(first) == 51):
            return "coco"
        if len(item) == len(LANDMARKS) or (isinstance(first, list) and first and len(first) == 33):
            return "blazepose"
    return None


def read_keypoint_file(
    path: str | os.PathLike,
    image_size: tuple[int, int] | None = None,
    fps: float = 30.0,
    min_confidence: float = DEFAULT_MIN_CONFIDENCE,
    kind: str = "auto",
) -> Tracks:
    """Tracks from any keypoint file (``KINDS``); ``kind`` "auto" tells it by ``keypoint_kind``.

    Parameters
    ----------
    path : the file (an OpenPose folder or one of its files).
    image_size : (width, height) pixels; OpenPose files and COCO results need it, BlazePose's
        normalised coordinates too unless the file has it; a tracks file keeps its own.
    fps : frames per second for the formats that hold none.
    min_confidence : keypoints less confident are missing (not for tracks files).
    kind : "auto" or one of ``KINDS``.

    Returns
    -------
    Tracks with the keypoints' confidences as ``weights`` (imported kinds).
    """
    if kind not in ("auto", *KINDS):
        raise InputError(f"expected a keypoint kind of {['auto', *KINDS]}, got {kind!r}")
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: expected a keypoint file or an OpenPose folder, got none")
    kind = keypoint_kind(path) if kind == "auto" else kind
    if kind == "tracks":
        return read_tracks(path)
    if kind == "openpose":
        folder = path if path.is_dir() else path.parent
        if image_size is None:
            raise InputError(
                f"{path}: expected the image size (an image_size argument, --image-size W H) "
                "for OpenPose keypoints, got none (OpenPose's JSON holds none)"
            )
        return read_openpose(folder, image_size, fps, min_confidence)
    reader = read_coco_keypoints if kind == "coco" else read_blazepose
    return reader(path, image_size, fps, min_confidence)
