"""Low-level candidates for one tracked joint: MSER and colour-MSER regions, SIFT/ORB matches
against the joint's dictionary of features, and pyramidal Lucas-Kanade optical flow.

The seed (ch. 4.3.2, 5.2) tracks hands, feet and head with SURF, MSER and colour MSER through a
"dictionary of features" that keeps the features of every confirmed frame. SURF is in no PyPI
OpenCV build; SIFT (or ORB) takes its place. :class:`JointDictionary` is one joint's dictionary:
the colour and size of the image region that carries it (a hand, the head, a shoe), where the
joint sits relative to that region's centre, and keypoint descriptors with their offsets to the
joint. Sizes and offsets are kept in metres (pixels divided by the camera scale), so they hold
while the person walks towards or away from the camera.

Every candidate is a pixel and an appearance score in (0, 1]: how much it looks like the joint.
The tracker (``tracker.py``) weighs them against the projected prior.
"""

from dataclasses import dataclass, field

import cv2
import numpy as np

_COLOUR_SIGMA = 14.0  # Lab units: colour difference at which a region's score falls to e^-1/2
_AREA_SIGMA = 0.7  # log-area difference likewise
_RATIO = 0.8  # Lowe's ratio test
_MAX_DESCRIPTORS = 600  # per joint, oldest dropped first
_LIMB_COLOUR = 12.0  # Lab: a region this close to the limb's own colour is the sleeve, not the part
_FEATURE_RADIUS_M = 0.12  # keypoints this close to a confirmed joint join its dictionary


@dataclass(frozen=True)
class Candidate:
    """A pixel (x right, y down) where a detector puts the joint, its appearance score in
    (0, 1], the detector's name and, for a region, its pixels (m, 2) x, y (which blob it is)."""

    position: np.ndarray
    appearance: float
    source: str
    pixels: np.ndarray | None = field(default=None, repr=False)


@dataclass(frozen=True)
class Region:
    """An MSER region: centroid (2,) pixels, area (pixels), mean Lab colour (3,), and whether it
    came from the colour image."""

    centroid: np.ndarray
    area: float
    colour: np.ndarray
    colour_mser: bool
    pixels: np.ndarray = field(repr=False)  # (m, 2) x, y


class FrameImages:
    """One video frame as the detectors read it: BGR, grey, Lab (float) and lazily the SIFT/ORB
    keypoints of windows and the whole frame's distances from a colour (``distance``)."""

    def __init__(self, bgr: np.ndarray) -> None:
        if bgr.ndim != 3 or bgr.shape[2] != 3 or bgr.dtype != np.uint8:
            raise ValueError(f"expected a BGR uint8 image (h, w, 3), got {bgr.shape} {bgr.dtype}")
        self.bgr = bgr
        self.grey = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
        lab = cv2.cvtColor(bgr, cv2.COLOR_BGR2LAB).astype(np.float64)
        lab[..., 0] *= 100.0 / 255.0  # OpenCV's 8-bit Lab: L in 0..255, a and b offset by 128
        lab[..., 1:] -= 128.0
        self.lab = lab
        self.size = (bgr.shape[1], bgr.shape[0])
        self._distances: dict[bytes, np.ndarray] = {}

    def distance(self, colour: np.ndarray) -> np.ndarray:
        """(h, w) every pixel's Lab distance from ``colour`` (3,), computed once per colour and
        frame: a frame's blobs read the same colours for both joints of a pair and for every
        background colour they are told apart from."""
        c = np.asarray(colour, dtype=np.float64).reshape(3)
        key = c.tobytes()
        if key not in self._distances:
            self._distances[key] = np.linalg.norm(self.lab - c, axis=-1)
        return self._distances[key]

    def window(self, centre: np.ndarray, half: float) -> tuple[int, int, int, int]:
        """(x0, y0, x1, y1) of a square window clipped to the image."""
        w, h = self.size
        x0 = int(np.clip(np.floor(centre[0] - half), 0, w - 1))
        y0 = int(np.clip(np.floor(centre[1] - half), 0, h - 1))
        x1 = int(np.clip(np.ceil(centre[0] + half), x0 + 1, w))
        y1 = int(np.clip(np.ceil(centre[1] + half), y0 + 1, h))
        return x0, y0, x1, y1

    def disc_lab(self, point: np.ndarray, radius: float) -> np.ndarray:
        """(m, 3) the Lab of the pixels whose centres lie within ``radius`` of ``point``."""
        x0, y0, x1, y1 = self.window(point, radius)
        yy, xx = np.mgrid[y0:y1, x0:x1]
        inside = (xx + 0.5 - point[0]) ** 2 + (yy + 0.5 - point[1]) ** 2 <= radius**2
        return self.lab[y0:y1, x0:x1][inside]

    def colour_at(self, point: np.ndarray, radius: int = 1) -> np.ndarray:
        """Mean Lab colour (3,) of the (2 radius + 1)^2 pixels around ``point``."""
        w, h = self.size
        x, y = int(np.clip(round(point[0]), 0, w - 1)), int(np.clip(round(point[1]), 0, h - 1))
        patch = self.lab[max(y - radius, 0) : y + radius + 1, max(x - radius, 0) : x + radius + 1]
        return patch.reshape(-1, 3).mean(axis=0)


def regions(
    images: FrameImages,
    box: tuple[int, int, int, int],
    min_area: int,
    max_area: int,
    colour: np.ndarray | None = None,
):
    """MSER regions of the grey crop and, given a Lab ``colour``, colour-MSER regions: MSER of
    the crop's distance to that colour (the joint's part is a dark extremal region there even
    where its brightness lies between its neighbours', as a hand between sleeve and wall)."""
    x0, y0, x1, y1 = box
    crops = [(False, images.grey[y0:y1, x0:x1])]
    if colour is not None:
        distance = np.linalg.norm(images.lab[y0:y1, x0:x1] - colour, axis=-1)
        crops.append((True, np.clip(4.0 * distance, 0, 255).astype(np.uint8)))
    out = []
    max_area = max(max_area, min_area + 1)
    for is_colour, crop in crops:
        if crop.shape[0] < 5 or crop.shape[1] < 5:
            continue
        mser = cv2.MSER_create(3 if is_colour else 5, int(min_area), int(max_area))
        found, _ = mser.detectRegions(np.ascontiguousarray(crop))
        for pts in found:
            pts = pts.reshape(-1, 2) + (x0, y0)
            lab = images.lab[pts[:, 1], pts[:, 0]]
            centroid = pts.mean(axis=0) + 0.5
            out.append(Region(centroid, float(len(pts)), lab.mean(axis=0), is_colour, pts))
    return out


def part_colours(images: FrameImages, point: np.ndarray, radius: float, k: int = 3):
    """(k, 3) Lab colours of the pixels within ``radius`` of ``point`` (k-means clusters): the
    colours the part carrying a joint may have."""
    lab = images.disc_lab(point, radius).astype(np.float32)
    if len(lab) < k:
        return lab.astype(np.float64) if len(lab) else images.colour_at(point)[None]
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 20, 0.5)
    cv2.setRNGSeed(0)
    _, _, centres = cv2.kmeans(lab, k, None, criteria, 3, cv2.KMEANS_PP_CENTERS)
    return centres.astype(np.float64)


@dataclass
class JointDictionary:
    """One joint's dictionary of features (module docstring), learnt from confirmed frames.

    colour : (3,) Lab of the region carrying the joint; area_m2 : its area in square metres;
    offset_m : (2,) joint minus region centroid, metres (image axes, y down); descriptors
    (D, L) and offsets (D, 2) metres from each keypoint to the joint.
    """

    colour: np.ndarray
    area_m2: float
    offset_m: np.ndarray
    descriptors: np.ndarray | None = None
    offsets: np.ndarray | None = None
    contrast: float = 0.0

    @classmethod
    def learn(
        cls,
        images: FrameImages,
        point: np.ndarray,
        scale: float,
        extractor=None,
        part_radius: float = 0.06,
        outward: np.ndarray | None = None,
        avoid: np.ndarray | None = None,
    ) -> "JointDictionary":
        """A joint's first dictionary from the pixel where it is: of the regions (MSER or
        colour MSER) that reach within 3 cm of it, the one that stands out most from its
        surroundings (the part that carries the joint: a hand, the head, a shoe, of about
        ``part_radius`` metres: a third to three times its area), or a small disc around the
        point if there is none. Given the direction ``outward`` (2,) in which the part extends
        from the joint, a region whose centroid lies more than 1.5 cm on the other side is not
        the part; given
        the Lab colours ``avoid`` (a, 3) of the clothes (the limb leading to the joint: the
        sleeve, the trouser leg; the torso), neither is a region of one of them."""
        half = 0.25 * scale
        box = images.window(point, half)
        expected = np.pi * (part_radius * scale) ** 2
        small, large = expected / 3.0, expected * 3.0
        reach = max(0.03 * scale, 2.0) ** 2
        behind = 0.015 * scale  # a part centred on its joint is not behind it
        best, best_contrast = None, 0.0
        for colour in part_colours(images, point, part_radius * scale):
            for r in regions(images, box, max(int(small), 4), int(large), colour):
                if not r.colour_mser:
                    continue
                if np.min(np.sum((r.pixels + 0.5 - point) ** 2, axis=1)) > reach:
                    continue
                if outward is not None and np.dot(r.centroid - point, outward) < -behind:
                    continue
                if avoid is not None and np.any(
                    np.linalg.norm(np.reshape(avoid, (-1, 3)) - r.colour, axis=1) < _LIMB_COLOUR
                ):
                    continue
                contrast = _contrast(images, r, box)
                if contrast > best_contrast:
                    best, best_contrast = r, contrast
        if best is None:
            colour, area, offset = images.colour_at(point, 2), np.pi * 0.03**2, np.zeros(2)
        else:
            colour, area = best.colour, best.area / scale**2
            offset = (point - best.centroid) / scale
        d = cls(np.asarray(colour), float(area), np.asarray(offset), contrast=best_contrast)
        if extractor is not None:
            d.add_features(images, point, scale, extractor)
        return d

    def colour_score(self, colour: np.ndarray) -> float:
        return float(np.exp(-0.5 * np.sum((colour - self.colour) ** 2) / _COLOUR_SIGMA**2))

    def region_candidates(self, found: list[Region], scale: float) -> list[Candidate]:
        """A candidate per region: its centroid moved by the joint's offset, scored by colour
        and size."""
        out = []
        for r in found:
            size = np.log(max(r.area / scale**2, 1e-9) / max(self.area_m2, 1e-9))
            score = self.colour_score(r.colour) * np.exp(-0.5 * (size / _AREA_SIGMA) ** 2)
            if score > 1e-3:
                source = "colour_mser" if r.colour_mser else "mser"
                position = r.centroid + scale * self.offset_m
                out.append(Candidate(position, float(score), source, r.pixels))
        return out

    def add_features(self, images: FrameImages, point: np.ndarray, scale: float, extractor):
        """Add the keypoints near a confirmed ``point`` to the dictionary (oldest dropped)."""
        radius = max(_FEATURE_RADIUS_M * scale, 4.0)
        kps, desc = extractor.detect(images, point, radius)
        if desc is None or not len(kps):
            return
        offsets = (point - kps) / scale
        if self.descriptors is None:
            self.descriptors, self.offsets = desc, offsets
        else:
            self.descriptors = np.concatenate([self.descriptors, desc])[-_MAX_DESCRIPTORS:]
            self.offsets = np.concatenate([self.offsets, offsets])[-_MAX_DESCRIPTORS:]

    def match_candidate(
        self, images: FrameImages, centre: np.ndarray, half: float, scale: float, extractor
    ) -> Candidate | None:
        """Keypoints in the window matched to the dictionary (ratio test): each votes for the
        joint at its position plus its offset; the median of two or more agreeing votes."""
        if self.descriptors is None or len(self.descriptors) < 2:
            return None
        kps, desc = extractor.detect(images, centre, half)
        if desc is None or len(kps) < 1:
            return None
        pairs = extractor.matcher.knnMatch(desc, self.descriptors, k=2)
        votes = [
            kps[m.queryIdx] + scale * self.offsets[m.trainIdx]
            for m, n in (p for p in pairs if len(p) == 2)
            if m.distance < _RATIO * n.distance
        ]
        if len(votes) < 2:
            return None
        votes = np.array(votes)
        centre_vote = np.median(votes, axis=0)
        agree = np.linalg.norm(votes - centre_vote, axis=1) < 0.05 * scale
        if agree.sum() < 2:
            return None
        score = min(1.0, agree.sum() / 4.0)
        return Candidate(votes[agree].mean(axis=0), float(score), extractor.name)


def _contrast(images: FrameImages, region: Region, box) -> float:
    """Lab distance between a region's mean colour and that of a 3-pixel ring around it."""
    x0, y0, x1, y1 = box
    mask = np.zeros((y1 - y0, x1 - x0), np.uint8)
    mask[region.pixels[:, 1] - y0, region.pixels[:, 0] - x0] = 1
    ring = cv2.dilate(mask, np.ones((7, 7), np.uint8)) - mask
    if not ring.any():
        return 0.0
    around = images.lab[y0:y1, x0:x1][ring.astype(bool)].mean(axis=0)
    return float(np.linalg.norm(region.colour - around))


class KeypointExtractor:
    """SIFT (default) or ORB keypoints and descriptors in round windows, with their matcher."""

    def __init__(self, kind: str = "sift") -> None:
        if kind == "sift":
            self.detector = cv2.SIFT_create()
            self.matcher = cv2.BFMatcher(cv2.NORM_L2)
        elif kind == "orb":
            self.detector = cv2.ORB_create(nfeatures=200, edgeThreshold=7, patchSize=15)
            self.matcher = cv2.BFMatcher(cv2.NORM_HAMMING)
        else:
            raise ValueError(f"expected descriptors 'sift' or 'orb', got {kind!r}")
        self.name = kind

    def detect(self, images: FrameImages, centre: np.ndarray, radius: float):
        """(keypoint positions (m, 2) pixels, descriptors (m, L) or None) within ``radius``
        (found in a crop around ``centre``: the cost follows the window, not the frame)."""
        margin = 16  # the descriptor's support beyond the window
        x0, y0, x1, y1 = images.window(centre, radius + margin)
        crop = images.grey[y0:y1, x0:x1]
        if crop.shape[0] < 8 or crop.shape[1] < 8:
            return np.zeros((0, 2)), None
        mask = np.zeros(crop.shape, np.uint8)
        c = (int(round(centre[0])) - x0, int(round(centre[1])) - y0)
        cv2.circle(mask, c, int(radius), 255, -1)
        kps, desc = self.detector.detectAndCompute(np.ascontiguousarray(crop), mask)
        if desc is None or not kps:
            return np.zeros((0, 2)), None
        return np.array([k.pt for k in kps], dtype=np.float64) + (x0, y0), desc


def flow(previous: FrameImages, current: FrameImages, points: np.ndarray):
    """Pyramidal Lucas-Kanade of ``points`` (n, 2) from ``previous`` to ``current``: positions
    (n, 2) and forward-backward errors (n,) in pixels (NaN where the flow failed or a point was
    NaN)."""
    out = np.full_like(points, np.nan, dtype=np.float64)
    fb = np.full(len(points), np.nan)
    ok = np.all(np.isfinite(points), axis=1)
    if not ok.any():
        return out, fb
    p0 = points[ok].astype(np.float32).reshape(-1, 1, 2)
    params = {"winSize": (21, 21), "maxLevel": 3}
    p1, st1, _ = cv2.calcOpticalFlowPyrLK(previous.grey, current.grey, p0, None, **params)
    p2, st2, _ = cv2.calcOpticalFlowPyrLK(current.grey, previous.grey, p1, None, **params)
    good = (st1.ravel() == 1) & (st2.ravel() == 1)
    err = np.linalg.norm((p2 - p0).reshape(-1, 2), axis=1)
    idx = np.flatnonzero(ok)
    out[idx[good]] = p1.reshape(-1, 2)[good]
    fb[idx[good]] = err[good]
    return out, fb
