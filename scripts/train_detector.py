"""Train the 2D joint detector (core/detect) on LSP and write the model that ships with it::

    OPENBLAS_NUM_THREADS=1 .venv/bin/python scripts/train_detector.py
        [--data ../shared/data/images2d/lsp_subset] [--train 0:300] [--held-out 300:400]
        [--out core/detect/model/lsp_psm.npz] [--scales 0.8,1,1.25] [--seed 0]
        [--rendered out/detector_renders [--rendered-count N]]

``--train`` and ``--held-out`` are 0-based index ranges ``start:stop`` into ``joints.mat`` (index
i is ``images/im%05d.jpg`` % (i + 1)); they must not overlap. The held-out range is only written
into the model's metadata, for benchmarks/bench_detector.py and the tests: no held-out image is
read here. The model is a compressed ``.npz`` of plain arrays (no pickle).

``--rendered`` adds the first ``--rendered-count`` (default: all) images of a folder written by
scripts/render_detector_training.py (``images/r00000.jpg`` ... and ``joints.npz``): mannequins
posed from MoCap training clips over LSP training backgrounds. They are mirrored like the LSP
images but not resized (``--scales`` applies to the LSP images only); the folder's own metadata
(its command, seed, the clips it leaves out) goes into the model's.
"""

import argparse
import hashlib
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # one small matrix product per tree node

import cv2  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from core.detect.lsp import read_lsp  # noqa: E402
from core.detect.model import SHIPPED, DetectSettings, save_model  # noqa: E402
from core.detect.training import train_detector  # noqa: E402
from core.errors import InputError  # noqa: E402

DATA = ROOT.parent / "shared" / "data" / "images2d" / "lsp_subset"


def index_range(text: str, n: int) -> range:
    """``start:stop`` -> range, inside [0, n)."""
    try:
        start, stop = (int(v) for v in text.split(":"))
    except ValueError:
        raise InputError(f"expected an index range start:stop, got {text!r}") from None
    if not 0 <= start < stop <= n:
        raise InputError(f"expected 0 <= start < stop <= {n}, got {text!r}")
    return range(start, stop)


def read_rendered(folder: Path, count: int) -> tuple[list, np.ndarray, np.ndarray, dict]:
    """The first ``count`` (0: all) rendered images of ``folder``, their (n, 14, 2) joints,
    (n, 14) visibility and a description for the model's metadata."""
    path = folder / "joints.npz"
    if not path.is_file():
        raise InputError(f"expected rendered images' joints at {path}, got no such file")
    with np.load(path, allow_pickle=False) as z:
        joints, visible, made = z["joints"], z["visible"], json.loads(str(z["metadata"]))
    count = count or len(joints)
    if not 0 < count <= len(joints):
        raise InputError(f"expected --rendered-count within 1..{len(joints)}, got {count}")
    images = []
    for i in range(count):
        name = folder / "images" / f"r{i:05d}.jpg"
        image = cv2.imread(str(name), cv2.IMREAD_COLOR)
        if image is None:
            raise InputError(f"expected a readable image, got {name}")
        images.append(image)
    digest = hashlib.sha256()
    for i in range(count):
        digest.update((folder / "images" / f"r{i:05d}.jpg").read_bytes())
    about = {
        "count": count,
        "of": len(joints),
        "sha256_images": digest.hexdigest(),
        "made_by": made,
    }
    return images, joints[:count], visible[:count], about


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, default=DATA)
    parser.add_argument("--train", default="0:300")
    parser.add_argument("--held-out", default="300:400")
    parser.add_argument("--out", type=Path, default=SHIPPED)
    parser.add_argument("--scales", default="0.8,1,1.25")
    parser.add_argument("--trees", type=int, default=DetectSettings().n_trees)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--rendered", type=Path, default=None)
    parser.add_argument("--rendered-count", type=int, default=0)
    args = parser.parse_args(argv)
    cv2.setNumThreads(1)
    lsp = read_lsp(args.data)
    n = len(lsp.images)
    train, held_out = index_range(args.train, n), index_range(args.held_out, n)
    if set(train) & set(held_out):
        raise InputError(f"expected disjoint --train and --held-out, got {train} and {held_out}")
    scales = tuple(float(s) for s in args.scales.split(","))
    settings = DetectSettings(n_trees=args.trees)
    images = []
    for i in train:
        image = cv2.imread(str(lsp.images[i]), cv2.IMREAD_COLOR)
        if image is None:
            raise InputError(f"expected a readable image, got {lsp.images[i]}")
        images.append(image)
    index = list(train)
    joints, visible = lsp.joints[index], lsp.visible[index]
    rescale = np.ones(len(images), bool)
    rendered = None
    if args.rendered is not None:
        extra, extra_joints, extra_visible, rendered = read_rendered(
            args.rendered, args.rendered_count
        )
        images += extra
        joints = np.concatenate([joints, extra_joints])
        visible = np.concatenate([visible, extra_visible])
        rescale = np.concatenate([rescale, np.zeros(len(extra), bool)])
    metadata = {
        "data": f"{args.data.name}: {n} images, joints.mat (14, 3, {n})",
        "train_indices": [train.start, train.stop],
        "held_out_indices": [held_out.start, held_out.stop],
        "split": (
            f"trained on 0-based indices {train.start}..{train.stop - 1} (im{train.start + 1:05d}"
            f"..im{train.stop:05d}.jpg); never trained on: {held_out.start}..{held_out.stop - 1}"
            f" (im{held_out.start + 1:05d}..im{held_out.stop:05d}.jpg)"
        ),
        "augmentation": f"mirror (left/right swapped); forest also at scales {list(scales)}"
        + (" (LSP images only)" if rendered else ""),
        "seed": args.seed,
        **({"rendered": rendered} if rendered else {}),
        "command": " ".join(
            ["scripts/train_detector.py", *(sys.argv[1:] if argv is None else argv)]
        ),
    }
    start = time.perf_counter()
    model = train_detector(
        images,
        joints,
        visible,
        settings,
        seed=args.seed,
        scales=scales,
        metadata=metadata,
        log=lambda line: print(f"{time.perf_counter() - start:7.1f} s  {line}", flush=True),
        rescale=rescale,
    )
    model.metadata["train_seconds"] = round(time.perf_counter() - start, 1)
    model.metadata["forest_nodes"] = int(len(model.forest.kind))
    path = save_model(args.out, model)
    print(
        f"wrote {path} ({path.stat().st_size / 1e6:.2f} MB) in {model.metadata['train_seconds']} s"
    )
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except InputError as error:
        print(f"error: {error}", file=sys.stderr)
        sys.exit(2)
