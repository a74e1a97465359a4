"""The first frame's parts of the tracked joints for the blob paths: which region carries each
joint (the hand beyond the wrist, the shoe ahead of the ankle, not the sleeve or the trouser
leg: ``part_cues``), a hidden hand's part taken from its mirror (``mirror_fallback``), the pairs
whose paths are found together (``part_groups``), whether a pair found one region for both
(``one_region``), the area each part is expected to cover (``part_area``) and the figure's box
(``figure_box``).
"""

import numpy as np

from ..body.canonical import CANONICAL_JOINTS, CANONICAL_PARENTS
from ..solve.online import OnlineNeighbours
from .detectors import FrameImages, JointDictionary

# Metres: about how large the body part carrying each joint looks (a circle of this radius):
# what the first frame's dictionary looks for near the joint.
PART_RADIUS = {
    "head": 0.1,
    "left_wrist": 0.05,
    "right_wrist": 0.05,
    "left_ankle": 0.06,
    "right_ankle": 0.06,
    "left_foot": 0.06,
    "right_foot": 0.06,
}


def part_radius(name: str) -> float:
    """Metres: ``PART_RADIUS`` of a joint, 0.06 for a joint it does not list."""
    return PART_RADIUS.get(name, 0.06)


MIRROR = {
    f"{a}_{part}": f"{b}_{part}"
    for part in ("wrist", "ankle", "foot", "elbow", "knee", "shoulder", "hip")
    for a, b in (("left", "right"), ("right", "left"))
}


def part_cues(online: OnlineNeighbours, names, start: np.ndarray, first: FrameImages) -> list:
    """Per tracked joint, (outward, avoid) for ``JointDictionary.learn`` from the first frame's
    retrieved poses: the image direction (2,) in which the part carrying the joint extends (the
    hand beyond the wrist, the skull above the head joint, the shoe from the ankle to the toe)
    and the Lab colours (a, 3) of the clothes: the torso (at the retrieved spine and chest) and
    the limb leading to the joint (the forearm's sleeve, the shin's trouser leg, the neck), read
    a quarter to a half of the way along it (medians over small discs); None where unknown.
    Without them the first frame's dictionary took the region of most contrast touching the
    joint, which on a clothed figure is as often the sleeve or the trouser leg as the part."""
    links = []
    for name in names:
        j = CANONICAL_JOINTS.index(name) if name in CANONICAL_JOINTS else -1
        parent = CANONICAL_JOINTS[CANONICAL_PARENTS[j]] if j > 0 else None
        children = [CANONICAL_JOINTS[c] for c, q in enumerate(CANONICAL_PARENTS) if q == j]
        links.append((parent, children[0] if j >= 0 and len(children) == 1 else None))
    ends = sorted({n for pair in links for n in pair if n} | set(names) | {"spine", "chest"})
    px = online.mean_pixels(tuple(ends))
    if px is None:
        return [(None, None)] * len(names)
    at = dict(zip(ends, px, strict=True))
    scale = online.scale
    torso = [median_colour(first, at[n], 0.04 * scale) for n in ("spine", "chest")]
    out = []
    for name, p, (parent, child) in zip(names, start, links, strict=True):
        tip = (at[child] - at[name]) if child else (at[name] - at[parent]) if parent else None
        outward = unit(tip)
        avoid = list(torso)
        if parent is not None:
            limb = p - (at[name] - at[parent])  # the parent joint seen from the start point
            # read beyond the part itself (the neck is shorter than the head is wide)
            clear = 1.2 * part_radius(name) * scale / max(np.linalg.norm(limb - p), 1e-9)
            fractions = [f for f in (0.25, 0.35, 0.5) if f >= clear]
            samples = [p + f * (limb - p) for f in fractions]
            if samples:
                colours = [median_colour(first, q, 0.02 * scale) for q in samples]
                avoid.append(np.median(colours, 0))
        out.append((outward, np.array(avoid)))
    return out


def median_colour(images: FrameImages, point: np.ndarray, radius: float) -> np.ndarray:
    """(3,) the median Lab of the pixels within ``radius`` (at least 2 px) of ``point`` (a
    clothes colour that one shaded or edge pixel does not decide)."""
    lab = images.disc_lab(point, max(radius, 2.0))
    return np.median(lab, axis=0) if len(lab) else images.colour_at(point)


def mirror_fallback(
    names, dictionaries: list[JointDictionary], cues: list, tolerance: float
) -> None:
    """A joint whose part was not found on the first frame takes its mirror joint's colour,
    size and (turned along its own limb) offset: the two hands and the two shoes look alike.

    Not found is: no region passed (contrast 0), or a colour more than ``tolerance`` from the
    mirror's and nearer the torso's clothes than the mirror's is (the far hand hidden behind
    the hips learns the shaded crease between them). ``cues`` are ``part_cues``' (outward,
    avoid) per joint, the torso's colours first in ``avoid``.
    """
    for j, name in enumerate(names):
        other = MIRROR.get(name)
        if other not in names:
            continue
        k = names.index(other)
        d, m = dictionaries[j], dictionaries[k]
        if m.contrast == 0.0:
            continue
        lost = d.contrast == 0.0
        if not lost and np.linalg.norm(d.colour - m.colour) > tolerance:
            lost = clothes_distance(d.colour, cues[j]) < clothes_distance(m.colour, cues[k])
        if lost:
            d.colour = m.colour.copy()
            d.area_m2 = m.area_m2
            outward = cues[j][0]
            size = float(np.linalg.norm(m.offset_m))
            d.offset_m = -outward * size if outward is not None else m.offset_m.copy()


def clothes_distance(colour: np.ndarray, cue) -> float:
    """Lab distance from a colour to the nearest of the torso's two clothes colours (the first
    two of a ``part_cues`` avoid list); inf without them."""
    avoid = cue[1]
    if avoid is None or len(avoid) < 2:
        return float("inf")
    return float(np.min(np.linalg.norm(np.asarray(avoid[:2]) - colour, axis=1)))


def unit(v: np.ndarray | None) -> np.ndarray | None:
    n = 0.0 if v is None else float(np.linalg.norm(v))
    return v / n if n > 0 else None


def part_groups(names, anchor: int | None) -> list[tuple[int, ...]]:
    """The joints whose paths are found together: a joint and its mirror (the two hands, the
    two shoes: one hand's blob is never the other's), or a joint alone; the anchor keeps its
    frame-by-frame track."""
    groups, seen = [], set()
    for j, name in enumerate(names):
        if j == anchor or j in seen:
            continue
        other = MIRROR.get(name)
        k = names.index(other) if other in names and names.index(other) != anchor else None
        group = (j,) if k is None else tuple(sorted((j, k)))
        seen.update(group)
        groups.append(group)
    return groups


def one_region(
    parts: list[JointDictionary], points: np.ndarray, scale: float, near: float = 0.02
) -> bool:
    """Whether the two joints of a pair found one first-frame region as their part (the feet
    together at the start: both shoes are one blob): their regions' centroids (each joint's
    pixel ``points`` (2, 2) less its offset) within ``near`` metres and their areas within 10 %.
    Such a part is two of the pair's, and a blob of its size holds both joints."""
    a, b = parts
    ca = points[0] - a.offset_m * scale
    cb = points[1] - b.offset_m * scale
    if a.contrast <= 0 or b.contrast <= 0 or a.area_m2 <= 0 or b.area_m2 <= 0:
        return False  # a part not found on the first frame (a disc, or its mirror's copy)
    same_size = abs(np.log(a.area_m2 / b.area_m2)) < np.log(1.1)
    return bool(np.linalg.norm(ca - cb) < near * scale and same_size)


def part_area(part: JointDictionary, name: str, shared: bool = False) -> float:
    """Square metres a joint's part is expected to cover: its first-frame region, or the disc
    of its radius if larger (the region may be part of the part: a shoe's heel). Where the
    pair found one region for both (``shared``, ``one_region``: the hands clasped, the feet
    together), half of that region: it holds both parts whole, and the disc's floor would make
    the blob of both smaller than one part (02_04 from the front: both hands 91 px, a hand's
    disc 161)."""
    if shared:
        return part.area_m2 / 2.0
    return max(part.area_m2, np.pi * part_radius(name) ** 2)


def figure_box(images: FrameImages, start: np.ndarray, scale: float) -> tuple[int, int, int, int]:
    """(x0, y0, x1, y1) the first frame's box around the figure: its tracked points' extent
    and 0.35 m beyond it (the torso and limbs between and around the points)."""
    lo, hi = start.min(axis=0) - 0.35 * scale, start.max(axis=0) + 0.35 * scale
    w, h = images.size
    return (
        int(np.clip(lo[0], 0, w)),
        int(np.clip(lo[1], 0, h)),
        int(np.clip(hi[0], 0, w)),
        int(np.clip(hi[1], 0, h)),
    )
