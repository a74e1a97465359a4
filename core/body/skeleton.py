"""Skeletons, motions and forward kinematics.

A ``Skeleton`` is topology plus rest offsets; a ``Motion`` is a skeleton animated by local joint
rotations (w-x-y-z quaternions) and local translations. Joints are ordered so that every parent
comes before its children (``parents[j] < j``; the root has parent -1).
"""

import functools
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from . import quaternion as quat


@dataclass(frozen=True, eq=False)
class Skeleton:
    """Joint names, parent indices (n_joints,) and rest offsets (n_joints, 3) from the parent.

    The root's offset is its rest position. Units are whatever the source uses until a motion is
    converted to the canonical skeleton (metres, Z up).
    """

    names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray

    def __post_init__(self) -> None:
        names = tuple(self.names)
        parents = np.asarray(self.parents, dtype=np.int64)
        offsets = np.asarray(self.offsets, dtype=np.float64)
        n = len(names)
        if parents.shape != (n,):
            raise InputError(f"expected parents of shape ({n},), got {parents.shape}")
        if offsets.shape != (n, 3):
            raise InputError(f"expected offsets of shape ({n}, 3), got {offsets.shape}")
        if n == 0:
            raise InputError("expected a skeleton with at least one joint, got none")
        if parents[0] != -1 or np.any(parents[1:] < 0) or np.any(parents[1:] >= np.arange(1, n)):
            raise InputError("expected joints ordered parents-first with one root at index 0")
        if len(set(names)) != n:
            dup = sorted({x for x in names if names.count(x) > 1})
            raise InputError(f"expected unique joint names, got duplicates {dup}")
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "parents", parents)
        object.__setattr__(self, "offsets", offsets)

    @property
    def n_joints(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        """Index of joint ``name``; InputError naming the known joints if absent."""
        try:
            return self.names.index(name)
        except ValueError:
            raise InputError(f"expected a joint of {list(self.names)}, got {name!r}") from None

    def children(self, j: int) -> list[int]:
        return [int(c) for c in np.flatnonzero(self.parents == j)]

    def bone_lengths(self) -> np.ndarray:
        """Length of each joint's offset from its parent, shape (n_joints,); root is 0."""
        lengths = np.linalg.norm(self.offsets, axis=1)
        lengths[0] = 0.0
        return lengths


@dataclass(frozen=True, eq=False)
class Motion:
    """An animated skeleton.

    rotations: (n_frames, n_joints, 4) local w-x-y-z quaternions.
    translations: (n_frames, n_joints, 3) local translations; the root's is its position, the
    others are their rest offsets unless the source animates them.
    """

    skeleton: Skeleton
    rotations: np.ndarray
    translations: np.ndarray
    fps: float
    name: str = ""
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        rot = np.asarray(self.rotations, dtype=np.float64)
        tra = np.asarray(self.translations, dtype=np.float64)
        j = self.skeleton.n_joints
        if rot.ndim != 3 or rot.shape[1:] != (j, 4):
            raise InputError(f"expected rotations of shape (n_frames, {j}, 4), got {rot.shape}")
        if tra.shape != rot.shape[:2] + (3,):
            raise InputError(
                f"expected translations of shape ({rot.shape[0]}, {j}, 3), got {tra.shape}"
            )
        if not (np.isfinite(self.fps) and self.fps > 0):
            raise InputError(f"expected a positive frame rate, got {self.fps}")
        object.__setattr__(self, "rotations", rot)
        object.__setattr__(self, "translations", tra)
        object.__setattr__(self, "fps", float(self.fps))

    @property
    def n_frames(self) -> int:
        return self.rotations.shape[0]

    def positions(self) -> np.ndarray:
        """Global joint positions (n_frames, n_joints, 3) by forward kinematics."""
        return forward_kinematics(self.skeleton.parents, self.rotations, self.translations)[0]


def forward_kinematics(
    parents: np.ndarray, rotations: np.ndarray, translations: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Global positions and rotations from local rotations and translations.

    Parameters
    ----------
    parents : (n_joints,) parent index per joint, parents before children, root -1.
    rotations : (..., n_joints, 4) local w-x-y-z quaternions.
    translations : (..., n_joints, 3) local translations (offsets from the parent joint, in the
        parent's frame); broadcast against rotations, so a (n_joints, 3) rest offset works.

    Returns
    -------
    positions : (..., n_joints, 3) global joint positions.
    global_rotations : (..., n_joints, 4) global joint rotations.
    """
    rotations = np.asarray(rotations, dtype=np.float64)
    translations = np.broadcast_to(
        np.asarray(translations, dtype=np.float64), rotations.shape[:-1] + (3,)
    )
    n = len(parents)
    if rotations.shape[-2] != n:
        raise InputError(f"expected rotations for {n} joints, got {rotations.shape[-2]}")
    g_rot = np.empty_like(rotations)
    g_pos = np.empty(rotations.shape[:-1] + (3,))
    for j in range(n):
        p = parents[j]
        if p < 0:
            g_rot[..., j, :] = rotations[..., j, :]
            g_pos[..., j, :] = translations[..., j, :]
        else:
            g_rot[..., j, :] = quat.multiply(g_rot[..., p, :], rotations[..., j, :])
            g_pos[..., j, :] = g_pos[..., p, :] + quat.rotate(
                g_rot[..., p, :], translations[..., j, :]
            )
    return g_pos, g_rot


def forward_kinematics_positions(
    parents: np.ndarray, rotations: np.ndarray, translations: np.ndarray
) -> np.ndarray:
    """Global positions (..., n_joints, 3) only, via rotation matrices: the solver's hot path.

    Same arguments and result as ``forward_kinematics(...)[0]``; joints of one tree depth are
    processed together, so the cost grows with the depth of the tree, not its size.
    """
    return forward_kinematics_matrices(parents, rotations, translations)[0]


def forward_kinematics_matrices(
    parents: np.ndarray, rotations: np.ndarray, translations: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Global positions (..., n_joints, 3) and global rotation matrices (..., n_joints, 3, 3).

    Same arguments as ``forward_kinematics_positions``; the matrices are what
    ``position_jacobian`` needs.
    """
    rotations = np.asarray(rotations, dtype=np.float64)
    translations = np.asarray(translations, dtype=np.float64)
    lead = rotations.shape[:-2]
    n = rotations.shape[-2]
    order, inverse, levels = _depth_order(parents)
    # Homogeneous 4x4 transforms [R t; 0 1] with the joints sorted by tree depth: each depth is
    # then one contiguous block and one matrix product gives its global rotations and positions.
    local = np.zeros(lead + (n, 4, 4))
    local[..., :3, :3] = quat.to_matrix(rotations[..., order, :])
    local[..., :3, 3] = translations[..., order, :]
    local[..., 3, 3] = 1.0
    glob = np.empty_like(local)
    start, stop, _ = levels[0]
    glob[..., start:stop, :, :] = local[..., start:stop, :, :]
    for start, stop, par in levels[1:]:
        glob[..., start:stop, :, :] = glob[..., par, :, :] @ local[..., start:stop, :, :]
    glob = glob[..., inverse, :3, :]
    return glob[..., 3], glob[..., :3]


_DEPTH_ORDER: dict[bytes, tuple] = {}


def _depth_order(parents: np.ndarray) -> tuple[np.ndarray, np.ndarray, list]:
    """Joints sorted by tree depth, the inverse permutation, and per depth (start, stop,
    parents' sorted indices); cached by the parents' bytes (the solver calls this thousands of
    times per clip)."""
    parents = np.asarray(parents, dtype=np.int64)
    key = parents.tobytes()
    hit = _DEPTH_ORDER.get(key)
    if hit is None:
        levels = _depth_levels(tuple(int(p) for p in parents))
        order = np.concatenate(levels)
        inverse = np.argsort(order)
        blocks, start = [], 0
        for idx in levels:
            blocks.append((start, start + len(idx), inverse[parents[idx]]))
            start += len(idx)
        hit = (order, inverse, blocks)
        if len(_DEPTH_ORDER) >= 16:
            _DEPTH_ORDER.pop(next(iter(_DEPTH_ORDER)))
        _DEPTH_ORDER[key] = hit
    return hit


def position_jacobian(
    parents: np.ndarray, positions: np.ndarray, global_matrices: np.ndarray, body_rates: np.ndarray
) -> np.ndarray:
    """Derivatives of forward-kinematics positions with respect to P parameters of one pose.

    A change of joint a's local rotation with body angular rate w_a (in a's own frame) moves
    every descendant j by (G_a w_a) x (p_j - p_a); the root translation and bone offsets are
    held fixed.

    Parameters
    ----------
    parents : (n_joints,) parent index per joint, parents first.
    positions : (n_joints, 3) global positions, global_matrices : (n_joints, 3, 3) global
        rotations, both from ``forward_kinematics_matrices``.
    body_rates : (n_joints, 3, P) body angular rate of each joint's local rotation per unit
        change of each parameter.

    Returns
    -------
    (n_joints, 3, P) d positions / d parameters.
    """
    anc = ancestor_matrix(parents)
    n, _, n_par = body_rates.shape
    # cross(w, p_a) = px_a @ w with px_a[i, j] = eps_ijk p_a[k]
    px = (positions @ _LEVI_CIVITA).reshape(n, 3, 3)
    w = global_matrices @ body_rates  # (J, 3, P) global angular rates
    total_w = (anc @ w.reshape(n, -1)).reshape(n, 3, n_par)  # sum over ancestors a of w_a
    total_wxp = (anc @ (px @ w).reshape(n, -1)).reshape(n, 3, n_par)  # ... of w_a x p_a
    return px @ total_w - total_wxp


def _levi_civita_map() -> np.ndarray:
    """(3, 9) map m with (p @ m).reshape(3, 3)[i, j] = eps_ijk p_k, the matrix of w -> w x p."""
    eps = np.zeros((3, 3, 3))
    eps[0, 1, 2] = eps[1, 2, 0] = eps[2, 0, 1] = 1.0
    eps[0, 2, 1] = eps[2, 1, 0] = eps[1, 0, 2] = -1.0
    return eps.reshape(9, 3).T.copy()


_LEVI_CIVITA = _levi_civita_map()


def ancestor_matrix(parents) -> np.ndarray:
    """(J, J) matrix with [j, a] = 1 where a is a strict ancestor of j, for (J,) parent
    indices (parents first, -1 for the root); cached per skeleton, so do not write to it."""
    return _ancestors(np.asarray(parents, dtype=np.int64).tobytes())


@functools.lru_cache(maxsize=16)
def _ancestors(parents_bytes: bytes) -> np.ndarray:
    """(J, J) matrix with [j, a] = 1 where a is a strict ancestor of j."""
    parents = np.frombuffer(parents_bytes, dtype=np.int64)
    anc = np.zeros((len(parents), len(parents)))
    for j, p in enumerate(parents):
        if p >= 0:
            anc[j] = anc[p]
            anc[j, p] = 1.0
    return anc


@functools.lru_cache(maxsize=16)
def _depth_levels(parents: tuple[int, ...]) -> list[np.ndarray]:
    depth = np.zeros(len(parents), dtype=np.int64)
    for j, p in enumerate(parents):
        depth[j] = 0 if p < 0 else depth[p] + 1
    return [np.flatnonzero(depth == d) for d in range(int(depth.max()) + 1)]


def local_from_global_rotations(parents: np.ndarray, global_rotations: np.ndarray) -> np.ndarray:
    """Local rotations (..., n_joints, 4) from global ones (..., n_joints, 4)."""
    g = np.asarray(global_rotations, dtype=np.float64)
    local = np.array(g)
    for j, p in enumerate(parents):
        if p >= 0:
            local[..., j, :] = quat.multiply(quat.conjugate(g[..., p, :]), g[..., j, :])
    return local
