"""Robust single-image pose (seed ch. 7.4): the three energies, the joint sets' evidence and
inference, recovery from a wrong limb, clicks mixed with detections, bad input."""

import dataclasses

import numpy as np
import pytest

from core.body.canonical import CANONICAL_PARENTS
from core.body.projection import camera_axes
from core.errors import InputError
from core.evaluation.corruption import LIMBS, body_height, corrupt_limbs
from core.evaluation.metrics import rec_err
from core.evaluation.video import normalised_truth
from core.ingest.mocap import load_clip
from core.knowledge.features import load_feature_sets
from core.knowledge.knowledge_base import KnowledgeBase
from core.solve.config import load_robust_image_config
from core.solve.image import solve_image
from core.solve.robust_energies import (
    anthropometric_energy,
    limb_lengths,
    projection_energy,
    retrieved_energy,
)
from core.solve.robust_image import refine_detection, set_score, solve_image_robust, unaries

from .conftest import HELD_OUT, f14_image, walk_image_kb

F14 = load_feature_sets()["F14"]
PARENTS = np.array(CANONICAL_PARENTS)


def _numeric_gradient(f, x: np.ndarray, step: float = 1e-6) -> np.ndarray:
    g = np.zeros_like(x)
    for i in np.ndindex(x.shape):
        d = np.zeros_like(x)
        d[i] = step
        g[i] = (f(x + d) - f(x - d)) / (2 * step)
    return g


@pytest.fixture
def pose() -> np.ndarray:
    return np.random.default_rng(0).normal(scale=0.3, size=(19, 3))


# --- energies (eq. 7.4-7.6) ------------------------------------------------------------------


def test_projection_energy_value_gradient_and_minimum(pose):
    rng = np.random.default_rng(1)
    axes, scale, offset = camera_axes(30.0, 20.0), 250.0, np.array([600.0, 400.0])
    exact = scale * pose @ axes.T + offset
    w = np.r_[np.ones(14), np.zeros(5)]
    target = exact + rng.normal(scale=5.0, size=exact.shape)
    value, grad = projection_energy(pose, axes, scale, offset, target, w)
    e = (exact - target)[:14] / scale
    assert value == pytest.approx((np.sum(e**2) + 1e-8) ** 0.25, rel=1e-12)
    numeric = _numeric_gradient(
        lambda x: projection_energy(x, axes, scale, offset, target, w)[0], pose
    )
    np.testing.assert_allclose(grad, numeric, atol=1e-6)
    assert np.all(grad[14:] == 0.0)  # joints outside the set do not pull
    # the minimum: a pose projecting onto the targets
    at_min, g_min = projection_energy(pose, axes, scale, offset, exact, w)
    assert at_min == pytest.approx(1e-2, rel=1e-6)  # eps^(1/4)
    assert np.abs(g_min).max() < 1e-12


def test_retrieved_energy_value_gradient_and_minimum(pose):
    rng = np.random.default_rng(2)
    nb = pose + rng.normal(scale=0.05, size=(8, 19, 3))
    w = rng.uniform(0.1, 1.0, 8)
    value, grad = retrieved_energy(pose, nb, w)
    expected = np.sum(w * (np.sum((pose - nb) ** 2, axis=(1, 2)) + 1e-8) ** 0.25)
    assert value == pytest.approx(expected, rel=1e-12)
    numeric = _numeric_gradient(lambda x: retrieved_energy(x, nb, w)[0], pose)
    np.testing.assert_allclose(grad, numeric, atol=1e-6)
    # a neighbour of dominant weight is the minimum (a kernel: the others cannot pull it off)
    w_one = np.r_[10.0, np.full(7, 0.1)]
    _, g = retrieved_energy(nb[0], nb, w_one)
    moved = retrieved_energy(nb[0] - 1e-3 * g / np.linalg.norm(g), nb, w_one)[0]
    assert retrieved_energy(nb[0], nb, w_one)[0] <= moved + 1e-12


def test_anthropometric_energy_value_gradient_and_minimum(pose):
    rng = np.random.default_rng(3)
    lengths = limb_lengths(pose, PARENTS)[None] * rng.uniform(0.9, 1.1, size=(6, 18))
    w = rng.uniform(0.1, 1.0, 6)
    value, grad = anthropometric_energy(pose, lengths, w, PARENTS)
    diff = limb_lengths(pose, PARENTS)[None] - lengths
    assert value == pytest.approx(np.sum(w * (np.sum(diff**2, 1) + 1e-8) ** 0.25), rel=1e-12)
    numeric = _numeric_gradient(lambda x: anthropometric_energy(x, lengths, w, PARENTS)[0], pose)
    np.testing.assert_allclose(grad, numeric, atol=1e-6)
    # minimum: the pose's own limb lengths; any rigid motion keeps it there
    own = limb_lengths(pose, PARENTS)[None]
    assert anthropometric_energy(pose + 0.3, own, np.ones(1), PARENTS)[0] == pytest.approx(1e-2)


# --- evidence, reliable set, refined 2D (eq. 7.12-7.14) ----------------------------------------


def test_a_set_with_the_corrupted_limb_gets_low_score_and_the_limb_is_refined():
    rng = np.random.default_rng(4)
    truth = rng.normal(scale=100.0, size=(14, 2))
    arm = [F14.index(j) for j in LIMBS["left_arm"]]
    x = truth.copy()
    x[arm] += np.array([120.0, -90.0])  # one limb moved by 1.5 rms radii
    conf = np.ones(14)
    sigma = 0.15 * np.sqrt(np.mean(np.sum((x - x.mean(0)) ** 2, 1)))
    # the set without the arm retrieves poses that explain the truth; the all-joint set's poses
    # are a compromise pulled towards the wrong arm, shifted everywhere by its camera
    clean = truth + rng.normal(scale=3.0, size=(64, 14, 2))
    compromise = truth + 0.5 * (x - truth) + 30.0 + rng.normal(scale=3.0, size=(64, 14, 2))
    s_clean = set_score(clean, x, conf, sigma, 0.05)
    s_all = set_score(compromise, x, conf, sigma, 0.05)
    assert s_clean > s_all + 5.0
    # eq. 7.13: the wrong arm adds nothing to any weight; the clean poses weigh ~11 of 14
    ev = unaries(clean, x, conf, sigma)
    assert ev[:, arm].max() < 1e-6
    assert ev.sum(1).min() > 10.0
    assert unaries(compromise, x, conf, sigma).sum(1).max() < 0.6 * ev.sum(1).min()
    x_hat, c_hat = refine_detection(x, conf, clean, ev.sum(1), sigma, 0.05)
    assert np.flatnonzero(c_hat == 0).tolist() == sorted(arm)
    assert np.abs(x_hat[arm] - truth[arm]).max() < 3.0  # replaced by the projection
    np.testing.assert_array_equal(x_hat[c_hat > 0], x[c_hat > 0])


# --- on a knowledge base -------------------------------------------------------------------------


@pytest.fixture(scope="module")
def robust_kb() -> KnowledgeBase:
    """DeepMimic + CMU Daz without 02_01 at 15 fps, F14 and the 14-joint ch. 7 sets."""
    sets = ("F5", "F7", "F9", "F11", "F14", "upper14", "lower14", "left14", "right14")
    return walk_image_kb(sets)


@pytest.fixture(scope="module")
def walk(robust_kb) -> np.ndarray:
    return normalised_truth(robust_kb, load_clip(HELD_OUT, fps=15.0))[1:]


# the seed's ch. 7.4 (method "sets"); the preset's "limbs" is tests/core/test_limb_outliers.py
SETS = dataclasses.replace(load_robust_image_config(), method="sets")


def test_robust_recovers_a_corrupted_held_out_frame(robust_kb, walk):
    rng = np.random.default_rng(5)
    errs = {"clean": [], "ch6": [], "robust": []}
    for f in (5, 15, 25, 35):
        truth = walk[f]
        x = f14_image(truth, 40.0 + 8 * f, 20.0)
        bad, _ = corrupt_limbs(x, F14, 1, 300.0 * body_height(truth), rng, (0.3, 0.3))
        errs["clean"].append(
            rec_err(solve_image_robust(robust_kb, x, F14, config=SETS).normalised, truth)[0]
        )
        errs["ch6"].append(
            rec_err(solve_image(robust_kb, bad, F14).normalised[None], truth[None])[0]
        )
        errs["robust"].append(
            rec_err(solve_image_robust(robust_kb, bad, F14, config=SETS).normalised, truth)[0]
        )
    m = {k: float(np.mean(v)) for k, v in errs.items()}
    # measured: clean 0.096, ch. 6 with the wrong limb 0.309, robust 0.149 (0.48 x ch. 6)
    assert m["robust"] < 0.6 * m["ch6"], m
    assert m["robust"] < m["clean"] + 0.08, m


def test_clicks_mixed_with_detections(robust_kb, walk):
    truth = walk[20]
    x = f14_image(truth, 100.0, 15.0)
    wrong = x.copy()
    wrist, ankle = F14.index("left_wrist"), F14.index("right_ankle")
    wrong[[wrist, ankle]] += np.array([[150.0, 80.0], [-140.0, 60.0]])
    conf = np.full(14, 0.6)  # a detector's scores ...
    clean = solve_image_robust(robust_kb, x, F14, conf, SETS)
    mixed = wrong.copy()
    mixed[wrist] = x[wrist]  # ... the user corrects the wrist (a click), keeps the ankle
    conf_mixed = conf.copy()
    conf_mixed[wrist] = 1.0
    r = solve_image_robust(robust_kb, mixed, F14, conf_mixed, SETS)
    assert r.outliers[ankle] and not r.outliers[wrist]
    e_clean = rec_err(clean.normalised[None], truth[None])[0]
    e_mixed = rec_err(r.normalised[None], truth[None])[0]
    # measured: 0.048 from the right detections, 0.076 with the wrong ankle kept
    assert e_mixed < e_clean + 0.05, (e_clean, e_mixed)


def test_bad_input_is_one_clear_error(robust_kb):
    x = np.random.default_rng(6).normal(size=(14, 2)) * 100
    with pytest.raises(InputError, match=r"at least 3 given 2D joints .* got 0 of 14"):
        solve_image_robust(robust_kb, x, F14, np.zeros(14))
    with pytest.raises(InputError, match=r"at least 3 given 2D joints .* got 0 of 14"):
        solve_image_robust(robust_kb, np.full((14, 2), np.nan), F14)
    with pytest.raises(InputError, match=r"expected 14 confidences in \[0, 1\]"):
        solve_image_robust(robust_kb, x, F14, np.full(14, np.nan))
    with pytest.raises(InputError, match=r"expected points of shape \(14, 2\)"):
        solve_image_robust(robust_kb, x[:3], F14)


def test_robust_preset_loads():
    c = load_robust_image_config()
    assert (c.k, c.k_w, c.n_components, c.iterations) == (256, 64, 18, 2)
    assert c.weights == (0.55, 0.35, 0.065)


def test_final_fit_ch6_solves_the_refined_2d(robust_kb, walk):
    truth = walk[25]
    x = f14_image(truth, 240.0, 30.0)
    bad = x.copy()
    leg = [F14.index(j) for j in LIMBS["right_leg"]]
    bad[leg] += np.array([160.0, 40.0])
    config = dataclasses.replace(SETS, final_fit="ch6")
    r = solve_image_robust(robust_kb, bad, F14, config=config)
    assert set(np.flatnonzero(r.outliers)) == set(leg)
    ch6 = rec_err(solve_image(robust_kb, bad, F14).normalised[None], truth[None])[0]
    assert rec_err(r.normalised[None], truth[None])[0] < 0.6 * ch6


def test_an_unsure_joint_is_not_retrieved_by_the_joint_sets(robust_kb, walk):
    """Method "sets": a wrist at confidence 0.05 (below retrieval_min_confidence) leaves the
    first retrieval, so only the families without it (lower, right) retrieve; at
    retrieval_min_confidence 0 every family does."""
    wrist = F14.index("left_wrist")
    conf = np.ones(14)
    conf[wrist] = 0.05
    truth = walk[20]
    x = f14_image(truth, 70.0, 20.0)
    x[wrist] += 0.3 * 300.0 * body_height(truth) * np.array([0.8, -0.6])
    assert SETS.retrieval_min_confidence == 0.3
    once = dataclasses.replace(SETS, iterations=1)  # set_scores: the first retrieval's
    r = solve_image_robust(robust_kb, x, F14, conf, once)
    every = solve_image_robust(
        robust_kb, x, F14, conf, dataclasses.replace(once, retrieval_min_confidence=0.0)
    )
    assert set(r.set_scores) == {"lower", "right"}, r.set_scores
    assert set(every.set_scores) == {"upper", "lower", "left", "right", "all"}
    # the second iteration retrieves on the refined, complete x_hat with every family
    assert len(solve_image_robust(robust_kb, x, F14, conf, SETS).set_scores) == 5
    # no accuracy claim: here the evidence weights already pick the same set (rec_err 0.232
    # both ways)
