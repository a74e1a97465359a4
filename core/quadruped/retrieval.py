"""Quadruped retrieval (seed ch. 8.3.3): kNN over a feature set and the lazy neighbourhood graph.

- 3D feature sets (F5p, F5v, F5a): :class:`Retriever3D`, a ``scipy.spatial.cKDTree`` over the
  knowledge base's (N, 15) rows.
- The 2D feature set (F5 under the virtual cameras): ``core.knowledge.retrieval.Retriever``
  itself, which reads a quadruped knowledge base as it reads the human one (``cameras``,
  ``feature_joints``, ``features``, ``normalisation``): :func:`retriever_2d`.
- The lazy neighbourhood graph over the K neighbours of consecutive frames (window Z = 10 in
  ch. 8.5.1.1): ``core.knowledge.olng.OnlineLazyNeighbourhoodGraph`` fits unchanged - it needs
  ``clip_of_pose``, ``frame_of_pose`` and ``cameras``; for 3D features every neighbour is seen
  by one dummy camera (:func:`lng_select`).
- :func:`class_votes`: per frame, how many of the selected neighbours belong to each clip label
  (the seed's Fig. 8.3 / 8.4).
"""

from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np
from scipy.spatial import cKDTree

from ..errors import InputError
from ..knowledge.olng import Selection
from ..knowledge.retrieval import Neighbours, Retriever
from ..knowledge.selection import select_neighbours
from .knowledge_base import FEATURES_3D, QuadrupedKB

LNG_WINDOW = 10  # Z, ch. 8.5.1.1
K_NEIGHBOURS = 256  # ch. 8.5.1


class Retriever3D:
    """kd-tree kNN over one 3D feature set of a quadruped knowledge base.

    Parameters
    ----------
    kb : the knowledge base.
    feature_set : "F5p", "F5v" or "F5a".
    """

    def __init__(self, kb: QuadrupedKB, feature_set: str = "F5p", leafsize: int = 32) -> None:
        if feature_set not in FEATURES_3D:
            raise InputError(
                f"expected a 3D feature set of {list(FEATURES_3D)}, got {feature_set!r}"
            )
        self.kb = kb
        self.feature_set = feature_set
        self.data = np.asarray(kb.features_3d[feature_set], dtype=np.float64)
        self.tree = cKDTree(self.data, leafsize=leafsize, balanced_tree=False)

    @property
    def n_rows(self) -> int:
        return int(self.tree.n)

    def query(self, features: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        """K nearest poses of each row of ``features``.

        Parameters
        ----------
        features : (M, D) rows of the same feature set (D = 15 for F5).
        k : neighbours per row, 1 <= k <= n_rows.

        Returns
        -------
        poses : (M, k) int64 pose indices, nearest first; distances : (M, k) float64.
        """
        x = np.asarray(features, dtype=np.float64)
        width = self.data.shape[1]
        if x.ndim != 2 or x.shape[1] != width or not np.isfinite(x).all():
            raise InputError(
                f"expected finite {self.feature_set} features of shape (n_frames, {width}), "
                f"got {x.shape}"
            )
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 1 <= k <= self.n_rows:
            raise InputError(f"expected k between 1 and {self.n_rows}, got {k!r}")
        d, i = self.tree.query(x, k=int(k))
        return np.asarray(i, dtype=np.int64).reshape(len(x), k), np.asarray(d).reshape(len(x), k)


def retriever_2d(kb: QuadrupedKB, feature_set: str = "F5") -> Retriever:
    """The human kd-tree retriever over the 2D feature set (rows: pose x camera)."""
    return Retriever(kb, feature_set)


def lng_select(
    kb: QuadrupedKB,
    poses: np.ndarray,
    distances: np.ndarray,
    cameras: np.ndarray | None = None,
    window: int = LNG_WINDOW,
    k_hat: int = K_NEIGHBOURS,
    valid: np.ndarray | None = None,
) -> Selection:
    """Lazy-neighbourhood-graph selection of retrieved neighbours, frame by frame (online).

    Parameters
    ----------
    kb : the knowledge base.
    poses, distances : (M, K) neighbours of M consecutive frames.
    cameras : (M, K) camera indices for 2D retrieval; None for 3D features (one camera).
    window : Z, frames a path cost looks back.
    k_hat : neighbours kept per frame.
    valid : (M,) frames that have neighbours (default all).

    Returns
    -------
    ``core.knowledge.olng.Selection`` with (M, min(k_hat, K)) arrays.
    """
    poses = np.asarray(poses, dtype=np.int64)
    if poses.ndim != 2 or np.shape(distances) != poses.shape:
        raise InputError(
            f"expected poses and distances of one shape (n_frames, K), got {poses.shape} and "
            f"{np.shape(distances)}"
        )
    graph_kb = kb
    if cameras is None:
        cameras = np.zeros_like(poses)
        graph_kb = SimpleNamespace(
            clip_of_pose=kb.clip_of_pose, frame_of_pose=kb.frame_of_pose, cameras=np.zeros((1, 2))
        )
    m = len(poses)
    ok = np.ones(m, dtype=bool) if valid is None else np.asarray(valid, dtype=bool)
    neighbours = Neighbours(
        rows=poses,
        poses=poses,
        cameras=np.asarray(cameras, dtype=np.int64),
        distances=np.asarray(distances, dtype=np.float64),
        feature_set=np.full(m, "", dtype=object),
        valid=ok,
    )
    return select_neighbours(graph_kb, neighbours, window=window, k_hat=k_hat)


@dataclass(frozen=True)
class ClassVotes:
    """labels: (L,) clip labels; counts: (M, L) neighbours per frame and label."""

    labels: tuple[str, ...]
    counts: np.ndarray

    def majority(self) -> np.ndarray:
        """(M,) the label with the most neighbours per frame ("" where none)."""
        best = np.array(self.labels, dtype=object)[np.argmax(self.counts, axis=1)]
        return np.where(self.counts.sum(axis=1) > 0, best, "")


def class_votes(kb: QuadrupedKB, poses: np.ndarray, weights: np.ndarray | None = None):
    """Per frame, the (weighted) number of neighbours of each clip label.

    Parameters
    ----------
    poses : (M, K) pose indices, -1 for none.
    weights : (M, K) neighbour weights, or None to count (0-weight LNG nodes count as 0).
    """
    poses = np.asarray(poses, dtype=np.int64)
    labels = kb.labels_of_poses()
    names = tuple(sorted(set(labels)))
    code = np.array([names.index(x) for x in labels], dtype=np.int64)
    w = np.ones(poses.shape) if weights is None else np.asarray(weights, dtype=np.float64)
    counts = np.zeros((len(poses), len(names)))
    rows = np.repeat(np.arange(len(poses)), poses.shape[1])
    ok = poses.ravel() >= 0
    np.add.at(counts, (rows[ok], code[poses.ravel()[ok]]), w.ravel()[ok])
    return ClassVotes(names, counts)
