"""Any 2D detector's keypoints onto canonical joints: one person followed, confidences kept.

A detector's output is, per frame, the keypoints of the people it found: an array
(n_people, n_keypoints, 3) of x, y (pixels, origin top-left, y down) and a confidence in [0, 1].
A :class:`KeypointLayout` says which keypoint is which canonical joint, and which canonical
joints a layout lacks are the mean of others (COCO-17 and BlazePose have no neck: the midpoint
of the shoulders). :func:`tracks_from_people` follows one person through the frames
(:func:`choose_person`) and gives ``Tracks`` whose ``weights`` are the keypoints' confidences; a
synthesised joint is there when all its parts are, with the smallest of their confidences.

The readers of OpenPose (``openpose``), COCO keypoint results (``coco``) and BlazePose landmarks
(``blazepose``) all end here.
"""

from dataclasses import dataclass, field

import numpy as np

from .. import checks
from ..body.canonical import CANONICAL_JOINTS
from ..errors import InputError
from .tracks import Tracks

DEFAULT_MIN_CONFIDENCE = 0.1
"""Keypoints less confident than this are missing (NaN)."""


@dataclass(frozen=True)
class KeypointLayout:
    """Which keypoint of a detector's output is which canonical joint.

    Attributes
    ----------
    name : the model ("BODY_25", "COCO-17", "BlazePose-33").
    n_keypoints : keypoints per person.
    joints : keypoint index -> canonical joint.
    synthesised : canonical joint -> keypoint indices whose mean it is (e.g. the neck as the
        midpoint of the shoulders), for joints the model has no keypoint of.
    """

    name: str
    n_keypoints: int
    joints: dict[int, str]
    synthesised: dict[str, tuple[int, ...]] = field(default_factory=dict)

    @property
    def joint_names(self) -> tuple[str, ...]:
        """The canonical joints these keypoints give, in canonical order."""
        names = set(self.joints.values()) | set(self.synthesised)
        return tuple(n for n in CANONICAL_JOINTS if n in names)


def check_min_confidence(min_confidence: object) -> float:
    """``min_confidence`` as a float in [0, 1], else InputError."""
    if not (checks.is_number(min_confidence) and 0.0 <= min_confidence <= 1.0):
        raise InputError(f"expected min_confidence in [0, 1], got {checks.show(min_confidence)}")
    return float(min_confidence)


def check_keypoints(row: np.ndarray, label: str) -> None:
    """InputError for pixel coordinates beyond ``checks.MAX_PIXELS`` or a confidence outside
    [0, 1] in keypoints (n, 3); ``label`` names the file and person."""
    far = np.flatnonzero(np.abs(row[:, :2]).max(axis=1) > checks.MAX_PIXELS)
    if far.size:
        k = int(far[0])
        raise InputError(
            f"{label}: keypoint {k}: expected x and y within +-{checks.MAX_PIXELS:g} px, got "
            f"{checks.show(row[k, :2])}"
        )
    odd = np.flatnonzero((row[:, 2] < 0) | (row[:, 2] > 1))
    if odd.size:
        k = int(odd[0])
        raise InputError(
            f"{label}: keypoint {k}: expected a confidence in [0, 1], got {float(row[k, 2])!r}"
        )


def choose_person(frames: list[np.ndarray], min_confidence: float) -> np.ndarray:
    """Index of the followed person in each frame, -1 where a frame has no people.

    In the first frame with people, the one with the highest mean keypoint confidence; in every
    later frame, the one nearest to the last choice (mean distance over the keypoints both see,
    confident enough), or the most confident one if no keypoint is shared.

    Parameters
    ----------
    frames : per frame, (n_people, n_keypoints, 3) arrays of x, y, confidence.
    min_confidence : keypoints below it do not count for the distance between people.

    Returns
    -------
    (n_frames,) int array.
    """
    chosen = np.full(len(frames), -1, dtype=np.int64)
    last = last_seen = None  # keypoints (n_keypoints, 3) of the last choice, and which count
    for t, people in enumerate(frames):
        if people.shape[0] == 0:
            continue
        seen = (people[..., 2] > 0) & (people[..., 2] >= min_confidence)  # (P, K)
        p = int(np.argmax(people[..., 2].mean(axis=1)))
        if last is not None:
            both = seen & last_seen
            shared = both.sum(axis=1)
            if shared.any():
                dist = np.linalg.norm(people[..., :2] - last[:, :2], axis=-1)  # (P, K)
                mean = (dist * both).sum(axis=1) / np.maximum(shared, 1)
                p = int(np.argmin(np.where(shared > 0, mean, np.inf)))
        chosen[t] = p
        last, last_seen = people[p], seen[p]
    return chosen


def canonical_keypoints(
    keypoints: np.ndarray, layout: KeypointLayout, min_confidence: float
) -> tuple[np.ndarray, np.ndarray]:
    """One person's keypoints (n_keypoints, 3) as ``layout.joint_names`` points and weights.

    Returns
    -------
    points (n_joints, 2) pixels and weights (n_joints,) in [0, 1], both NaN where a joint is
    missing (confidence 0 or below ``min_confidence``; a synthesised joint when any part is).
    """
    names = layout.joint_names
    ok = (keypoints[:, 2] > 0) & (keypoints[:, 2] >= min_confidence)
    points = np.full((len(names), 2), np.nan)
    weights = np.full(len(names), np.nan)
    for k, joint in layout.joints.items():
        if ok[k]:
            j = names.index(joint)
            points[j], weights[j] = keypoints[k, :2], keypoints[k, 2]
    for joint, parts in layout.synthesised.items():
        parts = list(parts)
        if ok[parts].all():
            j = names.index(joint)
            points[j] = keypoints[parts, :2].mean(axis=0)
            weights[j] = keypoints[parts, 2].min()
    return points, weights


def tracks_from_people(
    frames: list[np.ndarray],
    layout: KeypointLayout,
    image_size: tuple[int, int],
    fps: float,
    min_confidence: float,
    source: str,
    label: str,
    meta: dict | None = None,
) -> Tracks:
    """The tracks of the one person followed through ``frames`` (:func:`choose_person`).

    Parameters
    ----------
    frames : per frame, (n_people, layout.n_keypoints, 3) x, y pixels and confidence in [0, 1]
        (n_people may be 0).
    layout : the keypoints' meaning.
    image_size : (width, height) pixels; fps : frames per second.
    min_confidence : keypoints below it (or of confidence 0) are missing.
    source : ``meta["source"]`` ("openpose", "coco", "blazepose"); label : names the input in
        errors (a file or folder).
    meta : more entries for ``Tracks.meta``.

    Returns
    -------
    Tracks of shape (n_frames, len(layout.joint_names), 2) with ``weights`` the keypoints'
    confidences, ``meta`` = {"source", "model": layout.name, "people": (n_frames,) people per
    frame, "person": (n_frames,) the chosen person or -1, **meta}.
    """
    chosen = choose_person(frames, min_confidence)
    n = len(layout.joint_names)
    points = np.full((len(frames), n, 2), np.nan)
    weights = np.full((len(frames), n), np.nan)
    for t, (people, p) in enumerate(zip(frames, chosen, strict=True)):
        if p >= 0:
            points[t], weights[t] = canonical_keypoints(people[p], layout, min_confidence)
    info = {
        "source": source,
        "model": layout.name,
        "people": [int(people.shape[0]) for people in frames],
        "person": [int(p) for p in chosen],
        **(meta or {}),
    }
    try:
        return Tracks(points, layout.joint_names, fps, image_size, (), info, weights=weights)
    except InputError as e:  # e.g. keypoints far outside the image
        raise InputError(f"{label}: {e}") from None


def people_array(rows: list[np.ndarray], layout: KeypointLayout, label: str) -> np.ndarray:
    """(n_people, n_keypoints, 3) of one frame's people, each (n_keypoints, 3) checked
    (``check_keypoints``); an empty frame is (0, n_keypoints, 3)."""
    for i, row in enumerate(rows):
        if row.shape != (layout.n_keypoints, 3):
            raise InputError(
                f"{label}: person {i}: expected {layout.n_keypoints} {layout.name} keypoints, "
                f"got {row.shape[0]}"
            )
        if not np.isfinite(row).all():
            raise InputError(f"{label}: person {i}: expected finite keypoint values")
        check_keypoints(row, f"{label}: person {i}")
    return np.stack(rows) if rows else np.zeros((0, layout.n_keypoints, 3))
