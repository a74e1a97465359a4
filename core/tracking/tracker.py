"""The pose-prior feature tracker (seed ch. 5.2): 2D joint tracks of a video, frame by frame,
each frame's detections weighed against the projected K_hat neighbours of the MoCap knowledge.

Per frame t and tracked joint j:

1. the high-level prior: the neighbours retrieved for frame t - 1 (``core.solve.online``: kNN +
   OLNG over the knowledge base, the same retrieval as the video solve) played one clip frame on
   and projected with the current camera: a Gaussian (mu, Omega) per joint
   (``prior.joint_gaussians``), moved in the image so that the anchor joint's mean (the head)
   lies where the optical flow carries that joint's last point (the camera's image translation
   from the most reliable evidence, not from the root's extrapolated velocity);
2. low-level candidates (``detectors``): MSER and colour-MSER regions that look like the joint's
   dictionary of features, SIFT/ORB matches against that dictionary, and the optical flow of the
   joint's previous pixel;
3. the Bayes decision (eq. 5.1/5.2) scores each candidate within ``gate_sigma`` of the prior:
   its decision value times its appearance; the joints take their best candidates with no two
   on one image blob (``assignment``: the best-scoring joint first, a later one its best
   candidate on a blob still free); none left: the joint is LOST on this frame (NaN; the prior
   mean is kept for display only);
4. the chosen pixel and the prior mean are blended 0.6 / 0.4 (eq. 5.3); the confidence
   (appearance times the prior's density relative to its peak) becomes the point's weight in
   the solve; a confident point adds its features to the dictionary, and a confident region
   moves the joint's offset from the region's centroid a step (``offset_rate``) towards the
   blended point (the offset changes as a foot rolls or a hand turns);
5. the frame's points go back to the online retrieval (lost joints at their prior mean, for the
   retrieval only) for the next frame's prior.

A lost joint is searched again every frame in a window around its projected prior and picked up
when a region or keypoint match there agrees with the prior, looks like the joint (``reacquire``
appearance), is on a blob no other joint holds, and is confirmed by a second sighting: the best
candidate of the frame before, moved on with the prior, lies on it, or a region and a keypoint
vote of this frame agree on it (flow cannot re-acquire, it has no previous pixel).
"""

from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..formats.tracks import Tracks
from ..knowledge.knowledge_base import KnowledgeBase
from ..solve.config import SolverConfig
from ..solve.online import OnlineNeighbours
from .assignment import assign, same_blob
from .blobs import disc_centre, frame_colours, part_blobs
from .detectors import Candidate, FrameImages, JointDictionary, KeypointExtractor, flow, regions
from .parts import (
    figure_box,
    mirror_fallback,
    one_region,
    part_area,
    part_cues,
    part_groups,
    part_radius,
)
from .paths import PathSettings, best_paths
from .prior import SEED_BLEND, blend, joint_gaussians, log_bayes_decision, mahalanobis_sq

# A head's disc (``blobs.disc_centre``) is left out of the hands' blobs this many times its radius
# wide (its anti-aliased rim would be a sliver of a blob).
HEAD_MARGIN = 1.15
# The least confidence of a point on a blob path, however far the prior has drifted from it: it
# is a detection the path chose, and a weight of 0 would drop it from the solve altogether.
PATH_CONFIDENCE_FLOOR = 0.05


@dataclass(frozen=True)
class TrackerConfig:
    """Settings of the pose-prior tracker (lengths in metres, turned into pixels by the camera
    scale of each frame).

    blend : eq. 5.3's (w1 detected, w2 projected).
    reacquire_blend : the same for a joint picked up again on the frame after it was lost.
    min_sigma : floor of the prior's spread per axis.
    gate_sigma : a candidate farther than this many prior sigmas (Mahalanobis) is rejected.
    window : half-size of a joint's search window in prior sigmas, within [min_window,
        max_window].
    accept : least appearance score of a candidate on a tracked joint; reacquire : on a lost one.
    learn : least confidence of a point whose features join the dictionary.
    flow_score : appearance of an optical-flow candidate with a perfect forward-backward check
        (times its colour match).
    descriptors : "sift" or "orb".
    blob_radius : two point candidates (flow, keypoint votes) nearer than this are one blob,
        which only one joint may take (``assignment``).
    agree : a lost joint is picked up by a candidate that a second sighting within this
        distance confirms (the last frame's best moved with the prior, or another detector).
    offset_rate : step of a joint's region-to-joint offset towards a confident blended point.
    anchor : the joint whose optical flow places the prior in the image each frame (the head:
        a large skin blob that flow follows to a pixel or two); "" or a joint not tracked: the
        prior stays where the online camera's root and velocity put it.
    anchor_fb : the anchor's largest forward-backward flow error, pixels (a frame with a worse
        flow is not anchored).
    paths : the costs of the clip's best paths through the whole-frame part blobs
        (``paths``), which replace the frame-by-frame picks of every joint but the anchor once
        the clip is read; None keeps the frame-by-frame picks.
    blob_colour : Lab distance from a joint's part colour within which a pixel belongs to one
        of its blobs (``blobs.part_blobs``).
    blob_area : the least and most area of a blob, as fractions of the part's first-frame area.
    """

    blend: tuple[float, float] = SEED_BLEND
    min_sigma: float = 0.03
    gate_sigma: float = 2.5
    window: float = 3.0
    min_window: float = 0.12
    max_window: float = 0.45
    accept: float = 0.2
    reacquire: float = 0.4
    learn: float = 0.5
    flow_score: float = 0.5
    descriptors: str = "sift"
    blob_radius: float = 0.04
    agree: float = 0.05
    offset_rate: float = 0.2
    reacquire_blend: tuple[float, float] = (1.0, 0.0)
    anchor: str = "head"
    anchor_fb: float = 1.0
    paths: PathSettings | None = PathSettings()
    blob_colour: float = 8.0
    blob_area: tuple[float, float] = (0.06, 3.0)


@dataclass(frozen=True, eq=False)
class TrackResult:
    """What the tracker made of a clip of F frames and n joints.

    points : (F, n, 2) pixels (x right, y down), NaN where the joint is lost.
    confidence : (F, n) in [0, 1], NaN where lost.
    prior : (F, n, 2) the projected prior's mean per frame (display only; NaN before the first
        prior).
    source : (F, n) the detector each point came from ("" where lost, "start" on the first).
    """

    points: np.ndarray
    confidence: np.ndarray
    prior: np.ndarray
    source: np.ndarray

    @property
    def lost(self) -> np.ndarray:
        return np.isnan(self.points[..., 0])

    def tracks(self, joint_names, fps: float, image_size, meta: dict | None = None) -> Tracks:
        """The tracks file of the result: points with their confidences as weights."""
        return Tracks(
            self.points,
            tuple(joint_names),
            fps,
            tuple(image_size),
            meta=dict(meta or {}),
            weights=self.confidence,
        )


def track_frames(
    frames: Iterable[np.ndarray],
    start_points: np.ndarray,
    joint_names: tuple[str, ...],
    kb: KnowledgeBase,
    solver_config: SolverConfig,
    config: TrackerConfig | None = None,
    progress: Callable[[int, np.ndarray], None] | None = None,
) -> TrackResult:
    """Track joints from the points of the first frame through the following frames.

    Parameters
    ----------
    frames : BGR uint8 images (h, w, 3), the first being the frame of ``start_points``.
    start_points : (n, 2) pixels (x right, y down) of every joint on the first frame.
    joint_names : n canonical names covering one of the knowledge base's feature sets.
    kb, solver_config : the knowledge base and the retrieval settings of the solve.
    config : tracker settings (``TrackerConfig()``).
    progress : optional callable(frame index, points (n, 2)) after each frame; raising from it
        stops the tracking (nothing is returned).

    Returns
    -------
    TrackResult over the frames read.
    """
    config = config or TrackerConfig()
    start = np.array(start_points, dtype=np.float64)
    names = tuple(joint_names)
    if start.shape != (len(names), 2) or not np.all(np.isfinite(start)):
        raise InputError(
            f"expected start points of shape ({len(names)}, 2) with every joint placed, "
            f"got {start.shape}" + ("" if np.all(np.isfinite(start)) else " with missing joints")
        )
    it = iter(frames)
    try:
        first = FrameImages(next(it))
    except StopIteration:
        raise InputError("expected at least one frame to track, got none") from None
    state = _Tracker(kb, names, first, start, solver_config, config)
    if progress is not None:
        progress(0, start)
    for t, image in enumerate(it, start=1):
        state.step(FrameImages(image))
        if progress is not None:
            progress(t, state.points[-1])
    return state.result()


class _Tracker:
    """The frame loop's state: the online prior, the dictionaries and the rows made so far."""

    def __init__(self, kb, names, first: FrameImages, start, solver_config, config) -> None:
        self.config = config
        self.names = names
        self.online = OnlineNeighbours(kb, names, first.size, solver_config)
        self.extractor = KeypointExtractor(config.descriptors)
        if not self.online.push(start):
            raise InputError("expected the start points to retrieve neighbours, got none")
        scale = self.online.scale
        # the frame-by-frame picks keep the first frame's plain dictionaries; the blob paths
        # read the parts found with the limb cues (``part_cues``): on real footage the cued
        # dictionaries steered the frame-by-frame picks, and through the prior the head, off
        self.dictionaries = [JointDictionary.learn(first, p, scale, self.extractor) for p in start]
        self.parts = self.dictionaries
        if config.paths is not None:
            cues = part_cues(self.online, names, start, first)
            self.parts = [
                JointDictionary.learn(first, p, scale, None, part_radius(n), *c)
                for n, p, c in zip(names, start, cues, strict=True)
            ]
            mirror_fallback(names, self.parts, cues, config.blob_colour)
        self.previous = first
        n = len(names)
        self.points = [start]
        self.confidence = [np.ones(n)]
        self.prior = [np.full((n, 2), np.nan)]
        self.source = [np.array(["start"] * n, dtype=object)]
        # per lost joint, its best unconfirmed candidate of the last frame (re-acquisition)
        self.pending: list[np.ndarray | None] = [None] * n
        self.last_mean = np.array(start)
        self.anchor = names.index(config.anchor) if config.anchor in names else None
        self.groups = part_groups(names, self.anchor) if config.paths is not None else []
        # frame 0's "blobs" are the start points, so that frame 1's flow carries them
        self.blobs: list[list[np.ndarray]] = [
            [np.column_stack([start[list(g)], np.zeros(len(g))])] for g in self.groups
        ]
        self.moved: list[list[np.ndarray]] = [[np.zeros((0, 2))] for _ in self.groups]
        self.others = frame_colours(first, figure_box(first, start, scale)) if self.groups else None
        self.scales = [float(scale)]

    def step(self, images: FrameImages) -> None:
        cfg = self.config
        predicted = self.online.predict()
        scale = predicted.scale
        mean, cov = joint_gaussians(predicted.points, predicted.weights, cfg.min_sigma * scale)
        last = self.points[-1]
        flowed, fb = flow(self.previous, images, last)
        mean = mean + self._anchor_shift(mean, flowed, fb)
        n = len(self.names)
        lost = ~np.isfinite(last).all(axis=1)  # (n,) joints lost on the frame before
        scored = []
        for j in range(n):
            cands = self._candidates(j, images, mean[j], cov[j], scale)
            if not lost[j] and np.isfinite(fb[j]):
                colour = self.dictionaries[j].colour_score(images.colour_at(flowed[j]))
                score = cfg.flow_score * colour * np.exp(-0.5 * (fb[j] / 1.0) ** 2)
                cands.append(Candidate(flowed[j], float(score), "flow"))
            least = cfg.reacquire if lost[j] else cfg.accept
            scored.append(_scored(cands, mean[j], cov[j], cfg, least))
            if lost[j]:
                scored[j] = self._agreeing(j, scored[j], mean[j], scale)
        self.last_mean = mean
        picks = _assign_jointly(scored, cfg.blob_radius * scale)
        # the current frame's camera: the prior moved by the detections' common shift (the
        # root's image position), before the blend
        prior = mean + _common_shift(picks, mean)
        points, conf = np.full((n, 2), np.nan), np.full(n, np.nan)
        source = np.array([""] * n, dtype=object)
        for j, pick in enumerate(picks):
            if pick is None:
                continue
            cand, d2, _ = pick
            # a joint picked up again after a loss is written at its detection: the prior it
            # kept while lost was carried without evidence (``reacquire_blend``)
            weights = cfg.reacquire_blend if lost[j] else cfg.blend
            points[j] = blend(cand.position, prior[j], weights)
            conf[j] = cand.appearance * np.exp(-0.5 * d2 / cfg.gate_sigma**2)
            source[j] = cand.source
            if conf[j] >= cfg.learn and cand.source in ("mser", "colour_mser"):
                self._learn(j, images, cand.position, points[j], scale)
        # the retrieval reads the detections themselves (blending them with its own prior
        # would feed the prior back into itself); lost joints at the prior
        detected = np.array([prior[j] if p is None else p[0].position for j, p in enumerate(picks)])
        self.online.push(detected)
        self.points.append(points)
        self.confidence.append(conf)
        self.prior.append(prior)
        self.source.append(source)
        self._collect_blobs(images, points, scale)
        self.previous = images

    def _collect_blobs(self, images: FrameImages, points: np.ndarray, scale: float) -> None:
        """This frame's whole-frame blobs of every group's part colours (the anchor's blob, the
        head among the skin-coloured ones, left out; the largest ``paths.most``), and where the
        optical flow carries the frame before's blobs on this one."""
        cfg = self.config
        self.scales.append(float(scale))
        exclude, radius = None, 0.0
        if self.anchor is not None and np.all(np.isfinite(points[self.anchor])):
            d = self.parts[self.anchor]
            size = np.sqrt(d.area_m2 / np.pi) * scale
            centre = disc_centre(
                images,
                d.colour,
                cfg.blob_colour,
                points[self.anchor] - d.offset_m * scale,
                size,
                size,
            )
            exclude, radius = centre[None], HEAD_MARGIN * size
        for g, group in enumerate(self.groups):
            found = []
            for j in group:
                d = self.parts[j]
                area = d.area_m2 * scale**2
                lo, hi = cfg.blob_area[0] * area, cfg.blob_area[1] * self._part_area(j) * scale**2
                found.append(
                    part_blobs(
                        images, d.colour, cfg.blob_colour, (lo, hi), exclude, radius, self.others
                    )
                )
            blobs = _distinct(np.concatenate(found), cfg.blob_radius * scale)[: cfg.paths.most]
            carried, fb = flow(self.previous, images, self.blobs[g][-1][:, :2])
            carried[~(fb <= cfg.anchor_fb)] = np.nan
            self.blobs[g].append(blobs)
            self.moved[g].append(carried)

    def _anchor_shift(self, mean: np.ndarray, flowed: np.ndarray, fb: np.ndarray) -> np.ndarray:
        """(2,) the image shift that puts the anchor joint's prior mean on its optical flow;
        zero without an anchor or a good flow of it. The projected neighbours' root comes from
        a camera fitted to every detection and moved on at its velocity: once detections go
        wrong it runs away with them (on the run the whole prior left the figure), while the
        anchor's flow does not read the prior at all."""
        a = self.anchor
        if a is None or not (np.isfinite(fb[a]) and fb[a] <= self.config.anchor_fb):
            return np.zeros(2)
        return flowed[a] - mean[a]

    def _agreeing(self, j, scored, mean, scale):
        """A lost joint's acceptable candidates that a second sighting confirms: the best
        candidate of the previous frame, moved on with the prior, lies on it, or a region and
        a keypoint vote of this frame agree on it. The unconfirmed best is kept for the next
        frame's check."""
        ok, d2, score, floor = scored
        radius = self.config.agree * scale
        before = self.pending[j]
        self.pending[j] = ok[int(np.argmax(score))].position if ok else None
        moved = None if before is None else before + (mean - self.last_mean[j])
        keep = [
            i
            for i, c in enumerate(ok)
            if (moved is not None and np.linalg.norm(c.position - moved) < radius)
            or any(_two_cues(c, o, radius) for o in ok)
        ]
        return [ok[i] for i in keep], d2[keep], score[keep], floor

    def _candidates(self, j, images, mean, cov, scale) -> list[Candidate]:
        cfg = self.config
        sigma = float(np.sqrt(np.max(np.linalg.eigvalsh(cov))))
        half = np.clip(cfg.window * sigma, cfg.min_window * scale, cfg.max_window * scale)
        d = self.dictionaries[j]
        area = d.area_m2 * scale**2
        box = images.window(mean, half)
        found = regions(images, box, max(int(area / 6), 4), int(area * 6) + 8, d.colour)
        cands = d.region_candidates(found, scale)
        match = d.match_candidate(images, mean, half, scale, self.extractor)
        if match is not None:
            cands.append(match)
        return cands

    def _learn(self, j, images, found, point, scale) -> None:
        """A confident region pick at ``found`` (blended to ``point``): its keypoints join the
        dictionary and the region-to-joint offset steps towards the blended point. The part's
        colour and size stay the first frame's (a colour read at the joint can be the sleeve's).
        """
        d = self.dictionaries[j]
        d.add_features(images, found, scale, self.extractor)
        centroid = found - scale * d.offset_m
        a = self.config.offset_rate
        d.offset_m = (1 - a) * d.offset_m + a * (point - centroid) / scale

    def _part_area(self, j: int, shared: bool = False) -> float:
        """Square metres joint j's part is expected to cover (``parts.part_area``)."""
        return part_area(self.parts[j], self.names[j], shared)

    def result(self) -> TrackResult:
        """The clip's tracks: the frame-by-frame picks, then, with ``paths``, every group's
        best paths through its blobs in place of its joints' picks."""
        points, conf = np.array(self.points), np.array(self.confidence)
        prior, source = np.array(self.prior), np.array(self.source)
        scales = np.array(self.scales)
        for group, blobs, moved in zip(self.groups, self.blobs, self.moved, strict=True):
            if not distinctive(blobs, self.config.paths.most):
                continue  # the part's colour is everywhere: its frame-by-frame picks stay
            g = list(group)
            # the pair found one region on the first frame (feet together): half a part each
            shared = len(g) == 2 and one_region([self.parts[j] for j in g], points[0, g], scales[0])
            # one offset and one size for the pair: the two parts look alike, and an offset or a
            # size of each side's own would make one labelling cheaper than its mirror all clip
            # long (which joint is which is for the steps where the two meet to decide)
            offsets = np.array([self.parts[j].offset_m for j in g])
            offsets[:] = offsets.mean(axis=0)
            areas = np.full(len(g), np.mean([self._part_area(j, shared) for j in g]))
            path, agreement = best_paths(
                blobs,
                prior[:, g],
                points[0, g],
                scales,
                self.config.paths,
                offsets,
                moved,
                areas,
            )
            if not mostly_seen(path):
                continue  # the paths do not see this pair: its frame-by-frame picks stay
            points[1:, g] = path[1:]
            conf[1:, g] = np.maximum(agreement[1:], PATH_CONFIDENCE_FLOOR)  # NaN stays lost
            source[1:, g] = np.where(np.isnan(path[1:, :, 0]), "", "blob")
        _no_coincident_frames(points, conf)
        source[np.isnan(points[..., 0])] = ""
        return TrackResult(points, conf, prior, source)


def distinctive(blobs: list[np.ndarray], most: int) -> bool:
    """Whether a pair's part colour is not everywhere on this footage: fewer than the ``most``
    blobs read per frame on the median frame after the first (``blobs``: per frame, the (m, 3)
    blobs listed, at most ``most``). On the tai chi clip the feet's first-frame colour is 12
    blobs or more on every frame; on the renders the shoes are 4-9 on the median frame (the
    shoes and the darkest floor tiles' corners), the hands 1-3."""
    counts = [len(b) for b in blobs[1:]]
    return not counts or float(np.median(counts)) < most


def mostly_seen(path: np.ndarray) -> bool:
    """Whether a pair's path (F, g, 2) puts its joints on a blob on at least half of the
    joint-frames after the first. On the tai chi clip the hands' paths are lost on 82 and 98 %
    of the frames and their few points are wrong; on the renders a pair is lost on at most
    a third (the far hand hidden behind the body)."""
    return len(path) < 2 or bool(np.mean(np.isfinite(path[1:, :, 0])) >= 0.5)


def _no_coincident_frames(points: np.ndarray, conf: np.ndarray) -> None:
    """In place, on every frame whose visible points (F, n, 2) all lie within 1 px of each
    other (two joints of a pair on one merged blob, the rest lost), all but the first are lost:
    coincident points are no pose and give the solve no scale."""
    for t in range(1, len(points)):
        seen = np.flatnonzero(np.isfinite(points[t, :, 0]))
        if len(seen) > 1 and np.all(np.ptp(points[t, seen], axis=0) < 1.0):
            points[t, seen[1:]] = np.nan
            conf[t, seen[1:]] = np.nan


def _assign_jointly(scored: list, radius: float) -> list:
    """Per joint (candidate, squared Mahalanobis distance, score) or None: ``assignment.assign``
    over every joint's acceptable candidates."""
    chosen = assign([ok for ok, *_ in scored], [s for _, _, s, _ in scored], radius)
    return [
        None if i is None else (ok[i], float(d2[i]), float(s[i]))
        for (ok, d2, s, _), i in zip(scored, chosen, strict=True)
    ]


def _two_cues(a: Candidate, b: Candidate, radius: float) -> bool:
    """A region and a keypoint vote (different detectors) on one blob."""
    regions_ = ("mser", "colour_mser")
    return (a.source in regions_) != (b.source in regions_) and same_blob(a, b, radius)


def _common_shift(picks, mean: np.ndarray) -> np.ndarray:
    """(2,) the median offset of the picked candidates from the prior means (zero with fewer
    than two picks): what the projected neighbours lack of this frame's root position."""
    d = [p[0].position - mean[j] for j, p in enumerate(picks) if p is not None]
    return np.median(d, axis=0) if len(d) >= 2 else np.zeros(2)


def _scored(cands: list[Candidate], mean, cov, config: TrackerConfig, least: float):
    """The acceptable candidates of one joint (inside the gate, scoring at least ``least``)
    with their squared Mahalanobis distances (m,) and scores (m,): the log Bayes decision
    (eq. 5.1) plus the log appearance, less the decision's peak (at the prior mean) so that
    the scores of joints with wider and narrower priors compare; and the floor, the score of
    the least acceptable candidate (on the gate's edge, of appearance ``least``)."""
    peak = float(log_bayes_decision(mean, mean, cov)[0])
    floor = -0.5 * config.gate_sigma**2 + float(np.log(least))
    ok = [c for c in cands if c.appearance >= least]
    if not ok:
        return [], np.zeros(0), np.zeros(0), floor
    x = np.array([c.position for c in ok])
    d2 = mahalanobis_sq(x, mean, cov)
    inside = d2 <= config.gate_sigma**2
    score = log_bayes_decision(x, mean, cov) - peak + np.log([c.appearance for c in ok])
    keep = np.flatnonzero(inside)
    return [ok[i] for i in keep], d2[keep], score[keep], floor


def _distinct(blobs: np.ndarray, radius: float) -> np.ndarray:
    """The blobs (m, 3) (x, y, area) with any centred nearer than ``radius`` to an earlier one
    dropped (the same blob found through two joints' colours), largest first."""
    out: list[np.ndarray] = []
    for b in blobs[np.argsort(-blobs[:, 2], kind="stable")]:
        if all(np.linalg.norm(b[:2] - q[:2]) >= radius for q in out):
            out.append(b)
    return np.array(out, dtype=np.float64).reshape(-1, 3)
