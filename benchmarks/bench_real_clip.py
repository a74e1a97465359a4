"""The real clip: tracking survival and the plausibility of the 3D result, with no 3D truth.

A neural detector's 2D (BlazePose, ``benchmarks/blazepose_reference.py``, development only) is
the pseudo-truth. Rows, all from one run on the same frames:

- ``detector F14``: the detector's 14 joints with their confidences as the track file
  (``python -m core tracks import``), solved as a video;
- ``detector F5``: only its head, wrists and ankles;
- ``prior F5`` / ``blender F5``: the pose-prior tracker (core) / Blender's tracker (the add-on's
  Track Joint Markers, with ``--blender``) started from the detector's F5 on the first frame;
- ``learned F14``: the project's own 2D detector (seed ch. 7.3, ``core.detect``, the shipped LSP
  model) on every frame, its relative confidences as the weights (``--rows learned``): whether
  it could stand in for the neural detector on real footage.

Per row: mistracking of the tracked joints against the detector (lost, or off by more than 5 %
of the body height), and the solve's plausibility (``core/evaluation/plausibility.py``): the
largest bone-length variation, heading steps (max, 95th percentile, count above 15 degrees),
the trunk's tilt from the vertical, jitter, foot skate, and the share of the joints **not**
tracked whose projection lies within 5 % of the body height of the detector's point.

    /tmp/venvs/mp/bin/python benchmarks/blazepose_reference.py \\
        ../shared/data/video/hybrik_taiji.mp4 --out out/real/taiji_blazepose.json
    .venv/bin/python -m core tracks import out/real/taiji_blazepose.json \\
        --out out/real/taiji_f14.json
    .venv/bin/python -m core kb build --mocap ../shared/data --features F5 F14 --out out/kb_all_f14
    .venv/bin/python benchmarks/bench_real_clip.py --kb out/kb_all_f14 \\
        --reference out/real/taiji_f14.json [--rows detector prior blender] \\
        [--json out/real/rows.json]

Prints figures; asserts nothing.
"""

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy loads OpenBLAS

import cv2  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from core.evaluation import plausibility  # noqa: E402
from core.formats.tracks import Tracks, read_tracks  # noqa: E402
from core.knowledge.knowledge_base import load_knowledge_base  # noqa: E402
from core.solve.config import load_solver_config  # noqa: E402
from core.solve.video import solve_motion  # noqa: E402

DATA = ROOT.parent / "shared" / "data"
VIDEO = DATA / "video" / "hybrik_taiji.mp4"
F5 = ("head", "left_wrist", "right_wrist", "left_ankle", "right_ankle")
MISTRACK = 0.05  # of the body height


def reference_tracks(path: Path, start: int, frames: int) -> Tracks:
    """The detector's F14 tracks (an imported track file) of frames [start, start + frames)."""
    tracks = read_tracks(path)
    return tracks.between(start, min(start + frames, tracks.n_frames))


def extract_frames(video: Path, start: int, frames: int, folder: Path) -> Path:
    """Frames [start, start + frames) of ``video`` as PNGs; returns the first one's path."""
    from core.tracking.frames import read_frames

    for i, image in enumerate(read_frames(video, start, start + frames)):
        cv2.imwrite(str(folder / f"frame_{i + 1:04d}.png"), image)
    return folder / "frame_0001.png"


def mistracking(points: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """(n,) per joint, the share of frames 1.. lost or off by more than 5 % of body height."""
    height = np.nanmedian(plausibility.body_height_px(reference))
    err = np.linalg.norm(points - reference, axis=-1)[1:]
    seen = np.isfinite(reference).all(axis=-1)[1:]
    bad = ~np.isfinite(err) | (err > MISTRACK * height)
    return (bad & seen).sum(axis=0) / np.maximum(seen.sum(axis=0), 1)


def prior_tracks(first: Path, reference: Tracks, kb, config) -> Tracks:
    """The pose-prior tracker from the detector's F5 on the first frame."""
    from core.tracking.frames import read_frames
    from core.tracking.tracker import track_frames

    f5 = reference.select(F5)
    result = track_frames(read_frames(first), f5.points[0], F5, kb, config)
    return result.tracks(F5, reference.fps, reference.image_size)


def blender_tracks(first: Path, reference: Tracks) -> Tracks:
    """Blender's tracker (Track Joint Markers) from the detector's F5 on the first frame."""
    import bpy

    from benchmarks.addon import install

    install()
    import pose_from_video
    from pose_from_video.demo_render import load_movie_clip
    from pose_from_video.video import bridge

    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    pose_from_video.register()
    clip = load_movie_clip(SimpleNamespace(first_frame=first, fps=reference.fps))
    bridge.add_joint_tracks(clip, F5, 0, reference.select(F5).points[0])
    bpy.context.scene.frame_set(1)
    bpy.ops.pose_from_video.track(backwards=False, method="BLENDER")
    return bridge.tracks_from_clip(clip, F5, fps=reference.fps)


def learned_tracks(video: Path, start: int, reference: Tracks) -> Tracks:
    """The shipped 2D detector's 14 joints on each frame of the reference's span, with their
    relative confidences (``core.detect.joints``) as the weights."""
    from core.detect.joints import detect_canonical
    from core.tracking.frames import read_frames

    names = reference.joint_names
    points = np.full((reference.n_frames, len(names), 2), np.nan)
    weights = np.zeros((reference.n_frames, len(names)))
    for t, image in enumerate(read_frames(video, start, start + reference.n_frames)):
        found = detect_canonical(image)
        order = [found.joint_names.index(n) for n in names]
        points[t], weights[t] = found.positions[order], found.relative[order]
    return Tracks(points, names, reference.fps, reference.image_size, weights=weights)


def row(name: str, tracks: Tracks, reference: Tracks, kb, config) -> dict:
    """Solve ``tracks`` and measure it against the detector's F14 ``reference``."""
    t0 = time.perf_counter()
    result = solve_motion(kb, tracks, config)
    seconds = time.perf_counter() - t0
    names = reference.joint_names
    proj = plausibility.projected_points(result, names, reference.image_size)
    agree = plausibility.agreement(proj, reference.points)
    tracked = [n in tracks.joint_names for n in names]
    out = {"row": name, "tracked": list(tracks.joint_names), "solve_s": round(seconds, 1)}
    if name.split()[0] in ("prior", "blender", "learned"):
        ref = reference.select(tracks.joint_names).points
        miss = mistracking(tracks.points, ref)
        out["mistracking_pct"] = dict(
            zip(tracks.joint_names, np.round(100 * miss, 1).tolist(), strict=True)
        )
        out["mistracking_all_pct"] = round(100 * float(miss.mean()), 1)
    out["untracked_within_5pct"] = round(
        100 * float(np.nanmean(agree[~np.array(tracked)])) if not all(tracked) else np.nan, 1
    )
    out["tracked_within_5pct"] = round(100 * float(np.nanmean(agree[np.array(tracked)])), 1)
    out["per_joint_within_5pct"] = dict(zip(names, np.round(100 * agree, 1).tolist(), strict=True))
    out |= plausibility.summary(result)
    return out


def table(rows: list[dict]) -> str:
    cols = [
        ("row", "row"),
        ("mistracking_all_pct", "mistracking %"),
        ("tracked_within_5pct", "tracked joints within 5 % (projection) %"),
        ("untracked_within_5pct", "untracked joints within 5 % %"),
        ("heading_step_max_deg", "heading step max deg"),
        ("heading_step_p95_deg", "p95 deg"),
        ("heading_steps_over_15deg", "steps > 15 deg"),
        ("heading_range_deg", "heading range deg"),
        ("trunk_tilt_median_deg", "trunk tilt median deg"),
        ("trunk_tilt_max_deg", "max deg"),
        ("jitter_mm", "jitter mm/frame^2"),
        ("foot_skate_cm_s", "foot skate cm/s"),
        ("bone_length_cv_max_pct", "bone length CV max %"),
        ("solve_s", "solve s"),
    ]
    lines = ["| " + " | ".join(c[1] for c in cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        lines.append("| " + " | ".join(str(r.get(k, "")) for k, _ in cols) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kb", required=True, help="human knowledge base with F5 and F14")
    ap.add_argument(
        "--reference", type=Path, required=True, help="the detector's track file of the clip"
    )
    ap.add_argument("--video", type=Path, default=VIDEO)
    ap.add_argument("--start", type=int, default=160, help="first frame of the source")
    ap.add_argument("--frames", type=int, default=150)
    ap.add_argument("--config", default="pfv")
    ap.add_argument(
        "--rows",
        nargs="+",
        choices=("detector", "prior", "blender", "learned"),
        default=["detector", "prior", "blender"],
        help="which rows (blender: Blender's tracker through bpy; learned: the shipped 2D "
        "detector on every frame, not run by default)",
    )
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    kb = load_knowledge_base(args.kb)
    config = load_solver_config(args.config)
    reference = reference_tracks(args.reference, args.start, args.frames)
    print(
        f"{args.video.name} frames {args.start}-{args.start + reference.n_frames - 1}, "
        f"{reference.image_size[0]}x{reference.image_size[1]} at {reference.fps:.3f} fps; "
        f"knowledge base {args.kb}: {kb.n_poses} poses x {kb.n_cameras} cameras; "
        f"body height {np.nanmedian(plausibility.body_height_px(reference.points)):.0f} px"
    )
    rows: list[dict] = []

    def add(name: str, tracks: Tracks) -> None:
        rows.append(row(name, tracks, reference, kb, config))
        print(json.dumps(rows[-1]), flush=True)  # each row as soon as it is measured
        if args.json:
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.write_text(json.dumps(rows, indent=1))

    if "detector" in args.rows:
        add("detector F14", reference)
        add("detector F5", reference.select(F5))
    if "learned" in args.rows:
        t0 = time.perf_counter()
        learned = learned_tracks(args.video, args.start, reference)
        print(f"learned detector: {time.perf_counter() - t0:.1f} s", flush=True)
        add("learned F14", learned)
        add("learned F5", learned.select(F5))
    if {"prior", "blender"} & set(args.rows):
        with tempfile.TemporaryDirectory(prefix="pfv_real_") as tmp:
            first = extract_frames(args.video, args.start, reference.n_frames, Path(tmp))
            if "prior" in args.rows:
                t0 = time.perf_counter()
                prior = prior_tracks(first, reference, kb, config)
                print(f"prior tracker: {time.perf_counter() - t0:.1f} s", flush=True)
                add("prior F5", prior)
            if "blender" in args.rows:
                add("blender F5", blender_tracks(first, reference))
    print(table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
