"""The best paths of a pair of joints through the frames' part blobs (``core.tracking.paths``):
which blob is which foot through a crossing and through frames where the two shoes are one blob,
and lost where nothing is seen. The blobs are listed directly (centroid and area per frame), as
``blobs.part_blobs`` lists them on a frame."""

import numpy as np
import pytest

from core.errors import InputError
from core.tracking.paths import PathSettings, best_paths

SCALE = 100.0  # pixels per metre
PART_M2 = np.pi * 0.05**2  # a shoe's area
PART_PX = PART_M2 * SCALE**2


def _blobs(left: np.ndarray, right: np.ndarray, merge_px: float = 10.0) -> list[np.ndarray]:
    """Per frame, the (m, 3) blobs of two parts at the given (F, 2) pixels: one blob of twice
    the area at their midpoint while they are nearer than ``merge_px``, else one each (left
    first, so the order never tells them apart)."""
    out = []
    for a, b in zip(left, right, strict=True):
        if np.linalg.norm(a - b) < merge_px:
            out.append(np.array([[*(0.5 * (a + b)), 2.0 * PART_PX]]))
        else:
            out.append(np.array([[*a, PART_PX], [*b, PART_PX]]))
    return out


def _run(left, right, settings=None, prior=None, blobs=None):
    """The pair's best paths from the true start, through ``blobs`` (``_blobs`` of the two parts
    by default), without a prior unless one is given."""
    n = len(left)
    truth = np.stack([left, right], axis=1)  # (F, 2, 2)
    prior = np.full((n, 2, 2), np.nan) if prior is None else prior
    return best_paths(
        _blobs(left, right) if blobs is None else blobs,
        prior,
        truth[0],
        np.full(n, SCALE),
        settings,
        areas=np.array([PART_M2, PART_M2]),
    )


def _side_walk(n: int = 30) -> tuple[np.ndarray, np.ndarray]:
    """The left foot planted at x = 100, the right one swinging past it at 5 px per frame."""
    t = np.arange(n, dtype=float)
    left = np.stack([np.full(n, 100.0), np.full(n, 200.0)], axis=1)
    right = np.stack([40.0 + 5.0 * t, np.full(n, 200.0)], axis=1)
    return left, right


def test_a_foot_swinging_past_the_planted_one_keeps_its_label_through_the_merged_blob():
    left, right = _side_walk()
    points, agreement = _run(left, right)
    merged = np.linalg.norm(left - right, axis=1) < 10.0
    assert merged[11:14].all() and not merged[15:].any()  # the crossing is in the clip
    np.testing.assert_allclose(points[20:, 0], left[20:], atol=1e-6)
    np.testing.assert_allclose(points[20:, 1], right[20:], atol=1e-6)
    # on the merged frames both joints sit on the one blob
    np.testing.assert_allclose(points[merged, 0], points[merged, 1])
    assert np.all(agreement[1:] == 1.0)  # no prior given: agreement 1


def test_a_prior_with_the_labels_swapped_does_not_swap_the_paths():
    """The prior's cost reads where a joint of the pair is, not which one it is."""
    left, right = _side_walk()
    prior = np.stack([right, left], axis=1) + 3.0
    points, agreement = _run(left, right, prior=prior)
    np.testing.assert_allclose(points[20:, 0], left[20:], atol=1e-6)
    np.testing.assert_allclose(points[20:, 1], right[20:], atol=1e-6)
    assert np.all(agreement[1:] > 0.95)  # 4.2 px from the nearest prior, sigma 0.2 m = 20 px


def test_feet_standing_together_come_out_of_the_merged_blob_on_their_own_sides():
    """Two feet side by side, one blob for eleven frames, then a jump: each comes out on its own
    side. The step out of the merge reads the history kept into it, so the one best path into
    the merge alone can come out either way."""
    n = 34
    left = np.tile([112.0, 200.0], (n, 1))
    right = np.tile([96.0, 200.0], (n, 1))
    together = np.zeros(n, dtype=bool)
    together[10:21] = True
    left[together, 0], right[together, 0] = 106.0, 102.0  # 4 px apart: one blob
    up = np.arange(n) >= 24
    left[up, 1] -= 4.0 * np.arange(up.sum())
    right[up, 1] -= 4.0 * np.arange(up.sum())
    points, _ = _run(left, right)
    np.testing.assert_allclose(points[22:, 0], left[22:], atol=1e-6)
    np.testing.assert_allclose(points[22:, 1], right[22:], atol=1e-6)


def test_a_foot_with_no_blob_is_lost_and_picked_up_where_it_comes_back():
    left, right = _side_walk(20)
    blobs = _blobs(left, right)
    hidden = [5, 6, 7]  # the right foot's blob missing, the left one's alone
    for t in hidden:
        blobs[t] = np.array([[*left[t], PART_PX]])
    points, agreement = _run(left, right, blobs=blobs)
    assert np.isnan(points[hidden, 1]).all() and np.isnan(agreement[hidden, 1]).all()
    np.testing.assert_allclose(points[8, 1], right[8], atol=1e-6)
    np.testing.assert_allclose(points[hidden, 0], left[hidden], atol=1e-6)


def test_one_joint_alone_follows_its_blob_and_skips_a_sliver():
    n = 12
    x = np.stack([50.0 + 3.0 * np.arange(n), np.full(n, 80.0)], axis=1)
    blobs = [np.array([[*p, PART_PX], [p[0] + 4.0, p[1] + 4.0, 0.05 * PART_PX]]) for p in x]
    points, _ = best_paths(
        blobs,
        np.full((n, 1, 2), np.nan),
        x[:1],
        np.full(n, SCALE),
        PathSettings(),
        areas=np.array([PART_M2]),
    )
    np.testing.assert_allclose(points[:, 0], x, atol=1e-6)


def test_mismatched_inputs_say_what_was_expected():
    with pytest.raises(InputError, match=r"expected candidates for 3 frames"):
        best_paths([np.zeros((0, 3))] * 2, np.zeros((3, 2, 2)), np.zeros((2, 2)), np.ones(3))
    with pytest.raises(InputError, match=r"expected a group of 1 or 2 joints, got 3"):
        best_paths([np.zeros((0, 3))] * 2, np.zeros((2, 3, 2)), np.zeros((3, 2)), np.ones(2))


def test_frames_without_any_blob_lose_both_joints():
    left, right = _side_walk(8)
    blobs = _blobs(left, right)
    blobs[3] = np.zeros((0, 3))
    blobs[4] = np.zeros((0, 3))
    points, _ = _run(left, right, blobs=blobs)
    assert np.isnan(points[3:5]).all()
    np.testing.assert_allclose(points[6], np.stack([left[6], right[6]]), atol=1e-6)


def test_a_frame_of_only_coincident_points_keeps_one_of_them():
    """Both shoes on one merged blob and every other joint lost: two points at one pixel are no
    pose (the solve would get no scale from them), so one is kept and the other lost."""
    from core.tracking.tracker import _no_coincident_frames

    points = np.array(
        [
            [[10.0, 10.0], [20.0, 30.0], [25.0, 30.0]],
            [[np.nan, np.nan], [22.0, 31.0], [22.0, 31.0]],  # the pair on one blob, alone
            [[11.0, 10.0], [23.0, 31.0], [23.0, 31.0]],  # the pair on one blob, the head seen
        ]
    )
    conf = np.ones(points.shape[:2])
    _no_coincident_frames(points, conf)
    assert np.isfinite(points[1, 1]).all() and np.isnan(points[1, 2]).all()
    assert np.isnan(conf[1, 2]) and conf[1, 1] == 1.0
    assert np.isfinite(points[2]).all()  # with the head the frame has a scale: both kept


def test_a_pairs_paths_are_used_only_where_its_colour_is_a_few_blobs_it_mostly_sits_on():
    """A pair's paths replace its frame-by-frame picks only where its colour is not everywhere
    (on the median frame fewer blobs than the most read) and its path is on a blob on at least
    half of the joint-frames."""
    from core.tracking.tracker import distinctive, mostly_seen

    few = [np.zeros((0, 3))] + [np.zeros((5, 3))] * 9
    everywhere = [np.zeros((0, 3))] + [np.zeros((12, 3))] * 6 + [np.zeros((3, 3))] * 3
    assert distinctive(few, 12)
    assert not distinctive(everywhere, 12)
    assert distinctive([np.zeros((0, 3))], 12)  # one frame: nothing to judge by
    path = np.zeros((11, 2, 2))
    path[1:7, 0] = np.nan  # one joint lost on 6 of 10 frames, the other seen: 70 % seen
    assert mostly_seen(path)
    path[1:, 1] = np.nan  # the other lost too: 20 % seen
    assert not mostly_seen(path)
    assert mostly_seen(path[:1])


def _hidden_from_the_start() -> tuple[np.ndarray, list[np.ndarray]]:
    """Two hands, the fast one behind the slow one from the first frame (as the walk's hands
    start): (2, 2) start pixels (fast, slow) and 11 frames of blobs. The slow hand's blob, half a
    part, is seen on every frame; the fast one's comes out from behind it on frame 5, a sliver
    that grows."""
    start = np.array([[141.0, 165.0], [153.0, 151.0]])
    slow = [(155, 156), (158, 158), (160, 161), (161, 164), (161, 167), (162, 169), (162, 171)]
    slow += [(162, 172), (163, 173), (163, 174)]
    fast = [None] * 4 + [(172, 171, 0.15), (176, 171, 0.3), (181, 169, 0.45), (187, 167, 0.5)]
    fast += [(192, 163, 0.5), (197, 160, 0.5)]
    blobs = [np.zeros((0, 3))]
    for s, f in zip(slow, fast, strict=True):
        rows = [[*s, 0.5 * PART_PX]] + ([] if f is None else [[f[0], f[1], f[2] * PART_PX]])
        blobs.append(np.array(rows, dtype=float))
    return start, blobs


def test_a_joint_hidden_from_the_start_moves_on_at_its_first_flow():
    """The start's own flow (``moved[1]``, (g, 2)) is a hidden joint's first velocity. Without
    it the fast hand is expected to stay where it started, so the slow hand's blob is taken for
    it while it is hidden, and the labels come out swapped."""
    start, blobs = _hidden_from_the_start()
    n = len(blobs)
    unknown = [np.full((len(blobs[t - 1]), 2), np.nan) for t in range(2, n)]  # no flow after
    args = (blobs, np.full((n, 2, 2), np.nan), start, np.full(n, SCALE), None, None)
    areas = np.array([PART_M2, PART_M2])
    flowed = start + [[5.0, 1.0], [2.5, 3.5]]  # where the flow carries the start points
    points, _ = best_paths(*args, [np.zeros((0, 2)), flowed, *unknown], areas)
    assert np.isnan(points[1:5, 0]).all()
    np.testing.assert_allclose(points[5:, 0, 0], [172, 176, 181, 187, 192, 197])
    np.testing.assert_allclose(points[1:, 1, 0], [155, 158, 160, 161, 161, 162, 162, 162, 163, 163])
    blind, _ = best_paths(*args, [np.zeros((0, 2)), np.zeros((0, 2)), *unknown], areas)
    np.testing.assert_allclose(blind[5:, 1, 0], [172, 176, 181, 187, 192, 197])  # swapped


def test_shoes_overlapping_as_one_blob_of_1_3_shoes_hold_both_feet():
    """Feet together whose shoes overlap: the one blob is 1.3 times a shoe, and its centroid is
    nearer the right foot. Both feet coast on it (neither is lost, neither takes a velocity
    from its centroid), and each comes out on its own side when they part."""
    n = 30
    left = np.tile([112.0, 200.0], (n, 1))
    right = np.tile([96.0, 200.0], (n, 1))
    together = np.arange(n) >= 10
    together[20:] = False
    left[together, 0], right[together, 0] = 106.0, 102.0
    blobs = _blobs(left, right)
    for f in np.flatnonzero(together):
        blobs[f] = np.array([[101.0, 200.0, 1.3 * PART_PX]])
    up = np.arange(n) >= 22
    for f in np.flatnonzero(up):
        blobs[f][:, 1] -= 4.0 * (f - 21)
    left[up, 1] -= 4.0 * (np.flatnonzero(up) - 21)
    right[up, 1] -= 4.0 * (np.flatnonzero(up) - 21)
    points, _ = _run(left, right, blobs=blobs)
    np.testing.assert_allclose(points[together, 0], points[together, 1])
    np.testing.assert_allclose(points[20:, 0], left[20:], atol=1e-6)
    np.testing.assert_allclose(points[20:, 1], right[20:], atol=1e-6)


def test_feet_together_from_the_first_frame_each_hold_half_the_blob_of_both_shoes():
    """The feet start together: the first frame's part of each ankle is the one region of both
    shoes (``parts.one_region``), so the tracker reads each part as half of it. At half, the
    shoes' blob is two parts and both feet hold it until they part; at the whole region's area
    it is one part, and one foot leaves it for the dark crease above (as on 13_40 seen from the
    front, whose right ankle was mistracked on every frame)."""
    n = 30
    t = np.arange(n, dtype=float)
    left = np.tile([106.0, 200.0], (n, 1))
    right = np.tile([100.0, 200.0], (n, 1))
    apart = t >= 15
    left[apart, 0] += 3.0 * (t[apart] - 14)  # the left foot steps out to the right
    crease = [100.0, 170.0, PART_PX]  # a dark fold of the trousers, a shoe's size
    blobs = []
    for f in range(n):
        if apart[f] and left[f, 0] - right[f, 0] > 10:
            rows = [[*left[f], PART_PX], [*right[f], PART_PX], crease]
        else:
            rows = [[*(0.5 * (left[f] + right[f])), 2.0 * PART_PX], crease]
        blobs.append(np.array(rows))
    truth = np.stack([left, right], axis=1)
    args = (blobs, np.full((n, 2, 2), np.nan), truth[0], np.full(n, SCALE), None, None, None)
    half, _ = best_paths(*args, np.array([PART_M2, PART_M2]))
    together = ~apart
    together[0] = False
    np.testing.assert_allclose(half[together, 0], half[together, 1])  # both on the one blob
    np.testing.assert_allclose(half[together, 0, 0], 103.0)
    np.testing.assert_allclose(half[20:], truth[20:], atol=1e-6)
    whole, _ = best_paths(*args, np.array([2 * PART_M2, 2 * PART_M2]))
    off = np.linalg.norm(whole - truth, axis=-1)
    assert np.any(~np.isfinite(off[1:15]) | (off[1:15] > 20.0))  # a foot lost or on the crease
