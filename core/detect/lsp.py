"""The 14 joints of the Leeds Sports Pose dataset (LSP), its annotation file and PCK.

LSP's joint order (person-centric: "right" is the person's right) is kept everywhere in
``core.detect``. ``joints.mat`` holds ``joints`` of shape (14, 3, n_images): x, y in pixels
(origin at the top-left pixel's centre, y down) and a flag, 1 for an annotated (visible) joint and
0 for one that is not (its x, y are then meaningless, often outside the image).
"""

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError

LSP_JOINTS = (
    "right_ankle",
    "right_knee",
    "right_hip",
    "left_hip",
    "left_knee",
    "left_ankle",
    "right_wrist",
    "right_elbow",
    "right_shoulder",
    "left_shoulder",
    "left_elbow",
    "left_wrist",
    "neck",
    "head_top",
)
"""The 14 LSP joints in the dataset's order."""
LSP_SHORT = ("r ank", "r kne", "r hip", "l hip", "l kne", "l ank", "r wri", "r elb", "r sho",
             "l sho", "l elb", "l wri", "neck", "head")  # fmt: skip
"""Short column names of the LSP joints, in ``LSP_JOINTS`` order (benchmark tables)."""

FLIP = np.array([5, 4, 3, 2, 1, 0, 11, 10, 9, 8, 7, 6, 12, 13])
"""Joint ``FLIP[j]`` of a mirrored image is joint ``j`` of the original (left <-> right)."""

PARENTS = np.array([1, 2, 8, 9, 3, 4, 7, 8, 12, 12, 9, 10, -1, 12])
"""The kinematic tree of the pictorial structure model, rooted at the neck (-1): head top and
both shoulders hang from the neck, elbow from shoulder, wrist from elbow, hip from the shoulder of
its side, knee from hip, ankle from knee."""

_L_SHOULDER, _R_SHOULDER, _L_HIP, _R_HIP = 9, 8, 3, 2


@dataclass(frozen=True, eq=False)
class LspSet:
    """LSP annotations and the image files they belong to.

    Attributes
    ----------
    images : n_images image paths, ``images/im00001.jpg`` ... in index order.
    joints : (n_images, 14, 2) float64 pixels (x right, y down).
    visible : (n_images, 14) bool, True where the joint is annotated.
    """

    images: tuple[Path, ...]
    joints: np.ndarray
    visible: np.ndarray


def read_lsp(folder: str | Path) -> LspSet:
    """Read an LSP folder: ``joints.mat`` and ``images/im%05d.jpg`` (or ``im%04d.jpg``).

    Parameters
    ----------
    folder : the folder holding ``joints.mat`` and ``images/``.

    Returns
    -------
    LspSet with joints (n, 14, 2) and visible (n, 14).
    """
    from scipy.io import loadmat

    folder = Path(folder)
    mat = folder / "joints.mat"
    if not mat.is_file():
        raise InputError(f"expected LSP annotations at {mat}, got no such file")
    raw = np.asarray(loadmat(str(mat))["joints"], dtype=np.float64)
    if raw.ndim != 3 or raw.shape[:2] != (14, 3):
        raise InputError(f"expected joints of shape (14, 3, n) in {mat}, got {raw.shape}")
    n = raw.shape[2]
    images = []
    for i in range(1, n + 1):
        five, four = folder / "images" / f"im{i:05d}.jpg", folder / "images" / f"im{i:04d}.jpg"
        images.append(five if five.is_file() or not four.is_file() else four)
    joints = raw[:, :2, :].transpose(2, 0, 1).copy()
    visible = raw[:, 2, :].T > 0.5
    return LspSet(tuple(images), joints, visible)


def torso_size(joints: np.ndarray, visible: np.ndarray) -> np.ndarray:
    """Torso size per image: left shoulder to right hip, else right shoulder to left hip.

    Parameters
    ----------
    joints : (n, 14, 2) pixels.
    visible : (n, 14) bool.

    Returns
    -------
    (n,) float64 pixels, NaN where neither diagonal is annotated.
    """
    joints = np.asarray(joints, dtype=np.float64)
    visible = np.asarray(visible, dtype=bool)
    first = np.linalg.norm(joints[:, _L_SHOULDER] - joints[:, _R_HIP], axis=1)
    second = np.linalg.norm(joints[:, _R_SHOULDER] - joints[:, _L_HIP], axis=1)
    has_first = visible[:, _L_SHOULDER] & visible[:, _R_HIP]
    has_second = visible[:, _R_SHOULDER] & visible[:, _L_HIP]
    return np.where(has_first, first, np.where(has_second, second, np.nan))


def pck(
    predicted: np.ndarray, joints: np.ndarray, visible: np.ndarray, alpha: float = 0.2
) -> tuple[np.ndarray, np.ndarray]:
    """Percentage of correct keypoints: within ``alpha`` x torso size of the annotation.

    Only annotated joints of images with a torso size count (``torso_size``).

    Parameters
    ----------
    predicted : (n, 14, 2) pixels.
    joints, visible : the annotations, (n, 14, 2) and (n, 14).
    alpha : the fraction of the torso size.

    Returns
    -------
    correct : (n, 14) float64, 1.0 correct, 0.0 wrong, NaN not counted.
    per_joint : (14,) float64 fraction correct per joint.
    """
    predicted = np.asarray(predicted, dtype=np.float64)
    joints = np.asarray(joints, dtype=np.float64)
    if predicted.shape != joints.shape or joints.ndim != 3 or joints.shape[2] != 2:
        raise InputError(
            f"expected predicted and annotated joints of one shape (n, 14, 2), got "
            f"{predicted.shape} and {joints.shape}"
        )
    torso = torso_size(joints, visible)
    dist = np.linalg.norm(predicted - joints, axis=2)
    counted = np.asarray(visible, dtype=bool) & np.isfinite(torso)[:, None]
    correct = np.where(counted, (dist <= alpha * torso[:, None]).astype(np.float64), np.nan)
    with np.errstate(invalid="ignore"):
        per_joint = np.nansum(correct, axis=0) / counted.sum(axis=0)
    return correct, per_joint
