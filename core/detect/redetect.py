"""Re-detection with binaries from retrieved 3D poses (seed ch. 7.4.2-7.4.3, eq. 7.10-7.11).

After a first 3D fit, the retrieved poses that were kept, projected into the image by the fitted
camera (eq. 7.10), say where each joint lies relative to its parent far more sharply than the
binaries learned from all LSP poses. ``tree_from_poses`` turns them into the pictorial structure
model's binaries: per tree edge the weighted mean offset of the joint from its parent and the
weighted variance of that offset along each image axis (one Gaussian per edge; diagonal, so
that the distance transform stays separable and the inference exact). ``redetect`` runs the
exact tree inference again on the detector's kept unary heat maps with those binaries (eq. 7.11)
and returns the new 2D pose; ``redetect_canonical`` does it in the caller's pixels and canonical
joint names. Joints the user clicked (full confidence) are held where they are: their unary is
zero at their cell and ``-FIXED`` elsewhere, so they also pull their neighbours in the tree.
"""

import numpy as np

from ..errors import InputError
from .detector import cells_from_pixels, pixels_from_cells
from .joints import CANONICAL_OF_LSP, CanonicalJoints
from .model import DetectorModel, DetectSettings, load_model
from .psm import TreeModel, infer_pose

FIXED = 1e4
"""Log-unary penalty of a clicked joint anywhere but at its click."""

LSP_BONE_SCALE = np.array(
    [1.01, 1.00, 1.09, 1.09, 1.00, 1.01, 1.20, 1.08, 1.32, 1.32, 1.08, 1.20, 1.00, 2.29]
)
"""Per LSP joint, its annotated offset from its PSM parent over the canonical skeleton's
projected one (median over the 104 fully annotated training images 0..299, left and right
pooled; ``scripts/lsp_bone_scales.py --kb out/kb_robust``): LSP's head top is 2.3 times as far
from the neck as the canonical head, its shoulders 1.3 times as wide; 1 at the root (neck)."""


def tree_from_poses(
    cells: np.ndarray,
    weights: np.ndarray,
    parents: np.ndarray,
    variance_floor: float,
    bone_scale: np.ndarray | None = None,
) -> TreeModel:
    """One-Gaussian binaries per tree edge from 2D poses (the seed's eq. 7.11 binaries).

    Parameters
    ----------
    cells : (K, J, 2) float (row, col) grid positions of K projected poses.
    weights : (K,) >= 0, not all 0: each pose's weight (eq. 7.14).
    parents : (J,) the tree (one -1, the root).
    variance_floor : > 0, added to each offset variance (grid cells squared): the spread the
        unaries' own grid and blur leave.
    bone_scale : (J,) > 0, each joint's offsets are multiplied by it (the detector's
        skeleton against the poses'; default 1, ``LSP_BONE_SCALE`` for the shipped detector).

    Returns
    -------
    TreeModel with one component: means (J, 1, 2) the weighted mean offset (dy, dx) of each
    joint from its parent, precisions (J, 1, 2) the inverse of its weighted variance plus the
    floor, log weights 0 (the root's entries are unused: mean 0, precision 1).
    """
    cells = np.asarray(cells, np.float64)
    w = np.asarray(weights, np.float64)
    parents = np.asarray(parents, np.int64)
    if cells.ndim != 3 or cells.shape[1:] != (len(parents), 2) or not np.isfinite(cells).all():
        raise InputError(
            f"expected finite pose cells of shape (K, {len(parents)}, 2), got {cells.shape}"
        )
    if w.shape != (len(cells),) or not np.all(w >= 0) or not w.sum() > 0:
        raise InputError(f"expected {len(cells)} weights >= 0, not all 0, got shape {w.shape}")
    if not variance_floor > 0:
        raise InputError(f"expected a variance floor > 0, got {variance_floor}")
    w = w / w.sum()
    child = parents >= 0
    offsets = cells[:, child] - cells[:, parents[child]]  # (K, E, 2)
    if bone_scale is not None:
        scale = np.asarray(bone_scale, np.float64)
        if scale.shape != (len(parents),) or not np.all(scale > 0):
            raise InputError(f"expected {len(parents)} bone scales > 0, got {scale.shape}")
        offsets = offsets * scale[child, None]
    mean = np.einsum("k,kec->ec", w, offsets)
    var = np.einsum("k,kec->ec", w, (offsets - mean) ** 2) + variance_floor
    means = np.zeros((len(parents), 1, 2))
    precisions = np.ones((len(parents), 1, 2))
    means[child, 0] = mean
    precisions[child, 0] = 1.0 / var
    return TreeModel(parents, means, precisions, np.zeros((len(parents), 1)))


def redetect(
    heatmaps: np.ndarray,
    tree: TreeModel,
    settings: DetectSettings,
    binary_weight: float = 1.0,
    fixed: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The best 2D pose under ``tree``'s binaries on kept heat maps (eq. 7.11), exact.

    Parameters
    ----------
    heatmaps : (J, gh, gw) the detector's unary heat maps in [0, 1] (``Detection.heatmaps``).
    tree : binaries in grid cells (``tree_from_poses``).
    settings : the detector's settings (its unary floor).
    binary_weight : beta, the weight of the binaries against the log unaries.
    fixed : (J, 2) (row, col) cells of clicked joints, NaN for the others; None: none clicked.

    Returns
    -------
    cells (J, 2) int64 (row, col) and confidence (J,) the heat at each joint's cell.
    """
    heat = np.asarray(heatmaps, np.float64)
    j, gh, gw = heat.shape
    log_unaries = np.log(heat + settings.unary_floor)
    if fixed is not None:
        fixed = np.asarray(fixed, np.float64)
        if fixed.shape != (j, 2):
            raise InputError(f"expected fixed cells of shape ({j}, 2), got {fixed.shape}")
        for joint in np.flatnonzero(np.isfinite(fixed).all(axis=1)):
            r, c = np.clip(np.rint(fixed[joint]), 0, [gh - 1, gw - 1]).astype(np.int64)
            log_unaries[joint] = -FIXED
            log_unaries[joint, r, c] = 0.0
    cells, _ = infer_pose(log_unaries, tree, binary_weight)
    return cells, heat[np.arange(j), cells[:, 0], cells[:, 1]]


def redetect_canonical(
    found: CanonicalJoints,
    poses_px: np.ndarray,
    weights: np.ndarray,
    clicked: np.ndarray | None = None,
    points_px: np.ndarray | None = None,
    binary_weight: float = 1.0,
    model: DetectorModel | None = None,
) -> CanonicalJoints:
    """Re-detect the joints of ``found`` with binaries from projected poses, in its pixels.

    Parameters
    ----------
    found : a ``detect_canonical`` result with its ``detection`` (heat maps) kept.
    poses_px : (K, 14, 2) projected retrieved poses, pixels of ``found``'s image (x right,
        y down), joints in ``found.joint_names`` order.
    weights : (K,) their weights (eq. 7.14).
    clicked : (14,) bool, joints held at ``points_px`` (the user's clicks); default none.
    points_px : (14, 2) the current joints (clicked ones used); default ``found.positions``.
    binary_weight : beta of the re-detection's binaries.
    model : the detector that made ``found`` (default: the shipped one).

    Returns
    -------
    CanonicalJoints: the re-detected positions (clicked joints exactly where they were),
    confidence the heat at each (clicked: 1), relative over the first detection's best.
    """
    if found.detection is None:
        raise InputError("expected a detection with its heat maps kept, got one without")
    model = load_model() if model is None else model
    s, det = model.settings, found.detection
    n = len(found.joint_names)
    clicked = np.zeros(n, bool) if clicked is None else np.asarray(clicked, bool)
    points = found.positions if points_px is None else np.asarray(points_px, np.float64)
    poses = np.asarray(poses_px, np.float64)
    if poses.ndim != 3 or poses.shape[1:] != (n, 2) or clicked.shape != (n,):
        raise InputError(
            f"expected poses of shape (K, {n}, 2) and {n} clicked flags, got {poses.shape} "
            f"and {clicked.shape}"
        )
    # canonical order -> the detector's LSP order; the given image -> the detector's pixels
    lsp = [found.joint_names.index(CANONICAL_OF_LSP[name]) for name in det.joint_names]
    sx = found.image_size[0] / det.image_size[0]
    sy = found.image_size[1] / det.image_size[1]

    def to_cells(p):
        return cells_from_pixels((np.asarray(p)[..., lsp, :] + 0.5) / [sx, sy] - 0.5, s)

    tree = tree_from_poses(
        to_cells(poses), weights, model.tree.parents, s.variance_floor, LSP_BONE_SCALE
    )
    fixed = np.where(clicked[lsp, None], to_cells(points), np.nan)
    cells, heat = redetect(det.heatmaps, tree, s, binary_weight, fixed)
    back = np.empty(n, np.int64)
    back[lsp] = np.arange(n)
    positions = (pixels_from_cells(cells, s)[back] + 0.5) * [sx, sy] - 0.5
    positions[clicked] = points[clicked]
    confidence = np.where(clicked, 1.0, heat[back])
    top = float(found.confidence.max())
    relative = np.where(clicked, 1.0, np.minimum(confidence / top, 1.0) if top > 0 else 0.0)
    return CanonicalJoints(
        found.joint_names, positions, confidence, relative, found.scale, found.image_size, det
    )
