"""One image -> 3D pose, robust to wrong 2D joints (seed ch. 7.4): retrieval on joint sets.

One badly placed click or detection goes straight into an all-joint retrieval (ch. 6,
``image``). Here the 2D joints come with per-joint confidences c_i (a click is 1, a detector's
score otherwise, 0 or NaN for a joint not given) and:

1. **Retrieval on joint sets** (sec. 7.4.1): K = 256 rows for each family upper, lower, left,
   right and all (the first knowledge-base feature set of the family whose joints are all
   given), each with its own camera (eq. 7.7: ``image_camera.refine_camera`` over its joints).
   A set that leaves out a wrong joint retrieves poses that explain the other joints. A joint
   of confidence below ``retrieval_min_confidence`` is not "given" for the first retrieval
   (unless no set is complete without it).
2. **Evidence** (eq. 7.13/7.14): every retrieved pose is projected by its set's camera; its
   weight is the sum over the given joints of the unaries phi_i(y) = c_i exp(-|y - x_i|^2 /
   (2 sigma^2)), normalised to [0, 1]. A wrong joint is far from every projection and adds ~0
   to every weight, so it cannot dominate the sum. The K_w = 64 best poses of the inferred set
   are kept (``merge = "inferred"``, the seed's eq. 7.13; ``"all"`` pools the five sets' K
   poses and keeps the best 64 of the pool: 0.34 against 0.25 rec_err on 30 clean held-out
   images, the partial sets' poses fit their few joints too well).
3. **Reliable set and refined 2D** (eq. 7.12): the set whose retrieved poses, as a mixture,
   best explain the joints under a robust unary (max of the Gaussian and a floor: a joint may
   be an outlier) is inferred; a joint whose evidence stays below the floor against the
   weighted projection of the kept poses is judged wrong and replaced by that projection:
   the refined x_hat. :func:`refine_detection` is this step for joints and confidences; a 2D
   detector with part maps (ch. 7.3's PSM) can pass its own function of the same signature
   (re-run with binaries from the projected poses, eq. 7.11) to ``solve_image_robust``.
4. **Iteration** (sec. 7.4.3): x_hat is the query of the next retrieval (unaries stay those of
   the input); two iterations. With a detector's heat maps, ``solve.redetection`` also runs the
   detector again between whole solves, with binaries from the kept poses (``kept_projected``).
5. **Fit** (eq. 7.9): a PCA model of 18 components of the K_w weighted poses' positions,
   minimising 0.55 E_p + 0.35 E_r + 0.065 E_a (``robust_energies``) with L-BFGS; E_p over the
   joints x_hat keeps (weighted by their confidence), under the inferred set's camera.
"""

import dataclasses
import time
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from ..body.canonical import global_rotations_from_positions
from ..body.projection import camera_axes
from ..body.skeleton import forward_kinematics_positions, local_from_global_rotations
from ..errors import InputError
from ..formats.tracks import Tracks
from ..knowledge.knowledge_base import KnowledgeBase
from .config import RobustImageConfig, load_image_config, load_robust_image_config
from .image import ImageBatchResult, ImagePose, _query, _world, solve_image
from .image_camera import ImageCamera, refine_camera, vote_view
from .limb_outliers import kept_projection, projected_joints, solve_image_limbs
from .neighbours import aligned_positions, retriever_for
from .robust_energies import (
    anthropometric_energy,
    limb_lengths,
    projection_energy,
    retrieved_energy,
)


@dataclass(frozen=True, eq=False)
class SetRetrieval:
    """One joint set's neighbours (sec. 7.4.1) and their evidence (eq. 7.13).

    poses, cams: (K,) knowledge-base pose and camera indices, nearest first; positions:
    (K, J, 3) the poses turned to the set camera's azimuth; camera: the set's camera in pixels
    (scale: pixels per metre, offset: the root's pixel position); projected: (K, n, 2) pixel
    positions of the given joints; evidence: (K,) eq. 7.13; score: eq. 7.12's log posterior.
    """

    family: str
    feature_set: str
    poses: np.ndarray
    cams: np.ndarray
    positions: np.ndarray
    camera: ImageCamera
    camera_energy: float
    projected: np.ndarray
    evidence: np.ndarray
    score: float


@dataclass(frozen=True, eq=False, kw_only=True)
class RobustImagePose(ImagePose):
    """An :class:`ImagePose` (no left/right alternative) and what the robust solve inferred.

    joint_set: the inferred family (eq. 7.12); set_scores: {family: log posterior} of the last
    iteration; refined_points: (n, 2) x_hat in image pixels; outliers: (n,) bool, the given
    joints judged wrong; iterations: retrievals run; kept_projected: (K_w, n, 2) the kept
    retrieved poses of the last retrieval projected by their set's camera (``merge =
    "inferred"``: the inferred set's, which the fit uses), image (right, up) pixels, and
    kept_weights: (K_w,) their weights (eq. 7.14): what a detector re-detects with
    (``solve.redetection``).
    """

    joint_set: str
    set_scores: dict
    refined_points: np.ndarray
    outliers: np.ndarray
    iterations: int
    kept_projected: np.ndarray | None = None
    kept_weights: np.ndarray | None = None


def unaries(projected: np.ndarray, points: np.ndarray, confidences: np.ndarray, sigma: float):
    """(K, n) unaries c_i exp(-|y_ki - x_i|^2 / (2 sigma^2)) of projections (K, n, 2); 0 where
    a joint is not given (confidence 0)."""
    d2 = np.sum((projected - np.nan_to_num(points)[None]) ** 2, axis=-1)
    return confidences[None] * np.exp(-d2 / (2.0 * sigma**2))


def set_score(
    projected: np.ndarray, points: np.ndarray, confidences: np.ndarray, sigma: float, floor: float
) -> float:
    """Eq. 7.12 for one set: log of the best 2D pose's posterior under the set's poses.

    The binaries of the set are a mixture of its K projected poses (kernel width sigma), each
    joint's unary is max(phi_i, floor) (an inlier or a wrong joint); maximising over the 2D
    pose joint by joint gives max(c_i exp(-d^2 / (4 sigma^2)), floor) per joint and component.
    """
    d2 = np.sum((projected - np.nan_to_num(points)[None]) ** 2, axis=-1)
    g = np.log(np.maximum(confidences[None] * np.exp(-d2 / (4.0 * sigma**2)), floor))
    per_pose = g.sum(axis=1)
    top = per_pose.max()
    return float(top + np.log(np.mean(np.exp(per_pose - top))))


def refine_detection(
    points: np.ndarray,
    confidences: np.ndarray,
    projected: np.ndarray,
    weights: np.ndarray,
    sigma: float,
    floor: float,
) -> tuple[np.ndarray, np.ndarray]:
    """The refined 2D pose x_hat (eq. 7.12) from joints and confidences.

    Parameters
    ----------
    points : (n, 2) the input joints, pixels (NaN where not given).
    confidences : (n,) c_i in [0, 1] (0 where not given).
    projected : (K, n, 2) the kept retrieved poses projected by their sets' cameras.
    weights : (K,) their evidence weights (eq. 7.14).
    sigma, floor : the unary's width (pixels) and the outlier floor.

    Returns
    -------
    x_hat (n, 2) finite and its confidences (n,): a joint the weighted projection explains
    keeps its position and confidence; a wrong or missing one takes the projection and
    confidence 0. A detector with part maps replaces this function (same signature): it would
    re-run its PSM with the binaries of ``projected`` (eq. 7.11).
    """
    w = np.asarray(weights, dtype=np.float64)
    w = w / w.sum() if w.sum() > 0 else np.full(len(w), 1.0 / len(w))
    mean = np.einsum("k,kic->ic", w, projected)
    d2 = np.sum((mean - np.nan_to_num(points)) ** 2, axis=1)
    inlier = (confidences > 0) & (confidences * np.exp(-d2 / (4.0 * sigma**2)) >= floor)
    x_hat = np.where(inlier[:, None], np.nan_to_num(points), mean)
    return x_hat, np.where(inlier, confidences, 0.0)


def _checked_input(kb: KnowledgeBase, points_up, joint_names, confidences):
    names = tuple(joint_names)
    p = np.asarray(points_up, dtype=np.float64)
    if p.shape != (len(names), 2):
        raise InputError(f"expected points of shape ({len(names)}, 2), got {p.shape}")
    unknown = [n for n in names if n not in kb.joint_names]
    if unknown:
        raise InputError(f"expected canonical joint names {list(kb.joint_names)}, got {unknown}")
    finite = np.isfinite(p).all(axis=1)
    if confidences is None:
        c = finite.astype(np.float64)  # a click is full confidence
    else:
        c = np.asarray(confidences, dtype=np.float64)
        if c.shape != (len(names),) or not np.all((c >= 0) & (c <= 1)):
            raise InputError(
                f"expected {len(names)} confidences in [0, 1], got shape {c.shape} "
                f"with values {np.unique(c[~((c >= 0) & (c <= 1))])[:3].tolist() or 'in range'}"
            )
        c = np.where(finite, c, 0.0)
    if np.count_nonzero(c > 0) < 3:
        raise InputError(
            "expected at least 3 given 2D joints (finite, confidence > 0), "
            f"got {np.count_nonzero(c > 0)} of {len(names)}"
        )
    return names, p, c


def _retrieve_set(kb, family, fs, query, names, points, conf, sigma, config) -> SetRetrieval | None:
    """Sec. 7.4.1 and eq. 7.7, 7.10, 7.13 for one joint set; None when the set's joints are
    all at one place (a detector that put a body half on one cell): it cannot retrieve."""
    col = {n: i for i, n in enumerate(names)}
    joints = kb.feature_joints[fs]
    pts = query[[col[j] for j in joints]]
    centroid = pts.mean(axis=0)
    radius = float(np.sqrt(np.mean(np.sum((pts - centroid) ** 2, axis=1))))
    if radius < 1e-9:
        return None
    rows = _query(retriever_for(kb, fs), pts, config.k, config.search_eps)
    poses, cams = rows // kb.n_cameras, rows % kb.n_cameras
    az0, el0 = vote_view(kb.cameras, cams)
    fidx = kb.joint_indices(joints)
    nb = aligned_positions(
        kb, poses[: config.camera_neighbours], cams[: config.camera_neighbours], az0
    )
    cam, energy = refine_camera(
        (pts - centroid) / radius, nb[:, fidx], az0, el0, config.camera_max_nfev
    )
    px = ImageCamera(cam.azimuth, cam.elevation, cam.scale * radius, centroid + radius * cam.offset)
    positions = aligned_positions(kb, poses, cams, px.azimuth)
    projected = px.project(positions[:, kb.joint_indices(names)])
    ev = unaries(projected, points, conf, sigma).sum(axis=1)
    score = set_score(projected, points, conf, sigma, config.outlier_floor)
    return SetRetrieval(family, fs, poses, cams, positions, px, energy, projected, ev, score)


def _set_retrievals(kb, present: set, query, names, points, conf, sigma, config) -> dict:
    """{family: SetRetrieval} of every joint-set family complete in ``present``."""
    sets = {}
    for family, candidates in config.joint_sets.items():
        fs = _complete_set(kb, candidates, present)
        if fs is not None:
            found = _retrieve_set(kb, family, fs, query, names, points, conf, sigma, config)
            if found is not None:
                sets[family] = found
    return sets


def _complete_set(kb, candidates, given: set) -> str | None:
    for fs in candidates:
        if fs in kb.features and given.issuperset(kb.feature_joints[fs]):
            return fs
    return None


def _merged(kb: KnowledgeBase, sets: dict, best: str, config: RobustImageConfig):
    """Eq. 7.13/7.14: the K_w poses of the highest evidence, from every set (``merge = all``,
    a pose found by several sets once) or from the inferred one; weights in [0, 1]."""
    chosen = list(sets.values()) if config.merge == "all" else [sets[best]]
    ev = np.concatenate([s.evidence for s in chosen])
    rows = np.concatenate([s.poses * kb.n_cameras + s.cams for s in chosen])
    order = np.lexsort((-ev, rows))  # per row, highest evidence first
    first = order[np.r_[True, rows[order][1:] != rows[order][:-1]]]
    keep = first[np.argsort(-ev[first], kind="stable")][: config.k_w]
    lo, hi = ev.min(), ev.max()
    w = (ev[keep] - lo) / (hi - lo) if hi > lo else np.ones(len(keep))
    projected = np.concatenate([s.projected for s in chosen])[keep]
    poses = np.concatenate([s.poses for s in chosen])[keep]
    cams = np.concatenate([s.cams for s in chosen])[keep]
    return poses, cams, w, projected


def _fit(kb, positions, weights, camera, target, target_w, config) -> np.ndarray:
    """Eq. 7.9: the PCA model (``config.n_components``) of the weighted poses (K_w, J, 3)
    fitted to the 2D joints (J, 2) with weights (J,) under ``camera``; returns (J, 3)."""
    w = weights / weights.sum() if weights.sum() > 0 else np.full(len(weights), 1 / len(weights))
    flat = positions.reshape(len(positions), -1)
    mean = w @ flat
    _, _, vt = np.linalg.svd(np.sqrt(w)[:, None] * (flat - mean), full_matrices=False)
    basis = vt[: min(config.n_components, len(vt))]
    lengths = limb_lengths(positions, kb.parents)
    axes = camera_axes(camera.azimuth, camera.elevation)
    w_p, w_r, w_a = config.weights
    shape = positions.shape[1:]

    def energy(c: np.ndarray):
        x = (mean + c @ basis).reshape(shape)
        ep, gp = projection_energy(x, axes, camera.scale, camera.offset, target, target_w)
        er, gr = retrieved_energy(x, positions, w)
        ea, ga = anthropometric_energy(x, lengths, w, kb.parents)
        grad = (w_p * gp + w_r * gr + w_a * ga).ravel()
        return w_p * ep + w_r * er + w_a * ea, basis @ grad

    fit = minimize(
        energy,
        np.zeros(len(basis)),
        jac=True,
        method="L-BFGS-B",
        options={"maxiter": config.max_iter},
    )
    return (mean + fit.x @ basis).reshape(shape)


def solve_image_robust(
    kb: KnowledgeBase,
    points_up: np.ndarray,
    joint_names,
    confidences: np.ndarray | None = None,
    config: RobustImageConfig | None = None,
    refine=refine_detection,
) -> RobustImagePose:
    """3D pose of one image from 2D joints that may be wrong (seed ch. 7.4).

    Parameters
    ----------
    kb : knowledge base with feature sets of ``config.joint_sets`` (e.g. F14, upper14,
        lower14, left14, right14: ``kb build --features ...``).
    points_up : (n, 2) image (right, up) pixels, NaN for joints not given.
    joint_names : n canonical names, the order of ``points_up``.
    confidences : (n,) in [0, 1] per joint (a detector's scores; clicks 1); default 1 for
        every finite joint. 0 means not given.
    config : default the ``image_robust`` preset.
    refine : eq. 7.12's refinement, :func:`refine_detection` or a detector's own.

    Returns
    -------
    RobustImagePose.
    """
    config = config or load_robust_image_config()
    t0 = time.perf_counter()
    names, points, conf = _checked_input(kb, points_up, joint_names, confidences)
    if config.method == "limbs":
        given = np.where(conf[:, None] > 0, points, np.nan)
        return _limbs_result(kb, names, given, conf, config, t0)
    given = points[conf > 0]
    radius = float(np.sqrt(np.mean(np.sum((given - given.mean(axis=0)) ** 2, axis=1))))
    if radius < 1e-9:
        raise InputError("expected 2D joints with some extent, got all points at one place")
    sigma = config.unary_sigma * radius
    query, query_conf = points, conf
    for _ in range(config.iterations):  # sec. 7.4.3: x_hat is the next query
        present = {n for n, c in zip(names, query_conf > 0, strict=True) if c}
        sure = {
            n
            for n, c in zip(names, query_conf >= config.retrieval_min_confidence, strict=True)
            if c
        }
        sets = _set_retrievals(kb, sure & present, query, names, points, conf, sigma, config)
        if not sets:  # no set without the unsure joints: retrieve with them
            sets = _set_retrievals(kb, present, query, names, points, conf, sigma, config)
        if not sets:
            raise InputError(
                f"expected the joints of one of the knowledge base's joint sets "
                f"{[c for v in config.joint_sets.values() for c in v if c in kb.features]}, "
                f"got {sorted(present)}"
            )
        best = max(sets, key=lambda f: sets[f].score)
        poses, cams, w, projected = _merged(kb, sets, best, config)
        x_hat, c_hat = refine(points, conf, projected, w, sigma, config.outlier_floor)
        query, query_conf = x_hat, np.ones(len(names))  # x_hat is complete
    outliers = (conf > 0) & (c_hat == 0)
    kept_poses = {"kept_projected": projected, "kept_weights": w}
    if config.final_fit == "ch6":
        return _ch6_result(kb, names, x_hat, sets, best, outliers, config, t0, kept_poses)
    cam = sets[best].camera
    positions = aligned_positions(kb, poses, cams, cam.azimuth)  # one frame for the fit
    target = np.zeros((len(kb.joint_names), 2))
    target_w = np.zeros(len(kb.joint_names))
    idx = kb.joint_indices(names)
    target[idx], target_w[idx] = x_hat, c_hat
    fitted = _fit(kb, positions, w, cam, target, target_w, config)
    return _result(kb, names, fitted, cam, sets, best, x_hat, outliers, config, t0, kept_poses)


def _limbs_result(kb, names, points, conf, config, t0) -> RobustImagePose:
    """``method = "limbs"``: the limb-outlier solve (``limb_outliers``) as a RobustImagePose:
    joint_set is the feature set of the final retrieval, set_scores the last test's gains,
    refined_points the input with the dropped joints replaced by the pose's projection."""
    r = solve_image_limbs(
        kb,
        points,
        names,
        load_image_config(),
        config.limb_threshold,
        config.max_limbs,
        config.limb_sets,
        conf,
        config.retrieval_min_confidence,
    )
    fields_ = {f.name: getattr(r, f.name) for f in dataclasses.fields(ImagePose)}
    fields_["seconds"] = time.perf_counter() - t0
    refined = np.where(r.outliers[:, None], projected_joints(kb, r, names), points)
    kept = kept_projection(kb, r, names, config.k_w)
    return RobustImagePose(
        **fields_,
        joint_set=r.feature_set,
        set_scores={k: float(g) for k, g in r.gains[-1].items()},
        refined_points=np.where(np.isfinite(refined), refined, projected_joints(kb, r, names)),
        outliers=r.outliers,
        iterations=len(r.outlier_limbs) + 1,
        kept_projected=kept,
        kept_weights=np.ones(len(kept)),
    )


def _ch6_result(kb, names, x_hat, sets, best, outliers, config, t0, kept_poses) -> RobustImagePose:
    """``final_fit = "ch6"``: the ch. 6 solve of the refined 2D pose x_hat."""
    r = solve_image(kb, x_hat, names, load_image_config())
    fields = {f.name: getattr(r, f.name) for f in dataclasses.fields(ImagePose)}
    fields["seconds"] = time.perf_counter() - t0
    return RobustImagePose(
        **fields,
        joint_set=best,
        set_scores={f: float(s.score) for f, s in sets.items()},
        refined_points=x_hat,
        outliers=outliers,
        iterations=config.iterations,
        **kept_poses,
    )


def _result(
    kb, names, fitted, cam, sets, best, x_hat, outliers, config, t0, kept_poses
) -> RobustImagePose:
    """The fitted positions on the knowledge base's skeleton (rotations from positions, FK)."""
    g = global_rotations_from_positions(fitted[None])
    local = local_from_global_rotations(np.asarray(kb.parents), g)[0]
    offsets = np.array(kb.offsets, dtype=np.float64)
    offsets[0] = 0.0
    pos = forward_kinematics_positions(np.asarray(kb.parents), local[None], offsets[None])[0]
    fit = {"rotations": local, "positions": pos, "camera": cam}
    rot, world, normalised = _world(fit)
    kept = ~outliers
    proj = cam.project(pos[kb.joint_indices(names)] + fitted[0] - pos[0])
    residual = np.linalg.norm(proj - x_hat, axis=1)[kept]
    return RobustImagePose(
        rotations=rot,
        positions=world,
        normalised=normalised,
        camera=ImageCamera(cam.azimuth, cam.elevation, cam.scale, cam.offset),
        root_px=np.asarray(cam.offset, dtype=np.float64),
        feature_set=sets[best].feature_set,
        energy=float(sets[best].score),
        residual_px=float(residual.mean()) if residual.size else float("nan"),
        alternative_rotations=None,
        alternative_positions=None,
        alternative_energy=float("nan"),
        camera_energy=sets[best].camera_energy,
        ambiguous=False,
        swapped=False,
        seconds=time.perf_counter() - t0,
        joint_set=best,
        set_scores={f: float(s.score) for f, s in sets.items()},
        refined_points=x_hat,
        outliers=np.asarray(outliers),
        iterations=config.iterations,
        **kept_poses,
    )


def solve_images_robust(
    kb: KnowledgeBase,
    tracks: Tracks,
    config: RobustImageConfig | None = None,
    confidences: np.ndarray | None = None,
    progress=None,
) -> ImageBatchResult:
    """Every frame of ``tracks`` solved by :func:`solve_image_robust` (a batch of photos).

    confidences: (n_images, n_joints) per-joint scores, default 1 for every given joint;
    progress: optional callable(fraction, message). Each image's ``seconds`` excludes
    loading the kd-trees, which happens before the first image.
    """
    config = config or load_robust_image_config()
    pts = tracks.image_up()
    if confidences is not None and np.shape(confidences) != pts.shape[:2]:
        raise InputError(
            f"expected confidences of shape {pts.shape[:2]}, got {np.shape(confidences)}"
        )
    known = set(tracks.joint_names)
    for fs in {fs for candidates in config.joint_sets.values() for fs in candidates}:
        if fs in kb.features and known.issuperset(kb.feature_joints[fs]):
            retriever_for(kb, fs)  # load the kd-trees before the first image is timed
    poses = []
    for t in range(tracks.n_frames):
        c = None if confidences is None else confidences[t]
        try:
            poses.append(solve_image_robust(kb, pts[t], tracks.joint_names, c, config))
        except InputError as e:
            raise InputError(f"frame {t}: {e}") from None
        if progress is not None:
            progress((t + 1) / tracks.n_frames, f"image {t + 1}/{tracks.n_frames}")
    return ImageBatchResult(poses, tuple(kb.joint_names), np.asarray(kb.parents), kb.offsets)
