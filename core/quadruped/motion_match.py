"""Motion matching of retrieved neighbours: rerank them by how their clip's past fits the track's.

The five feature markers of one frame (F5: head and paws) do not tell a sitting dog from a
standing one seen from the front, nor a walk from a trot at mid-stride: many (pose, camera) rows
of the knowledge base project alike. Their recent past does not: the seed's own observation that
velocities and accelerations (F5v, F5a) separate gaits where positions do not (ch. 8.5.1.2), and
a dog that sat down a second ago has a different history from one that has stood still.

Per video frame t, each of the P rows retrieved on F5 (pose p of a clip, camera c) is scored by a
short window of the past: the markers of clip frames p, p - s, ..., p - w projected by camera c
against the tracks of frames t, t - s, ..., t - w,

    D(p, c) = sum_j || n(x_{t - j}) - n(P_c X_{p - j}) ||^2,    j = 0, s, ..., w,

where n centres each frame on its markers' centroid (as the 2D features are) and scales the
whole window by the root-mean-square spread of its current frame, so that a pose that grows or
shrinks in the image over the window, or moves, keeps that motion. The k rows of smallest D are
kept, D^(1/2) their distances. With w = 0 this is the single-frame distance of the normalised 2D
features. It is online: frame t reads frames up to t only.

Where the window reaches past the start of the track (or of its run of complete frames after a
gap), the run's first frame stands in for the frames before it, on both sides alike (track frame
t - j and clip frame p - j move back by the same amount); where it reaches past the start of a
candidate's clip, the clip's first frame stands in for the frames before it.

The window (w = 20 frames, s = 5, a pool of P = 1,024 rows reranked to K = 256) was chosen on
validation clips held out of the knowledge base and of the benchmark's test clips (the head and
paws tracked, better than the naive baseline overall by 9 % without, 27-28 % with; the table in
``benchmarks/QUADRUPED_RESULTS.md``).
"""

import numpy as np

from ..body.projection import camera_axes
from ..errors import InputError
from ..knowledge.motion_window import normalise_windows, window_offsets
from .knowledge_base import QuadrupedKB

__all__ = ["motion_rerank", "normalise_windows", "run_starts", "window_offsets"]

MOTION_WINDOW = 20  # w, frames back (30 fps: 0.67 s)
MOTION_STEP = 5  # s, frames between the window's samples


def run_starts(valid: np.ndarray) -> np.ndarray:
    """(M,) for every frame the first frame of its run of valid frames (itself if invalid)."""
    valid = np.asarray(valid, dtype=bool)
    t = np.arange(len(valid))
    breaks = np.r_[True, ~valid[:-1] | ~valid[1:]] if len(valid) else np.zeros(0, dtype=bool)
    return np.maximum.accumulate(np.where(breaks, t, 0)) if len(valid) else t


def motion_rerank(
    kb: QuadrupedKB,
    points: np.ndarray,
    marker_index: np.ndarray,
    poses: np.ndarray,
    cameras: np.ndarray,
    valid: np.ndarray,
    k: int,
    window: int = MOTION_WINDOW,
    step: int = MOTION_STEP,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The k of each frame's retrieved rows whose recent past best fits the tracks'.

    Parameters
    ----------
    kb : the knowledge base.
    points : (M, n, 2) tracks of the markers ``marker_index`` (n,) of the marker set, image
        (right, up) coordinates, NaN where missing; the markers seen in every frame of a
        frame's window are compared.
    poses, cameras : (M, P) retrieved pose and camera indices (-1 in invalid frames).
    valid : (M,) frames with retrieved rows; the others are left empty.
    k : rows kept per frame, 1 <= k <= P.
    window, step : the window's length and spacing in frames (``window_offsets``).

    Returns
    -------
    poses, cameras : (M, k) int64, best first; distances : (M, k) float64, D^(1/2) of the
    module docstring (-1, -1, inf in invalid frames).
    """
    offsets = window_offsets(window, step)
    poses = np.asarray(poses, dtype=np.int64)
    cameras = np.asarray(cameras, dtype=np.int64)
    pts = np.asarray(points, dtype=np.float64)
    m = len(pts)
    if poses.shape != cameras.shape or poses.ndim != 2 or len(poses) != m:
        raise InputError(
            f"expected poses and cameras of shape ({m}, P), got {poses.shape} and {cameras.shape}"
        )
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 1 <= k <= poses.shape[1]:
        raise InputError(f"expected k between 1 and {poses.shape[1]}, got {k!r}")
    valid = np.asarray(valid, dtype=bool)
    marks = np.asarray(kb.positions[:, np.asarray(marker_index)], dtype=np.float64)  # (N, n, 3)
    first = np.arange(kb.n_poses) - np.asarray(kb.frame_of_pose, dtype=np.int64)
    all_axes = camera_axes(kb.cameras[:, 0], kb.cameras[:, 1])  # (C, 2, 3)
    back = np.minimum(offsets[None], (np.arange(m) - run_starts(valid))[:, None])  # (M, J)
    out_p = np.full((m, k), -1, dtype=np.int64)
    out_c = np.full((m, k), -1, dtype=np.int64)
    out_d = np.full((m, k), np.inf)
    for t in np.flatnonzero(valid):
        track = pts[t - back[t]]  # (J, n, 2)
        seen = np.isfinite(track).all(axis=(0, 2))
        target = normalise_windows(track[:, seen])
        p = poses[t]
        frames = np.maximum(p[:, None] - back[t][None], first[p][:, None])  # (P, J)
        proj = np.einsum("pjnx,pdx->pjnd", marks[frames][:, :, seen], all_axes[cameras[t]])
        d = np.sum((normalise_windows(proj) - target) ** 2, axis=(1, 2, 3))
        best = np.argpartition(d, k - 1)[:k] if k < len(d) else np.arange(len(d))
        best = best[np.argsort(d[best], kind="stable")]
        out_p[t], out_c[t], out_d[t] = p[best], cameras[t, best], np.sqrt(d[best])
    return out_p, out_c, out_d
