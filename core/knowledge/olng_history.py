"""The history of a clip's OLNG (online lazy neighbourhood graph): every frame's kNN answer and
path costs as the graph ran, so that after the tracks of a few frames change only the part of
the graph they reach is run again (*Re-solve Around Frame*, ``core/solve/resolve_cache.py``).

What the graph remembers after a frame, its *state* (``OnlineLazyNeighbourhoodGraph.state``), is
each node's last Z path costs (Z the window) and the last Z - 1 start penalties. Those costs are
copies of node distances along each node's best path, so the state after frame u follows from
the frames u - Z + 1 .. u alone: their distances and start penalties, and which predecessor each
of their nodes took (the graph's ``links``). :class:`OLNGHistory` keeps, per frame, the kNN
answer (poses, cameras, distances (M, K)), the start penalty and, per pass (forward; backward for
the two-way graph), the path costs and links (M, K).

:meth:`OLNGHistory.update` takes new kNN answers for some frames. A pass starts again from the
state rebuilt just before the first changed frame and runs until its state is the recorded one
again: Z frames after the last changed frame with the same links over their last Z - 1 frames.
From there on every cost is the recorded one. Each frame whose costs changed gets its selection
again (the two-way score ahead + behind - d, as ``selection.select_windows``). The result is the
same, bit for bit, as running the graph over the whole clip with the new answers
(``tests/core/test_olng_history.py``).

Memory: 40 bytes per neighbour and frame (two-way), 160 KiB per frame at K = 4096.
"""

from dataclasses import dataclass

import numpy as np

from .knowledge_base import KnowledgeBase
from .olng import OnlineLazyNeighbourhoodGraph, Selection, best_selection, empty_selection
from .retrieval import Neighbours

BYTES_PER_NEIGHBOUR = 40
"""Per frame and kNN neighbour: pose, camera (int32), distance (float64), and per pass the path
cost (float64) and link (int32)."""


@dataclass(frozen=True)
class GraphSettings:
    """The OLNG's settings (``OnlineLazyNeighbourhoodGraph``), whether it runs both ways, and
    whether it runs at all (``use_olng`` False: each frame keeps its K_hat nearest, weight 1)."""

    use_olng: bool = True
    window: int = 8
    k_hat: int = 256
    max_step: int = 2
    penalty_quantile: float = 0.9
    penalty: float | None = None
    two_way: bool = False

    def graph(self, kb: KnowledgeBase, reverse: bool = False) -> OnlineLazyNeighbourhoodGraph:
        return OnlineLazyNeighbourhoodGraph(
            kb,
            self.window,
            self.k_hat,
            self.max_step,
            self.penalty_quantile,
            self.penalty,
            reverse=reverse,
        )


class OLNGHistory:
    """A clip's kNN answers and OLNG passes, frame by frame (see the module docstring).

    Attributes
    ----------
    poses, cameras : (M, K) int32, -1 in frames without neighbours; distances : (M, K) float64,
    inf there; valid : (M,) bool; penalty : (M,) start penalties (NaN in invalid frames).
    costs, links : {"forward", "backward"} -> (M, K) path costs, predecessor links (-1: the path
    starts in that frame); "backward" only for a two-way graph.
    selection : the Selection of every frame (M, K_hat), as ``selection.select_windows`` gives.
    ran : {pass: (M,) bool} the frames the last :meth:`update` ran each pass through again.
    """

    def __init__(self, n_frames: int, k: int, settings: GraphSettings) -> None:
        m = n_frames
        self.settings = settings
        self.poses = np.full((m, k), -1, dtype=np.int32)
        self.cameras = np.full((m, k), -1, dtype=np.int32)
        self.distances = np.full((m, k), np.inf)
        self.valid = np.zeros(m, dtype=bool)
        self.penalty = np.full(m, np.nan)
        passes = ("forward", "backward") if settings.two_way else ("forward",)
        passes = passes if settings.use_olng else ()
        self.costs = {p: np.full((m, k), np.inf) for p in passes}
        self.links = {p: np.full((m, k), -1, dtype=np.int32) for p in passes}
        kh = min(settings.k_hat, k)
        self.ran: dict[str, np.ndarray] = {}
        self._graphs: dict[str, OnlineLazyNeighbourhoodGraph] = {}
        # the kNN answers before a motion-window rerank (``RawAnswers``), when the graph's
        # answers are reranked ones; None when the graph takes the kNN answers themselves
        self.raw: RawAnswers | None = None
        self.selection = Selection(
            np.full((m, kh), -1, dtype=np.int64),
            np.full((m, kh), -1, dtype=np.int64),
            np.full((m, kh), np.inf),
            np.zeros((m, kh)),
            np.full((m, kh), np.inf),
            np.zeros(m, dtype=bool),
        )

    def __len__(self) -> int:
        return len(self.valid)

    @staticmethod
    def nbytes(n_frames: int, k: int) -> int:
        """Bytes a two-way history of ``n_frames`` frames at ``k`` neighbours holds."""
        return n_frames * k * BYTES_PER_NEIGHBOUR

    # -- recording, called by selection.select_windows as the graph runs -----------------------

    def record_frames(self, a: int, frames) -> None:
        """The kNN answer of frames a.. (poses, cameras, distances (n, K), valid (n,))."""
        n = len(frames.valid)
        valid = np.asarray(frames.valid, dtype=bool)
        self.valid[a : a + n] = valid
        self.poses[a : a + n] = np.where(valid[:, None], frames.poses, -1)
        self.cameras[a : a + n] = np.where(valid[:, None], frames.cameras, -1)
        self.distances[a : a + n] = np.where(valid[:, None], frames.distances, np.inf)

    def record_pass(self, name: str, t: int, costs, graph) -> None:
        """Frame t's path costs (K,) in pass ``name`` and the graph's links and penalty."""
        self.costs[name][t] = costs
        self.links[name][t] = graph.links
        self.penalty[t] = graph.last_penalty

    def record_selection(self, a: int, sel: Selection) -> None:
        """The selection of frames a.. (n, K_hat)."""
        for f in Selection.__dataclass_fields__:
            getattr(self.selection, f)[a : a + len(sel)] = getattr(sel, f)

    # -- the update ----------------------------------------------------------------------------

    def frame(self, t: int):
        """Frame t as the graph takes it: poses, cameras (K,) int64 and distances (K,)."""
        return self.poses[t].astype(np.int64), self.cameras[t].astype(np.int64), self.distances[t]

    def update(self, kb: KnowledgeBase, frames: np.ndarray, answers) -> np.ndarray:
        """Take new kNN ``answers`` (poses, cameras, distances (n, K), valid (n,)) of ``frames``
        (n,) ascending, run the graph again where they reach and select again there. ``kb``:
        the knowledge base the history was recorded on.

        Returns
        -------
        (M,) bool: the frames whose selection changed.
        """
        frames = np.asarray(frames, dtype=np.int64)
        before = {f: getattr(self.selection, f).copy() for f in ("poses", "cameras", "weights")}
        old_valid = self.selection.valid.copy()
        for i, t in enumerate(frames):
            self.record_frames(int(t), _Answer.one(answers, i))
        touched = np.zeros(len(self), dtype=bool)
        touched[frames] = True
        self.ran = {}
        if len(frames):
            for name in self.costs:
                self.ran[name] = self._rerun(kb, name, frames)
                touched |= self.ran[name]
        for t in np.flatnonzero(touched):
            self.select_frame(int(t))
        changed = self.selection.valid != old_valid
        for f, old in before.items():
            changed |= np.any(getattr(self.selection, f) != old, axis=1)
        return changed

    def select_frame(self, t: int) -> None:
        """Frame t's selection from its recorded costs (as ``select_windows``)."""
        kh = self.selection.poses.shape[1]
        if not self.valid[t]:
            sel = empty_selection(kh)
        elif not self.costs:  # no OLNG: the K_hat nearest
            p, c, d = self.frame(t)
            sel = Selection(
                p[None, :kh],
                c[None, :kh],
                d[None, :kh],
                np.ones((1, kh)),
                d[None, :kh],
                np.ones(1, dtype=bool),
            )
        else:
            p, c, d = self.frame(t)
            g = self.costs["forward"][t]
            if "backward" in self.costs:
                g = g + self.costs["backward"][t] - d
            sel = best_selection(p, c, d, g, kh)
        self.record_selection(t, sel)

    def _rerun(self, kb: KnowledgeBase, name: str, changed: np.ndarray) -> np.ndarray:
        """Run pass ``name`` again from before its first changed frame until its state is the
        recorded one; (M,) bool of the frames run."""
        m, z = len(self), self.settings.window
        order = np.arange(m) if name == "forward" else np.arange(m)[::-1]
        at = np.empty(m, dtype=np.int64)
        at[order] = np.arange(m)  # frame -> its place in this pass
        places = np.sort(at[changed])
        if name not in self._graphs:  # its tables are the knowledge base's: built once
            self._graphs[name] = self.settings.graph(kb, reverse=name == "backward")
        graph = self._graphs[name]
        run = np.zeros(m, dtype=bool)
        u, same = self._start(graph, order, int(places[0])), 0
        while u < m:
            t = int(order[u])
            old_links = self.links[name][t].copy()
            costs = graph.path_costs(*self.frame(t))
            self.record_pass(name, t, costs, graph)
            run[t] = True
            # links as recorded over the last Z - 1 frames, none of the last Z changed: the
            # state after u is the recorded one, and so is everything up to the next change
            same = same + 1 if np.array_equal(graph.links, old_links) else 0
            if u - places[places <= u].max() >= z and same >= z - 1:
                later = places[places > u]
                if not len(later):
                    break
                u, same = self._start(graph, order, int(later[0])), 0
                continue
            u += 1
        return run

    def _start(self, graph: OnlineLazyNeighbourhoodGraph, order: np.ndarray, u: int) -> int:
        """``graph`` as it was before place u of its pass (rebuilt from the record); u."""
        if u > 0:
            self._restore(graph, order, u - 1)
        else:
            graph.reset()
        return u

    def _restore(self, graph: OnlineLazyNeighbourhoodGraph, order: np.ndarray, u: int) -> None:
        """Put ``graph`` in its state after the frame at place u of the pass, rebuilt from the
        record of the frames at places u - Z + 1 .. u."""
        z = self.settings.window
        name = "backward" if graph.reverse else "forward"
        t = int(order[u])
        if not self.valid[t]:
            graph.reset()
            return
        v0 = u
        while v0 > 0 and u - v0 < z - 1 and self.valid[order[v0 - 1]]:
            v0 -= 1  # the earliest frame still in the state (none before a reset)
        penalties = np.zeros(max(z - 1, 0))  # as the graph appends them; zeros after a reset
        for w in range(max(0, v0 - (z - 1)), v0):
            valid = self.valid[order[w]]
            penalties = (
                _appended(penalties, self.penalty[order[w]]) if valid else np.zeros_like(penalties)
            )
        # The costs before v0 (NaN) are read only where frame v0's nodes extend paths, v0 is
        # then u - Z + 1, and those entries have left the rings by frame u.
        rings = np.full((self.poses.shape[1], z), np.nan)
        for w in range(v0, u + 1):
            links = self.links[name][order[w]]
            prefix = np.where(
                (links >= 0)[:, None], rings[np.maximum(links, 0), 1:], penalties[None, :]
            )
            rings = np.concatenate([prefix, self.distances[order[w]][:, None]], axis=1)
            penalties = _appended(penalties, self.penalty[order[w]])
        p, c, _ = self.frame(t)
        graph.resume(p, c, rings, penalties)


class RawAnswers:
    """A clip's kNN answers before the motion-window rerank (``knowledge.motion_window``), (M, K):
    what a re-solve reranks again around the frames whose tracks changed."""

    def __init__(self, n_frames: int, k: int) -> None:
        m = n_frames
        self.rows = np.full((m, k), -1, dtype=np.int64)
        self.distances = np.full((m, k), np.inf)
        self.feature_set = np.full(m, "", dtype=object)
        self.valid = np.zeros(m, dtype=bool)

    def put(self, a: int, nb: Neighbours) -> None:
        """The answer (n frames) of frames a .. a + n - 1."""
        n = len(nb.valid)
        self.rows[a : a + n] = nb.rows
        self.distances[a : a + n] = nb.distances
        self.feature_set[a : a + n] = nb.feature_set
        self.valid[a : a + n] = nb.valid

    def get(self, a: int, b: int, n_cameras: int) -> Neighbours:
        """Frames a .. b - 1 as a ``retrieval.Neighbours``."""
        rows, valid = self.rows[a:b], self.valid[a:b]
        return Neighbours(
            rows=rows,
            poses=np.where(valid[:, None], rows // n_cameras, -1),
            cameras=np.where(valid[:, None], rows % n_cameras, -1),
            distances=self.distances[a:b],
            feature_set=self.feature_set[a:b],
            valid=valid,
        )


def _appended(penalties: np.ndarray, p: float) -> np.ndarray:
    """The last Z - 1 start penalties after one more frame's (as the graph keeps them)."""
    return np.append(penalties[1:], p) if len(penalties) else penalties


@dataclass(frozen=True)
class _Answer:
    """One frame of a kNN answer, shaped as ``select_windows``' frames (1, K)."""

    poses: np.ndarray
    cameras: np.ndarray
    distances: np.ndarray
    valid: np.ndarray

    @classmethod
    def one(cls, answers, i: int) -> "_Answer":
        return cls(
            np.asarray(answers.poses[i : i + 1]),
            np.asarray(answers.cameras[i : i + 1]),
            np.asarray(answers.distances[i : i + 1]),
            np.asarray(answers.valid[i : i + 1], dtype=bool),
        )
