"""Online lazy neighbourhood graph (OLNG): temporally coherent choice among retrieved poses.

Tautges et al. 2011 [TZK+11]; the seed's §5.4 and eq. 5.5.

Why
---
A kNN search (``retrieval.py``) looks at one video frame at a time. With only a few 2D points
per frame many knowledge-base poses fit about equally well, and noise lets an unrelated pose
win now and then: the top hit jumps between clips from frame to frame. Real motion is
continuous, so a neighbour that belongs to a *run* of neighbours - the same MoCap clip playing
forward over several consecutive video frames - is far more trustworthy than an isolated hit,
even if the isolated hit is a little closer in 2D.

The graph
---------
- A *node* is one retrieved neighbour of one video frame t: a knowledge-base pose h (a frame of
  some MoCap clip), the virtual camera c it was seen by, and its feature distance d(t, k). Each
  video frame contributes its K nodes.
- An *edge* joins node k' of frame t-1 to node k of frame t when the two could be consecutive
  moments of one motion: both poses come from the same clip, the clip advances by 0, 1 or 2
  frames (``max_step``), and the cameras are equal or neighbours on the camera grid (azimuth
  and elevation each differ by at most one grid step; azimuth wraps at 360). The seed allows
  the dynamic-time-warping steps (1, 0) "video advances, clip holds" = advance 0, (1, 1) "both
  advance" = advance 1, and (0, 1) "clip advances within one video frame"; that last step
  would put two nodes in one frame, so here it is folded into the next edge as an advance of 2.
  Together these let the video play the clip at 0 to 2 times its speed.
- A *path* is a chain of edges through consecutive frames. Its *cost* is the sum of the node
  distances along it over the last Z frames (the window, default 8). A path may also start at
  any node; it then pays a *start penalty* for every earlier window frame it does not cover,
  one per-frame penalty each (default: the 90th-percentile distance of that frame's
  neighbours). So a node with no temporal support costs as if it had been matched by poor
  neighbours in all earlier window frames, while a node continuing a good run accumulates only
  small distances.

The graph is *lazy* because only the K retrieved nodes per frame exist (never the whole
database), and *online* because it is updated frame by frame: each new node takes the cheapest
of its predecessors' paths (dynamic programming, G(t, k) = d(t, k) + min over predecessors), and
each node remembers the last Z per-frame costs along its best path so the part older than the
window can be dropped as the window slides.

Output
------
Per frame the K-hat nodes (default 256) with the lowest path cost G are selected and weighted
by eq. 5.5, w = 1 - (G - min G) / max(G - min G): the best path gets weight 1, the worst
selected one weight 0 (all weights 1 when all costs are equal). The local pose model uses these
weighted neighbours. A frame without neighbours (no complete feature set) breaks continuity:
it resets the graph and the next frame starts afresh.
"""

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import InputError
from .knowledge_base import KnowledgeBase


def camera_adjacency(cameras: np.ndarray) -> np.ndarray:
    """Which cameras are equal or neighbours on the azimuth x elevation grid.

    The grid steps are the smallest gaps between distinct azimuths (wrapping at 360) and
    between distinct elevations; cameras are adjacent when both angles differ by at most one
    step (a single azimuth or elevation value makes that angle free).

    Parameters
    ----------
    cameras : (C, 2) azimuth, elevation in degrees.

    Returns
    -------
    (C, C) bool, symmetric, True on the diagonal.
    """
    cameras = np.asarray(cameras, dtype=np.float64)
    if cameras.ndim != 2 or cameras.shape[1] != 2 or not len(cameras):
        raise InputError(f"expected cameras of shape (n_cameras, 2), got {cameras.shape}")
    az = np.mod(cameras[:, 0], 360.0)
    el = cameras[:, 1]
    d_az = np.abs(az[:, None] - az[None, :])
    d_az = np.minimum(d_az, 360.0 - d_az)
    d_el = np.abs(el[:, None] - el[None, :])
    u_az = np.unique(np.round(az, 9))
    u_el = np.unique(np.round(el, 9))
    step_az = np.min(np.diff(np.append(u_az, u_az[0] + 360.0))) if len(u_az) > 1 else 360.0
    step_el = np.min(np.diff(u_el)) if len(u_el) > 1 else np.inf
    tol = 1e-6
    return (d_az <= step_az + tol) & (d_el <= step_el + tol)


@dataclass(frozen=True)
class Selection:
    """The K-hat best OLNG nodes per frame, best first.

    Attributes
    ----------
    poses : (M, K_hat) int64 knowledge-base pose indices; -1 in invalid frames.
    cameras : (M, K_hat) int64 camera indices; -1 in invalid frames.
    costs : (M, K_hat) float64 windowed path costs G; inf in invalid frames.
    weights : (M, K_hat) float64 eq. 5.5 weights in [0, 1], 1 for the best; 0 in invalid frames.
    distances : (M, K_hat) float64 feature distances of the nodes; inf in invalid frames.
    valid : (M,) bool, False for frames that had no neighbours.
    """

    poses: np.ndarray
    cameras: np.ndarray
    costs: np.ndarray
    weights: np.ndarray
    distances: np.ndarray
    valid: np.ndarray

    def __len__(self) -> int:
        return len(self.poses)


def _camera_neighbour_table(cameras: np.ndarray) -> np.ndarray:
    """(C, max degree) int32: row c lists the cameras adjacent to camera c (itself included),
    padded with a dummy camera C that no node has, so a padded entry finds no node."""
    adjacency = camera_adjacency(cameras)
    degree = adjacency.sum(axis=1)
    n_cameras = len(cameras)
    table = np.full((n_cameras, int(degree.max())), n_cameras, dtype=np.int32)
    for c in range(n_cameras):  # C is small (a few hundred)
        table[c, : degree[c]] = np.flatnonzero(adjacency[c])
    return table


def _pose_back_table(clip: np.ndarray, frame: np.ndarray, max_step: int) -> np.ndarray:
    """(max_step + 1, N) index of the pose s frames earlier in the same clip, -1 if none."""
    stride = int(frame.max()) + 1 + max_step  # the offset keeps frame - s inside its clip
    key = clip * stride + frame + max_step
    order = np.argsort(key, kind="stable")
    sorted_key = key[order]
    back = np.empty((max_step + 1, len(key)), dtype=np.int64)
    for s in range(max_step + 1):
        i = np.minimum(np.searchsorted(sorted_key, key - s), len(key) - 1)
        back[s] = np.where(sorted_key[i] == key - s, order[i], -1)
    return back


def concatenated(selections: list[Selection]) -> Selection:
    return Selection(
        *(
            np.concatenate([getattr(s, f) for s in selections])
            for f in Selection.__dataclass_fields__
        )
    )


class OnlineLazyNeighbourhoodGraph:
    """Frame-by-frame OLNG over a knowledge base (see the module docstring).

    Parameters
    ----------
    kb : knowledge base with ``clip_of_pose`` (N,), ``frame_of_pose`` (N,), ``cameras`` (C, 2).
    window : Z, frames a path cost looks back (>= 1; 1 means no temporal smoothing).
    k_hat : nodes selected per frame (fewer if a frame has fewer neighbours).
    max_step : largest clip-frame advance along an edge (>= 0).
    penalty_quantile : per-frame start penalty as this quantile of the frame's distances.
    penalty : fixed per-frame start penalty instead of the quantile, if given.
    reverse : True for a graph fed the video backwards: an edge then plays the clip backwards
        too (node k' of the frame pushed before is 0..``max_step`` clip frames *later*).
    """

    def __init__(
        self,
        kb: KnowledgeBase,
        window: int = 8,
        k_hat: int = 256,
        max_step: int = 2,
        penalty_quantile: float = 0.9,
        penalty: float | None = None,
        reverse: bool = False,
    ) -> None:
        for name, value, low in (
            ("window", window, 1),
            ("k_hat", k_hat, 1),
            ("max_step", max_step, 0),
        ):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
                raise InputError(f"expected an integer {name} >= {low}, got {value!r}")
        if not 0.0 <= penalty_quantile <= 1.0:
            raise InputError(f"expected penalty_quantile in [0, 1], got {penalty_quantile!r}")
        if penalty is not None and not (np.isfinite(penalty) and penalty >= 0):
            raise InputError(f"expected a finite penalty >= 0, got {penalty!r}")
        clip = np.asarray(kb.clip_of_pose, dtype=np.int64)
        frame = np.asarray(kb.frame_of_pose, dtype=np.int64)
        if clip.ndim != 1 or clip.shape != frame.shape or not len(clip):
            raise InputError(
                f"expected clip_of_pose and frame_of_pose of one shape (n_poses,), got "
                f"{clip.shape} and {frame.shape}"
            )
        if frame.min() < 0 or clip.min() < 0:
            raise InputError("expected non-negative clip_of_pose and frame_of_pose")
        self.window = int(window)
        self.k_hat = int(k_hat)
        self.max_step = int(max_step)
        self.penalty_quantile = float(penalty_quantile)
        self.penalty = None if penalty is None else float(penalty)
        self.n_poses = len(clip)
        self.n_cameras = len(kb.cameras)
        self.reverse = bool(reverse)
        # Backwards, "s frames earlier" in the mirrored frame numbering is s frames later.
        self._back = _pose_back_table(
            clip, frame.max() - frame if self.reverse else frame, self.max_step
        )
        self._camera_neighbours = _camera_neighbour_table(kb.cameras)
        # Direct-address lookup of the previous frame's nodes (no hashing, no sorting):
        # group_of_pose[h] = a previous-frame node index j with pose h (-1: pose absent), and
        # node_of_slot[j * (C + 1) + c] = the previous-frame node with pose h_j and camera c.
        # Both end in entries that stay -1: index -1 (no pose) reads group -1, and group -1
        # reads slots -(C + 1)..-1, the last C + 1 entries, which no node ever fills.
        self._stride = self.n_cameras + 1
        self._group_of_pose = np.full(self.n_poses + 1, -1, dtype=np.int32)
        self._node_of_slot = np.full(self._stride, -1, dtype=np.int32)
        self._prev_poses = np.empty(0, dtype=np.int64)
        self._prev_slots = np.empty(0, dtype=np.int64)
        self.reset()

    def reset(self) -> None:
        """Forget all paths: the next frame starts every path afresh."""
        self._group_of_pose[self._prev_poses] = -1
        self._node_of_slot[self._prev_slots] = -1
        self._prev_poses = np.empty(0, dtype=np.int64)
        self._prev_slots = np.empty(0, dtype=np.int64)
        self._rings = np.empty((0, self.window))  # previous nodes' last Z costs, oldest first
        self._tails = np.full(1, np.inf)  # their ring sums without the oldest entry; inf last
        self._penalties = np.zeros(self.window - 1)  # last Z-1 frame penalties, 0 before reset
        # Of the last frame pushed: each node's predecessor in the frame before (-1: its path
        # starts there) and the frame's start penalty (NaN for a frame without neighbours).
        # With the distances they determine the graph's state (``olng_history``).
        self.links = np.empty(0, dtype=np.int32)
        self.last_penalty = np.nan

    def state(self) -> dict[str, np.ndarray]:
        """The graph's memory of the last frame pushed (its nodes, their windowed costs and the
        recent start penalties), copied: :meth:`restore` takes it back, e.g. to run a stretch of
        frames again (``selection.select_windows``). About K x (window + 3) numbers."""
        return {
            "poses": self._prev_poses.copy(),
            "slots": self._prev_slots.copy(),
            "rings": self._rings.copy(),
            "tails": self._tails.copy(),
            "penalties": self._penalties.copy(),
        }

    def restore(self, state: dict[str, np.ndarray]) -> None:
        """Go back to a :meth:`state` of this graph: the next frame continues from there."""
        self._group_of_pose[self._prev_poses] = -1
        self._node_of_slot[self._prev_slots] = -1
        poses, slots = state["poses"].astype(np.int64), state["slots"].astype(np.int64)
        k = len(poses)
        if len(self._node_of_slot) < (k + 1) * self._stride:
            self._node_of_slot = np.full((k + 1) * self._stride, -1, dtype=np.int32)
        nodes = np.arange(k)
        self._group_of_pose[poses] = nodes  # the same writes as _remember: the same groups
        self._node_of_slot[slots] = nodes
        self._prev_poses, self._prev_slots = poses, slots
        self._rings = np.array(state["rings"], dtype=np.float64)
        self._tails = np.array(state["tails"], dtype=np.float64)
        self._penalties = np.array(state["penalties"], dtype=np.float64)

    def resume(self, poses, cameras, rings: np.ndarray, penalties: np.ndarray) -> None:
        """Continue after a frame of nodes ``poses``, ``cameras`` (K,) whose windowed costs were
        ``rings`` (K, window), the last window - 1 start penalties ``penalties``: the state
        :meth:`push` leaves, rebuilt from a record of the frames (``olng_history``)."""
        self._remember(np.asarray(poses, np.int64), np.asarray(cameras, np.int64), rings)
        self._penalties = np.array(penalties, dtype=np.float64)

    def _gap(self, k: int) -> Selection:
        self.reset()
        self.links, self.last_penalty = np.full(k, -1, dtype=np.int32), np.nan
        return empty_selection(min(self.k_hat, k))

    def _check(self, poses: Any, cameras: Any, distances: Any) -> tuple[np.ndarray, ...]:
        poses = np.asarray(poses)
        cameras = np.asarray(cameras)
        distances = np.asarray(distances, dtype=np.float64)
        if (
            poses.ndim != 1
            or not len(poses)
            or cameras.shape != poses.shape
            or distances.shape != poses.shape
        ):
            raise InputError(
                f"expected poses, cameras, distances of one shape (K,), got {poses.shape}, "
                f"{cameras.shape}, {distances.shape}"
            )
        if not (
            np.issubdtype(poses.dtype, np.integer) and np.issubdtype(cameras.dtype, np.integer)
        ):
            raise InputError(
                f"expected integer poses and cameras, got {poses.dtype} and {cameras.dtype}"
            )
        poses, cameras = poses.astype(np.int64), cameras.astype(np.int64)
        if np.all(poses < 0):
            return poses, cameras, distances  # a frame without neighbours
        if poses.min() < 0 or poses.max() >= self.n_poses:
            raise InputError(
                f"expected poses in [0, {self.n_poses}), got {poses.min()}..{poses.max()}"
            )
        if cameras.min() < 0 or cameras.max() >= self.n_cameras:
            raise InputError(
                f"expected cameras in [0, {self.n_cameras}), got {cameras.min()}..{cameras.max()}"
            )
        if not np.all(np.isfinite(distances)) or distances.min() < 0:
            raise InputError("expected finite, non-negative distances")
        return poses, cameras, distances

    def push(self, poses: np.ndarray, cameras: np.ndarray, distances: np.ndarray) -> Selection:
        """Add the next frame's K neighbours and select its K-hat best.

        Parameters
        ----------
        poses : (K,) knowledge-base pose indices; all -1 marks a frame without neighbours
            (what ``query_tracks`` returns for invalid frames), which resets the graph.
        cameras : (K,) camera indices.
        distances : (K,) feature distances.

        Returns
        -------
        Selection with arrays of shape (1, min(k_hat, K)).
        """
        poses, cameras, distances = self._check(poses, cameras, distances)
        if np.all(poses < 0):
            return self._gap(len(poses))
        costs = self._path_costs(poses, cameras, distances)
        return best_selection(poses, cameras, distances, costs, self.k_hat)

    def path_costs(self, poses: np.ndarray, cameras: np.ndarray, distances: np.ndarray):
        """Like :meth:`push`, but return every node's windowed path cost G, (K,) — inf for a
        frame without neighbours (which resets the graph)."""
        poses, cameras, distances = self._check(poses, cameras, distances)
        if np.all(poses < 0):
            self._gap(len(poses))
            return np.full(len(poses), np.inf)
        return self._path_costs(poses, cameras, distances)

    def _path_costs(self, poses: np.ndarray, cameras: np.ndarray, distances: np.ndarray):
        k = len(poses)
        start = self._penalties.sum()
        prefix = np.broadcast_to(self._penalties, (k, self.window - 1))
        path = np.full(k, start)  # cost of the best path up to t-1 (inside the window)
        links = np.full(k, -1, dtype=np.int32)
        if len(self._prev_poses) and self.window > 1:
            best, pred = self._best_predecessors(poses, cameras)
            extend = best <= start  # ties keep continuity
            path = np.where(extend, best, start)
            prefix = np.where(extend[:, None], self._rings[pred, 1:], prefix)
            links = np.where(extend, pred, -1).astype(np.int32)
        rings = np.empty((k, self.window))
        rings[:, :-1] = prefix
        rings[:, -1] = distances
        costs = path + distances
        self._remember(poses, cameras, rings)
        p = (
            self.penalty
            if self.penalty is not None
            else np.quantile(distances, self.penalty_quantile)
        )
        if self.window > 1:
            self._penalties = np.append(self._penalties[1:], p)
        self.links, self.last_penalty = links, float(p)
        return costs

    def _remember(self, poses: np.ndarray, cameras: np.ndarray, rings: np.ndarray) -> None:
        """Index this frame's nodes for the next frame's predecessor lookup."""
        k = len(poses)
        self._group_of_pose[self._prev_poses] = -1
        self._node_of_slot[self._prev_slots] = -1
        if len(self._node_of_slot) < (k + 1) * self._stride:
            self._node_of_slot = np.full((k + 1) * self._stride, -1, dtype=np.int32)
        nodes = np.arange(k)
        self._group_of_pose[poses] = nodes  # duplicates: the last write names the group
        slots = self._group_of_pose[poses] * self._stride + cameras
        self._node_of_slot[slots] = nodes
        self._prev_poses, self._prev_slots = poses, slots
        self._rings = rings
        self._tails = np.append(rings[:, 1:].sum(axis=1), np.inf)  # index -1 -> no predecessor

    def _best_predecessors(
        self, poses: np.ndarray, cameras: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Cheapest predecessor per node among the previous frame's nodes.

        Parameters
        ----------
        poses, cameras : (K,) this frame's nodes.

        Returns
        -------
        (K,) the best predecessor's path cost without its oldest ring entry (inf if none), and
        (K,) its node index in the previous frame (-1 if none).
        """
        back = self._back[:, poses].T  # (K, S) pose s clip frames earlier, -1 if none
        group = self._group_of_pose[back]  # (K, S), -1: not among the previous nodes
        nbrs = self._camera_neighbours[cameras]  # (K, D), padded with the dummy camera
        slots = group[:, :, None] * self._stride + nbrs[:, None, :]  # (K, S, D)
        node = self._node_of_slot[slots].reshape(len(poses), -1)  # -1 where none
        value = self._tails[node]
        j = value.argmin(axis=1)
        rows = np.arange(len(poses))
        return value[rows, j], node[rows, j]


def empty_selection(n: int) -> Selection:
    """The (1, n) selection of a frame without neighbours (-1 / inf / 0)."""
    return Selection(
        poses=np.full((1, n), -1, dtype=np.int64),
        cameras=np.full((1, n), -1, dtype=np.int64),
        costs=np.full((1, n), np.inf),
        weights=np.zeros((1, n)),
        distances=np.full((1, n), np.inf),
        valid=np.zeros(1, dtype=bool),
    )


def best_selection(poses, cameras, distances, costs, k_hat: int) -> Selection:
    """The k_hat nodes of one frame with the lowest cost, weighted by eq. 5.5; (1, n) arrays."""
    n = min(k_hat, len(costs))
    chosen = np.argpartition(costs, n - 1)[:n] if n < len(costs) else np.arange(n)
    chosen = chosen[np.argsort(costs[chosen], kind="stable")]
    g = costs[chosen]
    span = g[-1] - g[0]
    weights = 1.0 - (g - g[0]) / span if span > 0 else np.ones(n)
    return Selection(
        poses=poses[chosen][None],
        cameras=cameras[chosen][None],
        costs=g[None],
        weights=weights[None],
        distances=distances[chosen][None],
        valid=np.ones(1, dtype=bool),
    )
