"""Photo -> 3D pose with the seed's iteration of detection and retrieval (ch. 7.4.3).

``solve_image_redetected`` takes a detection (``detect.joints.detect_canonical``, its unary heat
maps kept) and, optionally, the user's corrections (clicked joints, full confidence):

1. the robust solve (``robust_image.solve_image_robust``: retrieval on joint sets, evidence
   weights, the refined 2D, the eq. 7.9 fit) of the detected joints with their confidences;
2. the PSM's binaries rebuilt from the kept retrieved poses, projected by the fitted camera
   (eq. 7.10-7.11, ``detect.redetect``); the exact tree inference run again on the kept heat
   maps with them; clicked joints stay where they are;
3. the robust solve again (re-retrieve, re-fit) of the re-detected joints and their heat.

``config.redetections`` rounds of 2-3 (the seed: one, "two iterations" in all).
"""

import time
from dataclasses import dataclass, field

import numpy as np

from ..detect.joints import CanonicalJoints
from ..detect.model import DetectorModel
from ..detect.redetect import redetect_canonical
from ..errors import InputError
from ..knowledge.knowledge_base import KnowledgeBase
from .config import RobustImageConfig, load_robust_image_config
from .robust_image import RobustImagePose, solve_image_robust


@dataclass(frozen=True, eq=False)
class RedetectedImage:
    """The result of ``solve_image_redetected``.

    Attributes
    ----------
    pose : the final robust pose (after the last re-detection).
    poses : every iteration's pose, the first (from the input joints) first.
    detections : the 2D joints each iteration solved, pixels (x right, y down) of the image:
        the input (the detection with the user's clicks) first, then each re-detection.
    clicked : (14,) bool, the joints held at the user's clicks.
    stage_seconds : wall seconds per stage: "solve" (every robust solve), "redetect".
    """

    pose: RobustImagePose
    poses: tuple[RobustImagePose, ...]
    detections: tuple[CanonicalJoints, ...]
    clicked: np.ndarray
    stage_seconds: dict = field(default_factory=dict)


def _checked(found: CanonicalJoints, points_px, confidences, clicked):
    n = len(found.joint_names)
    points = found.positions if points_px is None else np.asarray(points_px, np.float64)
    conf = found.relative if confidences is None else np.asarray(confidences, np.float64)
    mask = np.zeros(n, bool) if clicked is None else np.asarray(clicked, bool)
    if points.shape != (n, 2) or conf.shape != (n,) or mask.shape != (n,):
        raise InputError(
            f"expected points ({n}, 2), confidences ({n},) and clicked ({n},), got "
            f"{points.shape}, {conf.shape} and {mask.shape}"
        )
    if np.any(mask & ~np.isfinite(points).all(axis=1)):
        raise InputError("expected a position for every clicked joint, got NaN")
    conf = np.where(mask, 1.0, np.where(np.isfinite(points).all(axis=1), conf, 0.0))
    return points, conf, mask


def solve_image_redetected(
    kb: KnowledgeBase,
    found: CanonicalJoints,
    points_px: np.ndarray | None = None,
    confidences: np.ndarray | None = None,
    clicked: np.ndarray | None = None,
    config: RobustImageConfig | None = None,
    model: DetectorModel | None = None,
) -> RedetectedImage:
    """3D pose of a photo from its detected joints, re-detecting with the retrieved poses.

    Parameters
    ----------
    kb : a knowledge base with the robust joint sets (``solve_image_robust``).
    found : the detection, heat maps kept (``detect_canonical``).
    points_px : (14, 2) the joints to start from, pixels (x right, y down) of the image, in
        ``found.joint_names`` order: default the detected ones; the user's corrections here.
    confidences : (14,) in [0, 1]; default ``found.relative``; clicked joints get 1.
    clicked : (14,) bool, joints the user placed: full confidence, never moved.
    config : the robust preset (its ``redetections``, ``redetect_binary_weight``).
    model : the detector that made ``found`` (default: the shipped one).

    Returns
    -------
    RedetectedImage.
    """
    config = config or load_robust_image_config()
    points, conf, mask = _checked(found, points_px, confidences, clicked)
    height = float(found.image_size[1])
    names = found.joint_names

    def up(p: np.ndarray) -> np.ndarray:  # image (x, y down) <-> core's (right, up)
        return np.stack([p[..., 0], height - p[..., 1]], axis=-1)

    current = CanonicalJoints(
        names, points, conf, conf, found.scale, found.image_size, found.detection
    )
    seconds = {"solve": 0.0, "redetect": 0.0}
    t = time.perf_counter()
    poses = [solve_image_robust(kb, up(points), names, conf, config)]
    detections = [current]
    seconds["solve"] += time.perf_counter() - t
    for _ in range(config.redetections):
        t = time.perf_counter()
        last = poses[-1]
        current = redetect_canonical(
            found,
            up(last.kept_projected),  # the flip is its own inverse
            last.kept_weights,
            mask,
            points,
            config.redetect_binary_weight,
            model,
        )
        seconds["redetect"] += time.perf_counter() - t
        t = time.perf_counter()
        poses.append(solve_image_robust(kb, up(current.positions), names, current.relative, config))
        detections.append(current)
        seconds["solve"] += time.perf_counter() - t
    return RedetectedImage(poses[-1], tuple(poses), tuple(detections), mask, seconds)
