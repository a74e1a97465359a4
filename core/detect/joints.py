"""The detector's 14 LSP joints as canonical joints of an image of any size.

``detect_canonical`` shrinks an image larger than any the shipped model was trained on (LSP
images: 89-819 pixels wide, median 266, the person 63-174 pixels between its farthest joints)
to ``max_side`` pixels (a caller who knows the person is large passes a smaller one), runs
``detect_joints`` and returns the joints under their canonical names (LSP's head top stands in
for the canonical head, as the nose does for the keypoint imports), in the original image's
pixels, with each joint's confidence and its confidence relative to the image's most confident
joint. The detector's heat values are small (0.03-0.08 on LSP) and only comparable within one
image; the robust image solve (``solve.robust_image``) takes confidences on a click's scale, 1
being sure, so it is given the relative ones.
"""

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..body.canonical import CANONICAL_JOINTS
from ..errors import InputError
from .detector import Detection, detect_joints, read_image
from .lsp import LSP_JOINTS
from .model import DetectorModel, load_model

DEFAULT_MAX_SIDE = 820
"""An image's longer side is shrunk to this many pixels before detection (none is enlarged): the
widest LSP training image."""

CANONICAL_OF_LSP = {name: name for name in LSP_JOINTS} | {"head_top": "head"}
"""LSP joint -> canonical joint."""


@dataclass(frozen=True, eq=False)
class CanonicalJoints:
    """The joints detected in one image, under canonical names.

    Attributes
    ----------
    joint_names : the 14 F14 joints in canonical order.
    positions : (14, 2) float64 pixels of the given image (x right, y down, origin top-left).
    confidence : (14,) the detector's confidence in [0, 1].
    relative : (14,) ``confidence`` over its maximum: 1 for the most confident joint.
    scale : the image was resized by this factor for the detector (1: not resized).
    image_size : (width, height) pixels of the given image.
    detection : the detector's own result on the resized image (LSP order, its heat maps kept
        for re-detection with other binaries, ``redetect``); None when not kept.
    """

    joint_names: tuple[str, ...]
    positions: np.ndarray
    confidence: np.ndarray
    relative: np.ndarray
    scale: float
    image_size: tuple[int, int]
    detection: Detection | None = None


def detection_scale(width: int, height: int, max_side: int, min_side: int) -> float:
    """The factor that brings the longer side down to ``max_side`` without taking the shorter
    below ``min_side``; at most 1."""
    scale = min(1.0, max_side / max(width, height))
    return max(scale, min(1.0, min_side / min(width, height)))


def detect_canonical(
    image: str | Path | np.ndarray,
    max_side: int = DEFAULT_MAX_SIDE,
    model: DetectorModel | None = None,
) -> CanonicalJoints:
    """Detect the person's 14 joints in ``image`` and name them canonically.

    Parameters
    ----------
    image : a file name, or an (h, w, 3) BGR / (h, w) grey array.
    max_side : the longer side, pixels, the image is shrunk to first (if larger).
    model : a trained detector (default: the shipped LSP model).

    Returns
    -------
    CanonicalJoints with positions in ``image``'s pixels.

    Raises
    ------
    InputError : as ``detect_joints`` (unreadable, tiny, uniform, no person found), the size
        named in the given image's pixels.
    """
    model = load_model() if model is None else model
    data, name = read_image(image)
    if data.ndim not in (2, 3):
        raise InputError(f"expected an image of shape (h, w) or (h, w, 3), got {data.shape}")
    h, w = data.shape[:2]
    min_side = model.settings.min_side
    if min(h, w) < min_side:
        raise InputError(
            f"expected an image of at least {min_side} x {min_side} pixels, got {w} x {h} in {name}"
        )
    scale = detection_scale(w, h, max_side, min_side)
    small = data
    if scale < 1.0:
        size = (max(min_side, round(w * scale)), max(min_side, round(h * scale)))
        small = cv2.resize(np.asarray(data), size, interpolation=cv2.INTER_AREA)
    try:
        found = detect_joints(small, model)
    except InputError as e:
        raise InputError(str(e).replace("the image", name, 1)) from None
    sx, sy = w / small.shape[1], h / small.shape[0]
    canonical = [CANONICAL_OF_LSP[n] for n in found.joint_names]
    order = sorted(range(len(canonical)), key=lambda i: CANONICAL_JOINTS.index(canonical[i]))
    # pixel centres: (x + 0.5) scales with the image
    positions = (found.positions[order] + 0.5) * [sx, sy] - 0.5
    confidence = found.confidence[order]
    top = float(confidence.max())
    relative = confidence / top if top > 0 else np.zeros_like(confidence)
    return CanonicalJoints(
        tuple(canonical[i] for i in order), positions, confidence, relative, scale, (w, h), found
    )
