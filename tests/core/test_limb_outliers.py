"""The limb-outlier solve (core/solve/limb_outliers.py) on a real knowledge base: a displaced
limb is found and left out, clean input keeps every joint, two displaced limbs are found
together, the robust preset runs it, and a knowledge base without the sets is one clear error."""

import dataclasses

import numpy as np
import pytest

from core.errors import InputError
from core.evaluation.corruption import body_height, corrupt_limbs
from core.evaluation.metrics import rec_err
from core.evaluation.video import normalised_truth
from core.ingest.mocap import load_clip
from core.knowledge.features import load_feature_sets
from core.solve.config import load_robust_image_config
from core.solve.image import solve_image
from core.solve.lift import LiftSettings
from core.solve.limb_outliers import LIMBS, limb_gains, solve_image_limbs
from core.solve.robust_image import solve_image_robust

from .conftest import HELD_OUT, f14_image, walk_image_kb

F14 = load_feature_sets()["F14"]
SETS = (
    "F14",
    "upper14",
    "lower14",
    "left14",
    "right14",
    "no_arms14",
    "no_left_arm_right_leg14",
    "no_right_arm_left_leg14",
)


@pytest.fixture(scope="module")
def limbs_kb():
    """DeepMimic + CMU Daz without 02_01 at 15 fps, F14 and the sets without limbs."""
    return walk_image_kb(SETS)


@pytest.fixture(scope="module")
def walk(limbs_kb) -> np.ndarray:
    return normalised_truth(limbs_kb, load_clip(HELD_OUT, fps=15.0))[1:]


FRAMES = (5, 15, 25, 35)


def test_clean_input_keeps_every_limb_and_gains_stay_small(limbs_kb, walk):
    for f in FRAMES:
        x = f14_image(walk[f], 40.0 + 8 * f, 20.0)
        r = solve_image_limbs(limbs_kb, x, F14)
        assert r.outlier_limbs == () and not r.outliers.any()
        assert max(r.gains[0].values()) < 4.0, r.gains[0]
        # the same pose as the ch. 6 solve: nothing was dropped
        np.testing.assert_array_equal(r.normalised, solve_image(limbs_kb, x, F14).normalised)


def test_a_displaced_limb_is_found_and_left_out(limbs_kb, walk):
    rng = np.random.default_rng(5)
    errs = {"ch6": [], "limbs": []}
    for f in FRAMES:
        truth = walk[f]
        x = f14_image(truth, 40.0 + 8 * f, 20.0)
        bad, which = corrupt_limbs(x, F14, 1, 300.0 * body_height(truth), rng, (0.3, 0.3))
        r = solve_image_limbs(limbs_kb, bad, F14)
        assert r.outlier_limbs == tuple(which), (which, r.gains[0])
        assert set(np.flatnonzero(r.outliers)) == {F14.index(j) for j in LIMBS[which[0]]}
        errs["ch6"].append(rec_err(solve_image(limbs_kb, bad, F14).normalised, truth)[0])
        errs["limbs"].append(rec_err(r.normalised, truth)[0])
    m = {k: float(np.mean(v)) for k, v in errs.items()}
    # measured: ch. 6 with the wrong limb 0.31, the limb left out 0.20
    assert m["limbs"] < 0.75 * m["ch6"], m


def test_two_displaced_limbs_are_found_together(limbs_kb, walk):
    rng = np.random.default_rng(7)
    found = 0
    for f in FRAMES:
        truth = walk[f]
        x = f14_image(truth, 100.0 + 8 * f, 25.0)
        bad, which = corrupt_limbs(x, F14, 2, 300.0 * body_height(truth), rng, (0.3, 0.3))
        r = solve_image_limbs(limbs_kb, bad, F14)
        found += set(r.outlier_limbs) == set(which)
        assert len(r.outlier_limbs) <= 2
    assert found >= 3, found  # measured: 4 of 4


def test_gains_of_pairs_and_the_robust_preset(limbs_kb, walk):
    x = f14_image(walk[20], 200.0, 30.0)
    pose = solve_image(limbs_kb, x, F14)
    gains = limb_gains(limbs_kb, pose, x, F14, np.ones(14, bool), LiftSettings(), 2)
    assert len(gains) == 4 + 6 and all(len(k) in (1, 2) for k in gains)
    # on clean input no hypothesis pays its threshold (4 per limb); measured: -0.19 to 0.16
    assert all(g < 4.0 * len(k) for k, g in gains.items()), gains
    config = load_robust_image_config()
    assert config.method == "limbs" and config.limb_threshold == 4.0 and config.max_limbs == 2
    r = solve_image_robust(limbs_kb, x, F14)
    np.testing.assert_array_equal(r.normalised, pose.normalised)
    assert r.joint_set == "F14" and not r.outliers.any()
    assert r.kept_projected.shape == (config.k_w, 14, 2)
    sets_only = dataclasses.replace(config, method="sets")
    assert solve_image_robust(limbs_kb, x, F14, config=sets_only).joint_set in {
        "upper",
        "lower",
        "left",
        "right",
        "all",
    }


def test_a_knowledge_base_without_the_sets_is_one_clear_error(limbs_kb, walk):
    x = f14_image(walk[10], 60.0, 20.0)
    with pytest.raises(
        InputError, match=r"feature sets of F14 without limbs \(nope14\).*--features"
    ):
        solve_image_limbs(limbs_kb, x, F14, limb_sets=("nope14",))


def test_an_unsure_wrong_joint_is_left_out_of_the_retrieval(limbs_kb, walk):
    """A wrist moved by 30 % of the body height at confidence 0.05 (too light for the limb
    test to judge): below ``min_confidence`` it leaves the retrieval and weighs ~nothing in the
    lift; at ``min_confidence`` 0 it picks the neighbours like a sure joint."""
    wrist = F14.index("left_wrist")
    conf = np.ones(14)
    conf[wrist] = 0.05
    errs = {"clean": [], "retrieved": [], "left out": []}
    for f in FRAMES:
        truth = walk[f]
        x = f14_image(truth, 40.0 + 8 * f, 20.0)
        bad = x.copy()
        bad[wrist] += 0.3 * 300.0 * body_height(truth) * np.array([0.8, -0.6])
        sure = solve_image_limbs(limbs_kb, bad, F14, confidences=conf)
        unsure = solve_image_limbs(limbs_kb, bad, F14, confidences=conf, min_confidence=0.3)
        assert sure.feature_set == "F14" and sure.outlier_limbs == ()
        assert "left_wrist" not in limbs_kb.feature_joints[unsure.feature_set]
        assert not unsure.outliers.any()  # left out of the retrieval, not judged wrong
        errs["clean"].append(rec_err(solve_image_limbs(limbs_kb, x, F14).normalised, truth)[0])
        errs["retrieved"].append(rec_err(sure.normalised, truth)[0])
        errs["left out"].append(rec_err(unsure.normalised, truth)[0])
    m = {k: float(np.mean(v)) for k, v in errs.items()}
    # measured: clean 0.078, the wrist retrieved 0.277, left out 0.135
    assert m["left out"] < 0.6 * m["retrieved"] and m["left out"] < m["clean"] + 0.08, m
    # the preset leaves it out as well (a robust solve with the detector's confidences)
    config = load_robust_image_config()
    assert config.retrieval_min_confidence == 0.3
    r = solve_image_robust(limbs_kb, bad, F14, conf)
    assert "left_wrist" not in limbs_kb.feature_joints[r.joint_set]
