"""Online lazy neighbourhood graph (core/knowledge/olng.py) on a small synthetic knowledge base."""

import numpy as np
import pytest

from core.body.projection import camera_grid, project
from core.errors import InputError
from core.knowledge.olng import OnlineLazyNeighbourhoodGraph, camera_adjacency
from core.knowledge.retrieval import Retriever, query_tracks
from core.knowledge.selection import select_neighbours
from tests.core.test_retrieval import JOINTS, clip_angles, pose_positions, synthetic_kb

N_FRAMES = 100  # per knowledge-base clip; pose index = clip * N_FRAMES + frame


@pytest.fixture(scope="module")
def kb():
    return synthetic_kb(n_clips=12, n_frames=120, feature_sets=("F5",))


@pytest.fixture(scope="module")
def small_kb():
    return synthetic_kb(n_clips=8, n_frames=N_FRAMES, feature_sets=("F5",))


def test_camera_adjacency_is_one_grid_step_with_azimuth_wrap():
    cams = camera_grid(10.0, 15.0, 90.0)
    adj = camera_adjacency(cams)
    index = {(a, e): i for i, (a, e) in enumerate(cams)}
    c0 = index[(0.0, 0.0)]
    assert adj[c0, index[(350.0, 0.0)]] and adj[c0, index[(10.0, 15.0)]]
    assert adj[c0, index[(350.0, 15.0)]] and adj[c0, c0]
    assert not adj[c0, index[(20.0, 0.0)]] and not adj[c0, index[(0.0, 30.0)]]
    np.testing.assert_array_equal(adj, adj.T)
    degree = adj.sum(axis=1)
    assert degree[index[(180.0, 45.0)]] == 9 and degree[c0] == 6
    with pytest.raises(InputError, match=r"expected cameras of shape \(n_cameras, 2\), got \(4,\)"):
        camera_adjacency(np.zeros(4))


def held_out_queries(kb, rng, clip, noise):
    """Noisy F5 points of a perturbed copy of a knowledge-base clip, and its true 3D poses."""
    params = kb.clip_params[clip].copy()
    params[:, 0] += rng.normal(0.0, 0.05, len(params))
    params[:, 1] *= rng.uniform(0.9, 1.1, len(params))
    truth = pose_positions(clip_angles(params, np.arange(5, 105) + 0.5))  # between kb frames
    cols = [JOINTS.index(j) for j in kb.feature_joints["F5"]]
    pts = project(truth[:, cols], kb.cameras[[rng.integers(len(kb.cameras))]])[:, 0]
    scale = np.sqrt(np.mean(np.sum((pts - pts.mean(axis=1, keepdims=True)) ** 2, axis=-1)))
    return pts + rng.normal(0.0, noise * scale, pts.shape), truth


def coherence(kb, poses):
    """Share of consecutive frames whose poses continue one clip by 0..2 frames."""
    clip, frame = kb.clip_of_pose[poses], kb.frame_of_pose[poses]
    step = np.diff(frame)
    return np.mean((clip[1:] == clip[:-1]) & (step >= 0) & (step <= 2))


def test_olng_beats_plain_knn_on_noisy_held_out_motion(kb):
    rng = np.random.default_rng(0)
    r = Retriever(kb, "F5")
    knn_err, olng_err, knn_coh, olng_coh = [], [], [], []
    for clip in (0, 3, 6, 9):
        pts, truth = held_out_queries(kb, rng, clip, noise=0.05)
        nb = r.query(pts, k=256)
        sel = select_neighbours(kb, nb, window=8, k_hat=32)
        assert sel.poses.shape == (100, 32) and sel.valid.all()
        knn_err.append(np.linalg.norm(kb.positions[nb.poses[:, 0]] - truth, axis=-1).mean())
        olng_err.append(np.linalg.norm(kb.positions[sel.poses[:, 0]] - truth, axis=-1).mean())
        knn_coh.append(coherence(kb, nb.poses[:, 0]))
        olng_coh.append(coherence(kb, sel.poses[:, 0]))
    # Measured: kNN top hit 32 mm off, 54% coherent; OLNG best 19 mm off, 81% coherent.
    assert np.mean(olng_err) < 0.8 * np.mean(knn_err)
    assert np.mean(olng_coh) > np.mean(knn_coh) + 0.15


def test_weights_follow_eq_5_5(kb):
    rng = np.random.default_rng(0)
    pts, _ = held_out_queries(kb, rng, 2, noise=0.05)
    nb = Retriever(kb, "F5").query(pts[:30], k=200)
    sel = select_neighbours(kb, nb, window=8, k_hat=64)
    assert sel.weights.shape == (30, 64)
    assert sel.weights.min() >= 0.0 and sel.weights.max() <= 1.0
    np.testing.assert_array_equal(sel.weights[:, 0], 1.0)
    np.testing.assert_array_equal(sel.weights[:, -1], 0.0)
    assert np.all(np.diff(sel.costs, axis=1) >= 0)
    g = sel.costs
    expected = 1 - (g - g[:, :1]) / (g[:, -1:] - g[:, :1])
    np.testing.assert_allclose(sel.weights, expected)
    # every selected node is one of the frame's neighbours, with its distance
    for t in (0, 17, 29):
        keys = zip(nb.poses[t], nb.cameras[t], strict=True)
        lookup = dict(zip(keys, nb.distances[t], strict=True))
        got = [lookup[(h, c)] for h, c in zip(sel.poses[t], sel.cameras[t], strict=True)]
        np.testing.assert_array_equal(sel.distances[t], got)


def filler(rng, n):
    """Unrelated nodes from clips 2-4 with mediocre distances."""
    poses = rng.integers(2 * N_FRAMES, 5 * N_FRAMES, n)
    cams = rng.integers(0, 36, n)
    return poses, cams, rng.uniform(0.4, 2.0, n)


def test_isolated_close_hit_weighs_less_than_a_supported_run(small_kb):
    rng = np.random.default_rng(0)
    graph = OnlineLazyNeighbourhoodGraph(small_kb, window=8, k_hat=64)
    penalties = []
    for t in range(12):
        poses, cams, dists = filler(rng, 40)
        poses[0], cams[0], dists[0] = 10 + t, 5, 0.5  # clip 0 playing forward, one camera
        if t == 11:
            poses[1], cams[1], dists[1] = 5 * N_FRAMES + 50, 5, 0.1  # clip 5: no history
        penalties.append(np.quantile(dists, 0.9))
        sel = graph.push(poses, cams, dists)
    found = {h: i for i, h in enumerate(sel.poses[0])}
    supported, spurious = found[21], found[5 * N_FRAMES + 50]
    # the window keeps the run's last 8 frames; the spurious hit pays for 7 unsupported ones
    assert sel.costs[0, supported] == pytest.approx(8 * 0.5)
    assert sel.costs[0, spurious] == pytest.approx(0.1 + sum(penalties[4:11]))
    assert sel.weights[0, supported] > sel.weights[0, spurious]
    assert sel.weights[0, supported] == 1.0


def test_edges_need_same_clip_small_advance_and_adjacent_cameras(small_kb):
    # 12 x 3 grid (30 deg): camera 5 = az 150 el 0, 6 = az 180, 7 = az 210, 17 = az 150 el 30
    graph = OnlineLazyNeighbourhoodGraph(small_kb, window=4, k_hat=16, penalty=3.0)
    graph.push(np.array([10, 300]), np.array([5, 0]), np.array([0.5, 1.0]))
    poses = np.array([12, 13, 11, 11, 10, 9, N_FRAMES + 11])
    cams = np.array([6, 5, 7, 17, 5, 5, 5])
    sel = graph.push(poses, cams, np.full(7, 0.25))
    cost = {(h, c): g for h, c, g in zip(sel.poses[0], sel.cameras[0], sel.costs[0], strict=True)}
    linked, unlinked = 0.5 + 0.25, 3.0 + 0.25
    assert cost[(12, 6)] == linked  # advance 2, neighbouring azimuth
    assert cost[(11, 17)] == linked  # advance 1, neighbouring elevation
    assert cost[(10, 5)] == linked  # advance 0: the clip holds
    assert cost[(13, 5)] == unlinked  # advance 3 > max_step
    assert cost[(11, 7)] == unlinked  # azimuth two steps away
    assert cost[(9, 5)] == unlinked  # clips do not run backwards
    assert cost[(N_FRAMES + 11, 5)] == unlinked  # another clip


def test_invalid_frame_resets_the_graph(small_kb):
    rng = np.random.default_rng(0)
    r = Retriever(small_kb, "F5")
    positions = small_kb.positions[200:210].astype(np.float64)
    pts = project(positions, small_kb.cameras[[3]])[:, 0] + rng.normal(0, 0.01, (10, 19, 2))
    pts[4, JOINTS.index("head")] = np.nan  # no feature set complete: a gap
    nb = query_tracks({"F5": r}, pts, JOINTS, k=50)
    sel = select_neighbours(small_kb, nb, window=8, k_hat=20)
    np.testing.assert_array_equal(sel.valid, nb.valid)
    assert not sel.valid[4]
    assert (
        np.all(sel.poses[4] == -1)
        and np.all(sel.weights[4] == 0)
        and np.all(np.isinf(sel.costs[4]))
    )
    # right after a reset every path starts afresh: costs are the plain distances
    for t in (0, 5):
        np.testing.assert_allclose(sel.costs[t], nb.distances[t, :20])
    assert np.all(sel.costs[6] > nb.distances[6, :20].min())  # history again from frame 6
    cols = [JOINTS.index(j) for j in r.joints]
    fresh = select_neighbours(small_kb, r.query(pts[5:][:, cols], 50), window=8, k_hat=20)
    np.testing.assert_array_equal(fresh.poses, sel.poses[5:])
    np.testing.assert_allclose(fresh.costs, sel.costs[5:])


def test_graph_checks_its_inputs(small_kb):
    with pytest.raises(InputError, match=r"expected an integer window >= 1, got 0"):
        OnlineLazyNeighbourhoodGraph(small_kb, window=0)
    with pytest.raises(InputError, match=r"expected an integer k_hat >= 1, got 2.5"):
        OnlineLazyNeighbourhoodGraph(small_kb, k_hat=2.5)
    graph = OnlineLazyNeighbourhoodGraph(small_kb)
    with pytest.raises(InputError, match=r"expected poses, cameras, distances of one shape"):
        graph.push(np.arange(3), np.arange(2), np.zeros(3))
    with pytest.raises(InputError, match=r"expected poses in \[0, 800\), got 0..800"):
        graph.push(np.array([0, 800]), np.zeros(2, dtype=int), np.zeros(2))
    with pytest.raises(InputError, match=r"expected cameras in \[0, 36\), got 0..36"):
        graph.push(np.array([0, 1]), np.array([0, 36]), np.zeros(2))
    with pytest.raises(InputError, match=r"expected integer poses and cameras"):
        graph.push(np.array([0.0, 1.0]), np.array([0, 1]), np.zeros(2))


def test_reverse_graph_plays_clips_backwards(small_kb):
    graph = OnlineLazyNeighbourhoodGraph(small_kb, window=4, k_hat=16, penalty=3.0, reverse=True)
    graph.path_costs(np.array([12]), np.array([5]), np.array([0.5]))
    poses = np.array([12, 11, 10, 9, 13])
    costs = graph.path_costs(poses, np.full(5, 5), np.full(5, 0.25))
    linked, unlinked = 0.5 + 0.25, 3.0 + 0.25
    # fed the video backwards, the clip runs backwards: 12 -> 12, 11, 10 but not 9 or 13
    np.testing.assert_allclose(costs, [linked, linked, linked, unlinked, unlinked])


def test_two_way_costs_are_the_best_path_back_and_ahead(kb):
    rng = np.random.default_rng(0)
    pts, truth = held_out_queries(kb, rng, 4, noise=0.05)
    pts[40, 0] = np.nan  # a gap: both graphs restart there
    nb = query_tracks({"F5": Retriever(kb, "F5")}, pts, list(kb.feature_joints["F5"]), k=128)
    one = select_neighbours(kb, nb, window=6, k_hat=128)
    two = select_neighbours(kb, nb, window=6, k_hat=128, two_way=True)
    np.testing.assert_array_equal(two.valid, nb.valid)
    assert not two.valid[40] and np.all(two.poses[40] == -1) and np.all(two.weights[40] == 0)
    # G = forward + backward - d: the forward graph's cost plus the backward graph's on the
    # reversed video, per node, minus the node's distance counted twice
    back = OnlineLazyNeighbourhoodGraph(kb, window=6, k_hat=128, reverse=True)
    t = 20
    for s in range(39, t - 1, -1):  # frames 39..20 backwards (the gap at 40 resets)
        behind = back.path_costs(nb.poses[s], nb.cameras[s], nb.distances[s])
    fwd = {(h, c): g for h, c, g in zip(one.poses[t], one.cameras[t], one.costs[t], strict=True)}
    order = {(h, c): i for i, (h, c) in enumerate(zip(nb.poses[t], nb.cameras[t], strict=True))}
    for h, c, g, d in zip(
        two.poses[t], two.cameras[t], two.costs[t], two.distances[t], strict=True
    ):
        assert g == pytest.approx(fwd[(h, c)] + behind[order[(h, c)]] - d)
    # The centred window helps most where the online graph has no history yet, the first
    # frames. Measured: best node 21 -> 18 mm off on frames 0-7; 82% -> 100% coherent before
    # the gap.
    err = [
        np.linalg.norm(kb.positions[s.poses[:8, 0]] - truth[:8], axis=-1).mean() for s in (one, two)
    ]
    assert err[1] < 0.9 * err[0]
    assert coherence(kb, two.poses[:40, 0]) > coherence(kb, one.poses[:40, 0]) + 0.1


def test_selection_reports_progress_through_both_passes(kb):
    rng = np.random.default_rng(0)
    pts, _ = held_out_queries(kb, rng, 1, noise=0.05)
    nb = Retriever(kb, "F5").query(pts, k=64)  # 100 frames
    for two_way, expected in ((False, [0.64, 1.0]), (True, [0.32, 0.64, 0.96, 1.0])):
        seen = []
        select_neighbours(kb, nb, window=6, k_hat=16, two_way=two_way, progress=seen.append)
        np.testing.assert_allclose(seen, expected)
