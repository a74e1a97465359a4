"""What a full solve keeps for *Re-solve Around Frame* (issue 14), and the re-solve that uses it.

:func:`solve_with_cache` solves a clip like ``video.solve_motion`` and also returns a
:class:`ResolveCache`: the OLNG history of the clip (every frame's kNN answer and path costs,
``knowledge/olng_history.py``), the camera estimate before the frame fit refined it, and per
result (:class:`FitState`) what each frame was fitted from and what the fit gave, before the
gaps were blended.

:func:`resolve_cached` re-solves a window from it. Nothing is trusted; everything is compared:

- the knowledge base (the same object), the settings, the tracks' joints, rate, size and known
  poses, and the result (by a digest of its arrays: a result edited, or another one, is not the
  cache's) must be the cache's, else it returns None and the caller solves without it;
- the tracks are compared with the history's frame by frame: only the frames whose points
  changed (anywhere in the clip) are queried again, and the graph runs again only as far as
  they reach (``OLNGHistory.update``: the same selection as a whole-clip run);
- a frame's fit is kept when its points, weights, key-frame flag and selection are those it was
  fitted from and its two previous frames were kept too; from the first window frame where that
  fails the frames are fitted again, in order, from the camera estimate, until the window ends or
  the fit is back on the old one: two frames after the last changed input within
  ``REJOIN_MM`` of the old fit (joint positions) and ``REJOIN_DEG`` (heading). The frames after
  that keep the old fit, whose start then differs from the one it had by at most those amounts.

The refitted frames are merged into the result like ``resolve.resolve_window``'s window (faded
in at the window's inner edges); every other frame is the old result's, bit for bit.
"""

import hashlib
import weakref
from collections import OrderedDict
from dataclasses import dataclass, replace

import numpy as np

from ..formats.tracks import Tracks
from ..knowledge.knowledge_base import KnowledgeBase
from ..knowledge.motion_window import motion_rerank
from ..knowledge.olng_history import GraphSettings, OLNGHistory, RawAnswers
from ..knowledge.retrieval import query_tracks
from .camera import VideoCamera
from .config import SolverConfig, load_solver_config
from .neighbours import check_tracks, for_feature_sets, motion_rows, retriever_for
from .result import SolveResult
from .video import FrameFit, solve_motion
from .windows import window_frames

CACHE_BYTES = 256 << 20
"""The most a cache may hold (its OLNG history: ``olng_history.BYTES_PER_NEIGHBOUR`` per kNN
neighbour and frame, 160 KiB per frame at K = 4096, about 1,600 frames); a longer clip is
solved without one and re-solved without it."""
FITS_KEPT = 8
"""Results remembered per cache (the last re-solves: undo and redo find theirs)."""
REFIT_MAX_NFEV = 5
"""LM evaluations per refitted frame whose tracks did not change (the preset's, if fewer; a
frame whose tracks changed gets the preset's): pfv's 10 cost twice the time for the same
accuracy in the window (benchmarks/VIDEO_RESULTS.md, issue 14)."""
REJOIN_MM = 1.0
REJOIN_DEG = 0.1


@dataclass(eq=False)
class FitState:
    """What each frame of one result was fitted from and what the fit gave (M frames).

    points (M, n, 2) in image (right, up) pixels, weights (M, n), keyframe (M,): the tracks;
    selection (M, 16) uint8: a digest of each frame's selection; rotations (M, J, 4),
    positions (M, J, 3): the fit in each frame's view before the gaps were blended; camera
    (M, 5): refined; shown (M,): the result shows the frame's fit (not a blend of it).
    """

    points: np.ndarray
    weights: np.ndarray
    keyframe: np.ndarray
    selection: np.ndarray
    rotations: np.ndarray
    positions: np.ndarray
    camera: np.ndarray
    shown: np.ndarray

    def moved(self, inputs) -> np.ndarray:
        """(M,) frames whose tracks (``fit_inputs``: points, weights, key frames) are not these."""
        points, weights, keyframe = inputs
        out = changed_frames(self.points, points) | changed_frames(self.weights, weights)
        return out | (self.keyframe != keyframe)

    def reselected(self, selection: np.ndarray) -> np.ndarray:
        """(M,) frames whose selection digests (M, 16) are not these."""
        return np.any(self.selection != selection, axis=1)

    def refitted(self, span, inputs, selection, raw, camera, w) -> "FitState":
        """This state with frames s0..s1-1 fitted again from ``inputs`` and ``selection``: raw
        (rotations, positions) and camera of those frames, shown where their weight ``w`` in
        the result is 1."""
        s0, s1 = span
        out = FitState(*(np.array(getattr(self, f)) for f in FitState.__dataclass_fields__))
        for name, new in zip(("points", "weights", "keyframe"), inputs, strict=True):
            getattr(out, name)[s0:s1] = new[s0:s1]
        out.selection[s0:s1] = selection[s0:s1]
        out.rotations[s0:s1], out.positions[s0:s1] = raw
        out.camera[s0:s1] = camera
        out.shown[s0:s1] = w == 1.0
        return out


class ResolveCache:
    """A clip's full solve kept for re-solves (see the module docstring); made by
    :func:`solve_with_cache`. ``last`` describes the last :func:`resolve_cached` call: whether
    the cache was used (else why not), the frames queried again, selected again and refitted."""

    def __init__(self, kb: KnowledgeBase, tracks: Tracks, config: SolverConfig, k: int) -> None:
        self._kb = weakref.ref(kb)  # the cache does not keep a knowledge base alive
        self.config, self.k = config, k
        self.usable = tuple(check_tracks(kb, tracks))
        self.clip_key = _clip_key(tracks)
        settings = GraphSettings(
            config.use_olng, config.window, min(config.k_hat, k), two_way=config.two_way
        )
        self.history = OLNGHistory(tracks.n_frames, motion_rows(config, k), settings)
        if config.motion_window > 0:  # the graph takes reranked answers: keep the kNN's too
            self.history.raw = RawAnswers(tracks.n_frames, k)
        self.points = np.array(tracks.points)  # the tracks the history's kNN answers are of
        self.camera_estimate: np.ndarray | None = None
        self.fits: OrderedDict[bytes, FitState] = OrderedDict()
        self.broken = False
        self.last: dict = {}
        self.selection_keys = np.zeros((tracks.n_frames, 16), dtype=np.uint8)
        self._fit: FitState | None = None

    @property
    def kb(self) -> KnowledgeBase | None:
        """The knowledge base of the solve (None once it is gone)."""
        return self._kb()

    # -- recording the full solve (video.solve_motion's ``keep``) ------------------------------

    def started(self, camera: VideoCamera) -> None:
        self.camera_estimate = camera.as_array().copy()

    def fitted(self, fit: FrameFit) -> None:
        m = len(fit.points)
        self.selection_keys = selection_digests(self.history, np.arange(m))
        self._fit = FitState(
            *fit_inputs(fit.points, fit.point_weights, fit.keyframes),
            selection=self.selection_keys.copy(),
            rotations=fit.rotations.copy(),
            positions=fit.positions.copy(),
            camera=fit.camera.as_array().copy(),
            shown=np.ones(m, dtype=bool),
        )

    def remember(self, result: SolveResult, state: FitState) -> None:
        """Keep ``state`` as the fit of ``result`` (the last FITS_KEPT results)."""
        key = result_digest(result)
        self.fits[key] = state
        self.fits.move_to_end(key)
        while len(self.fits) > FITS_KEPT:
            self.fits.popitem(last=False)

    def knows(self, result: SolveResult) -> bool:
        """Whether ``result`` is one this cache solved or re-solved."""
        return not self.broken and result_digest(result) in self.fits

    def refusal(self, kb, tracks: Tracks, result: SolveResult, config: SolverConfig) -> str:
        """Why the cache cannot re-solve ``result`` from ``tracks`` ("" if it can)."""
        if self.broken:
            return "a re-solve from it was interrupted"
        if kb is not self.kb:
            return "another knowledge base"
        if _clip_key(tracks) != self.clip_key:
            return "other tracks (joints, frames, rate, image size or known poses)"
        usable = check_tracks(kb, tracks)
        if tuple(usable) != self.usable:
            return "other feature sets usable"
        if _normalised(kb, for_feature_sets(config, usable)) != self.config:
            return "other solver settings"
        if result_digest(result) not in self.fits:
            return "a result it did not make"
        known = np.asarray(tracks.known_frames, dtype=np.int64)
        if len(known) and changed_frames(self.points, tracks.points)[known].any():
            return "a known pose's tracks changed"
        return ""


def fit_inputs(points_up, weights, keyframes) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A fit's track inputs as a FitState keeps them: points (M, n, 2) in image (right, up)
    pixels, point weights (M, n) and (M,) key-frame flags."""
    flags = np.zeros(len(points_up), dtype=bool)
    flags[list(keyframes)] = True
    return np.array(points_up), np.array(weights), flags


def _clip_key(tracks: Tracks) -> tuple:
    known = None if tracks.known_positions is None else tracks.known_positions.tobytes()
    return (
        tracks.joint_names,
        tracks.n_frames,
        float(tracks.fps),
        tuple(tracks.image_size),
        tracks.marker_set,
        tuple(tracks.known_frames),
        known,
    )


def _normalised(kb: KnowledgeBase, config: SolverConfig) -> SolverConfig:
    return replace(config, stream_frames=window_frames(config, kb.n_poses * kb.n_cameras))


def changed_frames(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(M,) frames whose arrays (M, ...) differ (NaN equal to NaN)."""
    same = (a == b) | (np.isnan(a) & np.isnan(b))
    return ~same.reshape(len(a), -1).all(axis=1)


def result_digest(result: SolveResult) -> bytes:
    """A digest of a result's arrays and joints: equal for the same numbers only."""
    h = hashlib.blake2b(digest_size=16)
    for name in ("rotations", "positions", "root_relative", "normalised", "root_trajectory"):
        h.update(np.ascontiguousarray(getattr(result, name), dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(result.camera, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(result.residual_px, dtype=np.float64).tobytes())
    h.update("\n".join(result.joint_names).encode())
    return h.digest()


def selection_digests(history: OLNGHistory, frames: np.ndarray) -> np.ndarray:
    """(len(frames), 16) uint8 digests of the frames' selections (poses, cameras, weights)."""
    sel = history.selection
    out = np.zeros((len(frames), 16), dtype=np.uint8)
    for i, t in enumerate(frames):
        h = hashlib.blake2b(digest_size=16)
        for a in (sel.poses[t], sel.cameras[t], sel.weights[t], sel.valid[t : t + 1]):
            h.update(np.ascontiguousarray(a).tobytes())
        out[i] = np.frombuffer(h.digest(), dtype=np.uint8)
    return out


def solve_with_cache(
    kb: KnowledgeBase, tracks: Tracks, config: SolverConfig | None = None, progress=None
) -> tuple[SolveResult, ResolveCache | None]:
    """``video.solve_motion(kb, tracks, config, progress)`` and its cache for re-solves (None
    when the clip's history would exceed ``CACHE_BYTES``). The result is the same, bit for bit.
    """
    usable = check_tracks(kb, tracks)
    config = _normalised(kb, for_feature_sets(config or load_solver_config("ch5"), usable))
    k = min(config.k, min(retriever_for(kb, name).n_rows for name in usable))
    # motion windows without the OLNG weight the rows by their motion distance, which the
    # history's selection does not: such a solve keeps no cache
    no_graph_motion = config.motion_window > 0 and not config.use_olng
    if OLNGHistory.nbytes(tracks.n_frames, k) > CACHE_BYTES or no_graph_motion:
        return solve_motion(kb, tracks, config, progress), None
    cache = ResolveCache(kb, tracks, config, k)
    result = solve_motion(kb, tracks, config, progress, keep=cache)
    cache.remember(result, cache._fit)
    cache._fit = None
    return result, cache


def requery(cache: ResolveCache, tracks: Tracks) -> np.ndarray:
    """Bring the cache's history to ``tracks``: the frames whose points changed queried again
    and the graph run again where they reach; (M,) bool of the frames whose selection changed.
    An interruption marks the cache broken (its history half updated)."""
    frames = np.flatnonzero(changed_frames(cache.points, tracks.points))
    if not len(frames):
        return np.zeros(tracks.n_frames, dtype=bool)
    retrievers = {name: retriever_for(cache.kb, name) for name in cache.usable}
    answers = query_tracks(retrievers, tracks.image_up()[frames], tracks.joint_names, cache.k)
    graph_frames = frames
    if cache.history.raw is not None:  # rerank every frame whose motion window saw a change
        graph_frames, answers = rerank_changed(
            cache.kb, cache.config, cache.history, tracks, frames, answers
        )
    try:
        changed = cache.history.update(cache.kb, graph_frames, answers)
    except BaseException:
        cache.broken = True
        raise
    cache.points = np.array(tracks.points)
    cache.selection_keys[changed] = selection_digests(cache.history, np.flatnonzero(changed))
    cache.last["requeried"] = frames
    return changed


def rerank_changed(
    kb: KnowledgeBase,
    config: SolverConfig,
    history: OLNGHistory,
    tracks: Tracks,
    frames: np.ndarray,
    answers,
):
    """The motion-window reranks after new kNN ``answers`` (``retrieval.Neighbours``, (n, K)) of
    ``frames`` (n,): the answers go to ``history.raw``, and every frame within
    ``config.motion_window`` of a changed one is reranked again from the kept kNN answers, as
    ``neighbours.motion_reranked`` ranks it in a full solve. Returns (frames (n2,), the
    reranked answers (n2, the history's K)) for ``OLNGHistory.update``."""
    raw = history.raw
    for i, t in enumerate(frames):
        raw.put(int(t), type(answers)(*(getattr(answers, f)[i : i + 1] for f in _NB_FIELDS)))
    m, w = tracks.n_frames, config.motion_window
    near = np.zeros(m, dtype=bool)
    for t in frames:
        near[max(0, t - w) : min(m, t + w + 1)] = True
    out = np.flatnonzero(near)
    runs = np.split(out, np.flatnonzero(np.diff(out) > 1) + 1)
    keep, points = history.poses.shape[1], tracks.image_up()
    parts = [
        motion_rerank(
            kb,
            points,
            tracks.joint_names,
            raw.get(int(r[0]), int(r[-1]) + 1, kb.n_cameras),
            keep,
            w,
            config.motion_step,
            start=int(r[0]),
        )
        for r in runs
    ]
    merged = type(parts[0])(*(np.concatenate([getattr(p, f) for p in parts]) for f in _NB_FIELDS))
    return out, merged


_NB_FIELDS = ("rows", "poses", "cameras", "distances", "feature_set", "valid")
