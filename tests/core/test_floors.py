"""Floors (core/evaluation/floors.py) on the held-out walk of tests/core/conftest.py: the nearest
knowledge-base poses, the local model's span and the oracle retrieval for the solver."""

import numpy as np
import pytest

from core.body.projection import normalize_2d
from core.errors import InputError
from core.evaluation.floors import model_span_error_cm, nearest_poses, oracle_neighbours
from core.evaluation.metrics import mean_joint_error_cm
from core.ingest.mocap import load_clip
from core.knowledge.knowledge_base import normalise_rotations
from core.solve.config import load_solver_config
from core.solve.video import solve_motion

from .conftest import FIRST, HELD_OUT, N_FRAMES


@pytest.fixture(scope="module")
def nearest(solver_kb, held_out):
    return nearest_poses(solver_kb, held_out.truth, 64)


def test_nearest_poses_are_the_brute_force_nearest(solver_kb, held_out, nearest):
    poses, dist = nearest
    assert poses.shape == dist.shape == (N_FRAMES, 64)
    assert np.all(np.diff(dist, axis=1) >= 0)
    for t in (0, 17, N_FRAMES - 1):
        d = np.linalg.norm(np.asarray(solver_kb.positions) - held_out.truth[t], axis=-1).mean(-1)
        assert poses[t, 0] == np.argmin(d)
        np.testing.assert_allclose(dist[t], np.sort(d)[:64], rtol=1e-5)
    # measured 2.27 cm on this small knowledge base
    assert 1.0 < 100 * dist[:, 0].mean() < 3.0


def test_a_pose_mask_keeps_poses_out(solver_kb, held_out, nearest):
    mask = np.ones(solver_kb.n_poses, dtype=bool)
    mask[nearest[0][:, 0]] = False
    poses, dist = nearest_poses(solver_kb, held_out.truth, 1, mask=mask)
    assert mask[poses].all()
    assert np.all(dist[:, 0] >= nearest[1][:, 0])


def test_bad_floor_inputs_are_refused(solver_kb, held_out):
    with pytest.raises(InputError, match=r"expected truth of shape \(n_frames, 19, 3\)"):
        nearest_poses(solver_kb, held_out.truth[:, :5], 4)
    with pytest.raises(InputError, match="expected 1 <= k <="):
        nearest_poses(solver_kb, held_out.truth, 0)
    with pytest.raises(InputError, match="expected a pose mask of shape"):
        nearest_poses(solver_kb, held_out.truth, 4, mask=np.ones(3, dtype=bool))
    tracks = held_out.tracks(35.0, 20.0)
    with pytest.raises(InputError, match="expected a feature set of the knowledge base"):
        oracle_neighbours(solver_kb, tracks, held_out.truth, 8, feature_set="F99")
    with pytest.raises(InputError, match=f"expected {N_FRAMES} true poses, got 3"):
        oracle_neighbours(solver_kb, tracks, held_out.truth[:3], 8)


def test_oracle_cameras_match_the_tracks_and_missing_frames_are_invalid(solver_kb, held_out):
    tracks = held_out.tracks(35.0, 20.0)
    points = tracks.points.copy()
    points[5, 0] = np.nan
    gappy = type(tracks)(points, tracks.joint_names, tracks.fps, tracks.image_size)
    nb = oracle_neighbours(solver_kb, gappy, held_out.truth, 16)
    poses, cameras, weights, valid = nb.poses, nb.cameras, nb.weights, nb.valid
    assert valid.sum() == N_FRAMES - 1 and not valid[5]
    assert np.all(np.diff(weights, axis=1) <= 0) and weights.max() <= 1.0
    t = 12
    cols = [tracks.joint_names.index(n) for n in solver_kb.feature_joints["F5"]]
    q = normalize_2d(gappy.image_up()[t : t + 1, cols], solver_kb.normalisation).ravel()
    feats = np.asarray(solver_kb.features["F5"])
    c = solver_kb.n_cameras
    for i in (0, 7):
        fd = np.linalg.norm(feats[poses[t, i] * c : (poses[t, i] + 1) * c] - q, axis=-1)
        assert cameras[t, i] == np.argmin(fd)


def test_oracle_retrieval_solves_better_than_the_real_one(solver_kb, held_out):
    tracks = held_out.tracks(35.0, 20.0)
    pfv = load_solver_config("pfv").with_k(512)
    real = solve_motion(solver_kb, tracks, pfv)
    oracle = solve_motion(
        solver_kb, tracks, pfv, neighbours=oracle_neighbours(solver_kb, tracks, held_out.truth, 256)
    )
    e_real = mean_joint_error_cm(real.normalised, held_out.truth)
    e_oracle = mean_joint_error_cm(oracle.normalised, held_out.truth)
    # measured: retrieved 2.57 (2.61 without pfv's motion windows), oracle 2.33 cm
    assert e_oracle < 0.95 * e_real


def test_the_model_span_reaches_below_the_nearest_pose(solver_kb, held_out, nearest):
    rot = normalise_rotations(load_clip(HELD_OUT).local_rotations())[FIRST : FIRST + N_FRAMES]
    poses, dist = nearest
    span = model_span_error_cm(solver_kb, rot, poses, n_components=32)
    assert span.shape == (N_FRAMES,)
    # measured 0.28 cm against the nearest pose's 2.27
    assert span.mean() < 0.5 * 100 * dist[:, 0].mean()
    # a knowledge-base pose among its own 8 neighbours (7 eigenposes: all of them) is inside
    own = np.asarray(solver_kb.rotations[poses[:1, :1]], dtype=np.float64)[0]
    assert model_span_error_cm(solver_kb, own, poses[:1, :8], n_components=32)[0] < 1e-3
    with pytest.raises(InputError, match=r"expected rotations of shape \(40, J, 4\)"):
        model_span_error_cm(solver_kb, rot[:3], poses)
