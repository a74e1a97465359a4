"""Re-solve around a frame (issue 14): after a marker is moved on one frame, only a window of
frames around it is solved again and merged into the existing result.

Without a cache, :func:`resolve_window` runs the video solve's own machinery
(``windows.retrieve_windows``, the frame-by-frame fit of ``video``) on the frames of the window.
It is seeded from the existing result: the camera is the result's (per frame, as refined by its
solve), the two frames before the window start the smoothness terms, and the frames after it
close the gaps bridged inside it. The retrieval reads ``config.window`` frames more on each side,
so the OLNG sees the same runs of neighbours at the window's edges as the whole-clip solve.

With the cache of the clip's solve (``resolve_cache.solve_with_cache``) it does only what the
edit reaches, as the whole-clip solve would: the frames whose tracks changed are queried again,
the OLNG runs again as far as they reach (the same selection as a whole-clip retrieval), and the
window's frames are fitted again from the first one whose inputs changed (tracks or neighbours)
to ``blend`` frames after the last, from the full solve's camera estimate and the two frames
before; the frames before keep their fit, bit for bit. A 60-frame window costs 0.37 of the CPU time
(benchmarks/VIDEO_RESULTS.md, issue 14).

Either way the new motion is cross-faded into the old one over ``blend`` frames at each edge
inside the window, and at the cached span's own end (rotations by quaternion slerp, positions by
forward kinematics of the blended rotations, the root path by the blended camera), so nothing
jumps. Frames outside the window are the old result's, bit for bit.
"""

import time
from dataclasses import replace

import numpy as np

from .. import checks
from ..body import quaternion as quat
from ..body.skeleton import forward_kinematics_positions
from ..errors import InputError
from ..formats.tracks import Tracks
from ..knowledge.knowledge_base import KnowledgeBase
from .camera import VideoCamera
from .config import SolverConfig, load_solver_config
from .known_poses import known_poses_from_tracks
from .neighbours import WeightedNeighbours, heading_quat
from .resolve_cache import (
    REFIT_MAX_NFEV,
    FitState,
    ResolveCache,
    fit_inputs,
    requery,
    result_digest,
)
from .result import SolveResult
from .root_path import root_path
from .video import FrameFit, blend_gaps, known_mask, solve_frames
from .windows import WindowedNeighbours, retrieve_windows, window_frames, window_store

DEFAULT_WINDOW = 60
"""Frames re-solved around the current one (clipped to the clip)."""
DEFAULT_BLEND = 8
"""Frames at each inner edge of the window over which the new motion fades into the old
(tests/core/test_resolve.py measures the step at the edges against the old motion's)."""

_Z = np.array([0.0, 0.0, 1.0])


def window_span(n_frames: int, frame: int, window: int = DEFAULT_WINDOW) -> tuple[int, int]:
    """(first, end) of the ``window`` frames centred on ``frame``, shifted to lie inside a clip
    of ``n_frames`` frames (all of it if shorter)."""
    first = max(0, min(frame - window // 2, n_frames - window))
    return first, min(n_frames, first + window)


def fade_weights(first: int, end: int, n_frames: int, blend: int) -> np.ndarray:
    """(end - first,) weights of the new motion in frames first..end-1: rising from 0 to 1 over
    ``blend`` frames after an inner start, falling over ``blend`` frames before an inner end
    (raised cosine, never 0 or 1 inside a fade); 1 at an edge that is the clip's own."""
    n = end - first
    blend = min(blend, max((n - 1) // 2, 0))
    w = np.ones(n)
    ramp = 0.5 - 0.5 * np.cos(np.pi * np.arange(1, blend + 1) / (blend + 1))
    if first > 0 and blend:
        w[:blend] = np.minimum(w[:blend], ramp)
    if end < n_frames and blend:
        w[n - blend :] = np.minimum(w[n - blend :], ramp[::-1])
    return w


def resolve_window(
    kb: KnowledgeBase,
    tracks: Tracks,
    result: SolveResult,
    frame: int,
    config: SolverConfig | None = None,
    window: int = DEFAULT_WINDOW,
    blend: int = DEFAULT_BLEND,
    cache: ResolveCache | None = None,
) -> SolveResult:
    """The result with the frames around ``frame`` solved again from ``tracks``.

    Parameters
    ----------
    kb : the knowledge base the result was solved with.
    tracks : the clip's tracks now (M frames; e.g. with a marker moved on ``frame``).
    result : the existing solve of the clip's M frames (``solve_motion``'s, or one of these).
    frame : the 0-based frame to re-solve around.
    config : the solver settings (default: the pfv preset); use the result's own.
    window : frames re-solved, ``window_span(M, frame, window)``.
    blend : frames of cross-fade at each inner edge of the window (``fade_weights``).
    cache : the ``resolve_cache.ResolveCache`` of the clip's solve (``solve_with_cache``), if
        any: used when it is the cache of ``result`` with these settings and knowledge base
        (``cache.last`` says whether it was and what it did), and updated; else the window is
        solved without it.

    Returns
    -------
    A new SolveResult: frames outside the window as in ``result`` (the same values), inside
    them the new solve faded into the old; ``seconds`` of the re-solve.
    """
    t0 = time.perf_counter()
    config = config or load_solver_config("pfv")
    m = _check(kb, tracks, result, frame, window, blend)
    if cache is not None:
        refused = cache.refusal(kb, tracks, result, config)
        cache.last = {"used": not refused, "refused": refused}
        if not refused:
            return _resolve_cached(cache, tracks, result, window_span(m, frame, window), blend)
    first, end = window_span(m, frame, window)
    pad = config.window if config.use_olng else 0
    lo, hi = max(0, first - pad), min(m, end + pad)
    sub = tracks.between(lo, hi)
    config = replace(config, stream_frames=window_frames(config, kb.n_poses * kb.n_cameras))
    with window_store(sub.n_frames, config.stream_frames) as store:
        neighbours = retrieve_windows(kb, sub, config, store)
        t1 = time.perf_counter()
        known = known_poses_from_tracks(kb, sub)
        cam = _camera(result.camera[lo:hi])
        fit = FrameFit.start(kb, sub, config, cam, neighbours, known)
        turn = _world_turn(kb, tracks)
        span = (first - lo, end - lo)
        _seed(fit, result, lo, hi, span, turn)
        solve_frames(fit, span=span)
        fitted = neighbours.valid | known_mask(known, len(neighbours))
        fitted[: span[0]] = fitted[span[1] :] = True  # the old result's frames
        rot, _ = blend_gaps(kb, fit.rotations, fit.positions, fitted)
    new_camera = fit.camera.as_array()[span[0] : span[1]]
    inner = rot[span[0] : span[1]]
    w = fade_weights(first, end, m, blend)
    merged = _merge(kb, tracks, config, result, (first, end), inner, new_camera, turn, w)
    seconds = {"retrieval": t1 - t0, "solve": time.perf_counter() - t1}
    seconds["total"] = time.perf_counter() - t0
    return replace(merged, seconds=seconds)


def _resolve_cached(cache: ResolveCache, tracks: Tracks, result, window, blend) -> SolveResult:
    """``resolve_window`` from the clip's cache (``resolve_cache``): the changed frames queried
    again, the frames from the window's first changed fit input to ``blend`` frames after its
    last one fitted again, merged into ``result``.

    The refitted span fades into the old fit over its last ``blend`` frames (unless it ends
    with the window, which fades as in the uncached re-solve), and over its first ones when the
    frame before it shows a blend rather than its fit.
    """
    t0 = time.perf_counter()
    kb, config = cache.kb, cache.config
    m, (first, end) = tracks.n_frames, window
    requery(cache, tracks)
    t1 = time.perf_counter()
    key = result_digest(result)
    state = cache.fits[key]
    cache.fits.move_to_end(key)
    inputs = fit_inputs(tracks.image_up(), tracks.point_weights(), tracks.keyframes)
    moved = state.moved(inputs)  # the frames whose tracks changed
    inside = np.flatnonzero((moved | state.reselected(cache.selection_keys))[first:end]) + first
    cache.last.setdefault("requeried", np.zeros(0, dtype=np.int64))
    cache.last["refit"] = None
    if not len(inside):  # nothing the window's fit reads has changed
        seconds = {"retrieval": t1 - t0, "solve": 0.0, "total": time.perf_counter() - t0}
        return replace(result, seconds=seconds)
    s0, s1 = int(inside[0]), min(end, int(inside[-1]) + 1 + blend)
    fit, known = _refit(cache, tracks, state, s0)
    _solve_span(fit, (s0, s1), moved)
    raw = fit.rotations[s0:s1].copy(), fit.positions[s0:s1].copy()
    fitted = fit.neighbours.valid | known_mask(known, m)
    fitted[:s0] = fitted[s1:] = True  # the old fit's frames
    rot, _ = blend_gaps(kb, fit.rotations, fit.positions, fitted)
    w = _span_weights(fade_weights(first, end, m, blend), (first, end), (s0, s1), blend, state)
    new_camera = fit.camera.as_array()[s0:s1]
    turn = _world_turn(kb, tracks)
    merged = _merge(kb, tracks, config, result, (s0, s1), rot[s0:s1], new_camera, turn, w)
    seconds = {"retrieval": t1 - t0, "solve": time.perf_counter() - t1}
    seconds["total"] = time.perf_counter() - t0
    merged = replace(merged, seconds=seconds)
    cache.remember(
        merged, state.refitted((s0, s1), inputs, cache.selection_keys, raw, new_camera, w)
    )
    cache.last["refit"] = (s0, s1)
    return merged


def _solve_span(fit: FrameFit, span, moved: np.ndarray) -> None:
    """Fit frames s0..s1-1 again: those whose tracks moved with the preset's LM evaluations,
    the others (only their neighbours or previous frames changed) with REFIT_MAX_NFEV."""
    full, few = fit.config, replace(fit.config, max_nfev=min(fit.config.max_nfev, REFIT_MAX_NFEV))
    s0, s1 = span
    edges = np.flatnonzero(np.diff(np.r_[-1, moved[s0:s1].astype(int), -1]) != 0) + s0
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        fit.config = full if moved[a] else few
        solve_frames(fit, span=(a, b))
    fit.config = full


def _span_weights(window_w: np.ndarray, window, span, blend: int, state) -> np.ndarray:
    """(s1 - s0,) the new fit's weights in the refitted span s0..s1-1: the window's fades, a
    fade out over the span's last ``blend`` frames when it ends inside the window, and a fade
    in over its first ones when the frame before it does not show its fit."""
    (first, end), (s0, s1) = window, span
    n = s1 - s0
    w = np.array(window_w[s0 - first : s1 - first])
    if s1 < end:
        w = np.minimum(w, fade_weights(0, n, n + 1, blend))  # falls over the last frames
    if s0 > first and not state.shown[s0 - 1]:
        w = np.minimum(w, fade_weights(1, n + 1, n + 1, blend))  # rises over the first ones
    return w


def _refit(cache: ResolveCache, tracks: Tracks, state: FitState, s0: int):
    """The FrameFit of the clip seeded with ``state``'s fit, the camera estimate from frame s0
    on, the history's selection; and the known poses."""
    config = cache.config
    sel = cache.history.selection
    weights = sel.weights**config.weight_power if config.use_olng else sel.weights
    nb = WeightedNeighbours(sel.poses, sel.cameras, weights, sel.valid)
    neighbours = WindowedNeighbours.of(nb, len(nb))
    camera = np.array(state.camera)
    camera[s0:] = cache.camera_estimate[s0:]
    known = known_poses_from_tracks(cache.kb, tracks)
    fit = FrameFit.start(cache.kb, tracks, config, _camera(camera), neighbours, known)
    fit.rotations[:] = state.rotations
    fit.positions[:] = state.positions
    return fit, known


def _check(kb, tracks, result, frame, window, blend) -> int:
    """The clip's frame count M after checking the arguments (InputError naming the bad one)."""
    m = tracks.n_frames
    if len(result.rotations) != m:
        raise InputError(
            f"expected a result of the tracks' {m} frames to re-solve, got {len(result.rotations)}"
        )
    if tuple(result.joint_names) != tuple(kb.joint_names):
        raise InputError(
            f"expected a result on the knowledge base's joints {list(kb.joint_names)}, got "
            f"{list(result.joint_names)}"
        )
    checks.bounded_int(frame, "the frame to re-solve around", 0, m - 1)
    checks.bounded_int(window, "the re-solve window (frames)", 1, checks.MAX_FRAMES)
    checks.bounded_int(blend, "the re-solve blend (frames)", 0, checks.MAX_FRAMES)
    return m


def _camera(camera: np.ndarray) -> VideoCamera:
    """The result's per-frame camera (n, 5) as a VideoCamera of copies (the fit refines it)."""
    c = np.array(camera, dtype=np.float64)
    return VideoCamera(c[:, 0].copy(), c[:, 1].copy(), c[:, 2].copy(), c[:, 3:5].copy())


def _world_turn(kb: KnowledgeBase, tracks: Tracks) -> np.ndarray:
    """(4,) the turn about the vertical from the solver's world (camera at azimuth 0) into the
    known poses' world (``known_poses.to_user_world``); identity without known poses."""
    known = known_poses_from_tracks(kb, tracks)
    angle = 0.0 if known is None else np.radians(known.world_azimuth)
    return quat.from_axis_angle(_Z, np.array(angle))


def _seed(fit: FrameFit, result: SolveResult, lo: int, hi: int, span, turn) -> None:
    """The old result's frames lo..hi-1 outside ``span`` into ``fit``, in each frame's view
    (root-relative, the camera's heading taken out of the root), as the solve holds them."""
    az = result.camera[lo:hi, 0]
    rot = np.array(result.rotations[lo:hi])
    rot[:, 0] = quat.multiply(heading_quat(az), quat.multiply(quat.conjugate(turn), rot[:, 0]))
    pos = quat.rotate(heading_quat(az)[:, None, :], result.root_relative[lo:hi])
    outside = np.ones(hi - lo, dtype=bool)
    outside[span[0] : span[1]] = False
    fit.rotations[outside] = rot[outside]
    fit.positions[outside] = pos[outside]


def _merge(kb, tracks, config, result, window, rot_view, new_camera, turn, w) -> SolveResult:
    """The result with frames window[0]..window[1]-1 replaced by the new solve, faded in.

    rot_view (n, J, 4): the new rotations in each frame's view; new_camera (n, 5): its camera;
    w (n,): the new solve's weight in each frame (``fade_weights``).
    The camera is blended (the azimuth the short way round), the rotations slerped from the
    old ones, positions follow by forward kinematics and the root path by the blended camera's
    change of ``root_path.root_path``.
    """
    first, end = window
    camera = np.array(result.camera)
    step = new_camera - camera[first:end]
    step[:, 0] = (step[:, 0] + 180.0) % 360.0 - 180.0
    camera[first:end] += w[:, None] * step
    camera[first:end, 0] %= 360.0
    new = np.array(rot_view)
    new[:, 0] = quat.multiply(heading_quat(-new_camera[:, 0]), new[:, 0])
    old = np.array(result.rotations[first:end])
    old[:, 0] = quat.multiply(quat.conjugate(turn), old[:, 0])  # the solver's world
    local = quat.slerp(old, new, np.broadcast_to(w[:, None], old.shape[:2]))  # old's sign
    tra = np.broadcast_to(np.asarray(kb.offsets), local.shape[:-1] + (3,)).copy()
    tra[:, 0] = 0.0
    rel = forward_kinematics_positions(kb.parents, local, tra)
    unyaw = quat.conjugate(heading_quat(np.degrees(quat.yaw_about_z(local[:, 0]))))
    size, focal = tracks.image_size, config.focal_px
    moved = _path(camera, size, focal) - _path(result.camera, size, focal)
    root = np.array(result.root_trajectory)
    root[first:end] += quat.rotate(turn, moved[first:end])
    rotations = np.array(result.rotations)
    rotations[first:end] = local
    rotations[first:end, 0] = quat.multiply(turn, local[:, 0])
    out = {
        "rotations": rotations,
        "root_relative": np.array(result.root_relative),
        "normalised": np.array(result.normalised),
        "positions": np.array(result.positions),
        "root_trajectory": root,
        "camera": camera,
        "residual_px": np.array(result.residual_px),
    }
    out["root_relative"][first:end] = rel
    out["normalised"][first:end] = quat.rotate(unyaw[:, None, :], rel)
    out["positions"][first:end] = quat.rotate(turn, rel) + root[first:end, None, :]
    merged = replace(result, **out)
    out["residual_px"][first:end] = _residuals(kb, tracks, merged, first, end)
    return merged


def _residuals(kb, tracks: Tracks, result: SolveResult, first: int, end: int) -> np.ndarray:
    """(end - first,) mean pixel distance of each frame's tracked points from the result's
    projected joints; NaN where nothing is tracked."""
    px = result.projected_px(tracks.image_size)[first:end][:, kb.joint_indices(tracks.joint_names)]
    pts = tracks.points[first:end]
    err = np.linalg.norm(px - pts, axis=-1)  # NaN where a point is missing
    seen = np.isfinite(err)
    with np.errstate(invalid="ignore"):
        return np.where(seen.any(axis=1), np.nansum(err, axis=1) / seen.sum(axis=1), np.nan)


def _path(camera: np.ndarray, size, focal) -> np.ndarray:
    """``root_path.root_path`` of a solve's camera array (F, 5)."""
    return root_path(camera[:, 3:5], camera[:, 2], camera[:, 1], size, focal)
