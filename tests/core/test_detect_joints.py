"""core.detect.joints: the shipped detector's joints under canonical names, on images of any
size (held-out LSP images, index >= 300), and its errors naming the file."""

from pathlib import Path

import cv2
import numpy as np
import pytest

from core.body.canonical import CANONICAL_JOINTS
from core.detect.detector import detect_joints
from core.detect.joints import CANONICAL_OF_LSP, detect_canonical, detection_scale
from core.detect.lsp import LSP_JOINTS, read_lsp
from core.errors import InputError
from core.knowledge.features import load_feature_sets

LSP = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "images2d" / "lsp_subset"
needs_lsp = pytest.mark.skipif(not (LSP / "joints.mat").is_file(), reason=f"no LSP data at {LSP}")
HELD_OUT = 305  # never trained on (the shipped model's split: 300..399)


def test_detection_scale():
    assert detection_scale(266, 178, 820, 64) == 1.0  # LSP-sized: as it is
    assert detection_scale(1280, 720, 320, 64) == 0.25
    assert detection_scale(2000, 100, 320, 64) == pytest.approx(0.64)  # keeps 64 px


@needs_lsp
def test_canonical_joints_are_the_detectors_renamed(tmp_path):
    lsp = read_lsp(LSP)
    path = lsp.images[HELD_OUT]
    raw = detect_joints(path)
    found = detect_canonical(path)
    f14 = set(load_feature_sets()["F14"])
    assert found.joint_names == tuple(n for n in CANONICAL_JOINTS if n in f14)
    assert found.scale == 1.0  # LSP-sized: as it is
    for j, name in enumerate(LSP_JOINTS):
        k = found.joint_names.index(CANONICAL_OF_LSP[name])
        np.testing.assert_allclose(found.positions[k], raw.positions[j], atol=1e-9)
        assert found.confidence[k] == raw.confidence[j]
    assert found.relative.max() == 1.0 and found.relative.min() > 0.0
    np.testing.assert_allclose(found.relative, found.confidence / found.confidence.max())
    # the same photo twice as large is shrunk back and found at twice the pixels
    image = cv2.imread(str(path))
    big = tmp_path / "big.png"
    cv2.imwrite(str(big), cv2.resize(image, None, fx=2.0, fy=2.0, interpolation=cv2.INTER_CUBIC))
    large = detect_canonical(big, max_side=max(image.shape[:2]))
    assert large.scale == pytest.approx(0.5) and large.image_size == (
        2 * image.shape[1],
        2 * image.shape[0],
    )
    near = np.linalg.norm(large.positions - (2 * found.positions + 0.5), axis=1) < 12.0
    assert near.sum() >= 10, np.linalg.norm(large.positions - 2 * found.positions, axis=1)


def test_bad_images_name_the_file(tmp_path):
    tiny = tmp_path / "tiny.png"
    cv2.imwrite(str(tiny), np.zeros((30, 40, 3), np.uint8))
    with pytest.raises(InputError, match=r"at least 64 x 64 pixels, got 40 x 30 in .*tiny.png"):
        detect_canonical(tiny)
    grey = tmp_path / "grey.png"
    cv2.imwrite(str(grey), np.full((720, 1280, 3), 128, np.uint8))
    with pytest.raises(InputError, match=r"no person found in .*grey.png: the image is uniform"):
        detect_canonical(grey)
    with pytest.raises(InputError, match=r"readable image file, got .*gone.png' \(no such file"):
        detect_canonical(tmp_path / "gone.png")
