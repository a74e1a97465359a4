"""Camera estimate for the video solver (seed ch. 4.3.2 and 5.3): scaled orthographic
(:func:`estimate_camera`).

The view direction comes from the virtual cameras that retrieved the neighbours: each neighbour
votes for its camera (weighted by its OLNG weight), the strongest peaks of the azimuth histogram
are candidates, temporal coherence picks among them, and a Gaussian low-pass smooths the result
(circularly for azimuth). A static camera has one elevation: the vote over the whole clip.
Scale (pixels per metre) and the image position of the root come from the tracks against the
neighbours' projected feature joints, smoothed over time. No calibration is needed; a known
scale or view can be given and then wins.
"""

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.optimize import least_squares

from ..body.projection import camera_axes
from ..errors import InputError
from ..formats.tracks import Tracks
from ..knowledge.knowledge_base import KnowledgeBase
from .config import SolverConfig
from .neighbours import WeightedNeighbours, aligned_positions
from .windows import WindowedNeighbours


@dataclass(frozen=True, eq=False)
class VideoCamera:
    """Per-frame scaled orthographic camera.

    azimuth, elevation: (n_frames,) degrees (core.projection conventions); scale: (n_frames,)
    pixels per metre; root_px: (n_frames, 2) image (right, up) position of the root, pixels.
    """

    azimuth: np.ndarray
    elevation: np.ndarray
    scale: np.ndarray
    root_px: np.ndarray

    def axes(self) -> np.ndarray:
        """(n_frames, 2, 3) image right/up axes."""
        return camera_axes(self.azimuth, self.elevation)

    def as_array(self) -> np.ndarray:
        """(n_frames, 5): azimuth, elevation, scale, root x, root y."""
        return np.column_stack([self.azimuth, self.elevation, self.scale, self.root_px])


def _circular_smooth_deg(angles: np.ndarray, sigma: float) -> np.ndarray:
    rad = np.radians(angles)
    c = gaussian_filter1d(np.cos(rad), sigma, mode="nearest")
    s = gaussian_filter1d(np.sin(rad), sigma, mode="nearest")
    return np.degrees(np.arctan2(s, c)) % 360.0


def _wrap180(d: np.ndarray) -> np.ndarray:
    return (np.asarray(d) + 180.0) % 360.0 - 180.0


def vote_views(
    cameras_deg: np.ndarray,
    neighbour_cameras: np.ndarray,
    weights: np.ndarray,
    valid: np.ndarray,
    n_peaks: int = 3,
    sigma_frames: float = 2.0,
    static_elevation: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """View direction per frame from the neighbours' virtual cameras.

    Parameters
    ----------
    cameras_deg : (C, 2) the knowledge base's camera grid (azimuth, elevation).
    neighbour_cameras : (M, K) camera index of each neighbour (-1 where invalid).
    weights : (M, K) neighbour weights (OLNG weights, or ones for plain kNN).
    valid : (M,) frames that have neighbours; others are interpolated.

    Returns
    -------
    azimuth, elevation : (M,) degrees.
    """
    votes = ViewVotes(cameras_deg, n_peaks)
    votes.add(neighbour_cameras, weights, valid)
    return votes.views(sigma_frames, static_elevation)


class ViewVotes:
    """The neighbours' votes for the view, taken a window of frames at a time (:meth:`add`, in
    order), and the per-frame view they give (:meth:`views`): the strongest peaks of each
    frame's azimuth histogram are candidates, temporal coherence with the last two choices picks
    one; the elevation is the peak of the clip's votes (a static camera) or smoothed per frame.
    Per frame only the chosen azimuth, the elevation votes (one per grid elevation) and their
    mean are kept."""

    def __init__(self, cameras_deg: np.ndarray, n_peaks: int = 3) -> None:
        self.cameras_deg, self.n_peaks = np.asarray(cameras_deg), n_peaks
        self.el_grid = np.unique(self.cameras_deg[:, 1])
        self._azimuth, self._elevation, self._valid, self._el_votes = [], [], [], []
        self._prev: list[float] = []

    def add(self, neighbour_cameras: np.ndarray, weights: np.ndarray, valid: np.ndarray) -> None:
        """The next frames' votes: neighbour_cameras, weights (n, K), valid (n,)."""
        az_grid, el_grid, az_hist, el_hist = _view_votes(
            self.cameras_deg, neighbour_cameras, weights
        )
        # Spread each vote to the neighbouring bins a little so peaks between bins are found.
        az_soft = az_hist + 0.5 * (np.roll(az_hist, 1, axis=1) + np.roll(az_hist, -1, axis=1))
        azimuth = np.full(len(neighbour_cameras), np.nan)
        for t in np.flatnonzero(valid):
            order = np.argsort(-az_soft[t])[: self.n_peaks]
            cand = az_grid[order]
            score = az_soft[t, order] / max(az_soft[t, order[0]], 1e-12)
            if self._prev:
                # Temporal coherence: candidates close to the last choices are preferred.
                prev = np.radians(self._prev)
                ref = np.degrees(np.arctan2(np.mean(np.sin(prev)), np.mean(np.cos(prev))))
                score = score * np.exp(-((_wrap180(cand - ref) / 30.0) ** 2))
            azimuth[t] = _refine_peak(az_grid, az_soft[t], order[int(np.argmax(score))])
            self._prev = (self._prev + [azimuth[t]])[-2:]
        self._azimuth.append(azimuth)
        self._valid.append(np.asarray(valid, dtype=bool))
        self._el_votes.append(el_hist[valid])  # (n valid, E): summed once, in views()
        with np.errstate(invalid="ignore", divide="ignore"):
            el = (el_hist * el_grid).sum(1) / np.maximum(el_hist.sum(1), 1e-12)
        self._elevation.append(np.where(valid, el, np.nan))

    def views(self, sigma_frames: float = 2.0, static_elevation: bool = True):
        """Azimuth and elevation (M,) degrees of every frame added; gaps interpolated."""
        valid = np.concatenate(self._valid)
        if not np.any(valid):
            raise InputError("expected at least one frame with retrieved neighbours, got none")
        azimuth = _fill_gaps_circular(np.concatenate(self._azimuth))
        azimuth = _circular_smooth_deg(_unwrap_deg(azimuth), sigma_frames)
        azimuth = np.where(azimuth >= 360.0, azimuth - 360.0, azimuth)
        if static_elevation:
            # The peak of the clip's elevation votes, refined between bins (a weighted mean
            # would be pulled towards the middle of the grid by the spread of the votes).
            total = np.concatenate(self._el_votes).sum(axis=0)
            elevation = np.full(len(valid), _refine_peak_linear(self.el_grid, total))
        else:
            el = np.concatenate(self._elevation)
            elevation = gaussian_filter1d(_fill_gaps_linear(el), sigma_frames, mode="nearest")
        return azimuth, elevation


def _view_votes(cameras_deg: np.ndarray, neighbour_cameras: np.ndarray, weights: np.ndarray):
    """The grid's distinct azimuths (A,) and elevations (E,), and per frame the neighbours'
    weighted votes for them, (M, A) and (M, E); a neighbour of camera -1 does not vote."""
    m = len(neighbour_cameras)
    az_grid = np.unique(cameras_deg[:, 0])
    el_grid = np.unique(cameras_deg[:, 1])
    az_of = np.searchsorted(az_grid, cameras_deg[:, 0])
    el_of = np.searchsorted(el_grid, cameras_deg[:, 1])
    w = np.where(neighbour_cameras >= 0, weights, 0.0) + 1e-9 * (neighbour_cameras >= 0)
    cams = np.maximum(neighbour_cameras, 0)
    az_hist = np.zeros((m, len(az_grid)))
    el_hist = np.zeros((m, len(el_grid)))
    rows = np.repeat(np.arange(m), cams.shape[1])
    np.add.at(az_hist, (rows, az_of[cams].ravel()), w.ravel())
    np.add.at(el_hist, (rows, el_of[cams].ravel()), w.ravel())
    return az_grid, el_grid, az_hist, el_hist


def _refine_peak(grid: np.ndarray, hist: np.ndarray, i: int) -> float:
    """Sub-bin peak position by a parabola through the bin and its circular neighbours."""
    n = len(grid)
    if n < 3:
        return float(grid[i])
    a, b, c = hist[(i - 1) % n], hist[i], hist[(i + 1) % n]
    denom = a - 2 * b + c
    off = 0.0 if abs(denom) < 1e-12 else float(np.clip(0.5 * (a - c) / denom, -0.5, 0.5))
    step = (grid[1] - grid[0]) if n > 1 else 0.0
    return float((grid[i] + off * step) % 360.0)


def _refine_peak_linear(grid: np.ndarray, hist: np.ndarray) -> float:
    """Sub-bin peak of a histogram over a non-circular grid: the vote-weighted centre of the
    peak bin and its neighbours (at the grid's ends, of the bins that exist)."""
    i = int(np.argmax(hist))
    lo, hi = max(i - 1, 0), min(i + 2, len(grid))
    w = hist[lo:hi]
    return float(np.sum(w * grid[lo:hi]) / max(w.sum(), 1e-12))


def _unwrap_deg(a: np.ndarray) -> np.ndarray:
    return np.degrees(np.unwrap(np.radians(a)))


def _fill_gaps_linear(x: np.ndarray) -> np.ndarray:
    """Linear interpolation over NaN (nearest value at the ends), shape kept."""
    x = np.array(x, dtype=np.float64)
    ok = np.isfinite(x)
    if not ok.any():
        raise InputError("expected at least one finite value to interpolate, got none")
    idx = np.arange(len(x))
    x[~ok] = np.interp(idx[~ok], idx[ok], x[ok])
    return x


def _fill_gaps_circular(a: np.ndarray) -> np.ndarray:
    ok = np.isfinite(a)
    u = _unwrap_deg(a[ok])
    out = np.empty_like(a)
    idx = np.arange(len(a))
    out[:] = np.interp(idx, idx[ok], u)
    return out % 360.0


def fit_scale_and_root(
    points_up: np.ndarray,
    model_points: np.ndarray,
    azimuth: np.ndarray,
    elevation: np.ndarray,
    sigma_frames: float = 4.0,
    scale: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Scale (pixels per metre) and root image position per frame.

    Parameters
    ----------
    points_up : (M, n, 2) tracked feature joints, image (right, up) pixels, NaN if missing.
    model_points : (M, n, 3) the same joints of the neighbours' weighted mean pose (root-relative
        metres, in the frame the camera angles refer to).
    azimuth, elevation : (M,) degrees.
    scale : a known scale (pixels per metre) to use instead of the estimate.

    Returns
    -------
    scale : (M,), root_px : (M, 2).
    """
    axes = camera_axes(azimuth, elevation)  # (M, 2, 3)
    proj = np.einsum("mnk,mdk->mnd", model_points, axes)  # (M, n, 2) metres
    ok = np.all(np.isfinite(points_up), axis=-1)
    s = np.full(len(points_up), np.nan)
    root = np.full((len(points_up), 2), np.nan)
    for t in range(len(points_up)):
        k = ok[t]
        if k.sum() < 2:
            continue
        x, p = points_up[t, k], proj[t, k]
        xc, pc = x - x.mean(0), p - p.mean(0)
        denom = np.sum(pc * pc)
        if denom < 1e-12:
            continue
        s[t] = scale if scale else max(np.sum(xc * pc) / denom, 1e-6)
    if np.all(np.isnan(s)):
        raise InputError("expected at least one frame with two or more tracked points, got none")
    s = gaussian_filter1d(_fill_gaps_linear(s), sigma_frames, mode="nearest")
    for t in range(len(points_up)):
        k = ok[t]
        if k.any():
            root[t] = np.mean(points_up[t, k] - s[t] * proj[t, k], axis=0)
    root[:, 0] = _fill_gaps_linear(root[:, 0])
    root[:, 1] = _fill_gaps_linear(root[:, 1])
    return s, root


def estimate_camera(
    kb: KnowledgeBase,
    tracks: Tracks,
    neighbours: "WeightedNeighbours | WindowedNeighbours",
    config: SolverConfig,
) -> VideoCamera:
    """The camera of a video: view direction by the neighbours' votes (:class:`ViewVotes`), then
    scale and root image position from the tracks against the neighbours' weighted mean pose
    (:func:`fit_scale_and_root`); frames without neighbours keep the last mean pose.

    neighbours: a WeightedNeighbours (M, K) or a ``windows.WindowedNeighbours``, read a window
    at a time (twice: the votes, then the mean poses in the voted view).
    """
    if not set(tracks.joint_names) <= set(kb.joint_names):
        raise InputError(f"expected canonical joint names, got {list(tracks.joint_names)}")
    windows = neighbours.windows if hasattr(neighbours, "windows") else lambda: [(0, neighbours)]
    votes = ViewVotes(kb.cameras)
    for _, nb in windows():
        votes.add(nb.cameras, nb.weights, nb.valid)
    az, el = votes.views(sigma_frames=config.camera_sigma)
    fidx = kb.joint_indices(tracks.joint_names)
    model = np.zeros((len(az), len(fidx), 3))
    last = None
    for a, nb in windows():
        for i in range(len(nb)):
            t = a + i
            if nb.valid[i]:
                pos = aligned_positions(kb, nb.poses[i], nb.cameras[i], az[t])
                w = nb.weights[i] + 1e-6
                model[t] = np.einsum("k,kjd->jd", w / w.sum(), pos[:, fidx])
                last = model[t]
            elif last is not None:
                model[t] = last
    first = int(np.flatnonzero(neighbours.valid)[0])
    model[:first] = model[first]
    scale, root = fit_scale_and_root(tracks.image_up(), model, az, el, scale=config.scale)
    return VideoCamera(az, el, scale, root)


def fit_orthographic_view(
    points_3d: np.ndarray, points_up: np.ndarray
) -> tuple[float, float, float, np.ndarray]:
    """The scaled orthographic camera that sees known 3D points where they were tracked.

    Solves x = s * camera_axes(azimuth, elevation) @ X + b in the least-squares sense: a grid
    search over the view, then a bounded least-squares refinement of (azimuth, elevation, log s)
    with b in closed form. The camera is upright (no roll), as everywhere in the solver.

    Parameters
    ----------
    points_3d : (n, 3) metres, Z up, n >= 3 not all on one line.
    points_up : (n, 2) the same points in the image, (right, up) pixels.

    Returns
    -------
    azimuth, elevation : degrees (azimuth in [0, 360), elevation in [-90, 90]).
    scale : pixels per metre.
    offset : (2,) b, the image position of the 3D origin, pixels.
    """
    x3 = np.asarray(points_3d, dtype=np.float64)
    x2 = np.asarray(points_up, dtype=np.float64)
    if x3.ndim != 2 or x3.shape[1] != 3 or x2.shape != (len(x3), 2):
        raise InputError(
            f"expected points_3d (n, 3) and points_up (n, 2), got {x3.shape} and {x2.shape}"
        )
    if not (np.isfinite(x3).all() and np.isfinite(x2).all()):
        raise InputError("expected finite points for the camera fit, got NaN/inf")
    c3, c2 = x3 - x3.mean(axis=0), x2 - x2.mean(axis=0)
    sv = np.linalg.svd(c3, compute_uv=False) if len(x3) >= 3 else np.zeros(1)
    if len(x3) < 3 or sv[1] < 1e-3 * max(sv[0], 1e-12):
        raise InputError(
            f"expected at least 3 tracked points not on one line for the camera fit, got {len(x3)}"
            + (" on a line" if len(x3) >= 3 else "")
        )

    def residual(v: np.ndarray) -> np.ndarray:
        p = c3 @ camera_axes(v[0], v[1]).T
        return (c2 - np.exp(v[2]) * p).ravel()

    best = None
    for az in np.arange(0.0, 360.0, 15.0):
        for el in np.arange(-90.0, 90.1, 15.0):
            p = c3 @ camera_axes(az, el).T
            s = max(np.sum(c2 * p) / max(np.sum(p * p), 1e-12), 1e-9)
            cost = np.sum((c2 - s * p) ** 2)
            if best is None or cost < best[0]:
                best = (cost, np.array([az, el, np.log(s)]))
    lo, hi = [-np.inf, -90.0, -np.inf], [np.inf, 90.0, np.inf]  # an upright camera
    v = least_squares(residual, np.clip(best[1], lo, hi), bounds=(lo, hi)).x
    az, el = float(v[0]), float(v[1])
    scale = float(np.exp(v[2]))
    offset = x2.mean(axis=0) - scale * camera_axes(az, el) @ x3.mean(axis=0)
    return az % 360.0, el, scale, offset
