"""2D joint detector benchmark: PCK@0.2 on held-out LSP images, model size, time per image.

Prints a markdown table; asserts nothing::

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_detector.py [--model PATH]
        [--data ../shared/data/images2d/lsp_subset] [--limit N] [--rendered DIR ...]

The held-out images are the model's ``held_out_indices`` (metadata written by
scripts/train_detector.py), never trained on. PCK@0.2: an annotated joint is correct when the
prediction is within 0.2 x torso size of it, torso size = left shoulder to right hip (right
shoulder to left hip when those are not both annotated); images with neither are left out. Rows:

- ``detector``: ``detect_joints`` (forest unaries + PSM, exact inference);
- ``unaries only``: each joint at the maximum of its own heat map (no binaries);
- ``mean pose, image centre``: the mean training pose (each pose relative to its image's centre,
  over its longer side) placed at the image's centre, scaled by its longer side;
- ``mean pose, true box``: the mean training pose (relative to the box of its annotated joints,
  over the box's longer side) placed in the annotated box of the test image (an oracle box).

``--rendered`` adds a row per folder of rendered images (scripts/render_detector_training.py,
e.g. validation renders of training clips never trained on): the detector's PCK@0.2 on them.
"""

import argparse
import os
import platform
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from core.detect.detector import detect_joints, pixels_from_cells  # noqa: E402
from core.detect.lsp import LSP_JOINTS, LSP_SHORT, LspSet, pck, read_lsp  # noqa: E402
from core.detect.model import SHIPPED, load_model  # noqa: E402
from core.errors import InputError  # noqa: E402

DATA = ROOT.parent / "shared" / "data" / "images2d" / "lsp_subset"


def _box(joints: np.ndarray, visible: np.ndarray) -> tuple[np.ndarray, float]:
    seen = joints[visible]
    low, high = seen.min(axis=0), seen.max(axis=0)
    return (low + high) / 2.0, float(max((high - low).max(), 1.0))


def mean_pose_baselines(lsp: LspSet, train, test, sizes) -> dict[str, np.ndarray]:
    """Predictions (len(test), 14, 2) of the two mean-pose baselines."""
    j, v = lsp.joints, lsp.visible
    centre = lambda i: sizes[i] / 2.0  # noqa: E731
    side = lambda i: float(sizes[i].max())  # noqa: E731
    in_image = np.stack([(j[i] - centre(i)) / side(i) for i in train])
    in_box = np.stack([(j[i] - _box(j[i], v[i])[0]) / _box(j[i], v[i])[1] for i in train])
    w = v[list(train)][..., None]
    mean_image = (in_image * w).sum(axis=0) / w.sum(axis=0)
    mean_box = (in_box * w).sum(axis=0) / w.sum(axis=0)
    return {
        "mean pose, image centre": np.stack([centre(i) + side(i) * mean_image for i in test]),
        "mean pose, true box": np.stack(
            [_box(j[i], v[i])[0] + _box(j[i], v[i])[1] * mean_box for i in test]
        ),
    }


def rendered_row(folder: Path, model) -> str:
    """The table row of the detector's PCK@0.2 on a folder of rendered images."""
    with np.load(folder / "joints.npz", allow_pickle=False) as z:
        joints, visible = z["joints"], z["visible"]
    predicted = []
    for i in range(len(joints)):
        try:
            predicted.append(detect_joints(folder / "images" / f"r{i:05d}.jpg", model).positions)
        except InputError:
            predicted.append(np.full((14, 2), np.nan))  # counted as wrong
    predicted = np.stack(predicted)
    correct, per_joint = pck(predicted, joints, visible)
    error = np.linalg.norm(predicted - joints, axis=2)[~np.isnan(correct)]
    cells = " | ".join(f"{100 * p:.1f}" for p in per_joint)
    name = f"detector on {folder.name} ({len(joints)} rendered)"
    return f"| {name} | {cells} | **{100 * per_joint.mean():.1f}** | {np.nanmean(error):.0f} |"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--model", type=Path, default=SHIPPED)
    parser.add_argument("--data", type=Path, default=DATA)
    parser.add_argument("--limit", type=int, default=0, help="first N held-out images only")
    parser.add_argument("--rendered", type=Path, nargs="*", default=[])
    args = parser.parse_args(argv)
    cv2.setNumThreads(1)
    t0 = time.perf_counter()
    model = load_model(args.model)
    load_s = time.perf_counter() - t0
    lsp = read_lsp(args.data)
    train = range(*model.metadata["train_indices"])
    test = list(range(*model.metadata["held_out_indices"]))
    test = test[: args.limit] if args.limit else test
    sizes = np.array([cv2.imread(str(p)).shape[1::-1] for p in lsp.images], np.float64)
    rows = mean_pose_baselines(lsp, train, test, sizes)
    detected, unaries, wall, cpu, rejected, confidence = [], [], [], [], [], []
    for i in test:
        w0, c0 = time.perf_counter(), time.process_time()
        try:
            found = detect_joints(lsp.images[i], model)
        except InputError as error:
            rejected.append(f"{lsp.images[i].name}: {error}")
            detected.append(np.full((14, 2), np.nan))  # counted as wrong
            unaries.append(np.full((14, 2), np.nan))
            continue
        finally:
            wall.append(time.perf_counter() - w0)
            cpu.append(time.process_time() - c0)
        detected.append(found.positions)
        confidence.append(found.confidence.mean())
        peaks = [np.unravel_index(np.argmax(h), h.shape) for h in found.heatmaps]
        unaries.append(pixels_from_cells(np.array(peaks), model.settings))
    rows = {"detector": np.stack(detected), "unaries only": np.stack(unaries), **rows}
    joints, visible = lsp.joints[test], lsp.visible[test]
    print(f"model {args.model.name}: {args.model.stat().st_size / 1e6:.2f} MB, "
          f"{len(model.forest.kind)} forest nodes, loads in {load_s:.2f} s")  # fmt: skip
    print(f"held-out images: {len(test)} (indices {test[0]}..{test[-1]}), annotated joints "
          f"counted: {int((visible & ~np.isnan(pck(joints, joints, visible)[0])).sum())}, "
          f"rejected as 'no person found': {len(rejected)}")  # fmt: skip
    for line in rejected:
        print("  " + line)
    low, mid, high = np.percentile(confidence, [0, 50, 100])
    threshold = model.settings.min_confidence
    print(f"mean joint confidence per image: min {low:.3f}, median {mid:.3f}, max {high:.3f} "
          f"(the 'no person found' threshold: {threshold:.3f})")  # fmt: skip
    print(f"time per image: {np.mean(wall):.2f} s wall (median {np.median(wall):.2f}), "
          f"{np.mean(cpu):.2f} s CPU; {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}")  # fmt: skip
    print()
    print("| PCK@0.2 | " + " | ".join(LSP_SHORT) + " | **mean** | mean px error |")
    print("|---" * (len(LSP_SHORT) + 3) + "|")
    for name, predicted in rows.items():
        correct, per_joint = pck(predicted, joints, visible)
        error = np.linalg.norm(predicted - joints, axis=2)[~np.isnan(correct)]
        cells = " | ".join(f"{100 * p:.1f}" for p in per_joint)
        print(f"| {name} | {cells} | **{100 * per_joint.mean():.1f}** | {np.nanmean(error):.0f} |")
    for folder in args.rendered:
        print(rendered_row(folder, model))
    print(f"\n(joints: {', '.join(LSP_JOINTS)}; mean = mean of the 14 joints' PCK; px error =")
    print(" mean distance of the counted joints, rejected images left out)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
