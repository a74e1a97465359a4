"""The OLNG history (core/knowledge/olng_history.py) on the held-out walk of tests/core/conftest.py.

The history a retrieval records is the selection the solver fits, and updating it after some
frames' tracks changed gives what a retrieval of the changed tracks gives: the same poses,
cameras and predecessor links, the path costs and weights to rounding (a frame queried alone
goes through another BLAS kernel than in a batch: its distances can differ in the last bit).
"""

from dataclasses import replace

import numpy as np
import pytest

from core.formats.tracks import Tracks
from core.knowledge.retrieval import query_tracks
from core.solve.config import load_solver_config
from core.solve.neighbours import check_tracks, retriever_for
from core.solve.resolve_cache import ResolveCache, rerank_changed
from core.solve.windows import WindowStore, retrieve_windows

PFV = load_solver_config("pfv").with_k(512)
CH5 = load_solver_config("ch5").with_k(512)
CH4 = load_solver_config("ch4").with_k(256)
CONFIGS = {"pfv two-way": PFV, "ch5 one-way": CH5, "ch4 no OLNG": CH4}


def recorded(kb, tracks: Tracks, config, stream_frames: int = 16):
    """The history a retrieval of ``tracks`` records (in windows of ``stream_frames``), and the
    neighbours it gives the solver."""
    config = replace(config, stream_frames=stream_frames)
    history = ResolveCache(kb, tracks, config, config.k).history
    neighbours = retrieve_windows(kb, tracks, config, WindowStore(), record=history)
    return history, neighbours.gathered()


def edited(tracks: Tracks, frames: dict) -> Tracks:
    """The tracks with the right wrist moved on some frames ({frame: (dx, dy)}), or every
    point of a frame removed ({frame: None})."""
    points = np.array(tracks.points)
    j = tracks.joint_names.index("right_wrist")
    for t, move in frames.items():
        if move is None:
            points[t] = np.nan
        else:
            points[t, j] += move
    return replace(tracks, points=points)


def updated(kb, history, tracks: Tracks, frames, config=PFV) -> np.ndarray:
    """The history updated for new ``tracks`` whose ``frames`` changed, as a re-solve does it
    (with ``config``'s motion windows: the frames around them reranked again)."""
    frames = np.asarray(frames)
    retrievers = {n: retriever_for(kb, n) for n in check_tracks(kb, tracks)}
    k = (history.raw.rows if history.raw is not None else history.poses).shape[1]
    answers = query_tracks(retrievers, tracks.image_up()[frames], tracks.joint_names, k)
    if history.raw is not None:
        frames, answers = rerank_changed(kb, config, history, tracks, frames, answers)
    return history.update(kb, frames, answers)


def assert_same_history(a, b) -> None:
    """Poses, cameras, validity and links equal; costs and weights to 1e-12."""
    for f in ("poses", "cameras", "valid"):
        np.testing.assert_array_equal(getattr(a.selection, f), getattr(b.selection, f), f)
    np.testing.assert_allclose(a.selection.weights, b.selection.weights, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(a.valid, b.valid)
    for name in a.costs:
        np.testing.assert_array_equal(a.links[name], b.links[name], name)
        np.testing.assert_allclose(a.costs[name], b.costs[name], rtol=1e-12, atol=0, err_msg=name)


@pytest.mark.parametrize("config", CONFIGS.values(), ids=CONFIGS.keys())
def test_the_history_is_the_selection_the_solver_fits(solver_kb, held_out, config):
    tracks = held_out.tracks(35.0, 20.0)
    history, neighbours = recorded(solver_kb, tracks, config)
    sel = history.selection
    power = config.weight_power if config.use_olng else 1.0
    np.testing.assert_array_equal(sel.poses, neighbours.poses)
    np.testing.assert_array_equal(sel.cameras, neighbours.cameras)
    np.testing.assert_array_equal(sel.weights**power, neighbours.weights)
    assert sel.valid.all() and history.valid.all()
    assert sorted(history.costs) == (
        ["backward", "forward"] if config.two_way else ["forward"] if config.use_olng else []
    )


@pytest.mark.parametrize("config", CONFIGS.values(), ids=CONFIGS.keys())
def test_an_update_gives_the_retrieval_of_the_changed_tracks(solver_kb, held_out, config):
    tracks = held_out.tracks(35.0, 20.0)
    history, _ = recorded(solver_kb, tracks, config)
    before = (history.selection.poses.copy(), history.selection.weights.copy())
    new = edited(tracks, {20: (25.0, -15.0)})
    changed = updated(solver_kb, history, new, [20], config)
    fresh, _ = recorded(solver_kb, new, config, stream_frames=256)
    assert_same_history(history, fresh)
    # the changed frames are where the selection moved; the graph reaches both ways (two-way),
    # ahead only (one-way), or nowhere but the frame (no OLNG)
    moved = np.any(history.selection.poses != before[0], axis=1)
    moved |= np.any(history.selection.weights != before[1], axis=1)
    np.testing.assert_array_equal(moved, changed)
    assert changed[20]
    reach = np.flatnonzero(changed)
    if not config.use_olng:
        assert reach.tolist() == [20]
    elif config.two_way:
        assert reach.min() < 20 < reach.max()
    else:
        assert reach.min() == 20 - config.motion_window < reach.max()
    if config.use_olng:
        # the forward pass starts at the first frame whose graph answer changed: the changed
        # frame, or with motion windows the first frame whose window reaches it
        start = 20 - config.motion_window
        ran = history.ran["forward"]
        assert not ran[:start].any() and ran[start]


def test_updates_through_gaps_and_far_apart_frames(solver_kb, held_out):
    """A frame losing its points (a gap resets the graph), one far from it moved, then the gap
    filled again: each update is the retrieval of the tracks as they are then."""
    tracks = held_out.tracks(35.0, 20.0)
    history, _ = recorded(solver_kb, tracks, PFV)
    first = edited(tracks, {12: None, 35: (-20.0, 10.0)})
    updated(solver_kb, history, first, [12, 35])
    assert not history.valid[12] and not history.selection.valid[12]
    assert_same_history(history, recorded(solver_kb, first, PFV)[0])
    again = edited(first, {})
    again = replace(again, points=np.where(np.isnan(first.points), tracks.points, first.points))
    updated(solver_kb, history, again, [12])
    assert history.valid[12]
    assert_same_history(history, recorded(solver_kb, again, PFV)[0])


def test_the_graph_stops_where_its_state_is_the_recorded_one(solver_kb, held_out):
    """pfv's window of 12 frames: a change on frame 3 (its motion windows reach frames 0-13) is
    not felt 30 frames later, so the forward pass stops before the clip's end and the frames
    after keep their recorded costs, the same as a fresh retrieval's."""
    tracks = held_out.tracks(35.0, 20.0)
    history, _ = recorded(solver_kb, tracks, PFV)
    new = edited(tracks, {3: (10.0, 5.0)})
    updated(solver_kb, history, new, [3])
    ran = np.flatnonzero(history.ran["forward"])
    last_answer = 3 + PFV.motion_window  # the last frame whose reranked answer changed
    assert ran[0] == 0 and ran[-1] < len(tracks.points) - 1, ran
    assert ran[-1] >= last_answer + PFV.window  # at least a window past the last change
    assert_same_history(history, recorded(solver_kb, new, PFV)[0])
