"""Does the weak-perspective solve bias a clip whose depth changes? (issue 14, "Perspective")

    .venv/bin/python benchmarks/perspective_check.py [--config pfv] [--distance 4.6]

The held-out CMU walk 02_01 (knowledge base: ../shared/data/deepmimic + cmu_bvh/daz without
subject 02, built in memory, the seed's 252 cameras) is seen walking towards the camera
(azimuth 0, elevation 10: root depth 6.2 m -> 3.0 m with the camera 4.6 m from the mean root)
and across it (azimuth 90), by three cameras: orthographic, and a pinhole (``perspective``:
every joint at its own depth) with the same mean scale, solved without and with the true focal
length (``--focal-px``, f = scale x distance). Per row: the 3D error (cm, eq. 4.13: normalised
poses against the truth) and the naive baseline's (the mean of the solve's retrieved
neighbours) from the same run, and the root's depth path: the true and the solved change of
depth from the first to the last frame, and the RMS difference of the two paths (m).
"""

import argparse
import os
import sys
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy loads OpenBLAS

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from core.body.canonical import CANONICAL_JOINTS  # noqa: E402
from core.body.projection import view_direction  # noqa: E402
from core.evaluation.metrics import mean_joint_error_cm  # noqa: E402
from core.evaluation.synthetic import SyntheticConfig, synthesize_tracks  # noqa: E402
from core.evaluation.video import normalised_truth  # noqa: E402
from core.ingest.mocap import load_clip, load_library  # noqa: E402
from core.knowledge.knowledge_base import KBSettings, build_knowledge_base  # noqa: E402
from core.solve.config import load_solver_config  # noqa: E402
from core.solve.neighbours import neighbour_mean, retrieve  # noqa: E402
from core.solve.video import solve_motion  # noqa: E402

DATA = ROOT.parent / "shared" / "data"
VIEWS = {"towards": (0.0, 10.0), "across": (90.0, 10.0)}


def depth_path(root: np.ndarray, view: np.ndarray) -> np.ndarray:
    """(F,) the root's depth change along ``view`` from the first frame, metres."""
    return (root - root[0]) @ view


def solve_row(kb, clip, truth, tracks, config) -> dict:
    neighbours = retrieve(kb, tracks, config)
    result = solve_motion(kb, tracks, config, neighbours=neighbours)
    ok = neighbours.valid
    mean = neighbour_mean(kb, neighbours.poses[ok], neighbours.cameras[ok])
    el = float(np.median(result.camera[:, 1]))
    return {
        "error_cm": mean_joint_error_cm(result.normalised, truth),
        "baseline_cm": float(100 * np.linalg.norm(mean - truth[ok], axis=-1).mean()),
        "depth": depth_path(result.root_trajectory, view_direction(0.0, el)),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--config", default="pfv")
    ap.add_argument("--distance", type=float, default=4.6)
    args = ap.parse_args()
    clips, _ = load_library([DATA / "deepmimic", DATA / "cmu_bvh" / "daz"], exclude=["cmu_02"])
    kb = build_knowledge_base(clips, KBSettings())
    clip = load_clip(DATA / "cmu_bvh" / "daz" / "02_01.bvh", fps=kb.settings.fps)
    frames = slice(1, None)  # frame 0 of the Daz conversions is a T-pose
    positions = clip.positions[frames]
    truth = normalised_truth(kb, clip)[frames]
    config = load_solver_config(args.config)
    print(f"{kb.n_poses} poses x {kb.n_cameras} cameras; 02_01, {len(positions)} frames; ")
    print("| view | camera | solve | 3D cm | baseline cm | depth change true / solved m | RMS m |")
    print("|---|---|---|---:|---:|---:|---:|")
    for view_name, (az, el) in VIEWS.items():
        root = positions[:, 0] - positions[:, 0].mean(axis=0)
        true_depth = depth_path(root, view_direction(az, el))
        for model in ("orthographic", "perspective"):
            synth = SyntheticConfig(
                azimuth_deg=az, elevation_deg=el, model=model, distance=args.distance, fps=clip.fps
            )
            tracks = synthesize_tracks(positions, CANONICAL_JOINTS, synth)
            focal = tracks.meta["camera"].get("focal_px")
            solves = [("no --focal-px", config)]
            if focal:
                solves.append((f"--focal-px {focal:.0f}", replace(config, focal_px=focal)))
            for solve_name, cfg in solves:
                row = solve_row(kb, clip, truth, tracks, cfg)
                rms = float(np.sqrt(np.mean((row["depth"] - true_depth) ** 2)))
                print(
                    f"| {view_name} | {model} | {solve_name} | {row['error_cm']:.2f} | "
                    f"{row['baseline_cm']:.2f} | {true_depth[-1]:+.2f} / {row['depth'][-1]:+.2f} "
                    f"| {rms:.2f} |"
                )


if __name__ == "__main__":
    main()
