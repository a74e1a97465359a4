"""The knowledge-base neighbours a solve fits: found per frame, and turned to a view.

A video solve retrieves for every frame its K nearest (pose, camera) rows (kNN over the
frame's largest complete feature set) and, for ch. 5, keeps the K_hat best OLNG nodes with
their eq. 5.5 weights (:func:`retrieve`). The result, one :class:`WeightedNeighbours`, is what
the camera estimate and the frame-by-frame fit read. A neighbour pose was seen by its virtual
camera; :func:`aligned_rotations` and :func:`aligned_positions` turn it about the vertical so
that it is seen by the estimated camera instead. :func:`retriever_for` keeps one kd-tree
retriever per knowledge base and feature set for the process (the video and image solvers
share it).
"""

import os
from dataclasses import dataclass, fields, replace

import numpy as np

from ..body import quaternion as quat
from ..errors import InputError
from ..formats.tracks import Tracks
from ..knowledge.knowledge_base import KnowledgeBase
from ..knowledge.motion_window import motion_rerank, motion_weights
from ..knowledge.retrieval import Neighbours, Retriever, cached_retriever, query_tracks
from ..knowledge.selection import select_neighbours
from ..parallel import usable_cores
from .config import SolverConfig
from .local_model import align_hemisphere

_Z = np.array([0.0, 0.0, 1.0])
_QUERY_CHUNK = 256  # frames per kNN batch between progress reports
# five joint sets per robust image solve (ch. 7.4), or F14 and the ten sets without limbs of
# the limb-outlier solve (``limb_outliers.LIMB_SETS``), and one more
_RETRIEVERS_KEPT = 12


@dataclass(frozen=True, eq=False)
class WeightedNeighbours:
    """The neighbours a video solve fits: K knowledge-base poses per frame of M, best first.

    Not the kNN answer (``retrieval.Neighbours``: rows and distances) nor the OLNG's
    (``olng.Selection``: path costs), but what both end in for the solver.

    Attributes
    ----------
    poses : (M, K) int knowledge-base pose indices; anything (e.g. -1) in invalid frames.
    cameras : (M, K) int indices into ``kb.cameras``: the view each pose was retrieved under.
    weights : (M, K) float64 >= 0: eq. 5.5's OLNG weights (to ``config.weight_power``), or ones
        for plain kNN.
    valid : (M,) bool, frames that have neighbours; the solver bridges the others.
    """

    poses: np.ndarray
    cameras: np.ndarray
    weights: np.ndarray
    valid: np.ndarray

    def __len__(self) -> int:
        return len(self.poses)


def heading_quat(degrees: np.ndarray) -> np.ndarray:
    """(..., 4) turns about the vertical (+Z) by ``degrees`` (...,)."""
    return quat.from_axis_angle(_Z, np.radians(degrees))


def aligned_positions(
    kb: KnowledgeBase, poses: np.ndarray, cameras: np.ndarray, azimuth: float
) -> np.ndarray:
    """Neighbour positions (K, J, 3) of poses and cameras (K,) turned to camera ``azimuth``."""
    pos = np.asarray(kb.positions[poses], dtype=np.float64)
    turn = heading_quat(azimuth - kb.cameras[cameras, 0])  # (K, 4)
    return quat.rotate(turn[:, None, :], pos)


def aligned_rotations(
    kb: KnowledgeBase, poses: np.ndarray, cameras: np.ndarray, azimuth: float
) -> np.ndarray:
    """Neighbour local rotations (K, J, 4) of poses and cameras (K,) turned to ``azimuth``."""
    rot = np.asarray(kb.rotations[poses], dtype=np.float64)
    turn = heading_quat(azimuth - kb.cameras[cameras, 0])  # (K, 4)
    rot[:, 0] = quat.multiply(turn, rot[:, 0])
    return rot


def aligned_neighbours(
    kb: KnowledgeBase, poses: np.ndarray, cameras: np.ndarray, azimuth: float
) -> tuple[np.ndarray, np.ndarray]:
    """Neighbour rotations (K, J, 4) and positions (K, J, 3) turned to camera ``azimuth``."""
    return (
        aligned_rotations(kb, poses, cameras, azimuth),
        aligned_positions(kb, poses, cameras, azimuth),
    )


def neighbour_mean(kb: KnowledgeBase, poses: np.ndarray, cameras: np.ndarray) -> np.ndarray:
    """The unweighted mean pose of each frame's neighbours: the naive baseline of a solve.

    Each neighbour is turned about the vertical like the solve's neighbours
    (:func:`aligned_positions`), to the circular mean of the frame's neighbour camera azimuths,
    so the poses are averaged in one view and the mean keeps a heading near zero (the
    normalised frame of the truth).

    Parameters
    ----------
    poses, cameras : (M, K) knowledge-base pose and camera indices (all valid).

    Returns
    -------
    (M, J, 3) float64 mean positions, metres.
    """
    poses, cameras = np.asarray(poses), np.asarray(cameras)
    if poses.ndim != 2 or cameras.shape != poses.shape or poses.shape[1] == 0:
        raise InputError(
            f"expected poses and cameras of one shape (n_frames, K), got {poses.shape} and "
            f"{cameras.shape}"
        )
    az = np.radians(kb.cameras[cameras, 0])  # (M, K)
    centre = np.degrees(np.arctan2(np.sin(az).mean(axis=1), np.cos(az).mean(axis=1)))
    out = np.empty((len(poses),) + tuple(kb.positions.shape[1:]))
    for t in range(len(poses)):  # one frame at a time: K x J x 3 float64 stays small
        out[t] = aligned_positions(kb, poses[t], cameras[t], centre[t]).mean(axis=0)
    return out


def neighbour_accelerations(
    kb: KnowledgeBase,
    poses: np.ndarray,
    cameras: np.ndarray,
    azimuth: float,
    reference: np.ndarray,
) -> np.ndarray:
    """Second differences (K, 4J) of the neighbours' own motion in their clips, their rotations
    aligned to ``reference`` (J, 4); zero where a clip has no two earlier frames."""
    clip, frame = kb.clip_of_pose[poses], kb.frame_of_pose[poses]
    ok = frame >= 2
    p1, p2 = np.where(ok, poses - 1, poses), np.where(ok, poses - 2, poses)
    q = aligned_rotations(
        kb, np.concatenate([poses, p1, p2]), np.tile(cameras, 3), azimuth
    )  # one gather for the three frames
    q0, q1, q2 = align_hemisphere(q, reference).reshape(3, len(poses), *q.shape[1:])
    acc = (q0 - 2 * q1 + q2).reshape(len(poses), -1)
    acc[~ok | (kb.clip_of_pose[p2] != clip)] = 0.0
    return acc


def advanced_poses(kb: KnowledgeBase, poses: np.ndarray, steps: int) -> np.ndarray:
    """Pose indices ``steps`` frames later in their own clips (clamped to the clip's end)."""
    clip = kb.clip_of_pose[poses]
    last = np.array([c["first_pose"] + c["n_frames"] - 1 for c in kb.clips])[clip]
    return np.minimum(poses + steps, last)


_RETRIEVERS: dict[tuple[int, str], tuple[KnowledgeBase, Retriever]] = {}


def retriever_for(kb: KnowledgeBase, feature_set: str) -> Retriever:
    """The kd-tree retriever of a feature set, built once per process; for a knowledge base
    loaded from a folder the tree is also kept there (``retrieval.cached_retriever``) so the
    next process loads it instead of rebuilding. Its queries (all frames of a clip at once, before
    the frame-by-frame solve) use every core this process may run on."""
    hit = _RETRIEVERS.get((id(kb), feature_set))
    if hit is not None and hit[0] is kb:
        return hit[1]
    folder = kb.meta.get("folder")
    workers = usable_cores()
    if folder and os.access(folder, os.W_OK):
        r = cached_retriever(kb, folder, feature_set, workers=workers)
    else:
        r = Retriever(kb, feature_set, workers=workers)
    use_retriever(kb, r)
    return r


def use_retriever(kb: KnowledgeBase, retriever: Retriever) -> None:
    """Make :func:`retriever_for` answer ``retriever`` for ``kb`` and its feature set (e.g. a
    benchmark's tree of another leaf size); the process keeps the last few."""
    key = (id(kb), retriever.feature_set)
    _RETRIEVERS.pop(key, None)
    if len(_RETRIEVERS) >= _RETRIEVERS_KEPT:
        _RETRIEVERS.pop(next(iter(_RETRIEVERS)))
    _RETRIEVERS[key] = (kb, retriever)


def check_tracks(kb: KnowledgeBase, tracks: Tracks) -> dict[str, tuple[str, ...]]:
    """The knowledge base's feature sets whose joints ``tracks`` holds, {name: joints}.

    Raises InputError unless the tracks have 2 frames or more, the joints of a feature set, and
    a frame where all of them are visible.
    """
    if tracks.n_frames < 2:
        raise InputError(
            f"expected at least 2 frames for a video solve, got {tracks.n_frames} "
            f"(a single image is 'solve image')"
        )
    usable = {n: j for n, j in kb.feature_joints.items() if set(j) <= set(tracks.joint_names)}
    if not usable:
        sets = {n: list(j) for n, j in kb.feature_joints.items()}
        raise InputError(
            f"expected tracks with the joints of a knowledge-base feature set {sets}, "
            f"got {list(tracks.joint_names)}"
        )
    if not np.any(np.isfinite(tracks.points)):
        raise InputError("expected tracks with at least one visible point, got all null")
    col = {n: i for i, n in enumerate(tracks.joint_names)}
    seen = np.isfinite(tracks.points).all(axis=-1)  # (n_frames, n_joints)
    if not any(seen[:, [col[j] for j in js]].all(axis=1).any() for js in usable.values()):
        sets = {n: list(j) for n, j in usable.items()}
        raise InputError(
            f"expected at least one frame where every joint of a feature set {sets} is visible, "
            f"got none"
        )
    return usable


def for_feature_sets(config: SolverConfig, usable: dict[str, tuple[str, ...]]) -> SolverConfig:
    """``config`` as the solve of tracks with the ``usable`` feature sets ({name: joints}, from
    :func:`check_tracks`) uses it: without motion windows when the largest of them has more
    than ``config.motion_joints`` joints."""
    if config.motion_window <= 0:
        return config
    largest = max(len(j) for j in usable.values())
    return config if largest <= config.motion_joints else replace(config, motion_window=0)


def retrieve(
    kb: KnowledgeBase, tracks: Tracks, config: SolverConfig, progress=None
) -> WeightedNeighbours:
    """kNN (+ OLNG) neighbours of every frame, (M, K_hat).

    progress: optional callable(fraction) — the kNN queries are the first half, the OLNG the
    second; raising from it stops the retrieval.
    """
    usable = check_tracks(kb, tracks)
    config = for_feature_sets(config, usable)
    retrievers = {name: retriever_for(kb, name) for name in usable}
    k = min(config.k, min(r.n_rows for r in retrievers.values()))
    points = tracks.image_up()
    parts = []
    for s in range(0, len(points), _QUERY_CHUNK):
        parts.append(query_tracks(retrievers, points[s : s + _QUERY_CHUNK], tracks.joint_names, k))
        if progress is not None:
            progress(0.5 * min(s + _QUERY_CHUNK, len(points)) / len(points))
    nb = Neighbours(
        *(np.concatenate([getattr(p, f.name) for p in parts]) for f in fields(Neighbours))
    )
    kh = min(config.k_hat, k)
    nb = motion_reranked(kb, points, tracks.joint_names, config, nb, k)
    if not config.use_olng:
        return unweighted_neighbours(nb, kh, config)
    sel = select_neighbours(
        kb,
        nb,
        window=config.window,
        k_hat=kh,
        two_way=config.two_way,
        progress=None if progress is None else (lambda f: progress(0.5 + 0.5 * f)),
    )
    return WeightedNeighbours(sel.poses, sel.cameras, sel.weights**config.weight_power, sel.valid)


def motion_rows(config: SolverConfig, k: int) -> int:
    """Rows per frame after the motion-window rerank of a kNN answer of ``k`` rows: the best
    k_hat without the OLNG, the best ``motion_pool`` (at least k_hat) for it; ``k`` when the
    window is off."""
    if config.motion_window <= 0:
        return k
    return min(config.k_hat if not config.use_olng else max(config.motion_pool, config.k_hat), k)


def motion_reranked(
    kb: KnowledgeBase,
    points: np.ndarray,
    joint_names: tuple[str, ...],
    config: SolverConfig,
    nb: Neighbours,
    k: int,
    start: int = 0,
) -> Neighbours:
    """``nb`` (frames ``start`` ... of the clip's ``points`` (M, n, 2), image (right, up), K = k
    rows) reranked by the motion window (``knowledge.motion_window``) to ``motion_rows`` rows
    when ``config.motion_window`` > 0, else ``nb`` itself."""
    if config.motion_window <= 0:
        return nb
    keep = motion_rows(config, k)
    return motion_rerank(
        kb, points, joint_names, nb, keep, config.motion_window, config.motion_step, start=start
    )


def unweighted_neighbours(nb: Neighbours, kh: int, config: SolverConfig) -> WeightedNeighbours:
    """The first ``kh`` rows of a kNN (or motion-reranked) answer as the solve's neighbours:
    weights 1, or the motion weights (``motion_window.motion_weights``) after a rerank."""
    if config.motion_window > 0:
        weights = motion_weights(nb.distances[:, :kh])
    else:
        weights = np.ones((len(nb), kh))
    return WeightedNeighbours(nb.poses[:, :kh], nb.cameras[:, :kh], weights, nb.valid)


def checked_neighbours(
    kb: KnowledgeBase, n_frames: int, neighbours: WeightedNeighbours
) -> WeightedNeighbours:
    """Given neighbours (another retrieval's, an oracle's) checked against the knowledge base
    and the clip's frame count, their arrays as int / float64 / bool."""
    if not isinstance(neighbours, WeightedNeighbours):
        raise InputError(
            "expected neighbours as WeightedNeighbours(poses, cameras, weights, valid), got "
            f"{type(neighbours).__name__}"
        )
    poses, cameras = np.asarray(neighbours.poses), np.asarray(neighbours.cameras)
    weights = np.asarray(neighbours.weights, dtype=np.float64)
    valid = np.asarray(neighbours.valid, dtype=bool)
    m = n_frames
    if poses.ndim != 2 or len(poses) != m or poses.shape[1] == 0:
        raise InputError(f"expected neighbour poses of shape ({m}, K), got {poses.shape}")
    if cameras.shape != poses.shape or weights.shape != poses.shape or valid.shape != (m,):
        raise InputError(
            f"expected cameras and weights of shape {poses.shape} and valid of shape ({m},), "
            f"got {cameras.shape}, {weights.shape}, {valid.shape}"
        )
    if not valid.any():
        raise InputError("expected at least one frame with neighbours, got none")
    ok = valid[:, None]
    n_poses, n_cams = len(kb.positions), len(kb.cameras)
    bad_index = ((poses < 0) | (poses >= n_poses) | (cameras < 0) | (cameras >= n_cams)) & ok
    if bad_index.any() or not np.issubdtype(poses.dtype, np.integer):
        raise InputError(
            f"expected integer pose indices in [0, {n_poses}) and camera indices in "
            f"[0, {n_cams}) on valid frames, got {int(bad_index.sum())} out of range "
            f"(dtype {poses.dtype})"
        )
    if (~np.isfinite(weights) | (weights < 0))[valid].any():
        raise InputError("expected finite non-negative neighbour weights, got NaN/inf/negative")
    return WeightedNeighbours(poses, cameras, weights, valid)
