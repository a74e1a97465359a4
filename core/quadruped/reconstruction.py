"""Quadruped reconstruction from 2D marker tracks in Euclidean marker space (seed ch. 8.4).

Per video frame t with all feature markers (F5: head and paws) tracked:

1. retrieval: the K = 256 nearest (pose, camera) rows of the knowledge base's 2D F5 features
   (``core.knowledge.retrieval.Retriever``), then the online lazy neighbourhood graph (window
   Z = 10, ``core.knowledge.olng``) weights them (eq. 5.5);
2. camera: as for humans (``core.solve.camera``), scaled orthographic; the view is voted by the
   neighbours' virtual cameras, the scale fitted against the neighbours' mean pose;
3. model: the neighbours' normalised poses, each turned about Z from its own camera's azimuth to
   the voted one (a pose seen from azimuth a_k looks like the pose turned by a_t - a_k seen from
   a_t), feed a weighted PCA (eq. 8.1, ``marker_model.py``);
4. energy (eq. 8.2-8.5), minimised over the PCA coefficients with ``scipy.optimize.least_squares``
   (Levenberg-Marquardt), w_p = 1, w_c = 0.75, w_s = 0.05. The seed normalises each term "by a
   normalization factor l_t" without saying which; here l_t = (number of residuals) x sigma^2,
   which makes every term a mean of unitless squares, so that the weights compare like with like:

   - prior E_p: the Mahalanobis distance of X~ from the neighbours' mean in the PCA subspace,
     sum_v c_v^2 / lambda_v (eq. 8.3 as a squared norm, not squared twice), sigma = 1;
   - control E_c: the projected markers against the tracks, both centred on their centroid (the
     seed's normalisation of F5^vid), in metres (pixels / scale), sigma = ``control_sigma_m``.
     The seed tracks F5 only; here every marker of the set that is tracked in the frame counts
     (``control = "tracked"``, as the human video solver's control term takes every tracked
     joint), or only the feature markers (``control = "features"``, the seed's);
   - smoothness E_s: X~_t - 2 X^_{t-1} + X^_{t-2} over all markers, sigma = ``smooth_sigma_m``.

Retrieval always uses the feature markers (F5); the scale is fitted on the markers of the
control term. Online: frame t uses only frames up to t, except the camera, estimated over the
whole clip first as the human video solver does (the seed estimates its scale from the first
frames). Frames without every feature marker get no retrieval; their poses are bridged by
linear interpolation between the solved frames on either side (held at the ends).

The output is normalised (withers at the origin, sacrum on the x-z plane, ``normalisation.py``).
"""

from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import least_squares

from ..body.projection import camera_axes, normalize_2d
from ..errors import InputError
from ..solve.camera import fit_scale_and_root, vote_views
from .knowledge_base import QuadrupedKB
from .known_poses import QuadrupedKnownPoses, anchored_view
from .marker_model import fit_marker_model
from .motion_match import MOTION_STEP, MOTION_WINDOW, motion_rerank, window_offsets
from .normalisation import normalise_poses, rotation_z
from .retrieval import K_NEIGHBOURS, LNG_WINDOW, lng_select, retriever_2d

_CONTROL_DEFAULTS = {"features": (6, 0.03), "tracked": (14, 0.01)}
"""control mode -> (n_components, control_sigma_m) when the config leaves them None."""


@dataclass(frozen=True)
class QuadrupedSolverConfig:
    """Settings of the quadruped solve.

    The seed's K = 256, Z = 10 and weights 1 / 0.75 / 0.05. The seed gives no V, sigmas or view
    window; these defaults won on validation clips held out of both the knowledge base and the
    benchmark's test clips (D1_009_KAN01_002, D1_010_KAN01_004, D1_005_KAN01_001; 150 frames x
    28 views): V = 6 against 4 / 8 / 12 / 20, sigma_c = 3 cm against 0.3 / 1 / 2 / 5 / 100 cm,
    sigma_s = 3 cm against 0.3 / 1 cm, a view window of 10 degrees against 5 / 20 / 360 (all
    neighbours), all K nodes kept by the graph (k_hat 64 lost 27 % on sitting and standing).
    rerank_pool: with more than the feature markers tracked, or a motion window, retrieve this
    many (pose, camera) rows on F5 and keep the k whose projection of every tracked marker is
    nearest the tracks (``rerank_neighbours``) or whose recent past is (``motion_rerank``); 0:
    the k nearest on F5 alone. On the validation clips (every marker tracked, V = 14, 1 cm) a
    pool of 1024 gained 50 % over the baseline against 38 % without (walk 39 / trot 58 / canter
    48 / other 50 % against 22 / 51 / 36 / 37 %), at 69 frames per second against 201 on the
    loaded machine.
    motion_window, motion_step: rerank the pool by how the candidates' clip frames p, p - s, ...
    p - w fit the tracks of frames t, t - s, ..., t - w (``motion_match``), w = motion_window
    frames, s = motion_step; 0: the current frame only; None: w = 20 (s = 5) when the control
    term has the feature markers alone (F5 tracked, or control "features"), 0 with more. Chosen
    on the validation clips (8 views, F5 tracked): 26 % better than the baseline overall
    against 9 % without; with every marker tracked the window gained nothing (52 %) at a
    quarter of the speed (table in ``benchmarks/QUADRUPED_RESULTS.md``).
    control: "tracked" (every tracked marker in the control term and the scale fit) or
    "features" (the feature markers only, the seed's). n_components and control_sigma_m left
    None take the defaults of the markers in the control term (``resolved``): V = 6 and 3 cm
    for the feature markers alone (above), V = 14 and 1 cm for more, chosen on the same
    validation clips (28 views, every marker tracked; better than the baseline by, walk / trot
    / canter / other / all): V 6, 3 cm
    13 / 43 / 26 / 30 / 30 %; V 6, 1 cm 17 / 47 / 32 / 36 / 36 %; V 10, 1 cm 20 / 49 / 35 / 37 /
    38 %; V 14, 1 cm 22 / 51 / 36 / 37 / 38 %; V 10, 0.5 cm 19 / 48 / 35 / 35 / 37 %; V 12,
    1.5 cm 20 / 49 / 34 / 37 / 37 %. "features" on them: 8 / 37 / 17 / 1 / 11 %.
    keyframe_weight: the control weight's factor on key frames (verified tracks), the human
    pfv preset's 10 (not tuned for dogs). focal_px: the focal length (image units) that turns
    the change of scale into depth (``placement.world_motion``; None: 1.2 x the image width);
    scale: a known scale (image units per metre) instead of the fitted one.
    known_blend_frames: how far (frames) a known pose's camera correction reaches
    (``known_poses.anchored_view``; 0: the human solve's, over the whole clip).
    """

    k: int = K_NEIGHBOURS
    k_hat: int = K_NEIGHBOURS
    window: int = LNG_WINDOW
    motion_window: int | None = None
    motion_step: int = MOTION_STEP
    n_components: int | None = None
    w_prior: float = 1.0
    w_control: float = 0.75
    w_smooth: float = 0.05
    control_sigma_m: float | None = None
    smooth_sigma_m: float = 0.03
    view_window_deg: float = 10.0
    min_neighbours: int = 16
    control: str = "tracked"
    rerank_pool: int = 1024
    keyframe_weight: float = 10.0
    known_blend_frames: float = 15.0
    focal_px: float | None = None
    scale: float | None = None

    def __post_init__(self) -> None:
        if self.control not in _CONTROL_DEFAULTS:
            raise InputError(f"expected control 'tracked' or 'features', got {self.control!r}")
        if isinstance(self.rerank_pool, bool) or not isinstance(self.rerank_pool, int):
            raise InputError(f"expected rerank_pool a whole number >= 0, got {self.rerank_pool!r}")
        if self.rerank_pool < 0:
            raise InputError(f"expected rerank_pool a whole number >= 0, got {self.rerank_pool!r}")
        window_offsets(0 if self.motion_window is None else self.motion_window, self.motion_step)
        for name in ("k", "k_hat", "window", "n_components", "min_neighbours"):
            value = getattr(self, name)
            if value is None and name == "n_components":
                continue
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise InputError(f"expected {name} a whole number >= 1, got {value!r}")
        for name in ("w_prior", "w_control", "w_smooth", "keyframe_weight", "known_blend_frames"):
            if not getattr(self, name) >= 0:
                raise InputError(f"expected {name} >= 0, got {getattr(self, name)!r}")
        for name in ("control_sigma_m", "smooth_sigma_m"):
            if name == "control_sigma_m" and self.control_sigma_m is None:
                continue
            if not getattr(self, name) > 0:
                raise InputError(f"expected {name} > 0 metres, got {getattr(self, name)!r}")
        for name in ("focal_px", "scale"):
            value = getattr(self, name)
            if value is not None and not (np.isfinite(value) and value > 0):
                raise InputError(f"expected {name} > 0 (image units) or None, got {value!r}")

    def resolved(self, n_control: int, n_features: int) -> "QuadrupedSolverConfig":
        """This config with n_components and control_sigma_m set: given values stay, None takes
        the default of a control term over the feature markers alone (``n_control`` ==
        ``n_features`` or control "features") or over more markers."""
        mode = "features" if self.control == "features" or n_control <= n_features else "tracked"
        v, sigma = _CONTROL_DEFAULTS[mode]
        return replace(
            self,
            n_components=v if self.n_components is None else self.n_components,
            control_sigma_m=sigma if self.control_sigma_m is None else self.control_sigma_m,
        )


@dataclass(frozen=True, eq=False)
class QuadrupedSolveResult:
    """positions: (M, n_markers, 3) normalised poses, metres; solved: (M,) frames with a solve
    (the others bridged); azimuth, elevation: (M,) degrees; scale: (M,) image units per metre;
    poses, cameras, weights: (M, k_hat) the LNG's neighbours (-1 / 0 in frames without);
    heading_deg: (M,) the heading the final normalisation took off each fitted pose (None: 0),
    so the normalised pose is seen as it was fitted from ``view_azimuth`` = azimuth - heading."""

    positions: np.ndarray
    solved: np.ndarray
    azimuth: np.ndarray
    elevation: np.ndarray
    scale: np.ndarray
    poses: np.ndarray
    cameras: np.ndarray
    weights: np.ndarray
    heading_deg: np.ndarray | None = None

    @property
    def view_azimuth(self) -> np.ndarray:
        """(M,) degrees: the azimuth from which the normalised poses look as fitted."""
        if self.heading_deg is None:
            return self.azimuth
        return (self.azimuth - self.heading_deg) % 360.0


def check_tracks(kb: QuadrupedKB, points: np.ndarray, marker_names, fps: float | None = None):
    """The (M, F, 2) feature-marker columns of 2D tracks, checked against the knowledge base.

    Parameters
    ----------
    points : (M, n, 2) image (right, up) coordinates, any unit, NaN where a marker is missing.
    marker_names : the n tracked markers; must include the knowledge base's feature markers.
    fps : the tracks' frame rate, if known: must be the knowledge base's.

    Raises
    ------
    InputError naming the missing feature markers (a human track names human joints) or the
    wrong shape or frame rate.
    """
    names = tuple(marker_names)
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 3 or p.shape[1:] != (len(names), 2) or not len(p):
        raise InputError(
            f"expected 2D tracks of shape (n_frames, {len(names)}, 2) for markers {list(names)}, "
            f"got {p.shape}"
        )
    fset, wanted = next(iter(kb.feature_joints.items()))
    missing = [m for m in wanted if m not in names]
    if missing:
        raise InputError(
            f"expected tracks of the {kb.marker_set.name} feature set {fset} {list(wanted)}, got "
            f"markers {list(names)}: missing {missing}"
        )
    if fps is not None and abs(float(fps) - kb.settings.fps) > 1e-6 * kb.settings.fps:
        raise InputError(
            f"expected tracks at the knowledge base's {kb.settings.fps:g} fps, got {fps:g} "
            "(resample them first)"
        )
    return p[:, [names.index(m) for m in wanted]]


def control_tracks(kb: QuadrupedKB, points: np.ndarray, marker_names, config) -> tuple:
    """(M, C, 2) the tracked columns of the control term and their (C,) marker indices in the
    marker set: every tracked marker of the set, or only the feature markers."""
    names = tuple(marker_names)
    if config.control == "features":
        wanted = next(iter(kb.feature_joints.values()))
    else:
        wanted = tuple(m for m in kb.marker_names if m in names)
    p = np.asarray(points, dtype=np.float64)[:, [names.index(m) for m in wanted]]
    return p, kb.marker_set.index(wanted)


def retrieve_neighbours(kb: QuadrupedKB, points: np.ndarray, k: int):
    """kNN of the complete frames of (M, F, 2) feature tracks: poses, cameras, distances (M, k)
    (-1 / inf in incomplete frames) and valid (M,)."""
    valid = np.isfinite(points).all(axis=(1, 2))
    m = len(points)
    poses = np.full((m, k), -1, dtype=np.int64)
    cameras = np.full((m, k), -1, dtype=np.int64)
    distances = np.full((m, k), np.inf)
    if valid.any():
        nb = retriever_2d(kb).query(points[valid], k)
        poses[valid], cameras[valid], distances[valid] = nb.poses, nb.cameras, nb.distances
    return poses, cameras, distances, valid


def rerank_neighbours(kb: QuadrupedKB, ctrl, cidx, poses, cameras, valid, k: int):
    """The k of each frame's retrieved rows whose projection of the tracked markers is nearest.

    Parameters
    ----------
    ctrl : (M, C, 2) tracks of the markers ``cidx`` (C,), NaN where missing.
    poses, cameras : (M, K') retrieved pose and camera indices; valid : (M,).

    Returns
    -------
    poses, cameras, distances (M, k): both sides normalised as the 2D features are
    (``normalize_2d``), distances the Euclidean norm over the markers tracked in the frame.
    """
    out_p = np.full((len(poses), k), -1, dtype=np.int64)
    out_c = np.full((len(poses), k), -1, dtype=np.int64)
    out_d = np.full((len(poses), k), np.inf)
    for t in np.flatnonzero(valid):
        seen = np.isfinite(ctrl[t]).all(axis=1)
        cams = kb.cameras[cameras[t]]
        axes = camera_axes(cams[:, 0], cams[:, 1])  # (K', 2, 3)
        marks = np.asarray(kb.positions[poses[t]], dtype=np.float64)[:, cidx[seen]]
        proj = normalize_2d(np.einsum("kmj,kdj->kmd", marks, axes), kb.normalisation)
        target = normalize_2d(ctrl[t, seen], kb.normalisation)
        d = np.sqrt(((proj - target) ** 2).sum(axis=(1, 2)))
        best = np.argsort(d, kind="stable")[:k]
        out_p[t], out_c[t], out_d[t] = poses[t, best], cameras[t, best], d[best]
    return out_p, out_c, out_d


def solve_neighbours(kb: QuadrupedKB, feat, ctrl, cidx, config) -> tuple:
    """The solve's k neighbours per frame.

    The ``rerank_pool`` nearest (pose, camera) rows on the (M, F, 2) feature tracks ``feat``,
    reranked to ``config.k``: by the motion window over the (M, C, 2) control tracks ``ctrl`` of
    markers ``cidx`` when the window is on (``motion_match.motion_rerank``; by default when the
    control term has the feature markers alone); else, with more markers than those, by the
    current frame's projection of all of them (``rerank_neighbours``). The k nearest on F5
    alone when neither applies or ``rerank_pool`` <= k.

    Returns
    -------
    poses, cameras, distances (M, k) and valid (M,), as ``retrieve_neighbours``.
    """
    k = min(config.k, kb.n_poses * kb.n_cameras)
    window = config.motion_window
    if window is None:
        window = MOTION_WINDOW if ctrl.shape[1] <= feat.shape[1] else 0
    motion = window > 0
    rerank = config.rerank_pool > k and (motion or ctrl.shape[1] > feat.shape[1])
    pool = min(config.rerank_pool, kb.n_poses * kb.n_cameras) if rerank else k
    poses, cameras, distances, valid = retrieve_neighbours(kb, feat, pool)
    if rerank and motion:
        poses, cameras, distances = motion_rerank(
            kb, ctrl, cidx, poses, cameras, valid, k, window, config.motion_step
        )
    elif rerank:
        poses, cameras, distances = rerank_neighbours(kb, ctrl, cidx, poses, cameras, valid, k)
    return poses, cameras, distances, valid


def aligned_neighbours(kb: QuadrupedKB, poses, cameras, azimuth: float) -> np.ndarray:
    """(K, n_markers, 3) neighbour poses turned from their cameras' azimuths to ``azimuth``."""
    turn = np.radians(azimuth - kb.cameras[cameras, 0])
    return np.einsum("kij,kmj->kmi", rotation_z(turn), np.asarray(kb.positions[poses], float))


def solve_quadruped(
    kb: QuadrupedKB,
    points: np.ndarray,
    marker_names,
    config: QuadrupedSolverConfig | None = None,
    fps: float | None = None,
    keyframes=(),
    known: QuadrupedKnownPoses | None = None,
) -> QuadrupedSolveResult:
    """Reconstruct normalised marker poses from 2D tracks.

    Parameters
    ----------
    kb : the quadruped knowledge base.
    points : (M, n, 2) image (right, up) coordinates (e.g. pixels with y flipped), NaN where a
        marker is missing; at least the feature markers.
    marker_names : the n marker names of ``points``.
    config : solver settings (the seed's by default).
    fps : the tracks' frame rate, checked against the knowledge base's when given.
    keyframes : frames whose tracks are verified: their control term weighs
        ``config.keyframe_weight`` times more.
    known : known poses (``known_poses.known_poses``): the camera is corrected to agree with
        them and their frames take the known pose (solved even without tracks).

    Returns
    -------
    QuadrupedSolveResult with (M, n_markers, 3) normalised positions.
    """
    config = config or QuadrupedSolverConfig()
    feat = check_tracks(kb, points, marker_names, fps)
    markers = next(iter(kb.feature_joints.values()))
    ctrl, cidx = control_tracks(kb, points, marker_names, config)
    config = config.resolved(len(cidx), len(markers))
    poses, cameras, distances, valid = solve_neighbours(kb, feat, ctrl, cidx, config)
    if not valid.any():
        raise InputError(
            f"expected at least one frame with every feature marker {list(markers)} tracked, "
            "got none"
        )
    sel = lng_select(kb, poses, distances, cameras, config.window, config.k_hat, valid)
    azimuth, elevation = vote_views(kb.cameras, sel.cameras, sel.weights, valid)
    mean_ctrl = _mean_feature_pose(kb, sel, valid, azimuth, cidx)
    scale, _ = fit_scale_and_root(ctrl, mean_ctrl, azimuth, elevation, scale=config.scale)
    if known is not None:
        azimuth, elevation, scale = anchored_view(
            azimuth, elevation, scale, known, config.known_blend_frames
        )
    solved = valid.copy()
    if known is not None:
        solved[known.frames] = True
    camera = (azimuth, elevation, scale)
    out = _solve_frames(kb, sel, ctrl, cidx, camera, solved, known, keyframes, config)
    out = _bridge_gaps(out, solved)
    normalised, _, heading = normalise_poses(out, kb.marker_set)
    return QuadrupedSolveResult(
        positions=normalised,
        solved=solved,
        azimuth=azimuth,
        elevation=elevation,
        scale=scale,
        poses=sel.poses,
        cameras=sel.cameras,
        weights=sel.weights,
        heading_deg=np.degrees(heading),
    )


def _solve_frames(kb, sel, ctrl, cidx, camera, solved, known, keyframes, config) -> np.ndarray:
    """(M, n_markers, 3) every solved frame in order, NaN elsewhere: a known frame takes its
    known pose, the others the fit of their neighbours' model (``_solve_frame``); a frame's
    smoothness term starts from the two before it (none after a gap)."""
    azimuth, elevation, scale = camera
    known_at = {} if known is None else {int(t): i for i, t in enumerate(known.frames)}
    keys = frozenset(int(t) for t in keyframes)
    out = np.full((len(solved), kb.marker_set.n_markers, 3), np.nan)
    history: list[np.ndarray] = []
    for t in np.flatnonzero(solved):
        if history and not solved[t - 1]:
            history = []  # a gap breaks the smoothness term, as it resets the graph
        if t in known_at:
            out[t] = known.normalised[known_at[t]]
            history.append(out[t].ravel())
            continue
        ok = _in_view(kb, sel.poses[t], sel.cameras[t], azimuth[t], elevation[t], config)
        nbrs = aligned_neighbours(kb, sel.poses[t, ok], sel.cameras[t, ok], azimuth[t])
        model = fit_marker_model(nbrs, sel.weights[t, ok], config.n_components)
        axes = camera_axes(azimuth[t], elevation[t])
        seen = np.isfinite(ctrl[t]).all(axis=1)  # the feature markers always are
        target = (ctrl[t, seen] - ctrl[t, seen].mean(axis=0)) / scale[t]
        gain = config.keyframe_weight if t in keys else 1.0
        out[t] = _solve_frame(model, axes, cidx[seen], target, history[-2:], config, gain)
        history.append(out[t].ravel())
    return out


def _in_view(kb, poses, cameras, azimuth: float, elevation: float, config) -> np.ndarray:
    """(K,) the neighbours whose camera lies within ``view_window_deg`` of the voted view (all
    neighbours if fewer than ``min_neighbours`` do): a neighbour seen from elsewhere, e.g. the
    depth-flipped view that projects alike, would mix poses facing other ways into the model."""
    ok = poses >= 0
    cam = kb.cameras[np.maximum(cameras, 0)]
    d_az = np.abs((cam[:, 0] - azimuth + 180.0) % 360.0 - 180.0)
    d_el = np.abs(cam[:, 1] - elevation)
    near = ok & (d_az <= config.view_window_deg) & (d_el <= config.view_window_deg)
    return near if near.sum() >= config.min_neighbours else ok


def _mean_feature_pose(kb, sel, valid, azimuth, fidx) -> np.ndarray:
    """(M, F, 3) the LNG-weighted mean of the aligned neighbours' feature markers (NaN where
    invalid), for the scale fit."""
    out = np.full((len(valid), len(fidx), 3), np.nan)
    for t in np.flatnonzero(valid):
        ok = sel.poses[t] >= 0
        nbrs = aligned_neighbours(kb, sel.poses[t, ok], sel.cameras[t, ok], azimuth[t])[:, fidx]
        w = sel.weights[t, ok] + 1e-6
        out[t] = np.einsum("k,kfd->fd", w / w.sum(), nbrs)
    return out


def _solve_frame(model, axes, fidx, target, history, config, gain: float = 1.0) -> np.ndarray:
    """One frame's least-squares solve over the PCA coefficients; (n_markers, 3) positions.

    Every residual is linear in the coefficients c (the camera is fixed), r = J c + r0, so the
    Jacobian is constant and Levenberg-Marquardt converges in one or two steps.
    """
    v, n = model.n_components, len(fidx)
    centring = np.eye(n) - 1.0 / n  # both sides of the control term are centred
    p0 = (centring @ (model.mean.reshape(-1, 3)[fidx] @ axes.T)).ravel()
    proj = model.basis.reshape(v, -1, 3)[:, fidx] @ axes.T  # (V, n, 2)
    jc = np.einsum("fg,vgd->fdv", centring, proj).reshape(2 * n, v)
    wp = np.sqrt(config.w_prior / v)
    wc = np.sqrt(gain * config.w_control / (2 * n)) / config.control_sigma_m
    rows = [wp * np.diag(1.0 / np.sqrt(model.variances)), wc * jc]
    offsets = [np.zeros(v), wc * (p0 - target.ravel())]
    if len(history) == 2 and config.w_smooth > 0:
        ws = np.sqrt(config.w_smooth / model.mean.size) / config.smooth_sigma_m
        rows.append(ws * model.basis.T)
        offsets.append(ws * (model.mean - 2.0 * history[1] + history[0]))
    jac, r0 = np.vstack(rows), np.concatenate(offsets)
    fit = least_squares(lambda c: jac @ c + r0, np.zeros(v), jac=lambda c: jac, method="lm")
    return model.pose(fit.x)


def _bridge_gaps(positions: np.ndarray, solved: np.ndarray) -> np.ndarray:
    """Linear interpolation of unsolved frames between solved ones, held at the ends."""
    out = np.array(positions)
    good = np.flatnonzero(solved)
    bad = np.flatnonzero(~solved)
    if len(bad) == 0:
        return out
    flat = out.reshape(len(out), -1)
    for j in range(flat.shape[1]):
        flat[bad, j] = np.interp(bad, good, flat[good, j])
    return flat.reshape(out.shape)


def naive_baseline(kb: QuadrupedKB, points: np.ndarray, marker_names, k: int = K_NEIGHBOURS):
    """The naive baseline: per frame the mean of the K nearest knowledge-base poses (2D kNN, no
    LNG, no fitting), normalised; gaps bridged as in the solve. Returns (M, n_markers, 3)."""
    feat = check_tracks(kb, points, marker_names)
    poses, _, _, valid = retrieve_neighbours(kb, feat, min(k, kb.n_poses * kb.n_cameras))
    out = np.full((len(feat), kb.marker_set.n_markers, 3), np.nan)
    if valid.any():
        out[valid] = np.asarray(kb.positions, dtype=np.float64)[poses[valid]].mean(axis=1)
    return normalise_poses(_bridge_gaps(out, valid), kb.marker_set)[0]
