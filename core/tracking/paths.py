"""Which blob is which joint over a whole clip: the best paths of a group of joints of one part
colour (the two hands, the two shoes) through the frames' blobs (``blobs.part_blobs``), by
dynamic programming (Viterbi).

A frame's state gives each joint of the group one of the frame's blobs or "lost", no two joints
on one blob unless it is a merged one (larger than ``merged`` times the part: the two shoes as
one blob while the feet pass or stand together). Its cost is the sum over the joints of

- a lost joint: ``lost`` (the price of not explaining the joint on this frame);
- a joint on a blob: half its squared distance from the nearest of the group's projected priors,
  in ``prior_sigma`` metres (where the pose puts a hand, not which hand: the prior's left and
  right follow the frame-by-frame picks, swaps and all);
- a joint on a blob of another size than its part's: half the squared log-ratio of the areas in
  ``area_sigma`` (a shoe is not a sliver of shadow in the crease of a knee), and as much again
  for a blob of another size than the joint's blob on the frame before;

and a step from one frame's state to the next adds, for every joint on a blob, half the squared
distance from where it is expected, in ``speed_sigma`` metres: where the optical flow carries
the blob it was on the frame before, or, for a joint lost or merged before, the last place it
was seen on a blob of its own moved on at its velocity there (a joint hidden from the first
frame moves on at the flow of its start point). The allowance grows with the
frames it was lost (a foot that swings past the other comes back ahead of it), not with the
frames it was merged (it was there, under the other). A joint on a merged blob may lie anywhere
in it: its step is measured to the blob's edge, and it neither sets its last sighting nor its
velocity (the merged centroid is neither joint's).

Which joint is which is decided only by these steps, at the frames where the two meet: every
other cost is the same for a labelling and its mirror. The path with the least total cost is
the clip's answer. Each state keeps the last sighting and velocity of its ``histories`` best
paths, not only of the best one: the step after a merge depends on that history, and the path
that was cheapest into the merge need not be the cheapest out of it. The online tracker decides
each frame from the past alone, so one wrong pick steers its prior away and it seldom comes
back; the path also reads the frames after it.
"""

from dataclasses import dataclass, replace
from itertools import product

import numpy as np

from ..errors import InputError


@dataclass(frozen=True)
class PathSettings:
    """Costs of the best paths (metres, turned into pixels by each frame's camera scale).

    prior_sigma : a blob's distance from the projected prior at which its cost is 1/2.
    speed_sigma : the distance from where a joint is expected at which a step costs 1/2.
    lost : the cost of a joint without a blob on a frame.
    most : the blobs read per frame, largest first (bounds the states).
    area_sigma : the log-ratio of a blob's area to its part's at which its cost is 1/2.
    merged : a blob larger than this many times the group's part holds both joints (0: never).
    histories : the best paths kept per state (1: plain Viterbi).
    """

    prior_sigma: float = 0.2
    speed_sigma: float = 0.05
    lost: float = 8.0
    most: int = 12
    area_sigma: float = 0.7
    merged: float = 1.2
    histories: int = 10


def best_paths(
    candidates: list[np.ndarray],
    prior: np.ndarray,
    start: np.ndarray,
    scale: np.ndarray,
    settings: PathSettings | None = None,
    offsets: np.ndarray | None = None,
    moved: list[np.ndarray] | None = None,
    areas: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The best paths of g joints (g = 1 or 2) through the frames' blobs.

    Parameters
    ----------
    candidates : F arrays (m_t, 2) of blob pixels per frame, largest first, or (m_t, 3) with
        each blob's area in pixels (frame 0's are not read).
    prior : (F, g, 2) projected prior pixels per frame and joint (NaN: no prior term).
    start : (g, 2) the joints' pixels on frame 0 (where every path starts).
    scale : (F,) pixels per metre per frame.
    settings : ``PathSettings()`` by default.
    offsets : optional (g, 2) metres from a blob's centroid to each joint (image axes, y down;
        the shoe's centre lies ahead of the ankle), times each frame's scale.
    moved : optional F arrays, frame t's (m_{t-1}, 2): where the optical flow carries each blob
        of frame t - 1 on frame t (NaN where it failed); frame 0's is not read, and frame 1's
        may be (g, 2): where the flow carries the start points themselves (the joints' first
        velocity, kept while a joint is hidden from the start).
    areas : optional (g,) square metres each joint's part covers, read with candidates of 3
        columns (module docstring).

    Returns
    -------
    points : (F, g, 2) pixels, NaN where lost; row 0 is ``start``.
    agreement : (F, g) exp(-d^2 / 2) of each point's distance d from the nearest of the group's
        priors in ``prior_sigma`` (1 without a prior; NaN where lost; 1 on frame 0).
    """
    s = settings or PathSettings()
    prior = np.asarray(prior, dtype=np.float64)
    start = np.asarray(start, dtype=np.float64)
    scale = np.asarray(scale, dtype=np.float64)
    n_frames, g = prior.shape[:2]
    if start.shape != (g, 2) or len(candidates) != n_frames or scale.shape != (n_frames,):
        raise InputError(
            f"expected candidates for {n_frames} frames, start ({g}, 2) and scale "
            f"({n_frames},), got {len(candidates)}, {start.shape} and {scale.shape}"
        )
    if g not in (1, 2):
        raise InputError(f"expected a group of 1 or 2 joints, got {g}")
    shift0 = np.zeros((g, 2)) if offsets is None else np.asarray(offsets, dtype=np.float64)
    state = _Frame(
        start[None],
        np.full((1, g), -1),
        start[None],
        np.zeros((1, g)),
        np.zeros((1, g, 2)),
        np.full((1, g), np.nan),
        np.zeros((1, g)),
    )
    if moved is not None and n_frames > 1 and np.shape(moved[1]) == (g, 2):
        first = np.asarray(moved[1], dtype=np.float64) - start  # the start's flow
        state = replace(state, velocity=np.where(np.isfinite(first), first, 0.0)[None])
        moved = [moved[0], np.zeros((0, 2)), *moved[2:]]
    frames, cost, back = [state], np.zeros(1), [np.zeros(1, dtype=int)]
    for t in range(1, n_frames):
        shift = shift0 * scale[t]
        rows = np.asarray(candidates[t], dtype=np.float64)
        rows = rows.reshape(-1, rows.shape[-1] if rows.ndim == 2 else 2)[: s.most]
        part_px = None if areas is None else np.asarray(areas, dtype=np.float64) * scale[t] ** 2
        big = np.zeros(len(rows), dtype=bool)
        if part_px is not None and rows.shape[1] == 3 and s.merged > 0:
            big = rows[:, 2] > s.merged * part_px.max()
        here, index, unary = _states(rows[:, :2], shift, prior[t], scale[t], s, big)
        if part_px is not None and rows.shape[1] == 3:
            unary = unary + _size_costs(rows[:, 2], part_px, index, s)
        merged, slack = np.zeros(index.shape, dtype=bool), np.zeros(index.shape)
        if big.any():
            merged = (index >= 0) & big[np.maximum(index, 0)]
            slack = np.where(merged, np.sqrt(rows[np.maximum(index, 0), 2] / np.pi), 0.0)
        flowed = None if moved is None else np.asarray(moved[t], dtype=np.float64)
        expected = _expected(state, flowed, shift)
        step = _steps(state, expected, here, s.speed_sigma * scale[t], slack)
        area = np.full(index.shape, np.nan)
        if rows.shape[1] == 3 and len(rows):
            area = np.where(index >= 0, rows[np.maximum(index, 0), 2], np.nan)
            step = step + _growth_costs(state.area, area, s.area_sigma)
        total = cost[:, None] + step  # (E0, S1): E0 entries (states times histories) before
        m = min(max(s.histories, 1), total.shape[0])
        best = np.argsort(total, axis=0, kind="stable")[:m].T.reshape(-1)  # (S1 m,)
        jj = np.repeat(np.arange(len(here)), m)  # each state with its m best histories
        cost = total[best, jj] + unary[jj]
        here, index, merged, area = here[jj], index[jj], merged[jj], area[jj]
        seen = np.isfinite(here[..., 0]) & ~merged  # a merged blob's centroid is neither joint
        before = state.last[best]  # (E, g, 2) each entry's last sighting before this frame
        step_v = (here - before) / (state.since[best] + 1.0)[..., None]
        known = seen[..., None] & np.isfinite(before)
        velocity = np.where(known, step_v, state.velocity[best])
        last = np.where(seen[..., None], here, before)
        since = np.where(seen, 0.0, state.since[best] + 1.0)
        lost = np.where(seen | merged, 0.0, state.lost[best] + 1.0)
        state = _Frame(here, np.where(merged, -1, index), last, since, velocity, area, lost)
        frames.append(state)
        back.append(best)
    points = np.empty((n_frames, g, 2))
    i = int(np.argmin(cost))
    for t in range(n_frames - 1, -1, -1):
        points[t] = frames[t].pos[i]
        i = int(back[t][i])
    d2 = np.sum((points[:, :, None] - prior[:, None]) ** 2, axis=-1)  # (F, g, g)
    d2 = (
        np.min(np.where(np.isfinite(d2), d2, np.inf), axis=-1)
        / (s.prior_sigma * scale)[:, None] ** 2
    )
    agreement = np.where(np.isfinite(d2), np.exp(-0.5 * d2), 1.0)
    agreement = np.where(np.isnan(points[..., 0]), np.nan, agreement)
    agreement[0] = 1.0
    return points, agreement


@dataclass(frozen=True)
class _Frame:
    """One frame's entries (E of them: states times kept histories) for g joints: pos (E, g, 2)
    pixels (NaN: lost), index (E, g) blob per joint (-1: lost, merged or the start), last
    (E, g, 2) the last sighting on a blob of its own along the entry's path, since (E, g)
    frames since it, velocity (E, g, 2) pixels per frame between its last two sightings, area
    (E, g) pixels of each joint's blob (NaN: lost), lost (E, g) frames lost in a row (on no
    blob at all: a merged frame is not lost)."""

    pos: np.ndarray
    index: np.ndarray
    last: np.ndarray
    since: np.ndarray
    velocity: np.ndarray
    area: np.ndarray
    lost: np.ndarray


def _states(blobs: np.ndarray, shift: np.ndarray, prior: np.ndarray, scale: float, s, big):
    """The frame's states: pixels (S, g, 2) (a blob moved by the joint's ``shift`` (g, 2), or
    NaN per joint; no blob twice unless ``big`` (m,) marks it merged), blob indices (S, g)
    (-1: lost) and costs (S,)."""
    g = len(prior)
    options = [-1, *range(len(blobs))]
    shared = {int(i) for i in np.flatnonzero(big)}
    states = [
        c
        for c in product(options, repeat=g)
        if g == 1 or c[0] != c[1] or c[0] < 0 or c[0] in shared
    ]
    index = np.array(states, dtype=int).reshape(-1, g)
    here = np.full(index.shape + (2,), np.nan)
    if len(blobs):
        here = np.where((index >= 0)[..., None], blobs[np.maximum(index, 0)] + shift, np.nan)
    # the distance to the nearest of the group's priors (module docstring)
    ok = np.all(np.isfinite(prior), axis=-1)
    d2 = np.zeros(here.shape[:2])
    if ok.any():
        near = np.sum((here[:, :, None] - prior[None, None, ok]) ** 2, axis=-1).min(axis=-1)
        d2 = near / (s.prior_sigma * scale) ** 2  # (S, g)
    unary = np.where(index < 0, s.lost, 0.5 * d2).sum(axis=1)
    return here, index, unary


def _size_costs(area: np.ndarray, part: np.ndarray, index: np.ndarray, s) -> np.ndarray:
    """(S,) per state, half the squared log-ratio of each joint's blob area (m,) to its part's
    (g,) pixels, in ``area_sigma`` (0 for a lost joint)."""
    if not len(area):
        return np.zeros(len(index))
    ratio = np.log(np.maximum(area, 1.0)[np.maximum(index, 0)] / np.maximum(part, 1.0))
    return np.where(index < 0, 0.0, 0.5 * (ratio / s.area_sigma) ** 2).sum(axis=1)


def _expected(state: _Frame, flowed: np.ndarray | None, shift: np.ndarray) -> np.ndarray:
    """(S0, g, 2) where each joint of each earlier state is expected on this frame: its blob
    carried by the flow (moved by this frame's offset), else moved on at its velocity from
    where it was or was last seen (a foot swinging past the other while hidden)."""
    out = state.last + state.velocity * (state.since + 1.0)[..., None]
    if flowed is not None and len(flowed):
        carried = flowed[np.maximum(state.index, 0)] + shift
        use = (state.index >= 0)[..., None] & np.isfinite(carried)
        out = np.where(use, carried, out)
    return out


def _growth_costs(before: np.ndarray, after: np.ndarray, sigma: float) -> np.ndarray:
    """(S0, S1) half the squared log-ratio of each joint's blob area from one frame to the
    next (S0, g) -> (S1, g), in ``sigma``: a blob does not halve or double between frames, so a
    joint that steps from a small blob onto a large one has more likely changed blobs."""
    ratio = np.log(np.maximum(after[None], 1.0) / np.maximum(before[:, None], 1.0))
    return np.where(np.isfinite(ratio), 0.5 * (ratio / sigma) ** 2, 0.0).sum(axis=-1)


def _steps(state: _Frame, expected: np.ndarray, here: np.ndarray, sigma_px: float, slack):
    """(E0, S1) step costs: for every joint on a blob, half its squared distance from where it
    was expected, less ``slack`` (S1, g) pixels (a merged blob's radius), in ``sigma_px``
    (times the square root of 1 + the frames it has been lost)."""
    d = np.linalg.norm(here[None] - expected[:, None], axis=-1)  # (E0, S1, g)
    d2 = np.maximum(d - slack[None], 0.0) ** 2 / sigma_px**2
    d2 = d2 / (1.0 + state.lost[:, None, :])
    return np.where(np.isfinite(d2), 0.5 * d2, 0.0).sum(axis=-1)
