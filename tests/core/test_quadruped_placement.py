"""core.quadruped.placement: a quadruped solve back in the image and in a world, and 2D virtual
markers; checked on the exact projection of a real MANN walk (the solve's own inputs)."""

from pathlib import Path

import numpy as np
import pytest

from core.body.projection import camera_axes, view_direction
from core.errors import InputError
from core.quadruped import placement
from core.quadruped.markers import load_marker_set
from core.quadruped.normalisation import normalise_poses
from core.quadruped.readers import read_quadruped
from core.quadruped.reconstruction import QuadrupedSolveResult

MANN = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "quadruped" / "mann_dog_bvh"
needs_data = pytest.mark.skipif(not MANN.is_dir(), reason=f"MANN dog data not found at {MANN}")


def _result(normalised, azimuth, elevation, scale) -> QuadrupedSolveResult:
    m = len(normalised)
    full = np.full(m, 1.0)
    none = np.zeros((m, 1), dtype=np.int64)
    return QuadrupedSolveResult(
        positions=normalised,
        solved=np.ones(m, dtype=bool),
        azimuth=azimuth * full,
        elevation=elevation * full,
        scale=scale * full,
        poses=none,
        cameras=none,
        weights=none.astype(float),
    )


@pytest.fixture(scope="module")
def walk():
    clip = read_quadruped(MANN / "D1_007_KAN01_001.bvh")
    return clip.positions[60:90]


@needs_data
def test_a_perfect_solve_projects_onto_its_tracks_and_its_world_poses_too(walk):
    ms = load_marker_set("dog")
    normalised, _, heading = normalise_poses(walk, ms)
    az, el, scale = 25.0, 10.0, 300.0
    # The tracks: the world poses seen by a camera at azimuth (heading + az), shifted on screen.
    world_az = np.degrees(heading) + az
    axes = camera_axes(world_az, np.full(len(walk), el))
    tracks = np.einsum("mnk,mdk->mnd", walk, axes) * scale + np.array([320.0, 180.0])
    result = _result(normalised, az, el, scale)
    fidx = ms.index(ms.features["F5"])
    feat = tracks[:, fidx].copy()
    feat[7, 2] = np.nan  # a lost paw: that frame's offset comes from the other markers
    feat[9] = np.nan  # nothing tracked: from the frames either side
    image = placement.image_points(result, feat, fidx)
    err = np.linalg.norm(image - tracks, axis=-1).max(axis=1)  # (30,) px
    assert np.delete(err, 9).max() < 1e-9
    assert err[9] < 8.0  # interpolated: the centroid moves with the legs (measured 5.3 px)
    r = placement.residuals(image[:, fidx], feat)
    assert r.shape == (30,) and np.isnan(r[9]) and np.nanmax(r) < 1e-9
    motion = placement.world_motion(result, feat, fidx, ms, (640, 360))
    world = motion.positions
    # Seen from azimuth 0 at the same elevation, the world poses give the tracks back up to one
    # constant shift (the unknown camera position) ...
    seen = np.einsum("mnk,dk->mnd", world, camera_axes(0.0, el)) * scale
    shift = np.delete(tracks - seen, 9, axis=0).reshape(-1, 2)
    assert np.abs(shift - shift[0]).max() < 1e-9
    # ... they keep the markers' distances (a rigid turn and shift per frame), stand on z = 0,
    # the withers on the root trajectory, which at one scale keeps its depth along the view.
    d_true = np.linalg.norm(walk[:, 0] - walk[:, 13], axis=-1)
    d_world = np.linalg.norm(world[:, 0] - world[:, 13], axis=-1)
    assert np.abs(d_true - d_world).max() < 1e-9
    lowest = world[:, ms.index(ms.paws), 2].min(axis=1)
    assert np.percentile(lowest, 5) == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(world[:, ms.markers.index("withers")], motion.root_trajectory)
    depth = motion.root_trajectory @ view_direction(0.0, el)
    assert np.ptp(depth) < 1e-9
    # The dog walks across the image: along the world's x, the way the tracks move.
    travel = world[-1, ms.markers.index("withers")] - world[0, ms.markers.index("withers")]
    image_travel = tracks[-1, 2] - tracks[0, 2]
    assert np.sign(travel[0]) == np.sign(image_travel[0]) and abs(travel[0]) > 0.2


def test_offsets_need_one_complete_frame_and_matching_shapes():
    ms = load_marker_set("dog")
    result = _result(np.zeros((4, ms.n_markers, 3)), 0.0, 0.0, 100.0)
    fidx = ms.index(ms.features["F5"])
    with pytest.raises(InputError, match="expected a frame with a tracked marker, got none"):
        placement.image_offsets(result, np.full((4, 5, 2), np.nan), fidx)
    with pytest.raises(InputError, match=r"expected tracks of shape \(4, n_tracked, 2\)"):
        placement.image_offsets(result, np.zeros((3, 5, 2)), fidx)


def test_virtual_markers_in_2d_are_the_mix_of_their_parts():
    horse = load_marker_set("horse")
    rng = np.random.default_rng(0)
    names = ("ChistaFacialisL", "ChistaFacialisR", "Withers")
    points = rng.uniform(0, 500, size=(6, 3, 2))
    points[2, 1] = np.nan
    out, got = placement.with_virtual_2d(points, names, horse)
    assert got == (*names, "Forehead")
    np.testing.assert_allclose(out[:, 3], points[:, :2].mean(axis=1))
    assert np.isnan(out[2, 3]).all()
    # Without both parts there is no forehead; a set without virtual markers is unchanged.
    assert placement.with_virtual_2d(points[:, 1:], names[1:], horse)[1] == names[1:]
    dog = load_marker_set("dog")
    same, dog_names = placement.with_virtual_2d(points[:, :1], ("head",), dog)
    assert dog_names == ("head",) and same.shape == (6, 1, 2)
