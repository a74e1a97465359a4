"""core/evaluation/plausibility.py on a real MoCap walk and on motions changed in known ways."""

from pathlib import Path

import numpy as np
import pytest

from core.body.canonical import CANONICAL_JOINTS, CANONICAL_PARENTS
from core.body.quaternion import from_axis_angle, rotate
from core.errors import InputError
from core.evaluation import plausibility as pl
from core.ingest.mocap import load_clip

DATA = Path(__file__).resolve().parents[3] / "shared" / "data"
WALK = DATA / "cmu_bvh" / "daz" / "02_01.bvh"


@pytest.fixture(scope="module")
def walk() -> np.ndarray:
    """(F, 19, 3) world joint positions of a real walk, metres, Z up."""
    return load_clip(WALK).positions[:90]


def _about(axis, deg: np.ndarray) -> np.ndarray:
    return from_axis_angle(np.broadcast_to(np.asarray(axis, float), (len(deg), 3)), np.radians(deg))


def test_bone_lengths_of_mocap_are_constant_and_a_stretched_bone_shows(walk):
    spread = pl.bone_length_spread(walk, CANONICAL_PARENTS)
    assert spread.shape == (18,)
    assert np.nanmax(spread) < 0.5  # rigid MoCap bones: well under 1 %
    stretched = walk.copy()
    wrist = CANONICAL_JOINTS.index("left_wrist")
    elbow = CANONICAL_JOINTS.index("left_elbow")
    grow = 1.0 + 0.2 * np.sin(np.linspace(0, 6, len(walk)))[:, None]
    stretched[:, wrist] = walk[:, elbow] + grow * (walk[:, wrist] - walk[:, elbow])
    spread2 = pl.bone_length_spread(stretched, CANONICAL_PARENTS)
    assert spread2[wrist - 1] > 10.0 and np.argmax(spread2) == wrist - 1


def test_heading_steps_see_a_sudden_turn_and_nothing_in_a_straight_walk(walk):
    steps = pl.heading_steps_deg(walk, CANONICAL_JOINTS)
    assert steps.shape == (len(walk) - 1,)
    assert steps.max() < 15.0  # a straight walk: the hips sway, they do not turn
    root = walk[:, :1]
    yaw = np.where(np.arange(len(walk)) >= 45, 60.0, 0.0)
    turned = rotate(_about([0, 0, 1], yaw)[:, None, :], walk - root) + root
    steps2 = pl.heading_steps_deg(turned, CANONICAL_JOINTS)
    assert abs(steps2[44] - 60.0) <= steps[44] + 1e-9  # the walk's own step, plus the turn
    assert int((steps2 > 15.0).sum()) == 1


def test_trunk_tilt_is_small_upright_and_follows_a_lean(walk):
    tilt = pl.trunk_tilt_deg(walk, CANONICAL_JOINTS)
    assert np.median(tilt) < 15.0
    root = walk[:, :1]
    leaned = rotate(_about([1, 0, 0], np.full(len(walk), 30.0))[:, None, :], walk - root) + root
    lean = pl.trunk_tilt_deg(leaned, CANONICAL_JOINTS)
    assert np.median(lean) == pytest.approx(30.0, abs=np.median(tilt) + 1.0)


def test_jitter_grows_with_frame_noise(walk):
    smooth = pl.jitter_mm(walk)
    rng = np.random.default_rng(0)
    noisy = pl.jitter_mm(walk + rng.normal(0, 0.01, walk.shape))
    assert 0 < smooth < noisy
    assert noisy > 20.0  # 1 cm noise: the second difference is ~sqrt(6) cm per joint
    with pytest.raises(InputError, match="at least 3 frames"):
        pl.jitter_mm(walk[:2])


def test_foot_skate_is_small_on_mocap_and_large_when_the_body_slides(walk):
    planted = pl.foot_skate_cm_s(walk, CANONICAL_JOINTS, fps=30.0)
    sliding = walk + np.linspace(0, 3.0, len(walk))[:, None, None] * np.array([1.0, 0, 0])
    slid = pl.foot_skate_cm_s(sliding, CANONICAL_JOINTS, fps=30.0)
    # a real walk's ankles roll over heel and toe while planted: 48 cm/s measured on this clip
    assert planted < 60.0
    assert slid > 1.5 * planted  # 3 m over 2.8 s: 106 cm/s added


def test_agreement_counts_points_within_the_share_of_the_body_height():
    ref = np.zeros((4, 3, 2))
    ref[:, 0] = [100, 100]
    ref[:, 1] = [100, 300]  # the body is 200 px tall
    ref[:, 2] = [120, 200]
    ref[3, 2] = np.nan  # not detected on frame 3
    pts = ref.copy()
    pts[:, 2] = [120 + 9, 200]  # within 10 px (5 % of 200)
    pts[1, 0] = [100 + 11, 100]  # 11 px off once
    pts[2, 1] = np.nan  # lost once
    agree = pl.agreement(pts, ref)
    np.testing.assert_allclose(agree, [0.75, 0.75, 1.0])
    with pytest.raises(InputError, match="reference's shape"):
        pl.agreement(pts[:, :2], ref)


def test_missing_hips_are_named():
    with pytest.raises(InputError, match="right_hip"):
        pl.heading_deg(np.zeros((3, 2, 3)), ["head", "left_hip"])
