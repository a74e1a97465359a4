"""Video → full-body 3D motion (seed ch. 4 and 5): retrieval, camera, local models, energies.

``solve_motion`` runs online, frame by frame: frame t uses its retrieved (and, for ch. 5, OLNG-
weighted) neighbours (``neighbours.retrieve``), the camera estimate (``camera.estimate_camera``)
and the two previous results. Frames without usable tracks play the last neighbours' MoCap
forward, so gaps are bridged smoothly. The result (``result.SolveResult``) holds both a
root-relative motion and a root trajectory (image-plane translation from the tracks, depth from
the scale change, ground height from the feet).
"""

import time
from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import least_squares

from ..body import quaternion as quat
from ..body.projection import camera_axes
from ..body.skeleton import forward_kinematics_positions
from ..formats.tracks import Tracks
from ..knowledge.knowledge_base import KnowledgeBase, normalised_positions
from .camera import VideoCamera, estimate_camera
from .config import SolverConfig, load_solver_config
from .energies import FrameProblem
from .known_poses import KnownPoses, anchored_camera, known_poses_from_tracks, to_user_world
from .local_model import align_hemisphere, fit_local_model
from .neighbours import (
    WeightedNeighbours,
    advanced_poses,
    aligned_positions,
    aligned_rotations,
    check_tracks,
    checked_neighbours,
    for_feature_sets,
    heading_quat,
    neighbour_accelerations,
)
from .result import SolveResult
from .root_path import ground_height, root_path
from .windows import WindowedNeighbours, retrieve_windows, window_frames, window_store

_CAMERA_SIGMAS = FrameProblem.camera_sigmas  # root offset, heading, log-scale refinement
_KNOWN_SCALE_SIGMAS = (_CAMERA_SIGMAS[0], _CAMERA_SIGMAS[1], 1e-4)
_RETRIEVAL_SHARE = 0.2  # of a solve's progress: retrieval (kNN + OLNG), then the frames


def solve_motion(
    kb: KnowledgeBase,
    tracks: Tracks,
    config: SolverConfig | None = None,
    progress=None,
    neighbours: WeightedNeighbours | None = None,
    keep=None,
) -> SolveResult:
    """Reconstruct a full-body motion from 2D tracks.

    The clip is retrieved and fitted ``config.stream_frames`` frames at a time, fewer for a
    large k (``windows.window_frames``, ``windows.retrieve_windows``): the memory is bounded by
    that window, not by the clip's length, and the result is the same as in one window.
    progress: optional callable(fraction, message), called during retrieval (the first fifth:
    every 64 frames of each pass) and every few solved frames; raising from it (e.g.
    KeyboardInterrupt) cancels the solve with nothing half-made.
    neighbours: optional neighbours to solve from instead of retrieving, shaped like
    :func:`~core.solve.neighbours.retrieve`'s result (e.g. another retrieval, or an oracle in a
    benchmark).
    keep: what a later re-solve reads (``resolve_cache.solve_with_cache`` passes it): its
    ``history`` records the retrieval, ``started(camera)`` and ``fitted(fit)`` take the camera
    estimate and the frame fit before the gaps are blended.
    """
    config = for_feature_sets(config or load_solver_config("ch5"), check_tracks(kb, tracks))
    rows = kb.n_poses * kb.n_cameras
    config = replace(config, stream_frames=window_frames(config, rows))
    with window_store(tracks.n_frames, config.stream_frames) as store:
        return _solve_motion(kb, tracks, config, progress, neighbours, store, keep)


def _solve_motion(kb, tracks, config, progress, neighbours, store, keep=None) -> SolveResult:
    t0 = time.perf_counter()
    if neighbours is None:
        neighbours = retrieve_windows(
            kb,
            tracks,
            config,
            store,
            progress=_retrieval_progress(progress),
            record=None if keep is None else keep.history,
        )
    else:
        check_tracks(kb, tracks)
        neighbours = checked_neighbours(kb, tracks.n_frames, neighbours)
        neighbours = WindowedNeighbours.of(neighbours, config.stream_frames, store)
    t1 = time.perf_counter()
    cam = estimate_camera(kb, tracks, neighbours, config)
    known = known_poses_from_tracks(kb, tracks)
    if known is not None:
        cam = anchored_camera(cam, known)
    t2 = time.perf_counter()
    if keep is not None:
        keep.started(cam)
    fit = FrameFit.start(kb, tracks, config, cam, neighbours, known)
    solve_frames(fit, _frames_progress(progress))
    if keep is not None:
        keep.fitted(fit)
    fitted = neighbours.valid | known_mask(known, len(neighbours))
    rot, pos = blend_gaps(kb, fit.rotations, fit.positions, fitted)
    residual = fit.residual_px
    del fit, neighbours  # the result's arrays replace them
    t3 = time.perf_counter()
    result = _assemble(kb, tracks, config, cam, rot, pos, residual)
    if known is not None:
        world, world_rot, root = to_user_world(
            result.positions, result.rotations, result.root_trajectory, known
        )
        result = replace(result, positions=world, rotations=world_rot, root_trajectory=root)
    seconds = {
        "retrieval": t1 - t0,
        "camera": t2 - t1,
        "solve": t3 - t2,
        "total": time.perf_counter() - t0,
    }
    return replace(result, seconds=seconds)


def _retrieval_progress(progress):
    """A solve's progress(fraction, message) as retrieval's progress(fraction): its first part."""
    if progress is None:
        return None
    return lambda fraction: progress(_RETRIEVAL_SHARE * fraction, "retrieval")


def _frames_progress(progress):
    """A solve's progress(fraction, message) as the frame loop's: the part after retrieval."""
    if progress is None:
        return None
    return lambda fraction, message: progress(
        _RETRIEVAL_SHARE + (1.0 - _RETRIEVAL_SHARE) * fraction, message
    )


def known_mask(known: KnownPoses | None, m: int) -> np.ndarray:
    mask = np.zeros(m, dtype=bool)
    if known is not None:
        mask[known.frames] = True
    return mask


@dataclass(eq=False)
class FrameFit:
    """The frame-by-frame fit of one clip of M frames: what it reads and the arrays it fills.

    camera is refined in place, frame by frame (heading, root offset, scale); neighbours are
    read a window at a time; points (M, n, 2) are the tracks in image (right, up) pixels,
    feature_idx (n,) their joints in the knowledge base; keyframes the frames whose points are
    verified. Filled: rotations (M, J, 4) and positions (M, J, 3) root-relative in the view
    frame, residual_px (M,).
    """

    kb: KnowledgeBase
    config: SolverConfig
    camera: VideoCamera
    neighbours: WindowedNeighbours
    known: KnownPoses | None
    points: np.ndarray
    feature_idx: np.ndarray
    keyframes: frozenset[int]
    point_weights: np.ndarray
    rotations: np.ndarray
    positions: np.ndarray
    residual_px: np.ndarray

    @classmethod
    def start(
        cls,
        kb: KnowledgeBase,
        tracks: Tracks,
        config: SolverConfig,
        camera: VideoCamera,
        neighbours: WindowedNeighbours,
        known: KnownPoses | None,
    ) -> "FrameFit":
        m, j = tracks.n_frames, len(kb.joint_names)
        return cls(
            kb=kb,
            config=config,
            camera=camera,
            neighbours=neighbours,
            known=known,
            points=tracks.image_up(),
            feature_idx=kb.joint_indices(tracks.joint_names),
            keyframes=frozenset(tracks.keyframes),
            point_weights=tracks.point_weights(),
            rotations=np.zeros((m, j, 4)),
            positions=np.zeros((m, j, 3)),
            residual_px=np.full(m, np.nan),
        )


def solve_frames(fit: FrameFit, progress=None, span: tuple[int, int] | None = None) -> None:
    """Solve every frame in order (each starts from the two before it), a window of neighbours
    at a time; frames of known poses take the known pose. progress: optional
    callable(fraction, message) every 10 frames. span: (first, end) to solve only frames
    first..end-1, the others keeping what ``fit`` holds (a re-solve seeds them)."""
    m = len(fit.points)
    lo, hi = (0, m) if span is None else span
    known_at = {} if fit.known is None else {int(t): i for i, t in enumerate(fit.known.frames)}
    first = fit.neighbours.first_valid
    last_valid = (
        int(np.flatnonzero(fit.neighbours.valid)[0]),
        first.poses[0],
        first.cameras[0],
        first.weights[0],
    )
    for a, nb in fit.neighbours.windows():
        for i in range(len(nb)):
            t = a + i
            if not lo <= t < hi:
                if nb.valid[i]:
                    last_valid = (t, nb.poses[i], nb.cameras[i], nb.weights[i])
                continue
            if t in known_at:
                _take_known(fit, t, known_at[t])
            else:
                if nb.valid[i]:
                    last_valid = (t, nb.poses[i], nb.cameras[i], nb.weights[i])
                _fit_frame(fit, t, *_frame_neighbours(fit.kb, t, last_valid))
            if progress is not None and (t % 10 == 0 or t == m - 1):
                progress((t + 1) / m, f"frame {t + 1}/{m}")


def _take_known(fit: FrameFit, t: int, i: int) -> None:
    """Frame t takes known pose i."""
    q = fit.known.rotations[i]
    fit.rotations[t] = q
    fit.positions[t] = normalised_positions(q[None], np.asarray(fit.kb.offsets))[0]
    fit.residual_px[t] = _residual_px(
        fit.camera, t, fit.positions[t], fit.feature_idx, fit.points[t]
    )


def _frame_neighbours(kb: KnowledgeBase, t: int, last_valid: tuple):
    """Poses, cameras and weights (K,) of frame t from ``last_valid``: (frame, poses, cameras,
    weights) of frame t itself, of the last frame with neighbours before it, or (before any)
    of the first one. A frame without neighbours plays that frame's forward in their clips."""
    ref, p, c, w = last_valid
    if ref < t:
        p = advanced_poses(kb, p, t - ref)
    return p, c, w


def _fit_frame(fit: FrameFit, t: int, p: np.ndarray, c: np.ndarray, w: np.ndarray) -> None:
    """Fit frame t's pose to its points from neighbours p, c, w (K,) by Levenberg-Marquardt;
    the refined heading, offset and scale become part of this frame's camera."""
    config, cam = fit.config, fit.camera
    problem, prev1, prev2 = _frame_problem(fit, t, p, c, w)
    result = least_squares(
        problem.residual_vector,
        _start(problem, prev1, prev2, config.warm_start),
        jac=problem.jacobian,
        method="lm",
        max_nfev=config.max_nfev,
        ftol=config.ftol,
        xtol=config.xtol,
        x_scale=config.x_scale,
    )
    q, xyz = problem.pose(result.x[None])
    v = problem.model.n_components
    delta, psi, rho = result.x[v : v + 2], result.x[v + 2], result.x[v + 3]
    cam.azimuth[t] -= np.degrees(psi)
    cam.root_px[t] += cam.scale[t] * delta
    cam.scale[t] *= np.exp(rho)
    fit.rotations[t], fit.positions[t] = q[0], xyz[0]
    fit.residual_px[t] = _residual_px(cam, t, xyz[0], fit.feature_idx, fit.points[t])


def _frame_problem(fit: FrameFit, t: int, p: np.ndarray, c: np.ndarray, w: np.ndarray):
    """Frame t's energy (eq. 4.7 / 5.8) over the local model of its neighbours, and the two
    previous results in this frame's view (None on the first frames) for the LM start."""
    kb, config, cam = fit.kb, fit.config, fit.camera
    nb_rot = aligned_rotations(kb, p, c, cam.azimuth[t])
    if config.tilt_gate_deg is not None and t >= 1:
        w = _tilt_gated(
            w, _tilt_deg(nb_rot[:, 0]), _tilt_deg(fit.rotations[t - 1, 0]), config.tilt_gate_deg
        )
    if config.heading_gate_deg is not None and t >= 1:
        previous = _in_view(fit.rotations[t - 1], cam.azimuth[t] - cam.azimuth[t - 1], nb_rot[0])
        w = _heading_gated(w, nb_rot[:, 0], previous[0], config.heading_gate_deg)
    model = fit_local_model(nb_rot, w, config.n_components)
    ref_q = model.mean.reshape(-1, 4)
    nb_rot = align_hemisphere(nb_rot, ref_q)
    prev1, prev2, prev_pos = _previous_in_view(fit, t, ref_q)
    if config.variant == "ch5":
        # The kernel sums run over the best-weighted neighbours: the rest weigh ~0.
        top = np.argsort(-w, kind="stable")[: config.kernel_neighbours]
    else:
        top = np.arange(len(p))
    nb_pos = aligned_positions(kb, p[top], c[top], cam.azimuth[t])
    problem = FrameProblem(
        model=model,
        parents=kb.parents,
        offsets=np.asarray(kb.offsets),
        nb_rotations=nb_rot[top].reshape(len(top), -1),
        nb_positions=nb_pos.reshape(len(top), -1),
        nb_accel=(
            neighbour_accelerations(kb, p[top], c[top], cam.azimuth[t], ref_q)
            if config.variant == "ch5"
            else None
        ),
        nb_weights=w[top],
        feature_idx=fit.feature_idx,
        target=(fit.points[t] - cam.root_px[t]) / cam.scale[t],
        axes=camera_axes(cam.azimuth[t], cam.elevation[t]),
        weights=config.weights,
        variant=config.variant,
        control_case=config.control_case,
        control_gain=config.keyframe_weight if t in fit.keyframes else 1.0,
        prev1=None if prev1 is None else prev1.ravel(),
        prev2=None if prev2 is None else prev2.ravel(),
        prev_positions=prev_pos,
        point_weights=fit.point_weights[t],
        # a known scale (config.scale) stays as given: its refinement is held ~fixed
        camera_sigmas=_CAMERA_SIGMAS if config.scale is None else _KNOWN_SCALE_SIGMAS,
    )
    return problem, prev1, prev2


def _previous_in_view(fit: FrameFit, t: int, reference: np.ndarray):
    """The results of frames t-1 and t-2 turned into frame t's view: rotations (J, 4) of both,
    aligned to ``reference`` (from frame 2 on), and positions (J, 3) of t-1 (from frame 1)."""
    az = fit.camera.azimuth
    prev1 = prev2 = prev_pos = None
    if t >= 2:
        prev1 = _in_view(fit.rotations[t - 1], az[t] - az[t - 1], reference)
        prev2 = _in_view(fit.rotations[t - 2], az[t] - az[t - 2], reference)
    if t >= 1:
        prev_pos = quat.rotate(heading_quat(az[t] - az[t - 1]), fit.positions[t - 1])
    return prev1, prev2, prev_pos


def _residual_px(cam, t: int, xyz: np.ndarray, fidx: np.ndarray, points: np.ndarray) -> float:
    """Mean 2D distance (pixels) of frame t's tracked points from the projected joints xyz
    (J, 3); NaN when none is tracked."""
    present = np.all(np.isfinite(points), axis=-1)
    if not present.any():
        return np.nan
    proj = xyz[fidx[present]] @ camera_axes(cam.azimuth[t], cam.elevation[t]).T
    err = cam.scale[t] * proj + cam.root_px[t] - points[present]
    return float(np.mean(np.linalg.norm(err, axis=-1)))


def _tilt_deg(q: np.ndarray) -> np.ndarray:
    """Angle (...,) in degrees between the root's up axis and the vertical, for root rotations
    q (..., 4); independent of the heading."""
    up_z = 1.0 - 2.0 * (q[..., 1] ** 2 + q[..., 2] ** 2)  # Z component of q rotating +Z
    return np.degrees(np.arccos(np.clip(up_z, -1.0, 1.0)))


def _tilt_gated(w: np.ndarray, tilt: np.ndarray, previous: float, scale_deg: float) -> np.ndarray:
    """Neighbour weights (K,) times a Gaussian of the tilt change from the previous result: a
    body cannot turn upside down between two frames, though from straight above an upright and
    an upside-down figure project alike. Keeps the weights if the gate would remove them all."""
    gated = w * np.exp(-(((tilt - previous) / scale_deg) ** 2))
    return gated if gated.max() > 1e-3 * max(w.max(), 1e-12) else w


def _heading_gated(w: np.ndarray, q: np.ndarray, previous: np.ndarray, scale_deg: float):
    """Neighbour weights (K,) times a Gaussian of the heading change of their root rotations q
    (K, 4) from the previous result's (4,), both in this frame's view. Keeps the weights if the
    gate would remove them all."""
    turn = np.degrees(quat.yaw_about_z(q) - quat.yaw_about_z(previous))
    turn = (turn + 180.0) % 360.0 - 180.0
    gated = w * np.exp(-((turn / scale_deg) ** 2))
    return gated if gated.max() > 1e-3 * max(w.max(), 1e-12) else w


def _start(problem: FrameProblem, prev1, prev2, warm_start: str) -> np.ndarray:
    """LM starting point (P,): "previous" is the previous result's coefficients in this frame's
    model (zeros on the first frames); "best" is whichever has the lowest energy of that, its
    constant-velocity extrapolation from the two previous results, and the model mean (one
    batched evaluation)."""
    model = problem.model
    v = model.n_components
    x = np.zeros((3, problem.n_params))
    if prev1 is None:
        return x[0]
    x[0, :v] = model.coefficients(prev1.reshape(-1, 4))
    if warm_start == "previous" or prev2 is None:
        return x[0]
    x[1, :v] = 2.0 * x[0, :v] - model.coefficients(prev2.reshape(-1, 4))
    r = problem.residuals(x)  # x[2] = 0: the model mean
    return x[int(np.argmin(np.einsum("br,br->b", r, r)))]


def blend_gaps(kb, rot: np.ndarray, pos: np.ndarray, valid: np.ndarray):
    """Cross-fade each inner gap (frames without tracks) from the online bridge, which joins the
    frame before the gap smoothly, to an interpolation towards the frame after it, so the motion
    is continuous at both ends. rot (F, J, 4), pos (F, J, 3), changed in place and returned."""
    bad = np.flatnonzero(~valid)
    if len(bad) == 0:
        return rot, pos
    starts = bad[np.r_[True, np.diff(bad) > 1]]
    ends = bad[np.r_[np.diff(bad) > 1, True]]
    tra = np.broadcast_to(np.asarray(kb.offsets), (1,) + pos.shape[1:]).copy()
    tra[:, 0] = 0.0
    for a, b in zip(starts, ends, strict=True):
        if a == 0 or b == len(rot) - 1:
            continue  # a gap at either end has only one side to join
        n = b - a + 1
        after = align_hemisphere(rot[b + 1], rot[a - 1])
        for i, t in enumerate(range(a, b + 1)):
            f = (i + 1) / (n + 1)
            target = quat.slerp(rot[a - 1], after, np.full(len(after), f))
            w = 0.5 - 0.5 * np.cos(np.pi * f)  # 0 at the gap's start, 1 at its end
            rot[t] = quat.slerp(align_hemisphere(rot[t], target), target, np.full(len(after), w))
        pos[a : b + 1] = forward_kinematics_positions(kb.parents, rot[a : b + 1], tra)
    return rot, pos


def _in_view(q: np.ndarray, dazimuth: float, reference: np.ndarray) -> np.ndarray:
    """A previous result's rotations (J, 4) turned into the current frame's view."""
    q = np.array(q)
    q[0] = quat.multiply(heading_quat(np.array(dazimuth)), q[0])
    return align_hemisphere(q, reference)


def _assemble(kb, tracks, config, cam, rot, pos, res_px) -> SolveResult:
    """World motion: heading from the camera azimuth, root path from image motion and scale.
    rot (F, J, 4) becomes the world rotations (changed in place), pos (F, J, 3)."""
    heading = heading_quat(-cam.azimuth)  # camera fixed at azimuth 0 in the world
    world_rot = rot
    world_rot[:, 0] = quat.multiply(heading, rot[:, 0])
    world_rot = quat.canonical_hemisphere(world_rot, axis=0)
    root_relative = quat.rotate(heading[:, None, :], pos)
    root = root_path(cam.root_px, cam.scale, cam.elevation, tracks.image_size, config.focal_px)
    world = root_relative + root[:, None, :]
    feet = [
        kb.joint_names.index(n)
        for n in ("left_ankle", "right_ankle", "left_foot", "right_foot")
        if n in kb.joint_names
    ]
    ground = ground_height(world[:, feet, 2])
    root[:, 2] -= ground
    world[:, :, 2] -= ground
    unyaw = quat.conjugate(heading_quat(np.degrees(quat.yaw_about_z(world_rot[:, 0]))))
    normalised = quat.rotate(unyaw[:, None, :], root_relative)
    return SolveResult(
        positions=world,
        rotations=world_rot,
        root_relative=root_relative,
        normalised=normalised,
        root_trajectory=root,
        joint_names=tuple(kb.joint_names),
        parents=np.asarray(kb.parents),
        offsets=np.asarray(kb.offsets),
        fps=tracks.fps,
        residual_px=res_px,
        camera=cam.as_array(),
        seconds={},
    )
