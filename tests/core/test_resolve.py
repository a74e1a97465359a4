"""Re-solve around a frame (core/solve/resolve.py) on the held-out walk of tests/core/conftest.py.

A marker moved on one frame is what the user does before *Re-solve Around Frame*. Numbers in
the comments were measured with the session knowledge base on 40 frames of CMU 02_01 (pfv,
K = 512, window 20 around frame 20, blend 4).
"""

import re

import numpy as np
import pytest

from core.errors import InputError
from core.formats.tracks import Tracks
from core.solve.config import load_solver_config
from core.solve.resolve import fade_weights, resolve_window, window_span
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
