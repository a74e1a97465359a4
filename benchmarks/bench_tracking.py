"""2D tracking on the realistic render: Blender's tracker and the pose-prior tracker side by side.

    .venv/bin/python benchmarks/bench_tracking.py                       # all clips, both trackers
    .venv/bin/python benchmarks/bench_tracking.py --clips walk --trackers prior
    .venv/bin/python benchmarks/bench_tracking.py --out out/bench_tracking --png benchmarks/x.png
    .venv/bin/python benchmarks/bench_tracking.py --set validation --trackers prior --no-solve

Each held-out clip (CMU subject 02 and 13, absent from the knowledge base: DeepMimic plus the
CMU DeepMimic retargets without subjects 02 and 13) is rendered once in ``demo_render``'s
``realistic`` style (capsule mannequin, skin head and hands, blue clothes, no markers,
perspective camera 4.5 m away, Workbench motion blur, checkered floor; cached under ``--out``).
Both trackers start from the true F5 pixels of the first frame. Per clip and tracker:

- mistracking %: marker-frames (frames after the first) that are lost or farther than 5 % of the
  body height from the truth, per joint and overall;
- the 3D error (cm, eq. 4.13 after turning each pose about Z onto the truth, as
  ``metrics.heading_aligned_joint_error_cm``) of the solve (preset pfv) from the tracks, beside
  the solve from the exact 2D of the same frames; their ratio is the goal's (<= 1.2).

``--set validation`` runs five other held-out clips of the same subjects (``VALIDATION``: four
other clips in other views, and one other walk seen from the front, as the benchmark's front
walk): tracker settings are chosen on those, and the benchmark's four clips only report.
``--no-solve`` leaves out the two solves per clip and tracker (the 3D columns): the
mistracking alone, in a fraction of the time.

It prints a Markdown table and writes ``results.json`` under ``--out``, and an overlay PNG of the
pose-prior tracker's worst frame (truth, tracks, prior) to ``--png``.
"""

import argparse
import json
import math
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
F5 = ("head", "left_wrist", "right_wrist", "left_ankle", "right_ankle")
# name: (bvh, first MoCap frame at 30 fps, frames, azimuth from the walking direction, elevation)
CLIPS = {
    "walk": ("cmu_bvh/daz/02_01.bvh", 0, 60, 120.0, 8.0),
    "run": ("cmu_bvh/daz/02_03.bvh", 0, 40, 120.0, 8.0),
    "jump": ("cmu_bvh/daz/13_11.bvh", 20, 60, 120.0, 8.0),
    "walk front": ("cmu_bvh/daz/02_01.bvh", 0, 60, 170.0, 8.0),
}
# held out as well, for choosing settings: other clips of subjects 02 and 13, other views
VALIDATION = {
    "val 02_02": ("cmu_bvh/daz/02_02.bvh", 0, 60, 60.0, 8.0),
    "val 13_13": ("cmu_bvh/daz/13_13.bvh", 0, 60, 200.0, 8.0),
    "val 02_04": ("cmu_bvh/daz/02_04.bvh", 0, 60, 100.0, 8.0),
    "val 13_32": ("cmu_bvh/daz/13_32.bvh", 0, 60, 30.0, 8.0),
    # a walk seen from the front, as the benchmark's "walk front" (added in stop 18)
    "val 02_02 front": ("cmu_bvh/daz/02_02.bvh", 0, 60, 190.0, 8.0),
    # views from the front and from behind of a walk, a jump and a balance (added in stop 19:
    # no validation clip but one was frontal, where which foot is which is decided otherwise)
    "val 02_02 back": ("cmu_bvh/daz/02_02.bvh", 0, 60, 350.0, 8.0),
    "val 02_04 front": ("cmu_bvh/daz/02_04.bvh", 0, 60, 180.0, 8.0),
    "val 13_40 front": ("cmu_bvh/daz/13_40.bvh", 0, 60, 165.0, 8.0),
}
SETS = {"benchmark": list(CLIPS), "validation": list(VALIDATION)}
ALL_CLIPS = {**CLIPS, **VALIDATION}
LIBRARY = (DATA / "deepmimic", DATA / "cmu_deepmimic")
HELD_OUT = ("02_*", "13_*")
SIZE = (480, 360)
MISTRACK = 0.05  # of the body height


def render(name: str, out: Path):
    """The clip's realistic render, cached in out/<name>/ (frames + truth.npz)."""
    from pose_from_video.demo_render import RenderedVideo, RenderSettings, render_figure_video

    bvh, first, n, az, el = ALL_CLIPS[name]
    folder = out / name.replace(" ", "_")
    truth = folder / "truth.npz"
    if truth.is_file():
        z = np.load(truth)
        return RenderedVideo(
            frames_dir=folder,
            first_frame=folder / "frame_0001.png",
            joint_names=F5,
            points=z["points"],
            image_size=SIZE,
            fps=30.0,
            pixels_per_metre=float(z["ppm"]),
            skeleton_points=z["skeleton_points"],
            skeleton_positions=z["skeleton_positions"],
            style="realistic",
        )
    settings = RenderSettings(
        n_frames=n,
        size=SIZE,
        bvh=DATA / bvh,
        first_frame=first,
        azimuth_deg=az,
        elevation_deg=el,
        style="realistic",
    )
    video = render_figure_video(folder, settings)
    np.savez(
        truth,
        points=video.points,
        ppm=video.pixels_per_metre,
        skeleton_points=video.skeleton_points,
        skeleton_positions=video.skeleton_positions,
    )
    return video


def body_height_px(video) -> np.ndarray:
    """(F,) the figure's height in pixels per frame: its standing height (head joint to the
    lower ankle, plus the skull above the head joint) times the frame's image scale (the 2D
    over the 3D spread of its joints)."""
    from core.body.canonical import CANONICAL_JOINTS as J

    pos, pts = video.skeleton_positions, video.skeleton_points
    height_m = np.median(pos[:, J.index("head"), 2] - pos[:, [13, 17], 2].min(axis=1)) + 0.2
    c3 = pos - pos.mean(axis=1, keepdims=True)
    c2 = pts - pts.mean(axis=1, keepdims=True)
    # the 3D spread seen in the image: drop the depth axis (the largest residual direction)
    scale = np.sqrt(np.sum(c2**2, axis=(1, 2)) / np.maximum(_image_spread(c3, c2), 1e-9))
    return height_m * scale


def _image_spread(c3: np.ndarray, c2: np.ndarray) -> np.ndarray:
    """Per frame, the sum of squares of the 3D points projected onto the plane that best maps
    onto the 2D points (least squares)."""
    out = np.empty(len(c3))
    for t in range(len(c3)):
        m, *_ = np.linalg.lstsq(c3[t], c2[t], rcond=None)  # (3, 2)
        q, _ = np.linalg.qr(m)
        out[t] = np.sum((c3[t] @ q) ** 2)
    return out


def mistracking(tracks_px: np.ndarray, video) -> np.ndarray:
    """(n,) per joint, the share of frames 1.. lost or off by more than 5 % of body height."""
    err = np.linalg.norm(tracks_px - video.points, axis=-1)[1:]
    bad = ~np.isfinite(err) | (err > MISTRACK * body_height_px(video)[1:, None])
    return bad.mean(axis=0)


def blender_tracks(video, registered: list):
    """Blender's tracker (the add-on's Track Joint Markers) from the true first-frame pixels."""
    import bpy

    import pose_from_video
    from pose_from_video.demo_render import load_movie_clip
    from pose_from_video.video import bridge

    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    if not registered:
        pose_from_video.register()
        registered.append(True)
    clip = load_movie_clip(video)
    bridge.add_joint_tracks(clip, F5, 0, video.points[0])
    bpy.context.scene.frame_set(1)
    bpy.ops.pose_from_video.track(backwards=False, method="BLENDER")
    return bridge.tracks_from_clip(clip, F5, fps=video.fps)


def prior_tracks(video, kb, config):
    from core.tracking.frames import read_frames
    from core.tracking.tracker import track_frames

    result = track_frames(read_frames(video.first_frame), video.points[0], F5, kb, config)
    return result.tracks(F5, video.fps, video.image_size), result


def solve_error_cm(kb, tracks, video, config) -> float:
    from core.evaluation.metrics import heading_aligned_joint_error_cm
    from core.solve.video import solve_motion

    result = solve_motion(kb, tracks, config)
    return float(heading_aligned_joint_error_cm(result.positions, video.skeleton_positions).mean())


def overlay_png(video, result, path: Path) -> int:
    """The pose-prior tracker's worst frame (largest mean error, lost counted as the body
    height) with truth (green), tracks (red) and prior (blue); returns the frame."""
    import cv2

    h = body_height_px(video)
    err = np.linalg.norm(result.points - video.points, axis=-1)
    err = np.where(np.isfinite(err), err, h[:, None])
    t = int(np.argmax(err.mean(axis=1)))
    image = cv2.imread(str(video.frames_dir / f"frame_{t + 1:04d}.png"))
    for pts, colour in ((video.points[t], (0, 200, 0)), (result.prior[t], (255, 80, 0))):
        for p in pts:
            if np.all(np.isfinite(p)):
                cv2.circle(image, (int(p[0]), int(p[1])), 6, colour, 1, cv2.LINE_AA)
    for p in result.points[t]:
        if np.all(np.isfinite(p)):
            cv2.drawMarker(image, (int(p[0]), int(p[1])), (0, 0, 255), cv2.MARKER_CROSS, 10, 2)
    cv2.putText(image, f"frame {t}", (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 1)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), image)
    return t


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--set", choices=list(SETS), default="benchmark", help="the default clips")
    p.add_argument("--clips", nargs="+", choices=list(ALL_CLIPS))
    p.add_argument("--no-solve", action="store_true", help="mistracking only, no 3D columns")
    p.add_argument("--trackers", nargs="+", default=["blender", "prior"])
    p.add_argument("--out", default=str(ROOT / "out" / "bench_tracking"))
    p.add_argument("--png", default=str(ROOT / "benchmarks" / "tracking_worst_frame.png"))
    p.add_argument("--preset", default="pfv")
    args = p.parse_args(argv)
    args.clips = args.clips or SETS[args.set]
    install_addon()
    from core.knowledge.knowledge_base import KBSettings, load_or_build
    from core.solve.config import load_solver_config

    out = Path(args.out)
    kb, _, _ = load_or_build(LIBRARY, out / "kb", KBSettings(exclude=HELD_OUT))
    config = load_solver_config(args.preset)
    rows, registered, worst = [], [], None
    for name in args.clips:
        video = render(name, out)
        exact = _exact_tracks(video)
        row = {"clip": name, "frames": int(video.n_frames)}
        row["exact_cm"] = math.nan if args.no_solve else solve_error_cm(kb, exact, video, config)
        for tracker in args.trackers:
            t0 = time.perf_counter()
            if tracker == "blender":
                tracks, result = blender_tracks(video, registered), None
            else:
                tracks, result = prior_tracks(video, kb, config)
            seconds = time.perf_counter() - t0
            bad = mistracking(tracks.points, video)
            cm = math.nan if args.no_solve else solve_error_cm(kb, tracks, video, config)
            row[tracker] = {
                "mistracking_pct": {j: float(100 * b) for j, b in zip(F5, bad, strict=True)},
                "mistracking_all_pct": float(100 * bad.mean()),
                "lost_pct": float(100 * np.isnan(tracks.points[1:, :, 0]).mean()),
                "error_cm": cm,
                "ratio": cm / row["exact_cm"],
                "seconds": seconds,
            }
            if result is not None and (worst is None or bad.mean() > worst[0]):
                worst = (bad.mean(), video, result)
            print(name, tracker, json.dumps(row[tracker]), flush=True)
        rows.append(row)
    if worst is not None:
        frame = overlay_png(worst[1], worst[2], Path(args.png))
        print(f"worst frame {frame} of {worst[1].frames_dir.name} -> {args.png}")
    (out / "results.json").write_text(json.dumps(rows, indent=1))
    print(table(rows, args.trackers))
    return 0


def _exact_tracks(video):
    from core.formats.tracks import Tracks

    return Tracks(video.points, F5, video.fps, video.image_size)


def table(rows, trackers) -> str:
    """The Markdown table of the rows, and per tracker the mean over the clips ("–": not
    solved)."""
    head = "| clip | tracker | " + " | ".join(F5) + " | all | lost | 3D cm | exact 2D cm | ratio |"
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    means = {tr: [] for tr in trackers}
    for r in rows:
        for tr in trackers:
            m = r[tr]
            per = [m["mistracking_pct"][j] for j in F5]
            values = [*per, m["mistracking_all_pct"], m["lost_pct"], m["error_cm"]]
            values += [r["exact_cm"], m["ratio"]]
            means[tr].append(values)
            lines.append(f"| {r['clip']} | {tr} | " + _cells(values) + " |")
    if len(rows) > 1:
        for tr in trackers:
            lines.append(f"| mean | {tr} | " + _cells(np.mean(means[tr], axis=0)) + " |")
    return "\n".join(lines)


def _cells(values) -> str:
    """Per-joint percentages to 0 places, the rest to 1 or 2; "–" for NaN."""
    fmt = ["{:.0f}"] * len(F5) + ["{:.1f}", "{:.1f}", "{:.2f}", "{:.2f}", "{:.2f}"]
    return " | ".join(
        "–" if not np.isfinite(v) else f.format(v) for f, v in zip(fmt, values, strict=True)
    )


if __name__ == "__main__":
    sys.exit(main())
