"""Whole-frame colour blobs of a body part: where every hand-coloured or shoe-coloured patch of
a frame is, wherever the projected prior has drifted to.

The windowed detectors (``detectors``) search around the projected prior; once the prior has
drifted by more than its window the right region is never seen again. A part's colour (the
first frame's dictionary, ``JointDictionary.colour``) and size are distinctive enough to list
its few blobs over the whole frame instead (on the realistic render: two or three skin blobs,
the head and the hands, and five or six near-black ones, the shoes and the darkest tiles'
corners). Which blob is which joint over the clip is decided by ``paths``.
"""

import cv2
import numpy as np

from .detectors import FrameImages


def part_blobs(
    images: FrameImages,
    colour: np.ndarray,
    tolerance: float,
    area_range: tuple[float, float],
    exclude: np.ndarray | None = None,
    exclude_radius: float = 0.0,
    others: np.ndarray | None = None,
) -> np.ndarray:
    """Centroids of the frame's blobs of one colour.

    Parameters
    ----------
    images : the frame.
    colour : (3,) Lab of the part.
    tolerance : Lab distance within which a pixel has the part's colour.
    area_range : (least, most) pixels of a blob.
    exclude : optional (e, 2) pixels of parts tracked otherwise (the head for the hands): the
        pixels within ``exclude_radius`` of one are not the part's (a hand touching the face
        stays a blob of its own), and a blob holding one of them, or with its centroid within
        ``exclude_radius`` of one, is not listed.
    others : optional (c, 3) Lab of the frame's other colours (``frame_colours``): a pixel
        nearer to one of them than to the part is not the part's (a shaded hand and a light
        floor tile can lie within ``tolerance`` of each other); those within half the
        tolerance of the part are not read.

    Returns
    -------
    (m, 3) rows of centroid x, y (pixels, x right, y down) and area (pixels), largest first.
    """
    colour = np.asarray(colour, dtype=np.float64)
    distance = images.distance(colour)
    mask = distance < tolerance
    if others is not None:
        for c in np.asarray(others, dtype=np.float64).reshape(-1, 3):
            if np.linalg.norm(c - colour) > 0.5 * tolerance:
                mask &= distance < images.distance(c)
    mask = mask.astype(np.uint8)
    if exclude is not None and exclude_radius > 0:
        for x, y in np.asarray(exclude, dtype=np.float64).reshape(-1, 2):
            if np.isfinite(x) and np.isfinite(y):
                cv2.circle(mask, (int(round(x)), int(round(y))), int(round(exclude_radius)), 0, -1)
    n, labels, stats, centroids = cv2.connectedComponentsWithStats(mask, connectivity=8)
    lo, hi = area_range
    keep = [i for i in range(1, n) if lo <= stats[i, cv2.CC_STAT_AREA] <= hi]
    if exclude is not None:
        pts = np.asarray(exclude, dtype=np.float64).reshape(-1, 2)
        pts = pts[np.all(np.isfinite(pts), axis=1)]
        h, w = labels.shape
        held = {
            int(labels[int(np.clip(round(y), 0, h - 1)), int(np.clip(round(x), 0, w - 1))])
            for x, y in pts
        }
        keep = [
            i
            for i in keep
            if i not in held
            and not np.any(np.linalg.norm(pts - centroids[i], axis=1) < exclude_radius)
        ]
    keep.sort(key=lambda i: -stats[i, cv2.CC_STAT_AREA])
    rows = [(*(centroids[i] + 0.5), stats[i, cv2.CC_STAT_AREA]) for i in keep]
    return np.array(rows, dtype=np.float64).reshape(-1, 3)


def disc_centre(
    images: FrameImages,
    colour: np.ndarray,
    tolerance: float,
    guess: np.ndarray,
    radius: float,
    reach: float,
) -> np.ndarray:
    """(2,) pixels: the centre of the disc of ``radius`` within ``reach`` of ``guess`` that
    holds the most pixels of ``colour`` (within ``tolerance``); ``guess`` without any.

    The head is a disc of its own size; a hand touching the face joins its blob but cannot
    fill the head's disc, so the disc lands on the head and what lies outside it is the hand.
    """
    guess = np.asarray(guess, dtype=np.float64)
    r = max(float(radius), 1.0)
    x0, y0, x1, y1 = images.window(guess, reach + r)
    lab = images.lab[y0:y1, x0:x1]
    mask = np.linalg.norm(lab - np.asarray(colour, dtype=np.float64), axis=-1) < tolerance
    if not mask.any():
        return guess
    k = int(np.ceil(r))
    yy, xx = np.mgrid[-k : k + 1, -k : k + 1]
    kernel = ((xx * xx + yy * yy) <= r * r).astype(np.float32)
    count = cv2.filter2D(mask.astype(np.float32), -1, kernel, borderType=cv2.BORDER_CONSTANT)
    gy, gx = np.mgrid[y0:y1, x0:x1]
    near = (gx + 0.5 - guess[0]) ** 2 + (gy + 0.5 - guess[1]) ** 2 <= reach * reach
    count = np.where(near, count, -1.0)
    best = count.max()
    iy, ix = np.nonzero(count >= best - 0.5)
    return np.array([ix.mean() + x0 + 0.5, iy.mean() + y0 + 0.5])


def frame_colours(
    images: FrameImages, figure: tuple[int, int, int, int], k: int = 8, step: int = 4
) -> np.ndarray:
    """(k, 3) the background's dominant Lab colours: k-means of every ``step``-th pixel each
    way outside the ``figure``'s box (x0, y0, x1, y1) (the floor, the wall: a shaded hand can
    be as near a light floor tile as to its own colour; the figure's own shaded clothes are
    not read, they may be as near to the shoes)."""
    lab = images.lab[::step, ::step]
    yy, xx = np.mgrid[0 : images.lab.shape[0] : step, 0 : images.lab.shape[1] : step]
    x0, y0, x1, y1 = figure
    outside = (xx < x0) | (xx >= x1) | (yy < y0) | (yy >= y1)
    lab = lab[outside].reshape(-1, 3).astype(np.float32)
    if len(lab) < k:
        return np.zeros((0, 3))
    k = min(k, len(lab))
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 20, 0.5)
    cv2.setRNGSeed(0)
    _, _, centres = cv2.kmeans(lab, k, None, criteria, 2, cv2.KMEANS_PP_CENTERS)
    return centres.astype(np.float64)
