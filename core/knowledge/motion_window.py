"""Motion windows: rerank a frame's retrieved rows by how their clip moves around it.

Five tracked points of one frame (F5: head, wrists, ankles) do not tell a squat's way down from
its way up, nor a figure bending forward from one leaning back seen from the front: many (pose,
camera) rows of the knowledge base project alike, and the kNN and the OLNG keep them all. The
motion around the frame does: a row whose clip, seen by the row's camera, moves its points over
the frames before and after as the tracks move, is a row of the same motion.

Per video frame t each of the P retrieved rows (pose p of a clip, camera c) is scored over a
window of frames t + o, o in ``offsets`` (-w, ..., -s, 0, s, ..., w): the row's clip frames
p + o projected by camera c against the tracks of frames t + o,

    D(p, c) = sum_o || n(x_{t + o}) - n(P_c X_{p + o}) ||^2,

where n centres each frame on its points' centroid (as the 2D features are) and scales the whole
window by the root-mean-square spread of its frame t, so a figure that grows or shrinks in the
image keeps that motion. The knowledge base's poses are stored with their heading removed; where
it keeps the headings (``KnowledgeBase.headings``), each clip frame p + o is first turned about
the vertical by its heading change since frame p, so a turning clip's window turns as the
figure in the video does (without them a window sees every frame facing one way).
The rows of smallest D are kept, best first, with D^(1/2) as their distance. With w = 0 this is
the single-frame distance of the normalised 2D features.

The window looks ahead as well as back, so the solve that uses it is offline (the whole video is
known, as for the two-way OLNG). A track frame t + o outside the clip, or without every point of
frame t's feature set, leaves the window (on both sides alike); a clip frame p + o past the
start or end of the row's clip is that clip's first or last frame. The video solver's choice
of w and s, and the measurement behind it, are in ``presets/solver/pfv.toml``.

The quadruped solve's motion match (``core.quadruped.motion_match``) is the one-sided, online
form of this and shares :func:`window_offsets` and :func:`normalise_windows`.
"""

import numpy as np

from ..body.projection import camera_axes
from ..errors import InputError
from .knowledge_base import KnowledgeBase
from .retrieval import Neighbours


def window_offsets(window: int, step: int, centred: bool = False) -> np.ndarray:
    """(J,) the frame offsets of a window: 0, step, 2 step, ... up to ``window`` (frames back,
    for the one-sided window), or -window ... -step, 0, step ... window (``centred``)."""
    for name, value, low in (("motion window", window, 0), ("motion step", step, 1)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
            raise InputError(f"expected the {name} a whole number >= {low}, got {value!r}")
    ahead = np.arange(0, int(window) + 1, int(step), dtype=np.int64)
    return np.r_[-ahead[:0:-1], ahead] if centred else ahead


def normalise_windows(points: np.ndarray, ref: int = 0) -> np.ndarray:
    """Windows of 2D points, (..., J, n, 2), each frame centred on its centroid and the whole
    window divided by the root-mean-square spread of its frame ``ref``."""
    centred = points - points.mean(axis=-2, keepdims=True)
    sq = np.sum(centred[..., ref : ref + 1, :, :] ** 2, axis=-1)
    spread = np.sqrt(np.mean(sq, axis=-1))
    return centred / np.maximum(spread, 1e-9)[..., None, None]


def motion_weights(distances: np.ndarray) -> np.ndarray:
    """(M, K) weights of reranked rows, exp(-(D / median D)^2) per frame: 1 for the best match,
    about 0.37 at the frame's median distance; 0 where the distance is infinite."""
    d = np.asarray(distances, dtype=np.float64)
    finite = np.isfinite(d)
    some = finite.any(axis=1)
    med = np.ones(len(d))
    med[some] = np.nanmedian(np.where(finite[some], d[some], np.nan), axis=1)
    w = np.exp(-((np.where(finite, d, 0.0) / np.maximum(med, 1e-12)[:, None]) ** 2))
    return np.where(finite, w, 0.0)


def _check(nb: Neighbours, points: np.ndarray, start: int, keep: int) -> None:
    m = len(points)
    if not (0 <= start and start + len(nb) <= m):
        raise InputError(
            f"expected the neighbours' frames {start}..{start + len(nb) - 1} within the "
            f"tracks' 0..{m - 1}, got them outside"
        )
    k = nb.poses.shape[1]
    if isinstance(keep, bool) or not isinstance(keep, (int, np.integer)) or not 1 <= keep <= k:
        raise InputError(f"expected rows kept between 1 and {k}, got {keep!r}")


def motion_rerank(
    kb: KnowledgeBase,
    points: np.ndarray,
    joint_names: tuple[str, ...],
    nb: Neighbours,
    keep: int,
    window: int,
    step: int,
    start: int = 0,
) -> Neighbours:
    """The ``keep`` of each frame's retrieved rows whose motion best fits the tracks'.

    Parameters
    ----------
    kb : the knowledge base the rows are of.
    points : (M, n_joints, 2) the whole clip's tracks, image (right, up), NaN where missing.
    joint_names : the n_joints names of ``points``' second axis.
    nb : the kNN answer for frames ``start`` ... ``start + len(nb) - 1`` of the clip, (F, P);
        each frame is compared on the joints of the feature set it was retrieved with.
    keep : rows kept per frame, 1 <= keep <= P.
    window, step : the centred window's reach and spacing in frames (``window_offsets``).
    start : the clip frame of ``nb``'s first row (a streamed window's first frame).

    Returns
    -------
    Neighbours (F, keep), best first, ``distances`` D^(1/2) of the module docstring; invalid
    frames stay invalid (-1, inf).
    """
    pts = np.asarray(points, dtype=np.float64)
    _check(nb, pts, start, keep)
    offsets = window_offsets(window, step, centred=True)
    m, f = len(pts), len(nb)
    column = {name: i for i, name in enumerate(joint_names)}
    first = np.arange(kb.n_poses) - np.asarray(kb.frame_of_pose, dtype=np.int64)
    length = np.array([c["n_frames"] for c in kb.clips], dtype=np.int64)
    last = first + length[np.asarray(kb.clip_of_pose)] - 1
    axes = camera_axes(kb.cameras[:, 0], kb.cameras[:, 1]).astype(np.float32)  # (C, 2, 3)
    marks: dict[str, np.ndarray] = {}
    rows = np.full((f, keep), -1, dtype=np.int64)
    dist = np.full((f, keep), np.inf)
    for i in np.flatnonzero(nb.valid):
        name = str(nb.feature_set[i])
        joints = kb.feature_joints[name]
        if name not in marks:  # (N, n, 3) the set's joints of every pose
            marks[name] = np.asarray(kb.positions[:, kb.joint_indices(joints)], dtype=np.float32)
        t = start + int(i)
        cols = [column[j] for j in joints]
        frames = t + offsets
        inside = (frames >= 0) & (frames < m)
        seen = np.zeros(len(offsets), dtype=bool)
        seen[inside] = np.isfinite(pts[frames[inside]][:, cols]).all(axis=(1, 2))
        used = offsets[seen]
        ref = int(np.flatnonzero(used == 0)[0])
        target = normalise_windows(pts[t + used][:, cols], ref).astype(np.float32)  # (J, n, 2)
        p, c = nb.poses[i], nb.cameras[i]
        clip_frames = np.clip(p[:, None] + used[None], first[p][:, None], last[p][:, None])
        window = marks[name][clip_frames]
        if kb.headings is not None:
            window = _turned(window, kb.headings, clip_frames, p)
        d = _window_distances(window, axes[c], target, ref)
        best = np.argpartition(d, keep - 1)[:keep] if keep < len(d) else np.arange(len(d))
        best = best[np.argsort(d[best], kind="stable")]
        rows[i], dist[i] = nb.rows[i, best], np.sqrt(d[best])
    n_cameras = kb.n_cameras
    valid = np.asarray(nb.valid, dtype=bool)
    return Neighbours(
        rows=rows,
        poses=np.where(valid[:, None], rows // n_cameras, -1),
        cameras=np.where(valid[:, None], rows % n_cameras, -1),
        distances=dist,
        feature_set=nb.feature_set,
        valid=valid,
    )


def _turned(
    marks: np.ndarray, headings: np.ndarray, clip_frames: np.ndarray, poses: np.ndarray
) -> np.ndarray:
    """(P, J, n, 3) float32 the window's clip frames ``marks`` turned about Z by their heading
    change since their row's pose: headings (N,) radians, clip_frames (P, J) and poses (P,)
    pose indices."""
    h = np.asarray(headings, dtype=np.float32)
    turn = h[clip_frames] - h[poses][:, None]  # (P, J)
    cos, sin = np.cos(turn)[..., None], np.sin(turn)[..., None]
    x, y = marks[..., 0], marks[..., 1]
    return np.stack([cos * x - sin * y, sin * x + cos * y, marks[..., 2]], axis=-1)


def _window_distances(
    marks: np.ndarray, axes: np.ndarray, target: np.ndarray, ref: int
) -> np.ndarray:
    """(P,) squared distances D of P rows' windows to the normalised target window.

    marks : (P, J, n, 3) float32 the rows' clip frames' joints; axes : (P, 2, 3) float32 each
    row's camera's image axes; target : (J, n, 2) float32 ``normalise_windows`` of the tracks.
    The projection and ``normalise_windows`` written out per image axis: a batched product of
    3 x 2 matrices is several times slower in numpy.
    """
    x, y, z = marks[..., 0], marks[..., 1], marks[..., 2]
    parts = []
    for d in range(2):
        a = axes[:, d]
        u = x * a[:, 0, None, None] + y * a[:, 1, None, None] + z * a[:, 2, None, None]
        parts.append(u - u.mean(axis=-1, keepdims=True))  # (P, J, n) centred per frame
    spread = np.sqrt(np.mean(parts[0][:, ref] ** 2 + parts[1][:, ref] ** 2, axis=-1))
    inv = (1.0 / np.maximum(spread, 1e-9))[:, None, None]
    return sum(
        np.sum((u * inv - target[None, ..., d]) ** 2, axis=(1, 2)) for d, u in enumerate(parts)
    )
