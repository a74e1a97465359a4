"""Re-solve around a frame (core/solve/resolve.py) on the held-out walk of tests/core/conftest.py.

A marker moved on one frame is what the user does before *Re-solve Around Frame*. Numbers in
the comments were measured with the session knowledge base on 40 frames of CMU 02_01 (pfv,
K = 512, window 20 around frame 20, blend 4).
"""

import re
from dataclasses import replace

import numpy as np
import pytest

from core.errors import InputError
from core.formats.tracks import Tracks
from core.solve import resolve_cache
from core.solve.config import load_solver_config
from core.solve.resolve import fade_weights, resolve_window, window_span
from core.solve.resolve_cache import solve_with_cache
from core.solve.video import solve_motion

PFV = load_solver_config("pfv").with_k(512)
FRAME, WINDOW, BLEND = 20, 20, 4
MOVE = np.array([25.0, -15.0])  # pixels, the right wrist's marker on FRAME
ARRAYS = (
    "positions",
    "rotations",
    "root_relative",
    "normalised",
    "root_trajectory",
    "residual_px",
    "camera",
)


def moved(tracks: Tracks, joint: str, frame: int, by: np.ndarray) -> Tracks:
    """The tracks with one marker moved on one frame, that frame a key frame (as a user fixes
    a marker and toggles the key frame)."""
    points = np.array(tracks.points)
    points[frame, tracks.joint_names.index(joint)] += by
    return Tracks(points, tracks.joint_names, tracks.fps, tracks.image_size, (frame,))


def position_steps(x: np.ndarray) -> np.ndarray:
    """(F - 1,) mean joint displacement between consecutive frames of (F, J, 3), metres."""
    return np.linalg.norm(np.diff(x, axis=0), axis=-1).mean(axis=-1)


def rotation_steps(q: np.ndarray) -> np.ndarray:
    """(F - 1,) mean joint rotation between consecutive frames of (F, J, 4), degrees."""
    dots = np.abs(np.sum(q[1:] * q[:-1], axis=-1)).clip(0.0, 1.0)
    return np.degrees(2.0 * np.arccos(dots)).mean(axis=-1)


def marker_error_px(result, tracks: Tracks, kb, joint: str, frame: int) -> float:
    j = tracks.joint_names.index(joint)
    px = result.projected_px(tracks.image_size)[frame, kb.joint_indices([joint])[0]]
    return float(np.linalg.norm(px - tracks.points[frame, j]))


@pytest.fixture(scope="module")
def walk(solver_kb, held_out):
    """The full pfv solve of the held-out walk, and its tracks with the right wrist moved on
    FRAME."""
    tracks = held_out.tracks(35.0, 20.0)
    return tracks, solve_motion(solver_kb, tracks, PFV), moved(tracks, "right_wrist", FRAME, MOVE)


@pytest.fixture(scope="module")
def resolved(solver_kb, walk):
    _, old, edited = walk
    return resolve_window(solver_kb, edited, old, FRAME, PFV, window=WINDOW, blend=BLEND)


def test_frames_outside_the_window_are_the_old_results_bit_for_bit(walk, resolved):
    _, old, _ = walk
    first, end = window_span(len(old.rotations), FRAME, WINDOW)
    assert (first, end) == (10, 30)
    outside = np.r_[0:first, end : len(old.rotations)]
    for name in ARRAYS:
        a, b = getattr(old, name), getattr(resolved, name)
        assert a.shape == b.shape, name
        assert np.array_equal(a[outside], b[outside], equal_nan=True), name
        assert not np.array_equal(a[first:end], b[first:end]), name  # the window did change
    assert resolved.joint_names == old.joint_names
    assert set(resolved.seconds) == {"retrieval", "solve", "total"}


def test_a_moved_marker_pulls_its_frame_towards_it(solver_kb, walk, resolved):
    _, old, edited = walk
    before = marker_error_px(old, edited, solver_kb, "right_wrist", FRAME)
    after = marker_error_px(resolved, edited, solver_kb, "right_wrist", FRAME)
    # measured 34.9 px -> 2.6 px (the move is 29.2 px); a full solve of the edited tracks: 2.4
    assert before > 25.0
    assert after < 0.3 * before
    # the frame's mean residual over all five markers stays small
    assert resolved.residual_px[FRAME] < 3.0


def test_no_jump_at_the_window_edges(walk, resolved):
    """Continuity: every step through the fades and across the window's edges (rotations and
    root-relative positions) exceeds the old motion's step at the same frames by less than a
    quarter of the old motion's median step. The bound is not "1.5x the median": the old walk's
    own steps reach 1.5x its median at these frames and 1.8x (positions), 2.5x (rotations)
    elsewhere, so the seam is measured against the old step in the same place. Measured
    excess: at most 0.03 (positions) and 0.04 (rotations) of the median; 0.03 and 0.07 with
    blend 0 (no fade)."""
    _, old, _ = walk
    first, end = window_span(len(old.rotations), FRAME, WINDOW)
    seams = np.r_[first - 1 : first + BLEND, end - BLEND - 1 : end]
    for steps in (position_steps, rotation_steps):
        data = old.root_relative if steps is position_steps else old.rotations
        new = resolved.root_relative if steps is position_steps else resolved.rotations
        before, after = steps(data), steps(new)
        excess = (after[seams] - before[seams]) / np.median(before)
        assert excess.max() < 0.25, steps.__name__


def test_positions_follow_the_rotations_by_forward_kinematics(walk, resolved):
    _, old, _ = walk
    first, end = window_span(len(old.rotations), FRAME, WINDOW)
    # bone lengths: the same as the old result's (FK on the same skeleton)
    parents = np.asarray(resolved.parents)
    child = np.arange(1, len(parents))

    def bones(p: np.ndarray) -> np.ndarray:
        return np.linalg.norm(p[:, child] - p[:, parents[child]], axis=-1)

    np.testing.assert_allclose(
        bones(resolved.positions[first:end]),
        bones(old.positions[:1]).repeat(end - first, 0),
        atol=1e-9,
    )
    np.testing.assert_allclose(
        resolved.positions - resolved.root_relative,
        np.broadcast_to(resolved.root_trajectory[:, None, :], resolved.positions.shape),
        atol=1e-9,
    )


def test_unchanged_tracks_give_nearly_the_same_motion(solver_kb, walk):
    tracks, old, _ = walk
    again = resolve_window(solver_kb, tracks, old, FRAME, PFV, window=WINDOW, blend=BLEND)
    change = np.linalg.norm(again.root_relative - old.root_relative, axis=-1).mean(axis=-1)
    assert change.max() < 0.005  # metres; measured 0.0015 (the camera refined twice)


def test_window_span_is_clipped_to_the_clip():
    assert window_span(100, 50, 60) == (20, 80)
    assert window_span(100, 3, 60) == (0, 60)
    assert window_span(100, 97, 60) == (40, 100)
    assert window_span(40, 20, 60) == (0, 40)


def test_fade_weights():
    w = fade_weights(20, 80, 100, 8)
    assert w.shape == (60,)
    assert np.all((w[:8] > 0) & (w[:8] < 1)) and np.all(np.diff(w[:8]) > 0)
    np.testing.assert_allclose(w[8:52], 1.0)
    np.testing.assert_allclose(w[52:], w[:8][::-1])
    np.testing.assert_allclose(fade_weights(0, 100, 100, 8), 1.0)  # the clip's own edges
    assert fade_weights(0, 60, 100, 8)[0] == 1.0 and fade_weights(0, 60, 100, 8)[-1] < 1.0
    np.testing.assert_allclose(fade_weights(10, 13, 100, 8), [0.5, 1.0, 0.5])  # fades shrink


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"frame": 40}, "expected the frame to re-solve around as an integer in [0, 39], got 40"),
        ({"frame": -1}, "in [0, 39], got -1"),
        ({"frame": 2.0}, "as an integer in [0, 39], got 2.0"),
        ({"window": 0}, "expected the re-solve window (frames) as an integer"),
        ({"blend": -2}, "expected the re-solve blend (frames) as an integer"),
    ],
)
def test_bad_arguments_are_refused(solver_kb, walk, kwargs, message):
    tracks, old, _ = walk
    args = {"frame": FRAME, "window": WINDOW, "blend": BLEND, **kwargs}
    with pytest.raises(InputError, match=re.escape(message)):
        resolve_window(solver_kb, tracks, old, config=PFV, **args)


def test_a_result_of_another_clip_is_refused(solver_kb, walk):
    tracks, old, _ = walk
    with pytest.raises(InputError, match=r"expected a result of the tracks' 39 frames .* got 40"):
        resolve_window(solver_kb, tracks.between(0, 39), old, 5, PFV)


def test_tracks_between():
    points = np.arange(5 * 2 * 2, dtype=float).reshape(5, 2, 2) * 10 + 5
    tracks = Tracks(points, ("head", "left_wrist"), 30.0, (640, 480), (1, 3))
    part = tracks.between(1, 4)
    np.testing.assert_array_equal(part.points, points[1:4])
    assert part.keyframes == (0, 2)
    with pytest.raises(InputError, match=re.escape("0 <= first < end <= 5, got 3..2")):
        tracks.between(3, 3)


# -- the cached re-solve (core/solve/resolve_cache.py) ----------------------------------------

OTHER = 35  # a frame outside the window 10-29


@pytest.fixture
def cache(solver_kb, walk):
    """A fresh cache of the walk's solve (the tests below change it)."""
    tracks, _, _ = walk
    return solve_with_cache(solver_kb, tracks, PFV)


@pytest.fixture(scope="module")
def cached(solver_kb, walk):
    """The cached re-solve of the edited walk: its start, result and what the cache did."""
    tracks, _, edited = walk
    full, c = solve_with_cache(solver_kb, tracks, PFV)
    new = resolve_window(solver_kb, edited, full, FRAME, PFV, window=WINDOW, blend=BLEND, cache=c)
    return full, new, dict(c.last)


def test_a_solve_keeping_its_cache_is_the_same_solve(walk, cache):
    _, old, _ = walk
    full, c = cache
    for name in ARRAYS:
        np.testing.assert_array_equal(getattr(full, name), getattr(old, name), name)
    assert c.knows(full) and c.knows(old)  # the same numbers


def test_the_cached_re_solve_changes_only_the_frames_its_edit_reaches(walk, cached):
    full, new, last = cached
    first, end = window_span(len(full.rotations), FRAME, WINDOW)
    assert last["used"] and last["requeried"].tolist() == [FRAME]
    s0, s1 = last["refit"]
    # the OLNG reaches back before the moved frame (two-way); measured 10..30, the window
    assert first <= s0 < FRAME < s1 <= end
    outside = np.r_[0:s0, s1 : len(full.rotations)]
    for name in ARRAYS:
        a, b = getattr(full, name), getattr(new, name)
        assert np.array_equal(a[outside], b[outside], equal_nan=True), name
        assert not np.array_equal(a[s0:s1], b[s0:s1]), name
    assert set(new.seconds) == {"retrieval", "solve", "total"}


def test_the_cached_re_solve_agrees_with_the_uncached_one(
    solver_kb, held_out, walk, resolved, cached
):
    """Not the same numbers: the cached re-solve fits from the full solve's camera estimate
    (not its refined camera), only the frames whose inputs changed and those after them, with
    5 LM evaluations where only the neighbours changed. Measured: mean joint difference 0.50 cm
    over the window (1.5 at the moved frame), errors against the truth 2.76 (uncached) and 2.82
    cm (cached; 2.75 before the move), the moved marker 36.5 px -> 3.3 / 3.7 px."""
    _, old, edited = walk
    _, new, _ = cached
    first, end = window_span(len(old.rotations), FRAME, WINDOW)
    diff = np.linalg.norm(new.root_relative - resolved.root_relative, axis=-1).mean(axis=-1)
    assert diff[first:end].mean() < 0.01 and diff.max() < 0.03  # metres
    truth = held_out.truth[first:end]

    def error(r) -> float:
        return float(np.linalg.norm(r.normalised[first:end] - truth, axis=-1).mean())

    assert error(new) < 1.05 * error(resolved)
    before = marker_error_px(old, edited, solver_kb, "right_wrist", FRAME)
    assert marker_error_px(new, edited, solver_kb, "right_wrist", FRAME) < 0.15 * before


def test_no_jump_at_the_seams_of_the_cached_re_solve(cached):
    """As test_no_jump_at_the_window_edges, at the refitted span's edges and the fades inside
    it (measured excess 0.04 (positions), 0.14 (rotations) of the median step)."""
    full, new, last = cached
    s0, s1 = last["refit"]
    seams = np.r_[max(s0 - 1, 0) : s0 + BLEND, s1 - BLEND - 1 : s1]
    for steps, name in ((position_steps, "root_relative"), (rotation_steps, "rotations")):
        before, after = steps(getattr(full, name)), steps(getattr(new, name))
        excess = (after[seams] - before[seams]) / np.median(before)
        assert excess.max() < 0.25, steps.__name__


def test_unchanged_tracks_leave_the_cached_result_as_it_is(solver_kb, walk, cache):
    _, _, edited = walk
    full, c = cache
    once = resolve_window(solver_kb, edited, full, FRAME, PFV, window=WINDOW, blend=BLEND, cache=c)
    again = resolve_window(solver_kb, edited, once, FRAME, PFV, window=WINDOW, blend=BLEND, cache=c)
    assert c.last["used"] and c.last["refit"] is None and len(c.last["requeried"]) == 0
    for name in ARRAYS:
        np.testing.assert_array_equal(getattr(again, name), getattr(once, name), name)


def test_a_marker_moved_on_another_frame_is_queried_again_not_stale(solver_kb, walk, cache):
    """After a re-solve around FRAME, a marker moved on frame OTHER (outside that window): the
    next re-solve around FRAME queries OTHER again, the history is the retrieval of the tracks
    as they are now, and the window's frames whose neighbours that moved (the two-way OLNG
    reaches back from OTHER into the window: measured from frame 18) are fitted again; the
    re-solve around OTHER then follows the marker there."""
    _, old, edited = walk
    full, c = cache
    args = {"window": WINDOW, "blend": BLEND, "cache": c}
    once = resolve_window(solver_kb, edited, full, FRAME, PFV, **args)
    selected = c.history.selection.poses.copy()
    both = moved(edited, "left_ankle", OTHER, np.array([-20.0, 12.0]))
    both = Tracks(both.points, both.joint_names, both.fps, both.image_size, (FRAME, OTHER))
    again = resolve_window(solver_kb, both, once, FRAME, PFV, **args)
    assert c.last["used"] and c.last["requeried"].tolist() == [OTHER]
    fresh = solve_with_cache(solver_kb, both, PFV)[1].history.selection
    np.testing.assert_array_equal(c.history.selection.poses, fresh.poses)
    np.testing.assert_allclose(c.history.selection.weights, fresh.weights, rtol=0, atol=1e-12)
    first, end = window_span(len(old.rotations), FRAME, WINDOW)
    reached = np.flatnonzero(np.any(selected != fresh.poses, axis=1))
    s0, s1 = c.last["refit"]
    assert s0 == max(first, reached.min()) and s1 == end
    np.testing.assert_array_equal(again.positions[:s0], once.positions[:s0])
    np.testing.assert_array_equal(again.positions[end:], once.positions[end:])
    there = resolve_window(solver_kb, both, again, OTHER, PFV, **args)
    s0, s1 = c.last["refit"]
    assert s0 < OTHER < s1
    before = marker_error_px(old, both, solver_kb, "left_ankle", OTHER)
    assert marker_error_px(there, both, solver_kb, "left_ankle", OTHER) < 0.3 * before
    first, _ = window_span(len(old.rotations), OTHER, WINDOW)
    np.testing.assert_array_equal(there.positions[:first], again.positions[:first])


def test_a_re_solve_after_undo_finds_its_result(solver_kb, walk, cache, cached):
    """Undo puts the first result back on the armature: the cache still knows it and re-solves
    it to the same numbers as the first time (and as another cache of the same solve)."""
    _, _, edited = walk
    full, c = cache
    once = resolve_window(solver_kb, edited, full, FRAME, PFV, window=WINDOW, blend=BLEND, cache=c)
    undone = resolve_window(
        solver_kb, edited, full, FRAME, PFV, window=WINDOW, blend=BLEND, cache=c
    )
    assert c.last["used"]
    for name in ARRAYS:
        np.testing.assert_array_equal(getattr(undone, name), getattr(once, name), name)
        np.testing.assert_array_equal(getattr(undone, name), getattr(cached[1], name), name)


def test_a_cache_that_does_not_fit_is_not_used(solver_kb, walk, cache):
    """Other settings or a result the cache did not make: the re-solve is the uncached one, bit
    for bit; another knowledge base or tracks of other joints are refused too."""
    tracks, old, edited = walk
    full, c = cache
    args = {"window": WINDOW, "blend": BLEND}
    other = PFV.with_k(256)
    got = resolve_window(solver_kb, edited, full, FRAME, other, cache=c, **args)
    assert not c.last["used"] and c.last["refused"] == "other solver settings"
    np.testing.assert_array_equal(
        got.positions, resolve_window(solver_kb, edited, full, FRAME, other, **args).positions
    )
    nudged = replace(full, root_trajectory=full.root_trajectory + 1e-9)
    got = resolve_window(solver_kb, edited, nudged, FRAME, PFV, cache=c, **args)
    assert c.last["refused"] == "a result it did not make"
    np.testing.assert_array_equal(
        got.positions, resolve_window(solver_kb, edited, nudged, FRAME, PFV, **args).positions
    )
    assert c.refusal(replace(solver_kb), edited, full, PFV) == "another knowledge base"
    fewer = Tracks(tracks.points[:, 1:], tracks.joint_names[1:], tracks.fps, tracks.image_size)
    assert c.refusal(solver_kb, fewer, full, PFV).startswith("other tracks")
    assert c.refusal(solver_kb, edited, full, PFV) == ""


def test_an_interrupted_re_solve_breaks_its_cache(solver_kb, walk, cache, monkeypatch):
    _, _, edited = walk
    full, c = cache

    def cancelled(*args, **kwargs):
        raise KeyboardInterrupt("cancelled")

    monkeypatch.setattr(type(c.history), "update", cancelled)
    with pytest.raises(KeyboardInterrupt, match="cancelled"):
        resolve_window(solver_kb, edited, full, FRAME, PFV, window=WINDOW, cache=c)
    assert c.broken and not c.knows(full)
    assert c.refusal(solver_kb, edited, full, PFV) == "a re-solve from it was interrupted"


def test_a_clip_too_long_for_a_cache_is_solved_without_one(solver_kb, walk, monkeypatch):
    tracks, old, _ = walk
    monkeypatch.setattr(resolve_cache, "CACHE_BYTES", 1000)
    full, c = solve_with_cache(solver_kb, tracks, PFV)
    assert c is None
    np.testing.assert_array_equal(full.positions, old.positions)
