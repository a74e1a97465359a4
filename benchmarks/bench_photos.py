"""Real photos: the detector's PCK before and after the seed's second iteration (ch. 7.4.3).

On the held-out LSP images (the model's ``held_out_indices``, never trained on), each image is
detected (``detect_canonical``), solved by the robust fit with the joints' confidences, the 2D
pose re-detected with binaries from the kept retrieved poses (``solve_image_redetected``) and
solved again. Prints PCK@0.2 per joint and mean of the detection (iteration I), the
re-detection (iteration II) and each iteration's refined 2D x_hat, the time per stage, and
writes a contact sheet of the first ``--sheet-n`` images (OpenCV drawing)::

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_photos.py --kb out/kb_robust
        [--model core/detect/model/lsp_psm.npz] [--limit N] [--sheet benchmarks/photos_sheet.png]
        [--binary-weight B] [--redetections 1] [--start detection|annotation]
        [--json out/photos.json]

Contact sheet cells: the photo with the first detection (thin, orange) and the re-detection
(thick; person's right blue, left red, centre white), beside the final 3D pose drawn from the
fitted camera's view and from 90 degrees to its side.
"""

import argparse
import dataclasses
import json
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

from core.body.projection import camera_axes  # noqa: E402
from core.detect.joints import CANONICAL_OF_LSP, detect_canonical  # noqa: E402
from core.detect.lsp import LSP_JOINTS, LSP_SHORT, PARENTS, pck, read_lsp  # noqa: E402
from core.detect.model import SHIPPED, load_model  # noqa: E402
from core.errors import InputError  # noqa: E402
from core.knowledge.knowledge_base import load_knowledge_base  # noqa: E402
from core.solve.config import load_robust_image_config  # noqa: E402
from core.solve.redetection import solve_image_redetected  # noqa: E402

DATA = ROOT.parent / "shared" / "data" / "images2d" / "lsp_subset"
CELL = 150  # contact sheet cell height, pixels


def _side_colour(name: str) -> tuple[int, int, int]:
    return (255, 140, 40) if "right" in name else (40, 40, 255) if "left" in name else (240,) * 3


def draw_2d(image: np.ndarray, first: np.ndarray, last: np.ndarray, scale: float) -> np.ndarray:
    """The photo resized by ``scale`` with two LSP-order 2D poses (14, 2) drawn on it."""
    out = cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    for pose, thick in ((first, 1), (last, 2)):
        p = np.rint((pose + 0.5) * scale - 0.5).astype(int)
        for j, parent in enumerate(PARENTS):
            if parent >= 0:
                colour = (0, 165, 255) if thick == 1 else _side_colour(LSP_JOINTS[j])
                cv2.line(out, tuple(p[j]), tuple(p[parent]), colour, thick, cv2.LINE_AA)
        if thick == 2:
            for j in range(14):
                cv2.circle(out, tuple(p[j]), 2, _side_colour(LSP_JOINTS[j]), -1, cv2.LINE_AA)
    return out


def draw_3d(positions: np.ndarray, parents, names, elevation: float, size: int) -> np.ndarray:
    """(size, 2 size) panel: a 3D pose (J, 3) seen from the camera (azimuth 0) and its side."""
    panel = np.full((size, 2 * size, 3), 40, np.uint8)
    centred = positions - positions.mean(axis=0)
    for k, azimuth in enumerate((0.0, 90.0)):
        p2 = centred @ camera_axes(azimuth, elevation).T
        span = max(float(np.abs(p2).max()), 1e-6)
        px = np.stack([p2[:, 0], -p2[:, 1]], 1) * (0.42 * size / span) + [
            size * (k + 0.5),
            size / 2,
        ]
        px = np.rint(px).astype(int)
        for j, parent in enumerate(parents):
            if parent >= 0:
                cv2.line(panel, tuple(px[j]), tuple(px[parent]), _side_colour(names[j]), 2,
                         cv2.LINE_AA)  # fmt: skip
    cv2.line(panel, (size, 0), (size, size), (90, 90, 90), 1)
    return panel


def contact_sheet(cells: list[np.ndarray], columns: int) -> np.ndarray:
    """Cells of equal height in rows of ``columns``, padded to one width."""
    width = max(c.shape[1] for c in cells)
    padded = [np.pad(c, ((2, 2), (2, width - c.shape[1] + 2), (0, 0))) for c in cells]
    rows = []
    for r in range(0, len(padded), columns):
        row = padded[r : r + columns]
        row += [np.zeros_like(padded[0])] * (columns - len(row))
        rows.append(np.concatenate(row, axis=1))
    return np.concatenate(rows, axis=0)


def _down(points_up: np.ndarray, found) -> np.ndarray:
    """Core's image (right, up) pixels -> (x, y down) pixels of ``found``'s image."""
    return np.stack([points_up[:, 0], found.image_size[1] - points_up[:, 1]], axis=1)


def lsp_order(names: tuple[str, ...]) -> list[int]:
    """Indices into canonical-named joints that give LSP's order."""
    return [names.index(CANONICAL_OF_LSP[n]) for n in LSP_JOINTS]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--kb", type=Path, required=True)
    parser.add_argument("--model", type=Path, default=SHIPPED)
    parser.add_argument("--data", type=Path, default=DATA)
    parser.add_argument("--limit", type=int, default=0)
    parser.add_argument("--binary-weight", type=float, default=None)
    parser.add_argument("--redetections", type=int, default=1, help="the preset has 0")
    parser.add_argument(
        "--start",
        choices=("detection", "annotation"),
        default="detection",
        help="annotation: a probe, iteration I starts from the annotated joints (confidence 0.5) "
        "of the images with all 14 annotated",
    )
    parser.add_argument("--sheet", type=Path, default=None)
    parser.add_argument("--sheet-n", type=int, default=12)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args(argv)
    cv2.setNumThreads(1)
    model = load_model(args.model)
    config = dataclasses.replace(load_robust_image_config(), redetections=args.redetections)
    if args.binary_weight is not None:
        config = dataclasses.replace(config, redetect_binary_weight=args.binary_weight)
    kb = load_knowledge_base(args.kb)
    lsp = read_lsp(args.data)
    test = list(range(*model.metadata["held_out_indices"]))
    test = test[: args.limit] if args.limit else test
    if args.start == "annotation":
        test = [i for i in test if lsp.visible[i].all()]
    rows = {"detection (iteration I)": [], "re-detection (iteration II)": [],
            "refined x_hat, iteration I": [], "refined x_hat, iteration II": []}  # fmt: skip
    seconds = {"detect": [], "solve I": [], "redetect": [], "solve II": []}
    cells, warm = [], False
    for i in test:
        image = cv2.imread(str(lsp.images[i]), cv2.IMREAD_COLOR)
        t = time.perf_counter()
        try:
            found = detect_canonical(image, model=model)
        except InputError as error:
            print(f"{lsp.images[i].name}: {error}")
            for v in rows.values():
                v.append(np.full((14, 2), np.nan))
            continue
        t_detect = time.perf_counter() - t
        if not warm:  # load the kd-trees before the first timed solve
            solve_image_redetected(kb, found, config=config, model=model)
            warm = True
        order = lsp_order(found.joint_names)
        start = None
        if args.start == "annotation":
            start = np.zeros((14, 2))
            start[order] = lsp.joints[i]
        conf = None if start is None else np.full(14, 0.5)
        r = solve_image_redetected(kb, found, start, conf, config=config, model=model)
        rows["detection (iteration I)"].append(r.detections[0].positions[order])
        rows["re-detection (iteration II)"].append(r.detections[-1].positions[order])
        rows["refined x_hat, iteration I"].append(_down(r.poses[0].refined_points, found)[order])
        rows["refined x_hat, iteration II"].append(_down(r.poses[-1].refined_points, found)[order])
        seconds["detect"].append(t_detect)
        seconds["solve I"].append(r.poses[0].seconds)
        seconds["redetect"].append(r.stage_seconds["redetect"])
        seconds["solve II"].append(sum(p.seconds for p in r.poses[1:]))
        if args.sheet is not None and len(cells) < args.sheet_n:
            scale = CELL / image.shape[0]
            photo = draw_2d(image, rows["detection (iteration I)"][-1],
                            rows["re-detection (iteration II)"][-1], scale)  # fmt: skip
            pose = draw_3d(r.pose.positions, kb.parents, kb.joint_names,
                           r.pose.camera.elevation, CELL)  # fmt: skip
            cell = np.concatenate([photo, pose], axis=1)
            cv2.putText(cell, lsp.images[i].stem, (3, 12), cv2.FONT_HERSHEY_PLAIN, 0.9,
                        (255, 255, 255), 1, cv2.LINE_AA)  # fmt: skip
            cells.append(cell)
    joints, visible = lsp.joints[test], lsp.visible[test]
    print(f"held-out images {test[0]}..{test[-1]} ({len(test)}); model {args.model.name}; "
          f"redetect binary weight {config.redetect_binary_weight}; "
          f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"load average {os.getloadavg()[0]:.1f}")  # fmt: skip
    print("\n| PCK@0.2 (%) | " + " | ".join(LSP_SHORT) + " | **mean** | mean px error |")
    print("|---" * (len(LSP_SHORT) + 3) + "|")
    summary = {}
    for name, predicted in rows.items():
        correct, per_joint = pck(np.stack(predicted), joints, visible)
        error = np.linalg.norm(np.stack(predicted) - joints, axis=2)[~np.isnan(correct)]
        summary[name] = {"pck_mean": float(per_joint.mean()), "per_joint": per_joint.tolist()}
        cells_text = " | ".join(f"{100 * p:.1f}" for p in per_joint)
        print(f"| {name} | {cells_text} | **{100 * per_joint.mean():.1f}** | "
              f"{np.nanmean(error):.0f} |")  # fmt: skip
    print("\nseconds per image (wall, mean / median):")
    for stage, values in seconds.items():
        print(f"  {stage}: {np.mean(values):.3f} / {np.median(values):.3f}")
    total = np.sum([seconds[k] for k in seconds], axis=0)
    print(f"  total: {np.mean(total):.3f} / {np.median(total):.3f}")
    if args.sheet is not None and cells:
        sheet = contact_sheet(cells, columns=3)
        cv2.imwrite(str(args.sheet), sheet, [cv2.IMWRITE_PNG_COMPRESSION, 9])
        print(f"wrote {args.sheet} ({args.sheet.stat().st_size / 1e6:.2f} MB)")
    if args.json is not None:
        summary["seconds"] = {k: float(np.mean(v)) for k, v in seconds.items()}
        args.json.write_text(json.dumps(summary, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
