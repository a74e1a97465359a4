"""The lift of a pose onto its 2D joints (core/solve/lift.py): it reaches the image from a
wrong start, the derivatives it steps with are the residuals', a joint of weight 0 does not
pull, the Cauchy kernel holds a far-off joint back, and bad input is one clear error."""

from pathlib import Path

import numpy as np
import pytest

from core.body import quaternion as quat
from core.body.canonical import CANONICAL_JOINTS
from core.body.projection import camera_axes
from core.body.skeleton import ancestor_matrix
from core.errors import InputError
from core.ingest.mocap import load_clip
from core.solve.lift import BONE_GROUPS, LiftSettings, _Lift, _rotvec_quat, group_matrix, lift_pose

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data"
CLIP = DATA / "cmu_bvh" / "daz" / "02_01.bvh"
F14 = (
    "left_hip right_hip left_knee right_knee left_ankle right_ankle neck head left_shoulder "
    "right_shoulder left_elbow right_elbow left_wrist right_wrist"
).split()
IDX = np.array([CANONICAL_JOINTS.index(j) for j in F14])


@pytest.fixture(scope="module")
def walk():
    if not CLIP.is_file():
        pytest.skip(f"MoCap data not found under {DATA}")
    clip = load_clip(CLIP, fps=15.0)
    offsets = np.array(clip.offsets, dtype=np.float64)
    offsets[0] = 0.0
    return clip, offsets, clip.local_rotations()


def _project(pos, el=20.0, scale=300.0, root=(640.0, 360.0)):
    return scale * pos[IDX] @ camera_axes(0.0, el).T + np.array(root)


def _fk(parents, rotations, offsets):
    from core.body.skeleton import forward_kinematics_positions

    return forward_kinematics_positions(parents, rotations[None], offsets[None])[0]


def _perturbed(rotations, rng, angle=0.25):
    return quat.multiply(rotations, _rotvec_quat(rng.normal(scale=angle, size=(19, 3))))


def test_lift_reaches_the_image_from_a_perturbed_start(walk):
    clip, offsets, rot = walk
    parents = clip.PARENTS
    rng = np.random.default_rng(0)
    for f in (3, 20, 40):
        target = _project(_fk(parents, rot[f], offsets))
        start = _perturbed(rot[f], rng)
        before = np.linalg.norm(_project(_fk(parents, start, offsets)) - target, axis=1)
        settings = LiftSettings(sigma_2d=0.02, iterations=12)
        out = lift_pose(
            parents, offsets, CANONICAL_JOINTS, start, 20.0, 300.0, np.array([640.0, 360.0]),
            target, IDX, settings=settings,
        )  # fmt: skip
        # measured: from 20-48 px mean to 0.4-0.5 px
        assert before.mean() > 15.0
        assert out.residual_px.mean() < 1.5, out.residual_px
        # the result projects where residual_px says (lifted bones, lifted camera)
        proj = out.scale * out.positions[IDX] @ camera_axes(0.0, 20.0).T + out.root_px
        np.testing.assert_allclose(np.linalg.norm(proj - target, axis=1), out.residual_px)
        # skeleton_positions: the same rotations on the given bones
        np.testing.assert_allclose(out.skeleton_positions, _fk(parents, out.rotations, offsets))


def test_the_steps_use_the_residuals_derivatives(walk):
    clip, offsets, rot = walk
    parents = np.asarray(clip.PARENTS)
    rng = np.random.default_rng(1)
    q = _perturbed(rot[10], rng, 0.1)
    pts = _project(_fk(parents, rot[10], offsets)) + rng.normal(scale=5.0, size=(14, 2))
    problem = _Lift(
        parents=parents,
        offsets=offsets,
        groups=group_matrix(CANONICAL_JOINTS),
        subtree=ancestor_matrix(parents) + np.eye(19),
        axes=camera_axes(0.0, 25.0),
        points=pts,
        feature_idx=IDX,
        weight=np.full(14, 0.1),
        radius=80.0,
        settings=LiftSettings(),
    )
    lengths, log_scale, offset = rng.normal(scale=0.05, size=len(BONE_GROUPS)), 0.02, np.zeros(2)
    args = (300.0, np.array([640.0, 360.0]))
    e, _, _, _, jac = problem.evaluate(q, lengths, log_scale, offset, *args, True)
    h = 1e-6
    numeric = np.zeros_like(jac)
    for p in range(jac.shape[1]):
        d = np.zeros(jac.shape[1])
        d[p] = h
        qd = quat.multiply(q, _rotvec_quat(d[:57].reshape(19, 3)))
        rest = d[57:]
        g = len(BONE_GROUPS)
        ed = problem.evaluate(
            qd, lengths + rest[:g], log_scale + rest[g], offset + rest[g + 1 :], *args, False
        )[0]
        numeric[:, p] = (ed - e) / h
    np.testing.assert_allclose(jac, numeric, atol=2e-4 * np.abs(jac).max())


def test_a_joint_of_weight_zero_does_not_pull_and_the_kernel_holds_an_outlier(walk):
    clip, offsets, rot = walk
    parents = clip.PARENTS
    truth = _fk(parents, rot[25], offsets)
    target = _project(truth)
    start = _perturbed(rot[25], np.random.default_rng(2), 0.1)
    wrist = F14.index("left_wrist")
    far = target.copy()
    far[wrist] += np.array([250.0, -180.0])
    args = (parents, offsets, CANONICAL_JOINTS, start, 20.0, 300.0, np.array([640.0, 360.0]))
    w = np.ones(14)
    w[wrist] = 0.0
    a = lift_pose(*args, target, IDX, w)
    b = lift_pose(*args, far, IDX, w)
    np.testing.assert_array_equal(a.positions, b.positions)  # its target is not read
    plain = lift_pose(*args, far, IDX)
    cauchy = lift_pose(*args, far, IDX, settings=LiftSettings(robust=2.0))
    others = np.arange(14) != wrist

    def miss(r):  # how far the other joints were pulled off their targets
        return r.residual_px[others].mean()

    # measured: 1.4 px without the far joint, 13.3 px pulled by it, 1.6 px with the kernel
    assert miss(cauchy) < 0.3 * miss(plain), (miss(a), miss(plain), miss(cauchy))
    assert miss(cauchy) < miss(a) + 1.0


def test_bad_input_is_one_clear_error(walk):
    clip, offsets, rot = walk
    args = (clip.PARENTS, offsets, CANONICAL_JOINTS, rot[0], 20.0, 300.0, np.zeros(2))
    with pytest.raises(InputError, match=r"expected \(14, 2\) finite 2D joints .* got \(3, 2\)"):
        lift_pose(*args, np.zeros((3, 2)), IDX)
    bad = _project(_fk(clip.PARENTS, rot[0], offsets))
    bad[4] = np.nan
    with pytest.raises(InputError, match=r"expected \(14, 2\) finite 2D joints"):
        lift_pose(*args, bad, IDX)
    with pytest.raises(InputError, match="at least two distinct weighted 2D joints"):
        lift_pose(*args, np.ones((14, 2)), IDX)
