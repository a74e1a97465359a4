"""The corruption protocol (seed Tab. 7.x, issue 17): wrong limbs in the 2D input.

The images of the ch. 6 protocol (``image.synthetic_images``: held-out MoCap frames under
random weak-perspective cameras, the 14 joints of F14, Gaussian noise relative to the 2D pose's
size), then 0, 1 or 2 limbs (left/right arm: shoulder, elbow, wrist; left/right leg: hip,
knee, ankle) corrupted: each joint of a corrupted limb moves in a random direction by the
limb's displacement, drawn uniformly from 10-40 % of the body height in pixels (the camera
scale times the subject's head-to-ankle bone length). The same images, corrupted alike, are
solved by

- ``ch6``: the all-joint retrieval and fit of ch. 6 (``solve.image.solve_image``);
- ``robust``: retrieval on joint sets (``solve.robust_image.solve_image_robust``, clicks at
  full confidence);
- ``baseline``: the mean of the 64 nearest knowledge-base poses of the all-joint (F14) query,

and scored by ``metrics.rec_err`` (Procrustes-aligned largest joint error / backbone) and
``rec_rate`` (share < 0.3).
"""

import time

import numpy as np

from ..body.canonical import CANONICAL_JOINTS, CanonicalClip
from ..errors import InputError
from ..knowledge.knowledge_base import KnowledgeBase
from ..solve import limb_outliers
from ..solve.config import ImageConfig, RobustImageConfig
from ..solve.image import _query, solve_image
from ..solve.neighbours import retriever_for
from ..solve.robust_image import solve_image_robust
from .image import synthetic_images
from .metrics import rec_err, rec_rate
from .video import check_held_out

LIMBS = limb_outliers.LIMBS
"""The limbs one corruption displaces (three joints each): those the limb-outlier solve tests."""

SIDES = ("left", "right")
_HEIGHT_BONES = (("neck", "head"), ("chest", "neck"), ("spine", "chest"), ("pelvis", "spine"))


def body_height(pose: np.ndarray) -> float:
    """Head-to-ankle length (metres) of a canonical pose (19, 3) from its bones: the spine
    chain plus the mean leg (hip-knee-ankle), the same for every frame of a subject."""
    j = {n: i for i, n in enumerate(CANONICAL_JOINTS)}

    def bone(a: str, b: str) -> float:
        return float(np.linalg.norm(pose[j[a]] - pose[j[b]]))

    leg = [bone(f"{s}_hip", f"{s}_knee") + bone(f"{s}_knee", f"{s}_ankle") for s in SIDES]
    return sum(bone(a, b) for a, b in _HEIGHT_BONES) + float(np.mean(leg))


def corrupt_limbs(
    points: np.ndarray,
    joints,
    n_limbs: int,
    height_px: float,
    rng: np.random.Generator,
    displacement: tuple[float, float] = (0.1, 0.4),
) -> tuple[np.ndarray, list[str]]:
    """Displace ``n_limbs`` random limbs' joints of one image.

    Parameters
    ----------
    points : (n, 2) image pixels of ``joints`` (names).
    n_limbs : 0-4 limbs of :data:`LIMBS`, drawn without replacement.
    height_px : the body height in pixels.
    displacement : range of the limb's displacement, share of the body height.

    Returns
    -------
    The corrupted copy (n, 2) and the names of the corrupted limbs.
    """
    if not 0 <= n_limbs <= len(LIMBS):
        raise InputError(f"expected 0-{len(LIMBS)} corrupted limbs, got {n_limbs}")
    out = np.array(points, dtype=np.float64)
    names = list(joints)
    limbs = [str(x) for x in rng.choice(list(LIMBS), size=n_limbs, replace=False)]
    for limb in limbs:
        size = rng.uniform(*displacement) * height_px
        for joint in LIMBS[limb]:
            if joint in names:
                angle = rng.uniform(0.0, 2.0 * np.pi)
                out[names.index(joint)] += size * np.array([np.cos(angle), np.sin(angle)])
    return out, limbs


def baseline_pose(
    kb: KnowledgeBase, points: np.ndarray, joints, k: int = 64, eps: float = 2.0
) -> np.ndarray:
    """The naive baseline: the mean (J, 3) of the ``k`` nearest knowledge-base poses of the
    all-joint query (the knowledge base's set of exactly ``joints``, e.g. F14), the kd-tree
    search approximate as the solvers' (``eps``)."""
    fs = next((n for n, j in kb.feature_joints.items() if tuple(j) == tuple(joints)), None)
    if fs is None:
        raise InputError(f"expected a knowledge-base feature set of the joints {list(joints)}")
    rows = _query(retriever_for(kb, fs), np.asarray(points), k, eps)
    return np.asarray(kb.positions[rows // kb.n_cameras], dtype=np.float64).mean(axis=0)


def evaluate_corruption(
    kb: KnowledgeBase,
    clips: list[CanonicalClip],
    n: int = 300,
    levels=(0, 1, 2),
    noise: float = 0.02,
    image_config: ImageConfig | None = None,
    robust_config: RobustImageConfig | None = None,
    seed: int = 0,
    progress=None,
) -> dict:
    """rec_err / rec_rate of ch6, robust and baseline at 0, 1, 2 corrupted limbs.

    The same ``n`` images (frames, cameras, noise) at every level. Returns {"n", "noise",
    "levels": {level: {method: {rec_err, rec_rate, cpu_ms_per_image}, "limbs": {...}}}}.
    """
    check_held_out(kb, clips)
    joints = tuple(kb.feature_joints.get("F14", ()))
    if not joints:
        raise InputError("expected a knowledge base with F14")
    rng = np.random.default_rng(seed)
    images = synthetic_images(clips, n, joints, float(noise), rng)
    truth = np.stack([im["truth"] for im in images])
    methods = {
        "ch6": lambda p: solve_image(kb, p, joints, image_config).normalised,
        "robust": lambda p: solve_image_robust(kb, p, joints, None, robust_config).normalised,
        "baseline": lambda p: baseline_pose(kb, p, joints),
    }
    for m in methods.values():  # load the kd-trees before any image is timed
        m(images[0]["points"])
    out = {"n": n, "noise": noise, "joints": list(joints), "levels": {}}
    done, total = 0, n * len(levels)
    for level in levels:
        lrng = np.random.default_rng([seed, int(level)])
        corrupted = []
        for im in images:
            height = im["camera"][2] * body_height(im["truth"])
            corrupted.append(corrupt_limbs(im["points"], joints, int(level), height, lrng)[0])
        row = {}
        for name, method in methods.items():
            c0 = time.process_time()
            pred = np.stack([method(p) for p in corrupted])
            cpu = time.process_time() - c0
            errs = rec_err(pred, truth)
            row[name] = {
                "rec_err": float(errs.mean()),
                "rec_rate": rec_rate(errs),
                "cpu_ms_per_image": 1000.0 * cpu / n,
            }
        out["levels"][str(int(level))] = row
        done += n
        if progress is not None:
            progress(done / total, f"{level} corrupted limbs: {row['robust']['rec_err']:.3f}")
    return out
