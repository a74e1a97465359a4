"""Training the detector on annotated images: forest unaries and PSM binaries.

One forest of ``n_trees`` regression trees learns, for all 14 joints at once, the heat
exp(-d^2 / (2 sigma^2)) of the distance d (grid cells) from each joint, on the cells near the
annotated joints, cells drawn in the person's box and cells drawn anywhere on the grid; every
tree sees a random ``sample_fraction`` of them. The forest learns from every image as it is,
mirrored (left and right joints swapped) and, optionally, resized. The binaries are k-means
clusters of each joint's offset from its parent (images and mirrors), one diagonal Gaussian per
cluster, weighted by the cluster frequency to the power alpha (seed eq. 7.2).
"""

from collections.abc import Callable

import cv2
import numpy as np
from scipy.cluster.vq import kmeans2

from ..errors import InputError
from .detector import cells_from_pixels, padded_channels
from .forest import feature_maps, fit_tree, forest_from_trees
from .lsp import FLIP, LSP_JOINTS, PARENTS
from .model import DetectorModel, DetectSettings
from .psm import TreeModel


def mirrored(
    image: np.ndarray, joints: np.ndarray, visible: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The image flipped left-right, with its (14, 2) joints and (14,) flags relabelled."""
    flipped = cv2.flip(image, 1)
    moved = np.asarray(joints, np.float64).copy()
    moved[:, 0] = image.shape[1] - 1 - moved[:, 0]
    return flipped, moved[FLIP], np.asarray(visible)[FLIP]


def sample_cells(
    cells: np.ndarray,
    visible: np.ndarray,
    grid: tuple[int, int],
    settings: DetectSettings,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """Training cells of one image and their heat targets.

    The cells within 3 sigma of an annotated joint, ``settings.on_person`` cells drawn in the box
    of the annotated joints and ``settings.anywhere`` cells drawn anywhere on the grid; per joint
    the target is exp(-d^2 / (2 sigma^2)) at distance d (0 for an unannotated joint).

    Parameters
    ----------
    cells : (14, 2) real (row, col) PSM grid positions of the joints.
    visible : (14,) bool annotated joints.
    grid : (rows, cols) of the PSM grid.
    settings : sigma, on_person, anywhere.
    rng : random generator.

    Returns
    -------
    chosen : (k, 2) int64 distinct cells; target : (k, 14) float32.
    """
    radius = 3.0 * settings.sigma
    r = int(np.ceil(radius))
    disc = np.stack(np.mgrid[-r : r + 1, -r : r + 1], axis=-1).reshape(-1, 2)
    disc = disc[np.hypot(disc[:, 0], disc[:, 1]) <= radius]
    size = np.array(grid)
    seen = cells[visible]
    low, high = np.floor(seen.min(axis=0)) - 2, np.ceil(seen.max(axis=0)) + 2
    picked = [np.rint(c).astype(np.int64) + disc for c in seen]
    picked.append(np.rint(rng.uniform(low, high, (settings.on_person, 2))).astype(np.int64))
    picked.append(np.stack([rng.integers(0, n, settings.anywhere) for n in size], axis=1))
    chosen = np.unique(np.clip(np.concatenate(picked), 0, size - 1), axis=0)
    d2 = ((cells[None, :, :] - chosen[:, None, :]) ** 2).sum(axis=2)
    target = np.where(visible[None, :], np.exp(-d2 / (2.0 * settings.sigma**2)), 0.0)
    return chosen, target.astype(np.float32)


def fit_forest(
    images: list[np.ndarray],
    joints: np.ndarray,
    visible: np.ndarray,
    settings: DetectSettings,
    seed: int = 0,
    log: Callable[[str], None] = lambda _: None,
):
    """The unaries' forest: ``settings.n_trees`` trees regressing the 14 joints' heat
    (``sample_cells``).

    Parameters
    ----------
    images : n BGR images (mirror them beforehand to train on both).
    joints : (n, 14, 2) pixels; visible : (n, 14) bool.
    settings : detector settings.
    seed : seeds the sampling and the trees.
    log : called with a progress line per tree.

    Returns
    -------
    Forest with 14 outputs (``LSP_JOINTS`` order).
    """
    if len(images) != len(joints) or np.shape(joints)[1:] != (14, 2):
        raise InputError(
            f"expected n images with joints (n, 14, 2), got {len(images)} and {np.shape(joints)}"
        )
    rng = np.random.default_rng(seed)
    maps, where, targets = [], [], []
    for i, image in enumerate(images):
        padded = padded_channels(image, settings)
        grid = (
            padded.shape[1] - 2 * settings.tree.reach,
            padded.shape[2] - 2 * settings.tree.reach,
        )
        cells = cells_from_pixels(joints[i], settings)
        chosen, target = sample_cells(cells, visible[i], grid, settings, rng)
        maps.append(padded)
        where.append(chosen + settings.tree.reach)
        targets.append(target)
    features = feature_maps(maps, [(w[:, 0], w[:, 1]) for w in where])
    target = np.concatenate(targets)
    n = len(target)
    per_tree = int(round(settings.sample_fraction * n))
    n_channels = maps[0].shape[0]
    trees = []
    for t in range(settings.n_trees):
        rows = rng.choice(n, per_tree, replace=False)
        trees.append(fit_tree(features, target, rows, n_channels, settings.tree, rng))
        nodes = len(trees[-1]["kind"])
        log(f"tree {t + 1}/{settings.n_trees}: {per_tree} of {n} samples, {nodes} nodes")
    return forest_from_trees(trees)


def fit_binaries(
    joints: np.ndarray, visible: np.ndarray, settings: DetectSettings, seed: int = 0
) -> TreeModel:
    """Gaussian-mixture binaries of the LSP tree (``PARENTS``) from annotated poses.

    Parameters
    ----------
    joints : (n, 14, 2) pixels; visible : (n, 14) bool.
    settings : n_components, alpha, variance_floor and the grid.
    seed : seeds k-means.

    Returns
    -------
    TreeModel in grid cells, (dy, dx) offsets of each joint from its parent.
    """
    cells = cells_from_pixels(joints, settings)
    c = settings.n_components
    means = np.zeros((14, c, 2))
    precisions = np.ones((14, c, 2))
    log_weights = np.zeros((14, c))
    for j, p in enumerate(PARENTS):
        if p < 0:
            continue
        both = visible[:, j] & visible[:, p]
        offsets = cells[both, j] - cells[both, p]
        if len(offsets) < 3 * c:
            raise InputError(
                f"expected at least {3 * c} images annotating {LSP_JOINTS[j]} and its parent "
                f"{LSP_JOINTS[p]}, got {len(offsets)}"
            )
        centres, label = kmeans2(offsets, c, minit="++", seed=seed + j)
        for k in range(c):
            member = offsets[label == k]
            if len(member) < 2:
                log_weights[j, k] = -np.inf
                continue
            means[j, k] = member.mean(axis=0)
            precisions[j, k] = 1.0 / np.maximum(member.var(axis=0), settings.variance_floor)
            log_weights[j, k] = settings.alpha * np.log(len(member) / len(offsets))
    single = [a.astype(np.float32).astype(np.float64) for a in (means, precisions, log_weights)]
    return TreeModel(PARENTS, *single)  # float32 values, as the model file keeps them


def rescaled(image: np.ndarray, joints: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """The image resized by ``scale`` and its (14, 2) joints moved with it."""
    h, w = image.shape[:2]
    size = (max(1, round(w * scale)), max(1, round(h * scale)))
    method = cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR
    factor = np.array([size[0] / w, size[1] / h])
    # pixel centres: x' + 0.5 = (x + 0.5) * factor
    return cv2.resize(image, size, interpolation=method), (joints + 0.5) * factor - 0.5


def train_detector(
    images: list[np.ndarray],
    joints: np.ndarray,
    visible: np.ndarray,
    settings: DetectSettings,
    seed: int = 0,
    mirror: bool = True,
    scales: tuple[float, ...] = (1.0,),
    metadata: dict | None = None,
    log: Callable[[str], None] = lambda _: None,
    rescale: np.ndarray | None = None,
) -> DetectorModel:
    """Train the forest and the binaries on annotated images.

    Parameters
    ----------
    images : n BGR images; joints : (n, 14, 2) pixels; visible : (n, 14) bool.
    settings : detector settings.
    seed : seeds everything random.
    mirror : also train on every image flipped left-right (the forest and the binaries).
    scales : the forest also learns from every image (and its mirror) resized by these factors;
        the binaries learn from scale 1 only.
    metadata : stored with the model.
    log : progress lines.
    rescale : (n,) bool, the images ``scales`` applies to (default: all); the others (e.g.
        rendered images, whose people already come in many sizes) are learnt at scale 1 only.
    """
    images = list(images)
    joints = np.asarray(joints, np.float64)
    visible = np.asarray(visible, bool)
    if not (len(images) == len(joints) == len(visible)) or joints.shape[1:] != (14, 2):
        raise InputError(
            f"expected n images, joints (n, 14, 2) and visible (n, 14), got {len(images)}, "
            f"{joints.shape} and {visible.shape}"
        )
    rescale = np.ones(len(images), bool) if rescale is None else np.asarray(rescale, bool)
    if rescale.shape != (len(images),):
        raise InputError(f"expected rescale of shape ({len(images)},), got {rescale.shape}")
    if mirror:
        flipped = [mirrored(im, jt, vi) for im, jt, vi in zip(images, joints, visible, strict=True)]
        images = images + [f[0] for f in flipped]
        joints = np.concatenate([joints, np.stack([f[1] for f in flipped])])
        visible = np.concatenate([visible, np.stack([f[2] for f in flipped])])
        rescale = np.concatenate([rescale, rescale])
    tree = fit_binaries(joints, visible, settings, seed)
    forest_images, forest_joints, forest_visible = list(images), [joints], [visible]
    chosen = np.flatnonzero(rescale)
    for scale in scales:
        if scale != 1.0 and len(chosen):
            moved = [rescaled(images[i], joints[i], scale) for i in chosen]
            forest_images += [m[0] for m in moved]
            forest_joints.append(np.stack([m[1] for m in moved]))
            forest_visible.append(visible[chosen])
    forest = fit_forest(
        forest_images,
        np.concatenate(forest_joints),
        np.concatenate(forest_visible),
        settings,
        seed,
        log,
    )
    return DetectorModel(settings, forest, tree, dict(metadata or {}))
