"""A long clip in windows: its neighbours retrieved and kept a window of frames at a time.

A video solve of M frames at K = 4096 would hold, for the whole clip at once, the kNN answer
(M, K) of rows, poses, cameras and distances and the two-way OLNG's path costs: about 340 KiB
per frame, 33 GiB for 100,000 frames. Streamed, each window of ``SolverConfig.stream_frames``
frames is queried, run through the OLNG (which carries its paths across the windows:
``selection.select_windows``) and reduced to its K-hat weighted neighbours, which go to a
:class:`WindowStore`: in memory for a clip of one window, else in a temporary folder. The camera
estimate and the frame-by-frame fit then read the store back one window at a time. What stays
for the whole clip is per frame a few numbers (the tracks, the camera, the result's rotations
and positions), so the memory is bounded by the window, not by the clip.

The result does not depend on the window: the kNN answers each frame on its own, and the OLNG
and the fit carry their state (paths, camera choice, the previous frames) from one window to
the next (``tests/core/test_windows.py`` compares 16-frame windows with one).
"""

import shutil
import tempfile
from pathlib import Path

import numpy as np

from ..formats.tracks import Tracks
from ..knowledge.knowledge_base import KnowledgeBase
from ..knowledge.retrieval import query_tracks
from ..knowledge.selection import select_windows
from .config import SolverConfig
from .neighbours import (
    WeightedNeighbours,
    check_tracks,
    motion_reranked,
    retriever_for,
    unweighted_neighbours,
)

_FIELDS = ("poses", "cameras", "weights", "valid")
WINDOW_BYTES = 256 << 20
"""Memory for one window's kNN answer and OLNG costs, about 56 bytes per neighbour and frame:
with a large k a window holds fewer than ``SolverConfig.stream_frames`` frames."""
_BYTES_PER_NEIGHBOUR = 56


def window_frames(config: SolverConfig, n_poses_cameras: int) -> int:
    """Frames per window: ``config.stream_frames``, fewer when k (at most ``n_poses_cameras``,
    the knowledge base's rows) would make a window need more than ``WINDOW_BYTES``."""
    k = min(config.k, n_poses_cameras)
    return max(1, min(config.stream_frames, WINDOW_BYTES // (_BYTES_PER_NEIGHBOUR * k)))


class WindowStore:
    """Arrays kept by key: in a dict, or with ``folder`` as ``.npy`` files in a temporary folder
    made inside it (deleted by :meth:`close`), so that only the arrays being read are in memory.

    ``store[key] = {name: array}`` writes, ``store[key]`` reads the dict back.
    """

    def __init__(self, folder: str | Path | None = None) -> None:
        self._memory: dict | None = {} if folder is None else None
        self._folder = None if folder is None else Path(tempfile.mkdtemp(prefix="pfv-", dir=folder))

    def __setitem__(self, key: object, arrays: dict[str, np.ndarray]) -> None:
        if self._memory is not None:
            self._memory[key] = arrays
            return
        for name, a in arrays.items():
            np.save(self._folder / f"{key}.{name}.npy", np.asarray(a), allow_pickle=False)
        np.save(self._folder / f"{key}.npy", np.array(list(arrays), dtype=str))

    def __getitem__(self, key: object) -> dict[str, np.ndarray]:
        if self._memory is not None:
            return self._memory[key]
        names = np.load(self._folder / f"{key}.npy").tolist()
        return {n: np.load(self._folder / f"{key}.{n}.npy", allow_pickle=False) for n in names}

    def close(self) -> None:
        """Forget everything kept (and delete the temporary folder)."""
        if self._folder is not None:
            shutil.rmtree(self._folder, ignore_errors=True)
        self._memory = {} if self._memory is not None else None

    def __enter__(self) -> "WindowStore":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def window_store(n_frames: int, window_frames: int) -> WindowStore:
    """A store in memory for a clip of one window, else in the system's temporary folder."""
    return WindowStore(None if n_frames <= window_frames else tempfile.gettempdir())


class WindowedNeighbours:
    """The K-hat weighted neighbours of M frames, kept in ``store`` one window at a time.

    Attributes
    ----------
    n_frames : M; window_frames : frames per window (the last may be shorter).
    valid : (M,) bool, frames that have neighbours.
    first_valid : the first valid frame's neighbours as a one-frame WeightedNeighbours (the
        frames before it play them forward).
    """

    def __init__(self, store: WindowStore, n_frames: int, window_frames: int) -> None:
        self.store, self.n_frames, self.window_frames = store, n_frames, window_frames
        self.valid = np.zeros(n_frames, dtype=bool)
        self.first_valid: WeightedNeighbours | None = None

    @classmethod
    def of(
        cls, neighbours: WeightedNeighbours, window_frames: int, store: WindowStore | None = None
    ) -> "WindowedNeighbours":
        """Whole-clip neighbours (M, K) cut into windows (kept in memory unless ``store``)."""
        out = cls(store or WindowStore(), len(neighbours), window_frames)
        for a in range(0, len(neighbours), window_frames):
            out.put(a, _sliced(neighbours, a, a + window_frames))
        return out

    def __len__(self) -> int:
        return self.n_frames

    def put(self, start: int, nb: WeightedNeighbours) -> None:
        """Keep the window of frames from ``start`` (a multiple of ``window_frames``)."""
        self.store[f"nb{start // self.window_frames}"] = {f: getattr(nb, f) for f in _FIELDS}
        self.valid[start : start + len(nb)] = nb.valid
        if self.first_valid is None and nb.valid.any():
            i = int(np.flatnonzero(nb.valid)[0])
            self.first_valid = _sliced(nb, i, i + 1)

    def windows(self):
        """Yield (first frame, WeightedNeighbours of the window), in order."""
        for w, a in enumerate(range(0, self.n_frames, self.window_frames)):
            yield a, WeightedNeighbours(**self.store[f"nb{w}"])

    def gathered(self) -> WeightedNeighbours:
        """All the windows as one WeightedNeighbours (M, K): for a short clip or a test."""
        parts = [nb for _, nb in self.windows()]
        return WeightedNeighbours(
            *(np.concatenate([getattr(p, f) for p in parts]) for f in _FIELDS)
        )


def _sliced(nb: WeightedNeighbours, a: int, b: int) -> WeightedNeighbours:
    return WeightedNeighbours(*(np.asarray(getattr(nb, f)[a:b]) for f in _FIELDS))


def retrieve_windows(
    kb: KnowledgeBase,
    tracks: Tracks,
    config: SolverConfig,
    store: WindowStore,
    progress=None,
    record=None,
) -> WindowedNeighbours:
    """kNN (+ OLNG) neighbours of every frame, (M, K_hat), found and kept window by window.

    The same neighbours as :func:`~core.solve.neighbours.retrieve`; only one window's kNN
    answer, (``config.stream_frames``, K), is in memory at a time.
    progress: optional callable(fraction), raising from it stops the retrieval.
    record: optional ``olng_history.OLNGHistory`` of the clip that keeps every frame's kNN
    answer, path costs and selection (``resolve_cache.history_for`` makes one).
    """
    usable = check_tracks(kb, tracks)
    retrievers = {name: retriever_for(kb, name) for name in usable}
    k = min(config.k, min(r.n_rows for r in retrievers.values()))
    kh = min(config.k_hat, k)
    m, wf = tracks.n_frames, config.stream_frames
    points = tracks.image_up()
    out = WindowedNeighbours(store, m, wf)

    def knn(a: int, b: int):
        nb = query_tracks(retrievers, points[a:b], tracks.joint_names, k)
        if record is not None and record.raw is not None:  # the kNN answer before the rerank
            record.raw.put(a, nb)
        return motion_reranked(kb, points, tracks.joint_names, config, nb, k, start=a)

    if not config.use_olng:
        for a in range(0, m, wf):
            nb = knn(a, min(a + wf, m))
            if record is not None:
                record.record_frames(a, nb)
                for i in range(len(nb)):
                    record.select_frame(a + i)
            out.put(a, unweighted_neighbours(nb, kh, config))
            if progress is not None:
                progress(min(a + wf, m) / m)
        return out
    windows = select_windows(
        kb,
        knn,
        m,
        wf,
        window=config.window,
        k_hat=kh,
        two_way=config.two_way,
        progress=progress,
        keep=store,
        record=record,
    )
    for a, sel in windows:
        if record is not None:
            record.record_selection(a, sel)
        out.put(
            a,
            WeightedNeighbours(sel.poses, sel.cameras, sel.weights**config.weight_power, sel.valid),
        )
    return out
