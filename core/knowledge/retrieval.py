"""k-nearest-neighbour retrieval of knowledge-base poses from 2D joint positions (seed §4.3.3).

The knowledge base holds, per feature set (a named tuple of joints, ``presets/features.toml``),
the normalised 2D projections of every MoCap pose seen by every virtual camera: row ``r`` is pose
``r // C`` seen by camera ``r % C``. A :class:`Retriever` builds a kd-tree over one feature set
and answers "which (pose, camera) pairs look most like these 2D points?". Query points are
normalised here exactly as the knowledge base's features were, so they may come in any units.

The tree does not hold the stored features themselves. Normalised features are centred (every
normalisation subtracts the joints' mean x; "rms" and "centre" also their mean y), so each
2F-vector lies in a subspace of 2F - 2 (or 2F - 1) dimensions. ``features.feature_basis`` is an
orthonormal (Helmert) basis of that subspace; the tree is built on the features expressed in it
(F5: 10 -> 8 coordinates), which keeps every distance (up to float rounding), makes the float64 copy
20% smaller and its build faster. Queries are expressed in the same basis; whatever part of a
query lies outside the subspace is added back to the distances, so they are exact for any query.
The float64 tree input is filled chunk by chunk (``tree_input``: a memory-mapped ``.npy`` is read
with plain file reads), so the stored float32 features never sit in memory a second time.

The tree holds the rows in *camera-major* order (tree row ``i`` is camera ``i // N``, pose
``i % N``, N poses), not the stored pose-major order: consecutive tree rows are then consecutive
frames of one clip seen by one camera, which lie close together in feature space, so the build's
partitioning passes read memory nearly in order. On 77M F5 rows (300 k poses x 252 cameras) that
builds the tree 1.5x faster (``benchmarks/RESULTS.md``). :meth:`Retriever.kb_rows` converts tree
rows back to knowledge-base rows; callers never see the tree order.
:func:`cached_retriever` keeps the built tree as a pickle beside a saved knowledge base, so a later
session loads it (0.85 s for the full shared data) instead of building it (10-15 s). A knowledge
base may come from someone else: the tree is read by an unpickler that resolves only numpy's
arrays and scipy's ``cKDTree`` (``_TreeUnpickler``), so a hostile file cannot run code.

Video tracks lose joints (occlusion, tracking failure). :func:`query_tracks` picks, frame by
frame, the largest feature set whose joints are all present and batches the frames per set;
frames where no set is complete are returned marked invalid for the video solver to bridge.

Feature sets, the per-frame choice among them and their basis belong to ``features``; of the
:class:`KnowledgeBase` retrieval reads ``cameras`` (C, 2), ``feature_joints`` {name: joints},
``features`` {name: (N*C, 2F)} and ``normalisation``.
"""

import contextlib
import os
import pickle
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from ..body.projection import normalize_2d
from ..errors import InputError
from .features import chosen_feature_sets, feature_basis
from .knowledge_base import KnowledgeBase
from .tree_input import reduced_features, transposed_rows, tree_input

TREE_FORMAT = "pose_from_video.kdtree/3"  # /3: camera-major rows

# Measured on 2M x 10 float32 rows (leafsize 16): balanced_tree=False builds ~1.5x faster than
# True and queries as fast; compact_nodes=False builds ~1.7x faster again (2M: 0.8 s vs 1.3 s,
# 10M: 5.5 s vs 10 s) for ~15% slower queries (2M, k=4096: 3.2 vs 2.7 ms per frame), which wins
# for clips up to several thousand frames.
_TREE_OPTIONS = {"balanced_tree": False, "compact_nodes": False}
_CACHE_SIZE = 6  # the robust image solve (ch. 7.4) queries five joint sets per image
# (id(kb), feature set, leafsize) -> (the features array the tree was built from, tree).
# Holding the array keeps its id unique, so a new kb reusing an old id(kb) is detected.
# What a saved tree's pickle may name: numpy's array reconstruction (both numpy 1 and 2 module
# paths, so a cache written by either loads in both) and scipy's tree. Any other global, which a
# hostile file would use to run code (``os.system``, ``builtins.eval`` ...), is refused.
_TREE_GLOBALS = frozenset(
    {
        ("numpy", "dtype"),
        ("numpy", "ndarray"),
        ("numpy._core.numeric", "_frombuffer"),
        ("numpy.core.numeric", "_frombuffer"),
        ("numpy._core.multiarray", "_reconstruct"),
        ("numpy.core.multiarray", "_reconstruct"),
        ("scipy.spatial._ckdtree", "cKDTree"),
    }
)


class _TreeUnpickler(pickle.Unpickler):
    """Reads :meth:`Retriever.save_tree`'s payload and nothing that could run code."""

    def __init__(self, file, name: str):
        super().__init__(file)
        self._name = name

    def find_class(self, module: str, name: str):
        if (module, name) not in _TREE_GLOBALS:
            raise InputError(
                f"{self._name}: expected a saved kd-tree (numpy arrays and scipy's cKDTree), got "
                f"a reference to {module}.{name}"
            )
        return super().find_class(module, name)


_tree_cache: dict[tuple[int, str, int], tuple[np.ndarray, cKDTree]] = {}


@dataclass(frozen=True)
class Neighbours:
    """K nearest knowledge-base rows for M query frames.

    Attributes
    ----------
    rows : (M, K) int64 feature rows, nearest first; -1 in invalid frames.
    poses : (M, K) int64 pose indices (``rows // C``); -1 in invalid frames.
    cameras : (M, K) int64 camera indices (``rows % C``); -1 in invalid frames.
    distances : (M, K) float64 Euclidean distances in the flattened normalised feature space;
        inf in invalid frames.
    feature_set : (M,) object array of the feature-set name used per frame; "" if invalid.
    valid : (M,) bool, False where no feature set had all its joints (``query_tracks``).
    """

    rows: np.ndarray
    poses: np.ndarray
    cameras: np.ndarray
    distances: np.ndarray
    feature_set: np.ndarray
    valid: np.ndarray

    def __len__(self) -> int:
        return len(self.rows)


def _validate_k(k: object, n_rows: int, feature_set: str) -> int:
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 1 <= k <= n_rows:
        raise InputError(
            f"expected k between 1 and {n_rows} (rows of feature set {feature_set!r}), got {k!r}"
        )
    return int(k)


def _cached_tree(kb: KnowledgeBase, feature_set: str, leafsize: int, basis: np.ndarray) -> cKDTree:
    features = kb.features[feature_set]
    key = (id(kb), feature_set, leafsize)
    hit = _tree_cache.get(key)
    if hit is not None and hit[0] is features:
        return hit[1]
    data = tree_input(features, basis, len(kb.cameras))
    tree = cKDTree(data, leafsize=leafsize, **_TREE_OPTIONS)
    _remember_tree(key, features, tree)
    return tree


def _remember_tree(key: tuple[int, str, int], features: np.ndarray, tree: cKDTree) -> None:
    _tree_cache.pop(key, None)
    while len(_tree_cache) >= _CACHE_SIZE:
        del _tree_cache[next(iter(_tree_cache))]
    _tree_cache[key] = (features, tree)


def clear_tree_cache() -> None:
    """Forget all cached kd-trees (frees their memory once no Retriever holds them)."""
    _tree_cache.clear()


class Retriever:
    """kd-tree kNN search over one feature set of a knowledge base.

    Parameters
    ----------
    kb : knowledge base (``cameras``, ``feature_joints``, ``features``, ``normalisation``).
    feature_set : name of the feature set, a key of ``kb.features``.
    leafsize : kd-tree leaf size. 128: on 77M F5 rows (300k poses x 252 cameras) the tree
        peaks at 5.97 GB instead of 6.28 GB (leaf 64) and builds faster, and K=256/4096 queries
        are as fast on that and on the full shared data (``benchmarks/RESULTS.md``).
    workers : threads per query (``-1``: all cores), passed to ``cKDTree.query``.

    Trees are cached per (kb, feature set, leafsize), so a second Retriever on the same
    knowledge base does not rebuild; :func:`clear_tree_cache` drops them. The tree is built on
    the features in ``features.feature_basis`` coordinates (``tree.m`` is smaller than the stored
    feature width); ``basis`` holds that (2F, D) basis.
    """

    def __init__(
        self, kb: KnowledgeBase, feature_set: str = "F5", leafsize: int = 128, workers: int = 1
    ) -> None:
        if feature_set not in kb.features or feature_set not in kb.feature_joints:
            raise InputError(
                f"expected a feature set of {sorted(kb.features)}, got {feature_set!r}"
            )
        features = kb.features[feature_set]
        self.joints: tuple[str, ...] = tuple(kb.feature_joints[feature_set])
        n_cameras = len(kb.cameras)
        if features.ndim != 2 or features.shape[1] != 2 * len(self.joints):
            raise InputError(
                f"expected features {feature_set!r} of shape (n_rows, {2 * len(self.joints)}), "
                f"got {features.shape}"
            )
        if n_cameras < 1 or len(features) % n_cameras:
            raise InputError(
                f"expected a multiple of {n_cameras} cameras rows in features {feature_set!r}, "
                f"got {len(features)}"
            )
        self.kb = kb
        self.feature_set = feature_set
        self.leafsize = int(leafsize)
        self.workers = int(workers)
        self.n_cameras = n_cameras
        self.basis = feature_basis(len(self.joints), kb.normalisation)
        self.tree = _cached_tree(kb, feature_set, self.leafsize, self.basis)

    @property
    def n_rows(self) -> int:
        """Number of (pose, camera) rows in the tree."""
        return int(self.tree.n)

    def query(self, points: np.ndarray, k: int) -> Neighbours:
        """K nearest (pose, camera) rows for each frame of complete 2D feature points.

        Parameters
        ----------
        points : (M, n_feature_joints, 2) image (right, up) coordinates in any units, joints
            in ``self.joints`` order; NaN is rejected (use :func:`query_tracks`).
        k : neighbours per frame, 1 <= k <= ``n_rows``.

        Returns
        -------
        Neighbours with arrays of shape (M, k), all frames valid.
        """
        points = np.asarray(points, dtype=np.float64)
        n_joints = len(self.joints)
        if points.ndim != 3 or points.shape[1:] != (n_joints, 2):
            raise InputError(
                f"expected points of shape (n_frames, {n_joints}, 2) for feature set "
                f"{self.feature_set!r}, got {points.shape}"
            )
        bad = np.flatnonzero(~np.isfinite(points).all(axis=(1, 2)))
        if bad.size:
            raise InputError(
                f"expected finite points, got NaN/inf in frames {bad[:10].tolist()}"
                f"{' ...' if bad.size > 10 else ''}; use query_tracks for tracks with gaps"
            )
        k = _validate_k(k, self.n_rows, self.feature_set)
        x = normalize_2d(points, self.kb.normalisation).reshape(len(points), 2 * n_joints)
        return self.query_features(x, k)

    def query_features(self, features: np.ndarray, k: int) -> Neighbours:
        """K nearest rows for already normalised, flattened feature vectors.

        Parameters
        ----------
        features : (M, 2 * n_feature_joints) as stored in ``kb.features``.
        k : neighbours per frame, 1 <= k <= ``n_rows``.

        Returns
        -------
        Neighbours with arrays of shape (M, k).
        """
        features = np.asarray(features, dtype=np.float64)
        width = 2 * len(self.joints)
        if features.ndim != 2 or features.shape[1] != width:
            raise InputError(
                f"expected features of shape (n_frames, {width}), got {features.shape}"
            )
        k = _validate_k(k, self.n_rows, self.feature_set)
        m = len(features)
        reduced = features @ self.basis
        # the part of a query outside the features' subspace adds the same to every distance
        outside = np.sum((features - reduced @ self.basis.T) ** 2, axis=1)
        distances, rows = self._search(reduced, k)
        distances = np.sqrt(distances**2 + outside[:, None])
        return Neighbours(
            rows=rows,
            poses=rows // self.n_cameras,
            cameras=rows % self.n_cameras,
            distances=distances,
            feature_set=np.full(m, self.feature_set, dtype=object),
            valid=np.ones(m, dtype=bool),
        )

    def kb_rows(self, tree_rows: np.ndarray) -> np.ndarray:
        """Knowledge-base rows (pose * C + camera) of tree rows (camera * N + pose), any shape."""
        return transposed_rows(tree_rows, self.n_rows // self.n_cameras, self.n_cameras)

    def tree_rows(self, kb_rows: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`kb_rows`."""
        return transposed_rows(kb_rows, self.n_cameras, self.n_rows // self.n_cameras)

    def nearest_rows(self, reduced: np.ndarray, k: int, eps: float = 0.0) -> np.ndarray:
        """(M, k) knowledge-base rows nearest to queries already in ``basis`` coordinates.

        ``eps`` is scipy's approximate-search factor; no distances are returned.
        """
        reduced = np.atleast_2d(np.asarray(reduced, dtype=np.float64))
        return self._search(reduced, _validate_k(k, self.n_rows, self.feature_set), eps)[1]

    def _search(self, reduced: np.ndarray, k: int, eps: float = 0.0):
        """Tree distances (M, k) and knowledge-base rows (M, k) of queries (M, D) in the basis."""
        distances, tree_rows = self.tree.query(reduced, k=k, eps=eps, workers=self.workers)
        m = len(reduced)
        rows = self.kb_rows(np.asarray(tree_rows, dtype=np.int64).reshape(m, k))
        return np.asarray(distances, dtype=np.float64).reshape(m, k), rows

    def save_tree(self, path: str | Path) -> None:
        """Pickle the kd-tree (with its data) so a later session can skip the build.

        Figures for the full shared data are in ``benchmarks/RESULTS.md``.
        """
        payload = {
            "format": TREE_FORMAT,
            "feature_set": self.feature_set,
            "leafsize": self.leafsize,
            "shape": (self.n_rows, 2 * len(self.joints)),
            "basis": self.basis,
            "tree": self.tree,
        }
        with open(path, "wb") as f:
            pickle.dump(payload, f, protocol=pickle.HIGHEST_PROTOCOL)

    @classmethod
    def load_tree(
        cls, kb: KnowledgeBase, path: str | Path, feature_set: str = "F5", workers: int = 1
    ) -> "Retriever":
        """A Retriever over ``kb`` using a tree written by :meth:`save_tree`.

        The tree must have been built from the same features: its shape, its basis and a sample
        of 1000 evenly spaced rows are checked. The pickle may hold numpy arrays and a
        ``cKDTree`` only: InputError on a reference to anything else (no code of the file runs).
        """
        path = Path(path)
        with open(path, "rb") as f:
            payload = _TreeUnpickler(f, path.name).load()
        if not isinstance(payload, dict) or payload.get("format") != TREE_FORMAT:
            raise InputError(f"{path.name}: expected a {TREE_FORMAT!r} file")
        if payload["feature_set"] != feature_set:
            raise InputError(
                f"{path.name}: expected a tree of feature set {feature_set!r}, "
                f"got {payload['feature_set']!r}"
            )
        tree = payload["tree"]
        features = kb.features[feature_set]
        basis = feature_basis(len(kb.feature_joints[feature_set]), kb.normalisation)
        sample = np.unique(np.linspace(0, len(features) - 1, 1000).astype(np.int64))
        n_cameras = len(kb.cameras)
        same_shape = tuple(payload["shape"]) == features.shape and tree.n == len(features)
        if same_shape:  # tree rows are camera-major (see the module docstring)
            at = transposed_rows(sample, n_cameras, len(features) // n_cameras)
        if (
            not same_shape
            or not np.array_equal(payload["basis"], basis)
            or not np.allclose(tree.data[at], reduced_features(features[sample], basis), 0, 1e-9)
        ):
            raise InputError(
                f"{path.name}: expected a tree built from features {feature_set!r} of shape "
                f"{features.shape}, got one of shape {tuple(payload['shape'])} or other data"
            )
        leafsize = int(payload["leafsize"])
        _remember_tree((id(kb), feature_set, leafsize), features, tree)
        return cls(kb, feature_set, leafsize=leafsize, workers=workers)  # found in the cache


def cached_retriever(
    kb: KnowledgeBase,
    folder: str | Path,
    feature_set: str = "F5",
    leafsize: int = 128,
    workers: int = 1,
    save: bool = True,
) -> Retriever:
    """A Retriever whose kd-tree is kept beside its saved knowledge base.

    The tree lives in ``folder/tree_<set>_leaf<leafsize>_<digest>.pkl``, where ``<digest>``
    starts the knowledge base's ``meta["inputs_digest"]``: a tree written for other inputs is
    never found (and saving a knowledge base replaces the folder, trees included). Loading is
    several times faster than building (``benchmarks/RESULTS.md``) but the first session pays
    for writing the file, about as large as the tree in memory.

    Parameters
    ----------
    kb : a knowledge base loaded from ``folder`` (``knowledge_base.load_knowledge_base``).
    folder : the knowledge-base folder.
    feature_set, leafsize, workers : as for :class:`Retriever`.
    save : write the tree after building it when no saved tree was found.

    Returns
    -------
    The Retriever (its tree loaded, or built and, if ``save``, written).
    """
    digest = str(getattr(kb, "meta", {}).get("inputs_digest", "")) or "nodigest"
    path = Path(folder) / f"tree_{feature_set}_leaf{int(leafsize)}_{digest[:16]}.pkl"
    if path.is_file():
        try:
            return Retriever.load_tree(kb, path, feature_set, workers=workers)
        except Exception:  # stale, truncated or other bytes (a cache): rebuilt below
            with contextlib.suppress(OSError):
                path.unlink()
    r = Retriever(kb, feature_set, leafsize=leafsize, workers=workers)
    if save:
        tmp = path.with_name(path.name + ".tmp")
        try:
            r.save_tree(tmp)
            os.replace(tmp, path)
        except OSError:
            pass  # only a cache: a read-only or full folder keeps the tree in memory
        finally:
            with contextlib.suppress(OSError):
                tmp.unlink(missing_ok=True)
    return r


def query_tracks(
    retrievers: dict[str, Retriever],
    points_by_joint: np.ndarray,
    joint_names: Iterable[str],
    k: int,
) -> Neighbours:
    """kNN for 2D tracks with missing joints, choosing a feature set per frame.

    Each frame uses the retriever with the most joints that are all present (finite) in that
    frame (``features.chosen_feature_sets``); frames are grouped per chosen set for batch queries.
    Frames where no set is complete come back with ``valid`` False, rows/poses/cameras -1,
    distances inf and feature set "": the video solver bridges such gaps.

    Parameters
    ----------
    retrievers : {feature set name: Retriever}, all on the same knowledge base.
    points_by_joint : (M, n_joints, 2) image (right, up) coordinates, NaN where missing.
    joint_names : n_joints names, the order of ``points_by_joint``'s second axis.
    k : neighbours per frame, at most every used retriever's ``n_rows``.

    Returns
    -------
    Neighbours with arrays of shape (M, k).
    """
    points = np.asarray(points_by_joint, dtype=np.float64)
    joint_names = tuple(joint_names)
    if points.ndim != 3 or points.shape[1:] != (len(joint_names), 2):
        raise InputError(
            f"expected points_by_joint of shape (n_frames, {len(joint_names)}, 2), "
            f"got {points.shape}"
        )
    if not retrievers:
        raise InputError("expected at least one retriever, got none")
    for r in retrievers.values():
        _validate_k(k, r.n_rows, r.feature_set)
    m = len(points)
    column = {name: i for i, name in enumerate(joint_names)}
    rows = np.full((m, k), -1, dtype=np.int64)
    distances = np.full((m, k), np.inf)
    chosen = chosen_feature_sets(points, joint_names, {n: r.joints for n, r in retrievers.items()})
    for name, r in retrievers.items():
        frames = np.flatnonzero(chosen == name)
        if not frames.size:
            continue
        cols = [column[j] for j in r.joints]
        nb = r.query(points[frames][:, cols], k)
        rows[frames] = nb.rows
        distances[frames] = nb.distances
    valid = chosen != ""
    n_cameras = next(iter(retrievers.values())).n_cameras
    return Neighbours(
        rows=rows,
        poses=np.where(valid[:, None], rows // n_cameras, -1),
        cameras=np.where(valid[:, None], rows % n_cameras, -1),
        distances=distances,
        feature_set=chosen,
        valid=valid,
    )
