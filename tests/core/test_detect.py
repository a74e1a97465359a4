"""core.detect: HOG channels, the distance transform and exact PSM inference against brute
force, the shipped LSP model on held-out images, and bad input."""

import itertools
from pathlib import Path

import cv2
import numpy as np
import pytest

from core.detect.detector import cells_from_pixels, detect_joints
from core.detect.forest import TreeSettings
from core.detect.hog import CHANNELS, hog_channels
from core.detect.lsp import LSP_JOINTS, PARENTS, pck, read_lsp
from core.detect.model import SHIPPED, DetectSettings, load_model, save_model
from core.detect.psm import TreeModel, distance_transform_1d, distance_transform_2d, infer_pose
from core.detect.training import train_detector
from core.errors import InputError

LSP = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "images2d" / "lsp_subset"
needs_lsp = pytest.mark.skipif(not (LSP / "joints.mat").is_file(), reason=f"no LSP data at {LSP}")
N_HELD_OUT = 20  # the first held-out images the shipped model is checked on
PCK_FLOOR = 0.10  # measured 0.137 on them (numpy 1.26 and 2.5 alike), twice the true-box baseline


def _image(rng, h=61, w=81):
    smooth = cv2.GaussianBlur(rng.uniform(0, 255, (h, w, 3)).astype(np.float32), (0, 0), 2.0)
    return np.clip(smooth, 0, 255).astype(np.uint8)


def test_hog_shape_and_ranges():
    channels = hog_channels(_image(np.random.default_rng(0)), stride=4)
    assert channels.shape == (len(CHANNELS), 15, 20) == (13, 15, 20)
    assert channels.dtype == np.float32 and np.isfinite(channels).all()
    assert channels[:9].min() >= 0.0 and channels[:9].max() < 2.0
    assert channels[9].min() > 0.0  # gradient energy of a textured image
    assert 0.0 <= channels[10].min() and channels[10].max() <= 1.0  # L / 100


def test_hog_of_a_constant_image_has_no_gradients():
    channels = hog_channels(np.full((40, 40, 3), 128, np.uint8), stride=4)
    assert np.abs(channels[:10]).max() == 0.0
    np.testing.assert_allclose(channels[10], channels[10, 0, 0])


def test_hog_bins_of_vertical_and_horizontal_edges():
    step = np.zeros((40, 40, 3), np.uint8)
    step[:, 20:] = 200  # intensity changes along x: orientation 0 degrees
    bins = hog_channels(step, stride=4)[:9].sum(axis=(1, 2))
    assert bins[0] > 0 and np.abs(bins[1:]).max() == 0.0
    bins = hog_channels(step.transpose(1, 0, 2), stride=4)[:9].sum(axis=(1, 2))
    np.testing.assert_allclose(bins[4], bins[5], rtol=1e-6)  # 90 degrees, between 80 and 100
    assert bins[4] > 0 and np.abs(np.delete(bins, [4, 5])).max() < 1e-6 * bins[4]


def test_hog_mirrors_with_the_image():
    image = _image(np.random.default_rng(1), 40, 48)  # width a multiple of the stride
    channels = hog_channels(image, stride=4)
    mirrored = hog_channels(cv2.flip(image, 1), stride=4)
    opposite = [(-b) % 9 for b in range(9)] + list(range(9, 13))  # theta -> 180 - theta
    np.testing.assert_allclose(mirrored, channels[opposite][:, :, ::-1], atol=2e-5)


def test_distance_transform_1d_is_the_brute_force_minimum():
    rng = np.random.default_rng(0)
    for _ in range(100):
        n_rows, n = rng.integers(1, 6), rng.integers(1, 16)
        f = rng.normal(0.0, 3.0, (n_rows, n))
        weight = rng.uniform(0.05, 3.0)
        queries = np.sort(rng.uniform(-5, n + 5, rng.integers(1, 20)))
        d, arg = distance_transform_1d(f, weight, queries)
        brute = f[:, None, :] + weight * (queries[None, :, None] - np.arange(n)) ** 2
        np.testing.assert_allclose(d, brute.min(axis=2), rtol=0, atol=1e-9)
        np.testing.assert_array_equal(arg, brute.argmin(axis=2))


def test_distance_transform_2d_is_the_brute_force_minimum():
    rng = np.random.default_rng(1)
    f = rng.normal(size=(7, 9))
    d, arg_y, arg_x = distance_transform_2d(f, (0.3, 0.8), (1.3, -2.2))
    y, x = np.indices(f.shape)
    brute = (
        f[None, None]
        + 0.3 * (y[:, :, None, None] + 1.3 - y[None, None]) ** 2
        + 0.8 * (x[:, :, None, None] - 2.2 - x[None, None]) ** 2
    ).reshape(7, 9, -1)
    np.testing.assert_allclose(d, brute.min(axis=2), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(arg_y * 9 + arg_x, brute.argmin(axis=2))


def test_psm_inference_is_the_brute_force_maximum_over_a_tiny_tree():
    rng = np.random.default_rng(2)
    parents = np.array([-1, 0, 0, 1])  # a root with two children, one grandchild
    h, w, c = 3, 4, 2
    model = TreeModel(
        parents,
        rng.normal(0.0, 1.5, (4, c, 2)),
        rng.uniform(0.2, 2.0, (4, c, 2)),
        np.log(rng.uniform(0.2, 1.0, (4, c))),
    )
    unaries = rng.normal(0.0, 1.0, (4, h, w))
    cells, score = infer_pose(unaries, model, binary_weight=0.7)
    grid = np.stack(np.indices((h, w)), axis=-1).reshape(-1, 2)
    best, best_pose = -np.inf, None
    for pose in itertools.product(range(h * w), repeat=4):
        at = grid[list(pose)]
        total = sum(unaries[j, at[j, 0], at[j, 1]] for j in range(4))
        total += 0.7 * sum(model.edge_score(j, at[j] - at[parents[j]]) for j in (1, 2, 3))
        if total > best:
            best, best_pose = total, at
    assert score == pytest.approx(best, abs=1e-9)
    np.testing.assert_array_equal(cells, best_pose)


def test_pck_counts_joints_within_a_fifth_of_the_torso():
    joints = np.zeros((1, 14, 2))
    joints[0, 9] = (0.0, 0.0)  # left shoulder
    joints[0, 2] = (30.0, 40.0)  # right hip: torso 50 px, threshold 10 px
    visible = np.ones((1, 14), bool)
    visible[0, 13] = False
    predicted = joints.copy()
    predicted[0, 0, 0] += 9.9
    predicted[0, 1, 1] += 10.1
    correct, per_joint = pck(predicted, joints, visible)
    assert correct[0, 0] == 1.0 and correct[0, 1] == 0.0 and np.isnan(correct[0, 13])
    assert per_joint[1] == 0.0 and per_joint[2] == 1.0 and np.isnan(per_joint[13])
    visible[0, [2, 8]] = False  # neither diagonal of the torso annotated: the image does not count
    assert np.isnan(pck(predicted, joints, visible)[0]).all()


def _tiny_training_set(rng, n=4):
    images, joints = [], []
    for _ in range(n):
        image = _image(rng, 96, 112)
        points = rng.uniform((20, 20), (92, 76), (14, 2))
        for x, y in points.astype(int):
            cv2.circle(image, (int(x), int(y)), 3, (0, 0, 255), -1)
        images.append(image)
        joints.append(points)
    return images, np.stack(joints), np.ones((n, 14), bool)


def _tiny_settings(n_trees: int, max_depth: int, n_probes: int) -> DetectSettings:
    """Detector settings small enough to train on ``_tiny_training_set`` in a second."""
    tree = TreeSettings(max_depth=max_depth, min_leaf=5, n_probes=n_probes)
    return DetectSettings(
        n_trees=n_trees, sample_fraction=0.5, anywhere=20, on_person=10, tree=tree,
        n_components=1, min_side=32, min_confidence=0.0,
    )  # fmt: skip


def test_a_trained_model_saves_and_loads_without_pickle(tmp_path):
    rng = np.random.default_rng(3)
    images, joints, visible = _tiny_training_set(rng)
    settings = _tiny_settings(n_trees=2, max_depth=5, n_probes=8)
    model = train_detector(images, joints, visible, settings, seed=1, metadata={"split": "x"})
    path = save_model(tmp_path / "m.npz", model)
    with np.load(path, allow_pickle=False) as data:
        assert all(data[k].dtype != object for k in data.files)
    back = load_model(path)
    assert back.settings == settings and back.metadata == {"split": "x"}
    first, again = detect_joints(images[0], model), detect_joints(images[0], back)
    np.testing.assert_array_equal(first.positions, again.positions)
    np.testing.assert_array_equal(first.heatmaps, again.heatmaps)
    assert first.heatmaps.shape == (14, 96 // 4 + 12, 112 // 4 + 12)


def _same_model(a, b) -> bool:
    return all(
        np.array_equal(getattr(a.forest, f), getattr(b.forest, f))
        for f in ("kind", "channel", "offset", "threshold", "left", "leaf", "value", "roots")
    ) and np.array_equal(a.tree.means, b.tree.means)


def test_rescale_leaves_the_unmarked_images_at_scale_one():
    """Rendered images are learnt at scale 1 only: marking every image as not rescaled gives the
    model of scale 1 alone, marking all of them the default's, marking some a third model."""
    rng = np.random.default_rng(4)
    images, joints, visible = _tiny_training_set(rng)
    settings = _tiny_settings(n_trees=1, max_depth=4, n_probes=6)
    fit = lambda scales, rescale=None: train_detector(  # noqa: E731
        images, joints, visible, settings, seed=2, scales=scales, rescale=rescale
    )
    alone, both = fit((1.0,)), fit((1.0, 1.5))
    assert _same_model(fit((1.0, 1.5), np.zeros(4, bool)), alone)
    assert _same_model(fit((1.0, 1.5), np.ones(4, bool)), both)
    some = fit((1.0, 1.5), np.array([True, False, True, False]))
    assert not _same_model(some, alone) and not _same_model(some, both)
    with pytest.raises(InputError, match=r"expected rescale of shape \(4,\), got \(3,\)"):
        fit((1.0,), np.ones(3, bool))


@needs_lsp
def test_the_shipped_model_is_small_and_states_its_split():
    assert SHIPPED.stat().st_size < 10e6
    model = load_model()
    train, held_out = model.metadata["train_indices"], model.metadata["held_out_indices"]
    assert train == [0, 300] and held_out == [300, 400]
    assert model.forest.value.shape[1] == len(LSP_JOINTS) and len(model.forest.roots) >= 8
    np.testing.assert_array_equal(model.tree.parents, PARENTS)


@needs_lsp
def test_the_shipped_model_finds_joints_on_held_out_lsp_images():
    lsp = read_lsp(LSP)
    model = load_model()
    start = model.metadata["held_out_indices"][0]
    index = list(range(start, start + N_HELD_OUT))
    found = [detect_joints(lsp.images[i], model) for i in index]
    positions = np.stack([f.positions for f in found])
    _, per_joint = pck(positions, lsp.joints[index], lsp.visible[index])
    assert per_joint.mean() >= PCK_FLOOR
    first = found[0]
    cells = np.rint(cells_from_pixels(first.positions, model.settings)).astype(int)
    at = first.heatmaps[np.arange(14), cells[:, 0], cells[:, 1]]
    np.testing.assert_allclose(first.confidence, at)
    assert 0.0 <= first.confidence.min() and first.confidence.max() <= 1.0


@pytest.mark.parametrize(
    ("image", "match"),
    [
        (np.zeros((40, 50, 3), np.uint8), r"at least 64 x 64 pixels, got 50 x 40 in the image"),
        (np.full((120, 100, 3), 128, np.uint8), r"no person found in the image: .* uniform"),
        (np.zeros((80, 80, 4), np.uint8), r"expected an image of shape \(h, w\) or \(h, w, 3\)"),
    ],
)
def test_bad_images_are_one_clear_error(image, match):
    with pytest.raises(InputError, match=match):
        detect_joints(image, load_model())


def test_unreadable_files_are_named(tmp_path):
    with pytest.raises(InputError, match=r"readable image file, got '.*missing.jpg' \(no such"):
        detect_joints(tmp_path / "missing.jpg", load_model())
    text = tmp_path / "notes.jpg"
    text.write_text("not an image")
    with pytest.raises(InputError, match=r"got '.*notes.jpg' \(not an image OpenCV can decode\)"):
        detect_joints(text, load_model())


def test_an_image_without_structure_is_no_person():
    ramp = np.repeat(np.linspace(0, 255, 200)[None, :], 160, axis=0).astype(np.uint8)
    with pytest.raises(InputError, match=r"no person found in the image: the best pose's mean "
                       r"joint confidence is 0\.0\d\d, expected at least 0\.020"):  # fmt: skip
        detect_joints(ramp)
