"""Exclusive assignment of one frame's candidates to the tracked joints: no image blob carries
two joints (the seed's "double counting" of a hand or a shoe by both sides).

Each joint's acceptable candidates (inside its prior's gate, scored by the log Bayes decision
plus the log appearance relative to the decision's peak, ``tracker._scored``) are taken greedily:
the joint whose best candidate scores highest takes it first, and every later joint takes its
best candidate that is not on a blob already taken. Two candidates are on one blob when their
image regions overlap by a third of the smaller, a point candidate (flow, a keypoint vote) lies
on a region, or two points are nearer than a radius. A joint whose every candidate is taken is
lost on this frame.
"""

import numpy as np


def assign(candidates: list[list], scores: list[np.ndarray], radius: float) -> list[int | None]:
    """The chosen candidate per joint, no two joints on one blob.

    Parameters
    ----------
    candidates : per joint, its acceptable ``Candidate``s.
    scores : per joint, (m_j,) their scores (larger is better).
    radius : pixels within which two point candidates are one blob.

    Returns
    -------
    Per joint, the index of its chosen candidate, or None (lost on this frame).
    """
    order = sorted(
        (j for j, s in enumerate(scores) if len(s)), key=lambda j: -float(np.max(scores[j]))
    )
    taken: list = []
    out: list[int | None] = [None] * len(scores)
    for j in order:
        for i in np.argsort(-scores[j]):
            c = candidates[j][i]
            if not any(same_blob(c, t, radius) for t in taken):
                out[j] = int(i)
                taken.append(c)
                break
    return out


def same_blob(a, b, radius: float) -> bool:
    """Whether two candidates are on one image blob (module docstring)."""
    if a.pixels is not None and b.pixels is not None:
        return _overlap(a.pixels, b.pixels) >= min(len(a.pixels), len(b.pixels)) / 3.0
    if np.linalg.norm(a.position - b.position) < radius:
        return True
    if a.pixels is None and b.pixels is None:
        return False
    region, point = (a, b) if a.pixels is not None else (b, a)
    px = np.floor(point.position).astype(int)
    return bool(np.any(np.all(np.abs(region.pixels - px) <= 1, axis=1)))


def _overlap(p: np.ndarray, q: np.ndarray) -> int:
    """Pixels (x, y rows) the two sets share."""
    width = int(max(p[:, 0].max(), q[:, 0].max())) + 1
    return len(np.intersect1d(p[:, 1] * width + p[:, 0], q[:, 1] * width + q[:, 0]))
