"""From pixels: rendered mannequin images of held-out clips -> 2D detector -> 3D pose.

Renders (the demo renderer's ``realistic`` style: capsule mannequin, no markers, perspective
camera; needs the bpy module) single frames of held-out clips from several views, cached in
``--out``; then per image: the shipped detector (``detect_canonical``), the robust fit of its
joints and confidences (``solve_image_robust``), the same with one re-detection
(``solve_image_redetected``), the robust fit of the true 2D joints ("clicked ground truth", all
14 at full confidence) and the naive baseline (the mean of the 64 nearest knowledge-base poses of
the detected joints). rec_err (Procrustes, largest joint error / pelvis-neck) and rec_rate@0.3
against the rendered skeleton, the detector's PCK@0.2 on the renders, wall seconds per stage::

    OPENBLAS_NUM_THREADS=1 nice -n 10 /tmp/venvs/py313/bin/python benchmarks/bench_pixels.py \\
        --kb out/kb_robust [--out out/bench_pixels] [--json out/pixels.json] [--model PATH]

The knowledge base must leave out the clips rendered (``out/kb_robust`` excludes 02_01, 09_03,
13_11; benchmarks/IMAGE_RESULTS.md). ``--model`` is the detector (default: the shipped one).
The PCK is against the rendered canonical joints (the head: the canonical head joint, which the
detector's LSP head top stands in for).
"""

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks.addon import install as install_addon  # noqa: E402

DATA = ROOT.parent / "shared" / "data"
# clip: (bvh, first MoCap frames rendered, one image each)
CLIPS = {
    "walk": ("cmu_bvh/daz/02_01.bvh", (20, 50, 80)),
    "run": ("cmu_bvh/daz/09_03.bvh", (5, 15, 25)),  # 31 frames at 30 fps
    "jump": ("cmu_bvh/daz/13_11.bvh", (30, 60, 90)),
}
AZIMUTHS = (30.0, 100.0, 190.0, 260.0)  # from the walking direction
ELEVATION = 8.0
SIZE = (320, 240)


def rendered(out: Path) -> list[dict]:
    """Every (clip, frame, azimuth) image: its PNG path, true 2D (19, 2) and 3D (19, 3)."""
    images = []
    for name, (bvh, firsts) in CLIPS.items():
        for first in firsts:
            for az in AZIMUTHS:
                folder = out / f"{name}_{first}_{int(az)}"
                truth = folder / "truth.npz"
                if not truth.is_file():
                    from pose_from_video.demo_render import RenderSettings, render_figure_video

                    settings = RenderSettings(
                        n_frames=1, size=SIZE, bvh=DATA / bvh, first_frame=first,
                        azimuth_deg=az, elevation_deg=ELEVATION, style="realistic",
                    )  # fmt: skip
                    video = render_figure_video(folder, settings)
                    np.savez(truth, points=video.skeleton_points[0],
                             positions=video.skeleton_positions[0])  # fmt: skip
                z = np.load(truth)
                images.append({"name": folder.name, "clip": name, "png": folder / "frame_0001.png",
                               "points": z["points"], "positions": z["positions"]})  # fmt: skip
    return images


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--kb", type=Path, required=True)
    parser.add_argument("--out", type=Path, default=ROOT / "out" / "bench_pixels")
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--model", type=Path, default=None, help="detector (default: shipped)")
    args = parser.parse_args(argv)
    install_addon()
    import cv2

    from core.body.canonical import CANONICAL_JOINTS
    from core.detect.joints import detect_canonical
    from core.detect.model import load_model
    from core.errors import InputError
    from core.evaluation.corruption import baseline_pose
    from core.evaluation.metrics import rec_err
    from core.knowledge.knowledge_base import load_knowledge_base
    from core.solve.config import load_robust_image_config
    from core.solve.redetection import solve_image_redetected
    from core.solve.robust_image import solve_image_robust

    cv2.setNumThreads(1)
    images = rendered(args.out)
    model = load_model(args.model)
    kb = load_knowledge_base(args.kb)
    f14 = kb.feature_joints["F14"]
    config = load_robust_image_config()
    again = dataclasses.replace(config, redetections=1)
    rows = {k: [] for k in ("detected", "detected + re-detection", "clicked truth", "baseline")}
    secs = {k: [] for k in ("detect", "robust solve", "re-detect + solve II")}
    pck, warm = [], False
    for im in images:
        image = cv2.imread(str(im["png"]), cv2.IMREAD_COLOR)
        h = image.shape[0]
        true3d = im["positions"] - im["positions"][0]
        t = time.perf_counter()
        try:
            found = detect_canonical(image, model=model)
        except InputError as error:
            print(f"{im['name']}: {error}")
            continue
        secs["detect"].append(time.perf_counter() - t)
        names = found.joint_names
        up = np.column_stack([found.positions[:, 0], h - found.positions[:, 1]])
        truth_up = np.column_stack([im["points"][:, 0], h - im["points"][:, 1]])
        truth_up = truth_up[[CANONICAL_JOINTS.index(n) for n in names]]
        if not warm:  # the kd-trees load on the first query
            solve_image_robust(kb, up, names, found.relative)
            warm = True
        t = time.perf_counter()
        robust = solve_image_robust(kb, up, names, found.relative)
        secs["robust solve"].append(time.perf_counter() - t)
        t = time.perf_counter()
        redet = solve_image_redetected(kb, found, config=again, model=model)
        secs["re-detect + solve II"].append(time.perf_counter() - t - redet.poses[0].seconds)
        clicked = solve_image_robust(kb, truth_up, names)
        base = baseline_pose(kb, up[[names.index(n) for n in f14]], f14)
        solved = {
            "detected": robust.positions,
            "detected + re-detection": redet.pose.positions,
            "clicked truth": clicked.positions,
            "baseline": base,
        }
        for key, pose in solved.items():
            rows[key].append(rec_err((pose - pose[0])[None], true3d[None])[0])
        tp = im["points"][[CANONICAL_JOINTS.index(n) for n in names]]
        torso = np.linalg.norm(tp[names.index("left_shoulder")] - tp[names.index("right_hip")])
        for k, d in enumerate(redet.detections):
            pck.append((k, np.linalg.norm(d.positions - tp, axis=1) <= 0.2 * torso))
    print(f"detector {args.model or 'shipped'}")
    print(
        f"{len(images)} rendered images ({SIZE[0]} x {SIZE[1]}, clips {list(CLIPS)}, azimuths "
        f"{AZIMUTHS}, elevation {ELEVATION}); load average {os.getloadavg()[0]:.1f}"
    )
    print("\n| input | n | rec_err | rec_rate@0.3 |\n|---|---:|---:|---:|")
    summary = {}
    for key, errs in rows.items():
        e = np.array(errs)
        summary[key] = {
            "n": len(e),
            "rec_err": float(e.mean()),
            "rec_rate": float((e < 0.3).mean()),
        }
        print(f"| {key} | {len(e)} | {e.mean():.3f} | {100 * (e < 0.3).mean():.1f} % |")
    for k, label in ((0, "detection"), (1, "re-detection")):
        hits = np.array([p for i, p in pck if i == k])
        summary[f"pck_{label}"] = float(hits.mean())
        print(f"PCK@0.2 of the {label} on the renders: {100 * hits.mean():.1f} %")
    print("\nwall seconds per image (mean / median):")
    for stage, v in secs.items():
        summary[f"seconds_{stage}"] = float(np.mean(v))
        print(f"  {stage}: {np.mean(v):.3f} / {np.median(v):.3f}")
    total = np.array(secs["detect"]) + np.array(secs["robust solve"])
    print(f"  detector -> 3D (detect + robust solve): {total.mean():.3f} / {np.median(total):.3f}")
    if args.json is not None:
        args.json.write_text(json.dumps(summary, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
