"""The OLNG over a clip: each frame's K-hat neighbours selected from its retrieved ones.

:func:`select_neighbours` runs the online lazy neighbourhood graph (``olng``) over a whole clip's
kNN answer; :func:`select_windows` does the same a window of frames at a time, asking for each
window's kNN answer only when it needs it, so a long clip never holds them all (the video
solver's stream, ``core/solve/windows.py``). With ``two_way`` a second graph runs over the video
backwards and each node is scored by its best path back and ahead.
"""

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from .knowledge_base import KnowledgeBase
from .olng import (
    OnlineLazyNeighbourhoodGraph,
    Selection,
    best_selection,
    concatenated,
    empty_selection,
)
from .retrieval import Neighbours


def select_neighbours(
    kb: KnowledgeBase,
    neighbours: Neighbours,
    window: int = 8,
    k_hat: int = 256,
    max_step: int = 2,
    penalty_quantile: float = 0.9,
    penalty: float | None = None,
    two_way: bool = False,
    progress=None,
) -> Selection:
    """Run the OLNG over a whole clip of retrieved neighbours.

    Parameters
    ----------
    kb : knowledge base (see :class:`OnlineLazyNeighbourhoodGraph`).
    neighbours : ``retrieval.Neighbours`` for M frames: poses, cameras, distances (M, K) and
        valid (M,); invalid frames reset the graph.
    window, k_hat, max_step, penalty_quantile, penalty : as for the graph.
    two_way : False is the seed's online graph (a node's cost looks back over the last
        ``window`` frames). True also runs a graph over the video backwards and scores each node
        by its best path through it, back and ahead: G = G_forward + G_backward - d(t, k), a
        window of 2 * window - 1 frames centred on t. Needs the whole clip (offline), and costs
        a second graph pass.
    progress : optional callable(fraction) called every 64 frames of each pass and at the end;
        raising from it stops the selection.

    Returns
    -------
    Selection with arrays of shape (M, min(k_hat, K)).
    """
    poses = np.asarray(neighbours.poses)
    if poses.ndim != 2 or not poses.shape[0]:
        raise InputError(f"expected neighbour poses of shape (n_frames, K), got {poses.shape}")
    m = len(poses)
    windows = select_windows(
        kb,
        lambda a, b: _slice(neighbours, a, b),
        m,
        m,
        window=window,
        k_hat=k_hat,
        max_step=max_step,
        penalty_quantile=penalty_quantile,
        penalty=penalty,
        two_way=two_way,
        progress=progress,
    )
    return concatenated([sel for _, sel in windows])


def _slice(neighbours, a: int, b: int):
    """Frames [a, b) of neighbours (anything with poses, cameras, distances, valid)."""
    return _Frames(
        np.asarray(neighbours.poses[a:b]),
        np.asarray(neighbours.cameras[a:b]),
        np.asarray(neighbours.distances[a:b]),
        np.asarray(neighbours.valid[a:b], dtype=bool),
    )


@dataclass(frozen=True)
class _Frames:
    """Frames of retrieved neighbours: poses, cameras, distances (n, K), valid (n,)."""

    poses: np.ndarray
    cameras: np.ndarray
    distances: np.ndarray
    valid: np.ndarray

    def frame(self, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Frame i's poses, cameras, distances (K,); all -1 / inf for a frame without any."""
        if self.valid[i]:
            return self.poses[i], self.cameras[i], self.distances[i]
        k = self.poses.shape[1]
        return np.full(k, -1, dtype=np.int64), np.full(k, -1, dtype=np.int64), np.full(k, np.inf)


def select_windows(
    kb: KnowledgeBase,
    frames_of,
    n_frames: int,
    window_frames: int,
    window: int = 8,
    k_hat: int = 256,
    max_step: int = 2,
    penalty_quantile: float = 0.9,
    penalty: float | None = None,
    two_way: bool = False,
    progress=None,
    keep=None,
    record=None,
):
    """:func:`select_neighbours` over a clip of ``n_frames``, a window of ``window_frames``
    frames at a time: yields (first frame, Selection of that window), in order.

    ``frames_of(a, b)`` gives the retrieved neighbours of frames [a, b) (poses, cameras,
    distances (b - a, K), valid (b - a,)), e.g. a kNN query of those frames, so that no more than
    one window of them is held at once. The graph carries its paths across the windows, so the
    selection is the same as over the whole clip at once. With ``two_way`` the backward graph
    runs first, from the clip's end, keeping its state at each window's end in ``keep`` (a dict
    by default; a store on disk for long clips: ``keep[i] = state``, ``keep[i]``); then each
    window is asked for again, the forward graph continues through it and the backward graph,
    restored to the window's end, runs through it once more. ``progress`` as for
    :func:`select_neighbours`. ``record``: an ``olng_history.OLNGHistory`` to keep every
    frame's kNN answer and path costs in (for a later ``OLNGHistory.update``).
    """
    settings = (window, k_hat, max_step, penalty_quantile, penalty)
    graph = OnlineLazyNeighbourhoodGraph(kb, *settings)
    starts = list(range(0, n_frames, window_frames))
    passes = 2 if two_way else 1

    def tick(done: int) -> None:  # done: frames through all passes so far
        if progress is not None and (done % 64 == 0 or done == passes * n_frames):
            progress(done / (passes * n_frames))

    if not two_way:
        for a in starts:
            nb = frames_of(a, min(a + window_frames, n_frames))
            out = []
            if record is not None:
                record.record_frames(a, nb)
            for i in range(len(nb.valid)):
                if record is None:
                    out.append(graph.push(*_Frames.frame(nb, i)))
                else:
                    out.append(_recorded_push(graph, nb, i, k_hat, record, a + i))
                tick(a + i + 1)
            yield a, concatenated(out)
        return
    back = OnlineLazyNeighbourhoodGraph(kb, *settings, reverse=True)
    keep = {} if keep is None else keep
    done = 0
    behind = None
    for w in reversed(range(len(starts))):  # the backward pass, from the clip's end
        a, b = starts[w], min(starts[w] + window_frames, n_frames)
        keep[w] = back.state()
        nb = frames_of(a, b)
        if record is not None:
            record.record_frames(a, nb)
        behind = []
        for i in reversed(range(b - a)):
            behind.append(back.path_costs(*_Frames.frame(nb, i)))
            if record is not None:
                record.record_pass("backward", a + i, behind[-1], back)
            done += 1
            tick(done)
        behind.reverse()
    for w, a in enumerate(starts):
        b = min(a + window_frames, n_frames)
        nb = frames_of(a, b) if w else nb  # window 0 is the backward pass's last
        ahead = []
        for i in range(b - a):
            ahead.append(graph.path_costs(*_Frames.frame(nb, i)))
            if record is not None:
                record.record_pass("forward", a + i, ahead[-1], graph)
            tick(n_frames + a + i + 1)
        if w:
            back.restore(keep[w])
            behind = [back.path_costs(*_Frames.frame(nb, i)) for i in reversed(range(b - a))]
            behind.reverse()
        yield a, _two_way_window(nb, ahead, behind, k_hat)


def _recorded_push(graph, nb, i: int, k_hat: int, record, t: int) -> Selection:
    """``graph.push`` of frame i of ``nb`` (the same selection), its costs kept in ``record``
    as frame t's."""
    p, c, d = (np.asarray(x) for x in _Frames.frame(nb, i))
    costs = graph.path_costs(p, c, d)
    record.record_pass("forward", t, costs, graph)
    if not nb.valid[i]:
        return empty_selection(min(k_hat, len(p)))
    return best_selection(
        p.astype(np.int64), c.astype(np.int64), d.astype(np.float64), costs, k_hat
    )


def _two_way_window(nb, ahead: list, behind: list, k_hat: int) -> Selection:
    """The two-way selection of a window of frames: each node scored by its best path back
    (``ahead``: the forward graph's costs, (K,) per frame) and ahead (``behind``: the backward
    graph's) through it, G = ahead + behind - d."""
    out = []
    for i in range(len(nb.valid)):
        p, c, d = (np.asarray(x) for x in _Frames.frame(nb, i))
        if not nb.valid[i]:
            out.append(empty_selection(min(k_hat, len(p))))
            continue
        d = d.astype(np.float64)
        out.append(
            best_selection(
                p.astype(np.int64), c.astype(np.int64), d, ahead[i] + behind[i] - d, k_hat
            )
        )
    return concatenated(out)
