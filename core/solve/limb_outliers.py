"""One image -> 3D pose when whole limbs of the 2D input may be wrong: find them, leave them out.

A detector that puts an arm on the background, or a click on the wrong person, moves a limb's
three joints (an arm: shoulder, elbow, wrist; a leg: hip, knee, ankle) at once. The ch. 6
solve (``image.solve_image``, with its lift onto the 2D joints) then retrieves, fits and lifts
onto a figure no knowledge-base pose explains. Here:

1. The ch. 6 solve of every given joint.
2. **The test** (for each limb whose joints are given and still counted): the solved pose is
   lifted again (``lift.lift_pose``) onto the counted joints, once with all of them and once
   without the limb. The gain, the drop of the lift's cost (in units of its 2D tolerance,
   squared), is what the limb's 2D joints cost a pose that explains the others; a limb whose
   gain exceeds ``threshold`` and is the largest is judged wrong. On validation images
   (held-out clips, noise 0.02) no clean image had a gain above 4, and the limb with the
   largest gain was the displaced one in 98 % of the images with one displaced limb.
3. The limb's joints are dropped (NaN) and the image solved again: retrieval on the knowledge
   base's feature set of the remaining joints (``presets/features.toml``: ``no_left_arm14`` ...,
   ``upper14``, ``left14``, ``right14``), camera, fit and lift without them; the dropped
   limb's 3D comes from the retrieved poses alone. Steps 2-3 repeat up to ``max_limbs`` times.

A joint given with a confidence below ``min_confidence`` (a detection the detector is unsure
of) is left out of every retrieval in the same way, as if its limb were dropped, but stays in
the lifts at its confidence: a wrong one then moves neither the neighbours nor the pose much,
a right one still places its limb.
"""

from dataclasses import dataclass, fields, replace
from itertools import combinations

import numpy as np

from ..body.projection import camera_axes
from ..errors import InputError
from ..knowledge.knowledge_base import KnowledgeBase
from .config import ImageConfig, load_image_config
from .image import ImagePose, check_points, solve_image, unturned
from .image_camera import ImageCamera
from .lift import LiftSettings, lift_pose
from .neighbours import aligned_positions

LIMBS: dict[str, tuple[str, str, str]] = {
    "left_arm": ("left_shoulder", "left_elbow", "left_wrist"),
    "right_arm": ("right_shoulder", "right_elbow", "right_wrist"),
    "left_leg": ("left_hip", "left_knee", "left_ankle"),
    "right_leg": ("right_hip", "right_knee", "right_ankle"),
}
"""The limbs the test may leave out (three joints each)."""

LIMB_SETS = (
    "no_left_arm14",
    "no_right_arm14",
    "no_left_leg14",
    "no_right_leg14",
    "upper14",
    "left14",
    "right14",
    "no_arms14",
    "no_left_arm_right_leg14",
    "no_right_arm_left_leg14",
)
"""Feature sets of F14 without one or two limbs: the retrieval after limbs are dropped."""


@dataclass(frozen=True, eq=False, kw_only=True)
class LimbOutlierPose(ImagePose):
    """An :class:`ImagePose` of the joints kept, and what the test found.

    outlier_limbs: the limbs judged wrong, in the order found; gains: {limb: gain} of each
    test round (a list of dicts); outliers: (n,) bool, the given joints left out.
    """

    outlier_limbs: tuple[str, ...]
    gains: list
    outliers: np.ndarray


def limb_gains(
    kb: KnowledgeBase,
    pose: ImagePose,
    points_up: np.ndarray,
    joint_names,
    counted: np.ndarray,
    settings: LiftSettings,
    max_limbs: int = 1,
    confidences: np.ndarray | None = None,
) -> dict[tuple[str, ...], float]:
    """{limbs: gain} of every set of 1 to ``max_limbs`` limbs whose joints are all counted
    (step 2 of the module notes).

    Parameters
    ----------
    pose : a solve of the counted joints (rotations in the frame of its camera at azimuth 0).
    points_up : (n, 2) image (right, up) pixels of ``joint_names``.
    counted : (n,) bool, the joints the test weighs (finite, not yet dropped).
    confidences : (n,) their weights in the lifts, default 1.
    """
    names = list(joint_names)
    idx = kb.joint_indices(names)
    pts = np.where(counted[:, None], np.asarray(points_up, dtype=np.float64), 0.0)
    cam = pose.camera
    args = (kb.parents, kb.offsets, kb.joint_names, pose.rotations, cam.elevation, cam.scale)
    weights = counted * (1.0 if confidences is None else np.asarray(confidences, float))
    every = lift_pose(*args, pose.root_px, pts, idx, weights, settings).cost
    whole = [k for k, j in LIMBS.items() if all(n in names and counted[names.index(n)] for n in j)]
    gains = {}
    for size in range(1, max_limbs + 1):
        for limbs in combinations(whole, size):
            drop = np.array([any(n in LIMBS[k] for k in limbs) for n in names])
            w = np.where(drop, 0.0, weights)
            if np.count_nonzero(w) >= 3:
                gains[limbs] = every - lift_pose(*args, pose.root_px, pts, idx, w, settings).cost
    return gains


def _sets_config(kb: KnowledgeBase, config: ImageConfig, limb_sets) -> ImageConfig:
    if not any(s in kb.feature_joints for s in limb_sets):
        raise InputError(
            f"expected a knowledge base with feature sets of F14 without limbs "
            f"({', '.join(limb_sets)}), got {', '.join(sorted(kb.feature_joints))}; build one "
            f"with 'python -m core kb build --features F14 {' '.join(limb_sets)} ...'"
        )
    # only the sets the knowledge base has: the others cannot retrieve (and the ch. 6 solve
    # would refuse joints that complete a set the knowledge base lacks)
    have = tuple(s for s in limb_sets if s in kb.feature_joints and s not in config.feature_sets)
    return replace(config, feature_sets=tuple(config.feature_sets) + have)


def solve_image_limbs(
    kb: KnowledgeBase,
    points_up: np.ndarray,
    joint_names,
    config: ImageConfig | None = None,
    threshold: float = 4.0,
    max_limbs: int = 2,
    limb_sets=LIMB_SETS,
    confidences: np.ndarray | None = None,
    min_confidence: float = 0.0,
) -> LimbOutlierPose:
    """3D pose of one image whose limbs may be wrong (see the module notes).

    Parameters
    ----------
    kb : a knowledge base with F14 and the sets :data:`LIMB_SETS` (those it lacks are limbs
        that cannot be dropped).
    points_up : (n, 2) image (right, up) pixels, NaN for joints not given.
    joint_names : n canonical names.
    config : the ch. 6 solver's settings (default the ``image`` preset; its lift is what the
        test lifts with).
    threshold : the gain above which a limb is judged wrong.
    max_limbs : at most this many limbs are dropped.
    limb_sets : the feature sets the retrieval may use once limbs are dropped (the largest
        complete one the knowledge base has; a limb whose dropping leaves none stays). Each
        is one kd-tree in memory (~1.5 GB for 9M rows of F14 without a limb): the seed's
        ``upper14 lower14 left14 right14`` serve the robust solve of ch. 7.4 as well.
    confidences : (n,) in [0, 1], the joints' weights in the lifts (default 1).
    min_confidence : a given joint of lower confidence is left out of every retrieval (the
        knowledge base's largest feature set without it; when it has none, the joint is used)
        and counts in the lifts by its confidence only.

    Returns
    -------
    LimbOutlierPose.
    """
    config = _sets_config(kb, config or load_image_config(), limb_sets)
    settings = LiftSettings(
        config.lift_sigma_2d,
        config.lift_sigma_rotation,
        config.lift_sigma_length,
        max(config.lift_iterations, 1),
    )
    names = tuple(joint_names)
    pts = np.asarray(points_up, dtype=np.float64)
    check_points(kb, pts, names)
    conf = np.ones(len(names)) if confidences is None else np.asarray(confidences, float)
    sure = conf >= min_confidence

    def retrieved(kept: np.ndarray) -> np.ndarray:  # the joints of ``kept`` to retrieve by
        return kept & sure if _solvable(kb, names, kept & sure, config) else kept

    counted = np.isfinite(pts).all(axis=1)
    pose = solve_image(kb, pts, names, config, conf, retrieved(counted))
    found, rounds, seconds = [], [], pose.seconds
    while len(found) < max_limbs:
        left = max_limbs - len(found)
        gains = limb_gains(kb, pose, pts, names, counted, settings, left, conf)
        rounds.append({"+".join(k): g for k, g in gains.items()})
        # the hypothesis that explains most: each dropped limb must pay the threshold
        score = {k: g - threshold * len(k) for k, g in gains.items()}
        if not score or max(score.values()) <= 0.0:
            break
        limbs = max(score, key=score.get)
        found.extend(limbs)
        drop = np.array([any(n in LIMBS[k] for k in limbs) for n in names])
        if _solvable(kb, names, counted & ~drop, config):  # retrieve, fit and lift again
            counted = counted & ~drop
            kept = np.where(counted[:, None], pts, np.nan)
            pose = solve_image(kb, kept, names, config, conf, retrieved(counted))
            seconds += pose.seconds
        else:  # no feature set of the joints left: the same neighbours, lifted without them
            counted = counted & ~drop
            pose = _relifted(kb, pose, pts, names, counted * conf, config)
            break
    fields_ = {f.name: getattr(pose, f.name) for f in fields(ImagePose)}
    fields_["seconds"] = seconds
    return LimbOutlierPose(
        **fields_,
        outlier_limbs=tuple(found),
        gains=rounds,
        outliers=np.isfinite(pts).all(axis=1) & ~counted,
    )


def _relifted(kb, pose: ImagePose, pts, names, weights, config: ImageConfig) -> ImagePose:
    """The pose lifted again onto the joints of ``weights`` (n,) > 0 (``config``'s lift)."""
    settings = LiftSettings(
        config.lift_sigma_2d,
        config.lift_sigma_rotation,
        config.lift_sigma_length,
        max(config.lift_iterations, 1),
        config.lift_robust,
    )
    cam = pose.camera
    on = weights > 0
    idx = kb.joint_indices([n for n, c in zip(names, on, strict=True) if c])
    args = (kb.parents, kb.offsets, kb.joint_names, pose.rotations, cam.elevation, cam.scale)
    lifted = lift_pose(*args, pose.root_px, pts[on], idx, weights[on], settings)
    return replace(
        pose,
        rotations=lifted.rotations,
        positions=lifted.skeleton_positions,
        normalised=unturned(lifted.rotations, lifted.skeleton_positions),
        camera=ImageCamera(cam.azimuth, cam.elevation, lifted.scale, lifted.root_px),
        root_px=lifted.root_px,
        residual_px=float(np.mean(lifted.residual_px)),
    )


def _solvable(kb: KnowledgeBase, names, counted: np.ndarray, config) -> bool:
    """Whether the knowledge base has a feature set of the ``counted`` joints."""
    kept = {n for n, c in zip(names, counted, strict=True) if c}
    return any(
        fs in kb.feature_joints and kept.issuperset(kb.feature_joints[fs])
        for fs in config.feature_sets
    )


def kept_projection(kb: KnowledgeBase, pose: ImagePose, joint_names, k: int = 64) -> np.ndarray:
    """(k, n, 2) image (right, up) pixels of ``joint_names`` of the pose's ``k`` nearest
    retrieved poses, seen by its camera, each placed with its root at the pose's root: what a
    detector re-detects with (``solve.redetection``)."""
    poses, cams = pose.neighbour_poses[:k], pose.neighbour_cameras[:k]
    nb = aligned_positions(kb, poses, cams, 0.0)[:, kb.joint_indices(list(joint_names))]
    return pose.camera.scale * nb @ camera_axes(0.0, pose.camera.elevation).T + pose.root_px


def projected_joints(kb: KnowledgeBase, pose: ImagePose, joint_names) -> np.ndarray:
    """(n, 2) image (right, up) pixels of the solved pose's ``joint_names``."""
    at = pose.positions[kb.joint_indices(list(joint_names))]
    return pose.camera.scale * at @ camera_axes(0.0, pose.camera.elevation).T + pose.root_px
