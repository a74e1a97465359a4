"""A video solve streamed in windows (core/solve/windows.py) gives the one-window result.

The held-out walk (CMU 02_01, 40 frames, tests/core/conftest.py) is solved in windows of 16 or
7 frames and in one: the OLNG's paths, the camera's votes and the fit's previous frames cross
the window boundaries, so the positions are the same, bit for bit. The long-clip memory is
measured by benchmarks/bench_memory.py, not here.
"""

import tempfile
import tracemalloc
from dataclasses import replace

import numpy as np
import pytest

from core.formats.tracks import Tracks
from core.knowledge.retrieval import Retriever, query_tracks
from core.knowledge.selection import select_neighbours, select_windows
from core.solve.config import load_solver_config
from core.solve.neighbours import retrieve
from core.solve.video import solve_motion
from core.solve.windows import WindowedNeighbours, WindowStore, window_frames

PFV = load_solver_config("pfv").with_k(512)
CH5 = load_solver_config("ch5").with_k(512)


def _gappy(tracks: Tracks, frames: slice) -> Tracks:
    """The tracks with every point of ``frames`` missing (a gap the solver bridges)."""
    points = np.array(tracks.points)
    points[frames] = np.nan
    return replace(tracks, points=points)


@pytest.fixture
def temp_folder(tmp_path, monkeypatch):
    """The system's temporary folder, for this test: a long clip's windows are kept there."""
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    return tmp_path


@pytest.mark.parametrize("config", [PFV, CH5], ids=["pfv two-way", "ch5 one-way"])
def test_windows_of_16_frames_give_the_one_window_solve(solver_kb, held_out, temp_folder, config):
    # a gap across the first window boundary (frames 14-18): the bridge carries over
    tracks = _gappy(
        held_out.tracks(35.0, 20.0, rng=np.random.default_rng(0), noise_px=1.0), slice(14, 19)
    )
    one = solve_motion(solver_kb, tracks, replace(config, stream_frames=256))
    windows = solve_motion(solver_kb, tracks, replace(config, stream_frames=16))
    np.testing.assert_array_equal(windows.positions, one.positions)
    np.testing.assert_array_equal(windows.rotations, one.rotations)
    np.testing.assert_array_equal(windows.camera, one.camera)
    np.testing.assert_array_equal(windows.residual_px, one.residual_px)
    assert np.isnan(one.residual_px[14:19]).all() and np.isfinite(one.residual_px[:14]).all()
    # the solve is a real one: close to the truth (measured 4-6 cm), continuous at frame 16
    err = np.linalg.norm(windows.normalised - held_out.truth, axis=-1).mean()
    assert err < 0.10
    step = np.linalg.norm(np.diff(windows.positions, axis=0), axis=-1).max(axis=1)
    assert step[15] < 3 * np.median(step) + 0.01
    assert list(temp_folder.iterdir()) == []  # the windows' folder went with the solve


def test_windowed_selection_is_the_whole_clip_selection(solver_kb, held_out):
    tracks = held_out.tracks(35.0, 20.0, rng=np.random.default_rng(1), noise_px=2.0)
    points = tracks.image_up()
    points[20] = np.nan  # a frame without neighbours resets both graphs
    r = {"F5": Retriever(solver_kb, "F5")}
    nb = query_tracks(r, points, tracks.joint_names, 256)
    for two_way in (False, True):
        whole = select_neighbours(solver_kb, nb, window=6, k_hat=32, two_way=two_way)
        store = WindowStore()  # the backward graph's states at the window ends
        parts = select_windows(
            solver_kb,
            lambda a, b: query_tracks(r, points[a:b], tracks.joint_names, 256),
            len(points),
            7,
            window=6,
            k_hat=32,
            two_way=two_way,
            keep=store,
        )
        starts, sels = zip(*parts, strict=True)
        assert starts == tuple(range(0, 40, 7))
        for field in ("poses", "cameras", "costs", "weights", "valid"):
            got = np.concatenate([getattr(s, field) for s in sels])
            np.testing.assert_array_equal(got, getattr(whole, field), err_msg=field)
        assert not whole.valid[20] and whole.valid.sum() == 39


def test_store_on_disk_keeps_arrays_and_goes_away(tmp_path):
    rng = np.random.default_rng(0)
    a = {"poses": rng.integers(0, 9, (16, 4)), "weights": rng.random((16, 4))}
    with WindowStore(tmp_path) as store:
        store["nb0"] = a
        store[3] = {"rings": np.zeros((0, 8))}
        (folder,) = list(tmp_path.iterdir())
        assert len(list(folder.iterdir())) == 5  # three arrays and two lists of names
        back = store["nb0"]
        assert back.keys() == a.keys()
        for k in a:
            np.testing.assert_array_equal(back[k], a[k])
        assert store[3]["rings"].shape == (0, 8)
    assert not folder.exists()


def test_given_neighbours_are_windowed_like_retrieved_ones(solver_kb, held_out):
    tracks = held_out.tracks(35.0, 20.0)
    given = retrieve(solver_kb, tracks, PFV)
    w = WindowedNeighbours.of(given, 16)
    assert [a for a, _ in w.windows()] == [0, 16, 32]
    back = w.gathered()
    for field in ("poses", "cameras", "weights", "valid"):
        np.testing.assert_array_equal(getattr(back, field), getattr(given, field))
    assert w.first_valid.poses.shape == (1, given.poses.shape[1])
    a = solve_motion(solver_kb, tracks, replace(PFV, stream_frames=16), neighbours=given)
    b = solve_motion(solver_kb, tracks, PFV, neighbours=given)
    np.testing.assert_array_equal(a.positions, b.positions)


def _tiled(tracks: Tracks, n: int) -> Tracks:
    """The tracks played forwards and backwards in turn to ``n`` frames."""
    loop = np.concatenate([tracks.points, tracks.points[-2:0:-1]])
    return replace(tracks, points=loop[np.arange(n) % len(loop)], keyframes=())


def _peak_mib(solve) -> float:
    tracemalloc.start()
    try:
        solve()
        return tracemalloc.get_traced_memory()[1] / 2**20
    finally:
        tracemalloc.stop()


def test_a_streamed_solve_grows_by_its_per_frame_arrays_only(solver_kb, held_out, temp_folder):
    """Three times the frames: one window's memory grows with the kNN answer of every frame
    (measured 34 KiB per frame at k = 256), the streamed solve's only by its per-frame arrays
    (rotations, positions, camera, tracks; measured 0.4-1.5 KiB per frame)."""
    tracks = held_out.tracks(35.0, 20.0)
    config = replace(PFV.with_k(256), max_nfev=1)
    solve_motion(solver_kb, _tiled(tracks, 32), config)  # the kd-tree, built before measuring
    peaks = {}
    for frames in (32, 96):
        t = _tiled(tracks, frames)
        for w in (16, frames):
            run = replace(config, stream_frames=w)
            peaks[frames, w] = _peak_mib(lambda t=t, run=run: solve_motion(solver_kb, t, run))
    streamed = (peaks[96, 16] - peaks[32, 16]) * 1024 / 64  # KiB per frame
    one = (peaks[96, 96] - peaks[32, 32]) * 1024 / 64
    print(f"KiB per frame: streamed {streamed:.2f}, one window {one:.2f}")
    assert streamed < 4 and one > 8


def test_a_large_k_streams_fewer_frames_at_a_time():
    assert window_frames(PFV.with_k(4096), 10**9) == 256  # the preset's stream_frames
    assert window_frames(PFV.with_k(100_000), 10**9) == (256 << 20) // (56 * 100_000) == 47
    assert window_frames(PFV.with_k(100_000), 1000) == 256  # k is at most the rows
    assert window_frames(replace(PFV, stream_frames=1), 10**9) == 1


def test_known_poses_and_key_frames_cross_the_windows_unchanged(solver_kb, held_out, temp_folder):
    from .test_known_poses import with_known

    tracks = with_known(held_out.tracks(35.0, 20.0), held_out.positions, frames=(3, 20, 33))
    tracks = replace(tracks, keyframes=(15, 16, 17))
    one = solve_motion(solver_kb, tracks, PFV)
    windows = solve_motion(solver_kb, tracks, replace(PFV, stream_frames=16))
    np.testing.assert_array_equal(windows.positions, one.positions)
    np.testing.assert_array_equal(windows.rotations, one.rotations)
    # the known frames are the known poses, in the user's world
    err = np.linalg.norm(windows.positions[[3, 20, 33]] - held_out.positions[[3, 20, 33]], axis=-1)
    assert err.max() < 0.05
