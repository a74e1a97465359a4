"""The marker armature's skeleton: a marker set's ``[bones]`` as a rest pose and a posed motion.

A solved quadruped clip is marker positions; in Blender it becomes an armature whose bones run
from marker to marker (``presets/quadruped/<set>.toml`` ``[bones]``), plus a root bone at the
root marker (the withers) that carries the root motion and the heading. This module is that
armature's arithmetic, without Blender:

- rest pose: lengths are the median marker distances over the clip, directions the median
  direction of each bone in the normalised poses (heading removed, ch. 8.3), so the rest pose is
  the clip's typical standing pose facing +x; bones start at their head marker's rest position
  (children of the root start at the rest withers, above the ground at its median height);
- pose: the root bone turns with the heading and sits on the withers; every other bone sits on
  its head marker and turns by the smallest rotation (after the heading) that aims it at its
  tail marker. Heads are exact; a tail misses its marker by the bone's length noise only.

Bones are not connected (every head is placed), so the armature reproduces the markers whatever
the sources' bone length noise.
"""

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..retarget.foot_lock import rotation_between
from .markers import MarkerSet
from .normalisation import headings, rotation_z

ROOT_BONE = "root"
"""Name of the marker armature's root bone (at the root marker)."""

_ROOT_LENGTH = 0.25  # of the median root-to-heading marker distance (withers to sacrum)
_MIN_LENGTH = 1e-3  # metres: a shorter median distance gives this length (Blender drops 0)


@dataclass(frozen=True, eq=False)
class MarkerSkeleton:
    """The marker armature's bones: the root bone, then ``marker_set.bones`` in order.

    names: (B,) bone names; parents: (B,) parent index (-1 for the root bone);
    head_markers, tail_markers: (B,) marker indices (the root's tail marker is -1);
    rest_heads, rest_tails: (B, 3) rest pose, metres, Z up, facing +x; lengths: (B,).
    """

    names: tuple[str, ...]
    parents: np.ndarray
    head_markers: np.ndarray
    tail_markers: np.ndarray
    rest_heads: np.ndarray
    rest_tails: np.ndarray

    @property
    def lengths(self) -> np.ndarray:
        return np.linalg.norm(self.rest_tails - self.rest_heads, axis=-1)

    @property
    def rest_directions(self) -> np.ndarray:
        """(B, 3) unit rest directions."""
        return (self.rest_tails - self.rest_heads) / self.lengths[:, None]


def solved_frames(positions: np.ndarray, marker_set: MarkerSet) -> np.ndarray:
    """(n_frames,) bool: frames whose physical markers are all finite (the others are unsolved)."""
    p = check_marker_positions(positions, marker_set)
    physical = marker_set.index(marker_set.physical)
    return np.isfinite(p[:, physical]).all(axis=(1, 2))


def check_marker_positions(positions: np.ndarray, marker_set: MarkerSet) -> np.ndarray:
    """Positions (n_frames, n_markers, 3) as float64, InputError for any other shape or inf."""
    p = np.asarray(positions, dtype=np.float64)
    if p.ndim != 3 or p.shape[1:] != (marker_set.n_markers, 3) or p.shape[0] < 1:
        raise InputError(
            f"expected marker positions of shape (n_frames, {marker_set.n_markers}, 3) for "
            f"marker set {marker_set.name!r}, got {p.shape}"
        )
    if np.isinf(p).any():
        raise InputError("expected finite marker positions (NaN for unsolved), got inf")
    return p


def marker_skeleton(marker_set: MarkerSet, positions: np.ndarray) -> MarkerSkeleton:
    """The rest pose of ``marker_set``'s armature from a clip's marker positions.

    Parameters
    ----------
    marker_set : a set with a ``[bones]`` table.
    positions : (n_frames, n_markers, 3) metres, Z up; frames with a NaN marker are ignored.

    Returns
    -------
    MarkerSkeleton (B = 1 + len(marker_set.bones) bones).
    """
    if not marker_set.bones:
        raise InputError(
            f"{marker_set.path or marker_set.name}: expected a [bones] table to build an "
            "armature from, got none"
        )
    p = check_marker_positions(positions, marker_set)
    solved = solved_frames(p, marker_set)
    if not solved.any():
        raise InputError(
            f"expected at least one frame with every marker of set {marker_set.name!r}, got none"
        )
    p = p[solved]
    heading = headings(p, marker_set)
    root = marker_set.markers.index(marker_set.root)
    local = np.einsum("fij,fmj->fmi", rotation_z(-heading), p - p[:, root : root + 1])
    names = [ROOT_BONE, *(b.name for b in marker_set.bones)]
    parents = [-1, *(names.index(b.parent) if b.parent else 0 for b in marker_set.bones)]
    head_markers = [root, *(marker_set.markers.index(b.head) for b in marker_set.bones)]
    tail_markers = [-1, *(marker_set.markers.index(b.tail) for b in marker_set.bones)]
    rest = {root: np.array([0.0, 0.0, float(np.median(p[:, root, 2]))])}
    heads, tails = [rest[root]], []
    back = marker_set.markers.index(marker_set.heading)
    spine = float(np.median(np.linalg.norm(p[:, back] - p[:, root], axis=-1)))
    tails.append(rest[root] + [max(_ROOT_LENGTH * spine, _MIN_LENGTH), 0.0, 0.0])
    for h, t in zip(head_markers[1:], tail_markers[1:], strict=True):
        if h not in rest:
            raise InputError(
                f"{marker_set.name}: expected [bones] to start each bone at the root marker or "
                f"at a marker an earlier bone reaches, got {marker_set.markers[h]!r}"
            )
        d = local[:, t] - local[:, h]
        length = max(float(np.median(np.linalg.norm(d, axis=-1))), _MIN_LENGTH)
        unit = d / np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-12)
        direction = np.median(unit, axis=0)
        norm = np.linalg.norm(direction)
        direction = direction / norm if norm > 1e-9 else np.array([0.0, 0.0, -1.0])
        heads.append(rest[h])
        tails.append(rest[h] + length * direction)
        rest.setdefault(t, tails[-1])
    return MarkerSkeleton(
        names=tuple(names),
        parents=np.array(parents, np.int64),
        head_markers=np.array(head_markers, np.int64),
        tail_markers=np.array(tail_markers, np.int64),
        rest_heads=np.array(heads),
        rest_tails=np.array(tails),
    )


def marker_pose(
    skeleton: MarkerSkeleton,
    marker_set: MarkerSet,
    positions: np.ndarray,
    rest_rotations: np.ndarray,
) -> np.ndarray:
    """Armature-space bone matrices (F, B, 4, 4) that put the bones on the markers.

    Parameters
    ----------
    skeleton : from ``marker_skeleton``.
    positions : (F, n_markers, 3) solved frames only (no NaN), armature space.
    rest_rotations : (B, 3, 3) the bones' rest rotations (Blender's ``Bone.matrix_local``, Y
        along the bone, its roll included).

    Returns
    -------
    (F, B, 4, 4): the root bone turned by the heading about Z at the root marker; each other
    bone at its head marker, aimed at its tail marker.
    """
    p = check_marker_positions(positions, marker_set)
    if not np.isfinite(p[:, marker_set.index(marker_set.physical)]).all():
        raise InputError("expected marker positions of solved frames only, got NaN")
    turn = rotation_z(headings(p, marker_set))  # (F, 3, 3)
    n_frames, n_bones = len(p), len(skeleton.names)
    pose = np.zeros((n_frames, n_bones, 4, 4))
    pose[..., 3, 3] = 1.0
    pose[:, 0, :3, :3] = turn @ rest_rotations[0]
    pose[:, :, :3, 3] = p[:, skeleton.head_markers]
    for b in range(1, n_bones):
        want = p[:, skeleton.tail_markers[b]] - p[:, skeleton.head_markers[b]]
        turned = turn @ skeleton.rest_directions[b]
        aim = rotation_between(turned, want) @ turn
        pose[:, b, :3, :3] = aim @ rest_rotations[b]
    return pose


def markers_from_bones(
    skeleton: MarkerSkeleton, marker_set: MarkerSet, heads: np.ndarray, tails: np.ndarray
) -> np.ndarray:
    """Marker positions (..., n_markers, 3) from bone heads and tails (..., B, 3).

    A marker is the head of the first bone that starts there, else the tail of the bone that
    ends there; virtual markers follow from the physical ones by their specs.
    """
    from .markers import with_virtual

    index = {}
    for b in range(len(skeleton.names)):
        index.setdefault(int(skeleton.head_markers[b]), ("head", b))
    for b in range(1, len(skeleton.names)):
        index.setdefault(int(skeleton.tail_markers[b]), ("tail", b))
    physical = marker_set.index(marker_set.physical)
    shape = heads.shape[:-2]
    out = np.empty(shape + (len(physical), 3))
    for k, m in enumerate(physical):
        end, b = index[int(m)]
        out[..., k, :] = (heads if end == "head" else tails)[..., b, :]
    flat = out.reshape(-1, len(physical), 3)
    return with_virtual(flat, marker_set).reshape(shape + (marker_set.n_markers, 3))
