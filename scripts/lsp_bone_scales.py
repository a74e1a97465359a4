"""Measure how LSP's annotated bones compare with the knowledge base's projected ones::

    OPENBLAS_NUM_THREADS=1 .venv/bin/python scripts/lsp_bone_scales.py --kb out/kb_robust
        [--data ../shared/data/images2d/lsp_subset] [--train 0:300]

LSP's joints are not the canonical skeleton's: its head top lies above the canonical head, its
shoulders are wider. For every training image with all 14 joints annotated (never the held-out
ones), the robust solve (``solve_image_robust``) of the annotated joints retrieves poses; the
ratio of each PSM tree edge's annotated length to the weighted mean of the kept poses' projected
offset is taken, and its median per edge (left and right pooled) printed, as the Python line that
``core/detect/redetect.py`` holds (``LSP_BONE_SCALE``, LSP joint order, 1 at the root).
"""

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from core.body.canonical import CANONICAL_JOINTS  # noqa: E402
from core.detect.joints import CANONICAL_OF_LSP  # noqa: E402
from core.detect.lsp import FLIP, LSP_JOINTS, PARENTS, read_lsp  # noqa: E402
from core.knowledge.knowledge_base import load_knowledge_base  # noqa: E402
from core.solve.robust_image import solve_image_robust  # noqa: E402

DATA = ROOT.parent / "shared" / "data" / "images2d" / "lsp_subset"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--kb", type=Path, required=True)
    parser.add_argument("--data", type=Path, default=DATA)
    parser.add_argument("--train", default="0:300")
    args = parser.parse_args(argv)
    kb = load_knowledge_base(args.kb)
    lsp = read_lsp(args.data)
    canon = [CANONICAL_OF_LSP[n] for n in LSP_JOINTS]
    names = tuple(sorted(canon, key=CANONICAL_JOINTS.index))
    order = [names.index(c) for c in canon]  # LSP joint i is names[order[i]]
    child = PARENTS >= 0
    ratios = []
    for i in range(*(int(v) for v in args.train.split(":"))):
        if not lsp.visible[i].all():
            continue
        height = cv2.imread(str(lsp.images[i])).shape[0]
        points = np.zeros((14, 2))
        points[order] = lsp.joints[i]
        r = solve_image_robust(kb, np.stack([points[:, 0], height - points[:, 1]], 1), names)
        proj = r.kept_projected[:, order]
        w = r.kept_weights / r.kept_weights.sum()
        mean = np.einsum("k,kec->ec", w, proj[:, child] - proj[:, PARENTS[child]])
        annotated = lsp.joints[i][child] - lsp.joints[i][PARENTS[child]]
        ratios.append(np.linalg.norm(annotated, axis=1) / np.linalg.norm(mean, axis=1))
    full = np.ones((len(ratios), 14))
    full[:, child] = np.array(ratios)
    median = np.median(np.concatenate([full, full[:, FLIP]]), axis=0)  # both sides pooled
    for j in np.flatnonzero(child):
        print(f"# {LSP_JOINTS[j]:>15} <- {LSP_JOINTS[PARENTS[j]]:<15} {median[j]:.2f}")
    print(f"# {len(ratios)} training images with all joints annotated")
    print("LSP_BONE_SCALE = np.array([" + ", ".join(f"{v:.2f}" for v in median) + "])")
    return 0


if __name__ == "__main__":
    sys.exit(main())
