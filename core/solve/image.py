"""One image -> 3D pose (seed ch. 6): photos, hand-drawn sketches, or a batch of frames.

For each image the largest feature set (F5, F7, F9, F11, F14) whose joints were all given picks
the K = 256 nearest knowledge-base rows; the camera comes from their votes and the 2D joints
(``image_camera``); a PCA model of the neighbours' joint angles (eq. 6.5) is fitted by
minimising (eq. 6.6-6.10)

    w_pa E_pa + w_pp E_pp + w_c E_c

E_pa and E_pp: square-root kernels sum_k sqrt(|w * (Q_k - Q)|) to the neighbours' joint angles
and forward-kinematics positions (all joints); E_c: sqrt(|w * (M f(Q) - x)|) over the feature
joints, with per-joint weights w by degrees of freedom (presets/solver/image.toml). All three
are distances, not squared distances, in quaternion units and metres (the 2D joints are
divided by the camera scale), so the seed's weights 0.8 / 1.4 / 1.8 balance like-sized terms.
Besides the PCA coefficients the camera's heading, log-scale and offset are refined a little.

No temporal coupling: images are independent. A hand-drawn figure does not need human
proportions: the normalised 2D pose only selects neighbours, and E_c is a kernel (it pulls, but
one badly drawn limb cannot dominate the MoCap prior). Left and right are ambiguous in many
drawings and photos (front view vs back view); the left/right-swapped reading is solved too,
kept only when clearly better, and offered as the alternative when the two are close.
"""

import functools
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from ..body import quaternion as quat
from ..body.canonical import MIRROR_INDEX, swapped_name
from ..body.projection import camera_axes, normalize_2d
from ..body.skeleton import forward_kinematics_positions
from ..errors import InputError
from ..formats.tracks import Tracks
from ..knowledge.features import choose_feature_set, chosen_feature_sets, load_feature_sets
from ..knowledge.knowledge_base import KnowledgeBase
from .config import ImageConfig, load_image_config
from .image_camera import ImageCamera, refine_camera, vote_view
from .lift import Lifted, LiftSettings, lift_pose
from .local_model import align_hemisphere, fit_local_model
from .neighbours import aligned_neighbours, heading_quat, retriever_for

_EPS = 1e-6


@dataclass(frozen=True, eq=False)
class ImagePose:
    """The 3D pose of one image.

    rotations: (J, 4) local quaternions, the root's heading such that a camera at azimuth 0 and
    ``camera.elevation`` sees the pose as in the image; positions: (J, 3) their root-relative FK
    positions; normalised: (J, 3) the same pose with the heading removed (knowledge-base frame).
    camera: azimuth (the view relative to the figure's front), elevation, scale in pixels per
    metre and root_px (2,) image (right, up) pixels. alternative_*: the left/right-swapped
    reading's pose (None unless ambiguous); ambiguous: its camera energy (eq. 6.4) was within
    ``tie_ratio`` of the chosen reading's;
    swapped: the chosen pose is the swapped reading.
    neighbour_poses, neighbour_cameras: (K,) the chosen reading's retrieved knowledge-base poses
    and their virtual cameras, nearest first (what the pose model was fitted to).
    """

    rotations: np.ndarray
    positions: np.ndarray
    normalised: np.ndarray
    camera: ImageCamera
    root_px: np.ndarray
    feature_set: str
    energy: float
    residual_px: float
    alternative_rotations: np.ndarray | None
    alternative_positions: np.ndarray | None
    alternative_energy: float
    camera_energy: float
    ambiguous: bool
    swapped: bool
    seconds: float
    neighbour_poses: np.ndarray | None = None
    neighbour_cameras: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class _Problem:
    """One image's pose fit: parameters are PCA coefficients (V), root offset (2, metres),
    heading change psi (radians) and log-scale change rho."""

    model: object
    parents: np.ndarray
    translations: np.ndarray  # (1, J, 3) offsets, root at the origin
    nb_rot: np.ndarray  # (K, 4J) weighted by joint, hemisphere-aligned
    nb_pos: np.ndarray  # (K, 3J) weighted by joint
    jw_rot: np.ndarray  # (4J,)
    jw_pos: np.ndarray  # (3J,)
    feature_idx: np.ndarray
    feature_w: np.ndarray  # (n,)
    target: np.ndarray  # (n, 2) metres in the camera's image plane
    axes: np.ndarray  # (2, 3)
    weights: tuple[float, float, float]

    def pose(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        q = self.model.pose(x[:, : self.model.n_components])
        t = np.broadcast_to(self.translations, (len(x),) + self.translations.shape[1:])
        return q, forward_kinematics_positions(self.parents, q, t)

    def residuals(self, x: np.ndarray) -> np.ndarray:
        """(B, R) residuals of parameter vectors (B, P); energy = sum of squares."""
        x = np.atleast_2d(x)
        v = self.model.n_components
        delta, psi, rho = x[:, v : v + 2], x[:, v + 2], x[:, v + 3]
        q, pos = self.pose(x)
        w_pa, w_pp, w_c = self.weights
        k = len(self.nb_rot)
        blocks = [
            np.sqrt(w_pa / k) * _kernel(q.reshape(len(x), -1) * self.jw_rot, self.nb_rot),
            np.sqrt(w_pp / k) * _kernel(pos.reshape(len(x), -1) * self.jw_pos, self.nb_pos),
        ]
        pts = pos[:, self.feature_idx]
        cs, sn = np.cos(psi)[:, None], np.sin(psi)[:, None]
        turned = np.stack(
            [cs * pts[..., 0] - sn * pts[..., 1], sn * pts[..., 0] + cs * pts[..., 1], pts[..., 2]],
            axis=-1,
        )
        proj = np.exp(rho)[:, None, None] * turned @ self.axes.T + delta[:, None, :]
        e = (proj - self.target) * self.feature_w[:, None]
        d2 = np.sum(e**2, axis=(1, 2))
        # |r|^2 = |e|^2 / sqrt(|e|^2 + eps) ~ |e|: the kernel of eq. 6.10 as a vector residual,
        # which linearises better for LM than the scalar (|e|^2)^(1/4).
        blocks.append(np.sqrt(w_c) * e.reshape(len(x), -1) / ((d2 + _EPS) ** 0.25)[:, None])
        blocks.append(0.1 * np.stack([psi / np.radians(10.0), rho / 0.1], axis=1))
        blocks.append(1e-2 * delta)
        return np.concatenate(blocks, axis=1)

    def residual_vector(self, x: np.ndarray) -> np.ndarray:
        return self.residuals(x[None])[0]

    def jacobian(self, x: np.ndarray, step: float = 1e-5) -> np.ndarray:
        batch = np.vstack([x, x + step * np.eye(len(x))])
        r = self.residuals(batch)
        return ((r[1:] - r[0]) / step).T


def _kernel(x: np.ndarray, samples: np.ndarray) -> np.ndarray:
    """(|x - s_k|^2 + eps)^(1/4) for x (B, D), samples (K, D) -> (B, K)."""
    d2 = np.sum(x**2, 1)[:, None] - 2.0 * x @ samples.T + np.sum(samples**2, 1)[None]
    return (np.maximum(d2, 0.0) + _EPS) ** 0.25


def _query(retriever, points: np.ndarray, k: int, eps: float) -> np.ndarray:
    """(k,) feature rows nearest to one image's feature joints (n, 2).

    The kd-tree search is approximate (scipy's ``eps``: every returned distance is within
    1 + eps of the true k-th nearest). In the 26-dimensional F14 space of the full shared data
    (9.5M rows) eps = 1 takes ~8 ms CPU and returns 97% of the exact neighbours, eps = 2 ~2 ms
    and 73%, at the same rec_err (benchmarks/IMAGE_RESULTS.md).
    """
    x = normalize_2d(points, retriever.kb.normalisation).reshape(1, -1) @ retriever.basis
    return retriever.nearest_rows(x, min(int(k), retriever.n_rows), eps=eps)[0]


def swapped_names(joint_names) -> tuple[str, ...]:
    """Joint names with left_ and right_ exchanged (the figure read from the other side)."""
    return tuple(swapped_name(n) for n in joint_names)


def check_points(kb: KnowledgeBase, points_up: np.ndarray, joint_names) -> None:
    """Raise InputError unless ``points_up`` is (n, 2) for n canonical ``joint_names``."""
    p = np.asarray(points_up)
    names = tuple(joint_names)
    if p.shape != (len(names), 2):
        raise InputError(f"expected points of shape ({len(names)}, 2), got {p.shape}")
    unknown = [n for n in names if n not in kb.joint_names]
    if unknown:
        raise InputError(f"expected canonical joint names {list(kb.joint_names)}, got {unknown}")


def _reading(
    kb: KnowledgeBase,
    points_up: np.ndarray,
    names: tuple,
    config: ImageConfig,
    camera_nfev: int | None = None,
) -> dict:
    """Retrieval and camera (both phases) for one reading of the 2D joints; the camera's LM
    stops after ``camera_nfev`` evaluations (default ``config.camera_max_nfev``)."""
    present = [n for n, ok in zip(names, np.isfinite(points_up).all(1), strict=True) if ok]
    sets = {fs: kb.feature_joints[fs] for fs in config.feature_sets if fs in kb.feature_joints}
    if not sets:
        raise InputError(
            f"expected a knowledge base with feature sets {list(config.feature_sets)}, "
            f"got {sorted(kb.feature_joints)}"
        )
    fs = choose_feature_set(present, sets)
    check_feature_set_used(kb, present, fs, config)
    joints = kb.feature_joints[fs]
    col = {n: i for i, n in enumerate(names)}
    pts = points_up[[col[j] for j in joints]]
    centroid = pts.mean(axis=0)
    radius = float(np.sqrt(np.mean(np.sum((pts - centroid) ** 2, axis=1))))
    if radius < 1e-9:
        raise InputError("expected 2D joints with some extent, got all points at one place")
    rows = _query(retriever_for(kb, fs), pts, config.k, config.search_eps)
    poses, cams = rows // kb.n_cameras, rows % kb.n_cameras
    az0, el0 = vote_view(kb.cameras, cams)
    fidx = kb.joint_indices(joints)
    x = normalize_2d(pts, "rms")
    _, nb_pos = aligned_neighbours(kb, poses, cams, az0)
    # eq. 6.4 over the nearest neighbours (rows come nearest first)
    nb_cam = nb_pos[: config.camera_neighbours, fidx]
    nfev = config.camera_max_nfev if camera_nfev is None else camera_nfev
    cam, energy = refine_camera(x, nb_cam, az0, el0, nfev)
    return {
        "camera_nfev": nfev,
        "camera_start": (az0, el0, nb_cam),
        "names": names,
        "feature_set": fs,
        "feature_idx": fidx,
        "x": x,
        "centroid": centroid,
        "radius": radius,
        "poses": poses,
        "cams": cams,
        "camera": cam,
        "camera_energy": energy,
    }


_preset_feature_sets = functools.cache(load_feature_sets)


def check_feature_set_used(kb: KnowledgeBase, present, chosen: str, config: ImageConfig) -> None:
    """Refuse 2D joints that complete a larger feature set of ``config.feature_sets`` than the
    knowledge base's ``chosen`` one: retrieval would silently use fewer of them (14 clicked
    joints on an F5-only knowledge base are retrieved on 5). Raises InputError naming the
    feature set the joints need and how to build it."""
    preset = _preset_feature_sets()
    sets = {fs: preset[fs] for fs in config.feature_sets if fs in preset}
    try:
        wanted = choose_feature_set(present, sets)
    except InputError:
        return  # the joints complete no preset set beyond the knowledge base's own
    n_used, n_wanted = len(kb.feature_joints[chosen]), len(sets[wanted])
    if n_wanted <= n_used:
        return
    features = " ".join(sorted(set(kb.feature_joints) | {wanted}, key=lambda f: (len(f), f)))
    raise InputError(
        f"expected a knowledge base with feature set {wanted} for the {len(present)} given "
        f"joints, got one with {', '.join(sorted(kb.feature_joints))} only: retrieval would use "
        f"{n_used} of the {n_wanted} joints of {wanted}; build one with "
        f"'python -m core kb build --features {features} --mocap ... --out ...', or give only "
        f"the joints of {chosen}"
    )


def _full_camera(reading: dict, config: ImageConfig) -> dict:
    """The reading with its camera's LM run to ``config.camera_max_nfev`` evaluations."""
    if reading["camera_nfev"] >= config.camera_max_nfev:
        return reading
    az0, el0, nb_cam = reading["camera_start"]
    cam, energy = refine_camera(reading["x"], nb_cam, az0, el0, config.camera_max_nfev)
    return {
        **reading,
        "camera": cam,
        "camera_energy": energy,
        "camera_nfev": config.camera_max_nfev,
    }


def _fit_pose(
    kb: KnowledgeBase, reading: dict, config: ImageConfig, max_nfev: int | None = None
) -> dict:
    """The PCA pose model of the neighbours fitted to the 2D joints (eq. 6.5-6.10), with at
    most ``max_nfev`` LM evaluations (default ``config.max_nfev``)."""
    cam, fidx, x = reading["camera"], reading["feature_idx"], reading["x"]
    nb_rot, nb_pos = aligned_neighbours(kb, reading["poses"], reading["cams"], cam.azimuth)
    model = fit_local_model(nb_rot, None, config.n_components)
    nb_rot = align_hemisphere(nb_rot, model.mean.reshape(-1, 4))
    jw = config.joint_weights(kb.joint_names)
    jw_rot, jw_pos = np.repeat(jw, 4), np.repeat(jw, 3)
    offsets = np.array(kb.offsets, dtype=np.float64)
    offsets[0] = 0.0
    kn = slice(0, config.kernel_neighbours)  # the nearest first
    problem = _Problem(
        model=model,
        parents=np.asarray(kb.parents),
        translations=offsets[None],
        nb_rot=nb_rot[kn].reshape(len(nb_rot[kn]), -1) * jw_rot,
        nb_pos=nb_pos[kn].reshape(len(nb_pos[kn]), -1) * jw_pos,
        jw_rot=jw_rot,
        jw_pos=jw_pos,
        feature_idx=fidx,
        feature_w=jw[fidx],
        target=(x - cam.offset) / cam.scale,
        axes=camera_axes(cam.azimuth, cam.elevation),
        weights=config.weights,
    )
    x0 = np.zeros(model.n_components + 4)
    fit = least_squares(
        problem.residual_vector,
        x0,
        jac=problem.jacobian,
        method="lm",
        max_nfev=config.max_nfev if max_nfev is None else max_nfev,
    )
    q, pos = problem.pose(fit.x[None])
    v = model.n_components
    delta, psi, rho = fit.x[v : v + 2], fit.x[v + 2], fit.x[v + 3]
    camera = ImageCamera(
        float((cam.azimuth - np.degrees(psi)) % 360.0),
        cam.elevation,
        float(cam.scale * np.exp(rho)),
        cam.offset + delta * cam.scale,
    )
    proj = camera.project(pos[0, fidx])
    return {
        **reading,
        "rotations": q[0],
        "positions": pos[0],
        "camera": camera,
        "energy": float(fit.cost * 2.0),
        "residual_px": float(np.mean(np.linalg.norm(proj - x, axis=1)) * reading["radius"]),
    }


def _world(fit: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rotations and positions with the heading that a camera at azimuth 0 sees as the image;
    and the normalised (heading-free) positions."""
    heading = heading_quat(np.array(-fit["camera"].azimuth))
    rot = np.array(fit["rotations"])
    rot[0] = quat.multiply(heading, rot[0])
    pos = quat.rotate(heading[None, :], fit["positions"])
    return rot, pos, unturned(rot, pos)


def unturned(rotations: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """Positions (J, 3) turned about the vertical so that the root's heading (of rotations
    (J, 4)) is zero: the knowledge base's normalised frame."""
    unyaw = heading_quat(-np.degrees(quat.yaw_about_z(rotations[0])))
    return quat.rotate(unyaw[None, :], positions)


def lift_fit(
    kb: KnowledgeBase,
    reading: dict,
    rotations: np.ndarray,
    scale: float,
    root_px: np.ndarray,
    config: ImageConfig,
    target: tuple,
) -> Lifted:
    """The fitted pose (rotations (J, 4) in the frame of the camera at azimuth 0) lifted onto
    the 2D joints, and ``config.lift_starts`` of the reading's nearest neighbours (those whose
    own projection fits the joints best) lifted too; the cheapest lift (``lift.lift_pose``).
    target: (n, 2) image (right, up) pixels of every given joint (not only the feature set's:
    a joint the retrieval left out still places its limb), their (n,) joint indices and (n,)
    weights (or None)."""
    settings = LiftSettings(
        config.lift_sigma_2d,
        config.lift_sigma_rotation,
        config.lift_sigma_length,
        config.lift_iterations,
        config.lift_robust,
    )
    points, fidx, w = target
    el = reading["camera"].elevation
    args = (kb.parents, kb.offsets, kb.joint_names)
    best = lift_pose(*args, rotations, el, scale, root_px, points, fidx, w, settings)
    if config.lift_starts <= 0:
        return best
    kn = slice(0, config.kernel_neighbours)
    poses, cams = reading["poses"][kn], reading["cams"][kn]
    nb_rot, nb_pos = aligned_neighbours(kb, poses, cams, 0.0)  # the camera at azimuth 0
    proj = scale * nb_pos[:, fidx] @ camera_axes(0.0, el).T  # (K, n, 2)
    if w is None or np.ptp(w) == 0.0:  # equal weights: the plain mean and misfit
        shift = points.mean(axis=0) - proj.mean(axis=1)  # (K, 2) each neighbour's root, centred
        misfit = np.sum((proj + shift[:, None] - points) ** 2, axis=(1, 2))
    else:  # a joint of weight ~0 (unsure, maybe wrong) neither places nor picks the starts
        share = w / w.sum()
        shift = share @ points - np.einsum("i,kic->kc", share, proj)
        misfit = np.einsum("i,kic->k", w, (proj + shift[:, None] - points) ** 2)
    start = replace(settings, iterations=config.lift_start_iterations)
    lifts = [best]
    for k in np.argsort(misfit)[: config.lift_starts]:
        lifts.append(lift_pose(*args, nb_rot[k], el, scale, shift[k], points, fidx, w, start))
    best = min(lifts, key=lambda x: x.cost)
    if config.lift_consensus <= 0:
        return best
    # the lifts' rotations averaged with weights exp(-(cost - min cost) / lift_consensus) and
    # lifted once more: near-equal lifts of different depth layouts are blended, not picked
    # between (off in the preset: no steady gain on validation, benchmarks/IMAGE_RESULTS.md)
    cost = np.array([x.cost for x in lifts])
    share = np.exp(-(cost - cost.min()) / config.lift_consensus)
    blended = average_rotations(np.stack([x.rotations for x in lifts]), share, best.rotations)
    return lift_pose(*args, blended, el, best.scale, best.root_px, points, fidx, w, settings)


def average_rotations(rotations: np.ndarray, weights: np.ndarray, near: np.ndarray) -> np.ndarray:
    """(J, 4) the weighted mean of unit quaternions (K, J, 4) per joint, each first turned to
    the hemisphere of ``near`` (J, 4), normalised; weights (K,) >= 0, not all 0."""
    sign = np.where(np.sum(rotations * near[None], axis=-1, keepdims=True) < 0.0, -1.0, 1.0)
    mean = np.einsum("k,kjc->jc", np.asarray(weights, dtype=np.float64), sign * rotations)
    return mean / np.linalg.norm(mean, axis=-1, keepdims=True)


def _lift_target(kb: KnowledgeBase, pts: np.ndarray, names, weights):
    """Every given joint's pixels (m, 2), joint indices (m,) in skeleton order (the lift
    does not depend on the order the joints came in) and weights (m,) (None: all 1)."""
    given = np.isfinite(pts).all(axis=1)
    idx = np.asarray(kb.joint_indices([n for n, g in zip(names, given, strict=True) if g]))
    order = np.argsort(idx)
    w = None if weights is None else np.asarray(weights, dtype=np.float64)[given][order]
    return pts[given][order], idx[order], w


def solve_image(
    kb: KnowledgeBase,
    points_up: np.ndarray,
    joint_names,
    config: ImageConfig | None = None,
    weights: np.ndarray | None = None,
    retrieved: np.ndarray | None = None,
) -> ImagePose:
    """3D pose of one image from its 2D joints.

    Parameters
    ----------
    kb : knowledge base with (some of) the feature sets of ``config.feature_sets``.
    points_up : (n_joints, 2) image (right, up) pixels, NaN for joints not given.
    joint_names : n_joints canonical names, the order of ``points_up``.
    config : solver settings; default the ``image`` preset.
    weights : (n_joints,) >= 0, each joint's weight in the lift (a detector's confidences);
        default 1.
    retrieved : (n_joints,) bool, the given joints that retrieval, camera and fit may use
        (default every given one); the others count in the lift only, by their ``weights``
        (a detection too weak to pick neighbours by).

    Returns
    -------
    The ImagePose (the chosen reading, and the left/right-swapped alternative).
    """
    config = config or load_image_config()
    t0 = time.perf_counter()
    names = tuple(joint_names)
    check_points(kb, points_up, names)
    pts = np.asarray(points_up, dtype=np.float64)
    if retrieved is not None and np.shape(retrieved) != (len(names),):
        raise InputError(
            f"expected {len(names)} retrieval flags, one per joint, got {np.shape(retrieved)}"
        )
    query = pts if retrieved is None else np.where(np.asarray(retrieved)[:, None], pts, np.nan)
    best = _reading(kb, query, names, config)
    alt = None
    if config.check_mirror:
        # The swapped reading's camera LM may stop early: it only has to show whether that
        # reading is competitive (its energy after 3 evaluations was within 4 % of the full
        # LM's on 150 held-out images); it is completed if that reading is chosen.
        alt = _reading(kb, query, swapped_names(names), config, config.mirror_camera_nfev)
    # The prior decides between the two readings: how well the retrieved poses explain the 2D
    # joints (the camera energy of eq. 6.4); the given reading wins unless clearly worse.
    swapped = alt is not None and alt["camera_energy"] < config.switch_ratio * best["camera_energy"]
    if swapped:
        best, alt = _full_camera(alt, config), best
    ambiguous = alt is not None and alt["camera_energy"] < config.tie_ratio * best["camera_energy"]
    best = _fit_pose(kb, best, config)
    alt = _fit_pose(kb, alt, config, config.alternative_max_nfev) if ambiguous else None
    rot, pos, normalised = _world(best)
    alt_rot = alt_pos = None
    if alt is not None:
        alt_rot, alt_pos, _ = _world(alt)
    cam = best["camera"]
    root_px = best["centroid"] + best["radius"] * cam.offset
    scale, residual_px = cam.scale * best["radius"], best["residual_px"]
    if config.lift_iterations > 0:
        target = _lift_target(kb, pts, best["names"], weights)
        lifted = lift_fit(kb, best, rot, scale, root_px, config, target)
        radius = float(np.sqrt(np.mean(np.sum((target[0] - target[0].mean(0)) ** 2, axis=1))))
        # a lift that still misses a joint by far chased 2D joints no pose explains (a wrong
        # limb): the fit, which the prior held, is kept; a joint counts by its weight (one the
        # detector is unsure of may be missed)
        missed = lifted.residual_px * (1.0 if target[2] is None else target[2])
        if missed.max() <= config.lift_fallback * radius:
            rot, pos, scale, root_px = (
                lifted.rotations,
                lifted.skeleton_positions,  # the knowledge base's skeleton, like the fit
                lifted.scale,
                lifted.root_px,
            )
            normalised = unturned(rot, pos)
            proj = scale * pos[target[1]] @ camera_axes(0.0, cam.elevation).T + root_px
            residual_px = float(np.mean(np.linalg.norm(proj - target[0], axis=1)))
    return ImagePose(
        rotations=rot,
        positions=pos,
        normalised=normalised,
        camera=ImageCamera(cam.azimuth, cam.elevation, scale, root_px),
        root_px=root_px,
        feature_set=best["feature_set"],
        energy=best["energy"],
        residual_px=residual_px,
        alternative_rotations=alt_rot,
        alternative_positions=alt_pos,
        alternative_energy=float("nan") if alt is None else alt["energy"],
        camera_energy=best["camera_energy"],
        ambiguous=bool(ambiguous),
        swapped=bool(swapped),
        seconds=time.perf_counter() - t0,
        neighbour_poses=best["poses"],
        neighbour_cameras=best["cams"],
    )


def mirrored_pose_positions(positions: np.ndarray) -> np.ndarray:
    """A pose (..., J, 3) reflected across X = 0 with left and right exchanged."""
    p = np.asarray(positions)[..., MIRROR_INDEX, :].copy()
    p[..., 0] *= -1.0
    return p


@dataclass(frozen=True, eq=False)
class ImageBatchResult:
    """Independent images (the frames of a track file), stacked: (n_images, ...)."""

    poses: list
    joint_names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray

    def arrays(self) -> dict:
        """The batch as arrays (the .npz content). ``alternative_*`` hold the left/right
        reading of the images flagged ``ambiguous`` and repeat the chosen pose elsewhere."""
        p = self.poses

        def alt(x, name):
            a = getattr(x, f"alternative_{name}")
            return getattr(x, name) if a is None else a

        return {
            "positions": np.stack([x.positions for x in p]),
            "rotations": np.stack([x.rotations for x in p]),
            "normalised": np.stack([x.normalised for x in p]),
            "alternative_positions": np.stack([alt(x, "positions") for x in p]),
            "alternative_rotations": np.stack([alt(x, "rotations") for x in p]),
            "joint_names": np.array(self.joint_names),
            "parents": np.asarray(self.parents),
            "offsets": np.asarray(self.offsets),
            "camera": np.array([[x.camera.azimuth, x.camera.elevation, x.camera.scale] for x in p]),
            "root_px": np.stack([x.root_px for x in p]),
            "feature_set": np.array([x.feature_set for x in p]),
            "residual_px": np.array([x.residual_px for x in p]),
            "energy": np.array([x.energy for x in p]),
            "ambiguous": np.array([x.ambiguous for x in p]),
            "swapped": np.array([x.swapped for x in p]),
            "seconds": np.array([x.seconds for x in p]),
        }

    def save_npz(self, path: Path) -> None:
        """Write the arrays atomically (temp file renamed into place)."""
        path = Path(path)
        tmp = path.with_name(path.name + ".part.npz")
        try:
            np.savez(tmp, **self.arrays())
            tmp.replace(path)
        finally:
            tmp.unlink(missing_ok=True)


def solve_images(
    kb: KnowledgeBase, tracks: Tracks, config: ImageConfig | None = None, progress=None
) -> ImageBatchResult:
    """Every frame of ``tracks`` solved as an independent image (a batch of photos).

    progress: optional callable(fraction, message); raising from it cancels. Each image's
    ``seconds`` excludes loading the kd-trees, which happens before the first image.
    """
    config = config or load_image_config()
    pts = tracks.image_up()
    seen = np.isfinite(pts).all(axis=2)  # (n_images, n_joints)
    for t in np.flatnonzero(~seen.any(axis=1))[:1]:
        raise InputError(f"expected 2D joints in every image, got none in frame {t}")
    sets = {fs: kb.feature_joints[fs] for fs in config.feature_sets if fs in kb.feature_joints}
    for fs in set(chosen_feature_sets(pts, tracks.joint_names, sets)) - {""}:
        retriever_for(kb, fs)
    poses = []
    for t in range(tracks.n_frames):
        poses.append(solve_image(kb, pts[t], tracks.joint_names, config))
        if progress is not None:
            progress((t + 1) / tracks.n_frames, f"image {t + 1}/{tracks.n_frames}")
    return ImageBatchResult(poses, tuple(kb.joint_names), np.asarray(kb.parents), kb.offsets)
