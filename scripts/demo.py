"""The main job on a default input, end to end in Blender (the bpy module)::

    .venv/bin/python scripts/demo.py [--frames 60] [--out out/demo]     (bash scripts/demo.sh)

1. A knowledge base from a modest library (``../shared/data/deepmimic`` and
   ``../shared/data/cmu_bvh/daz``) with the CMU walk 02_01 held out — every conversion of it —
   built once with ``python -m core kb build --exclude cmu_02_01`` and cached in ``out/``.
2. A short video rendered with Workbench of a stick figure walking 02_01, its head, wrists and
   ankles coloured spheres (``pose_from_video/demo_render.py``).
3. The five markers placed from the ground truth on the first frame only, written as a
   ``pose_from_video.markers/1`` file, and the batch command run on it
   (``pose_from_video/cli.py reconstruct --markers``): Blender's tracker follows the markers
   through the video, the solver reconstructs the motion, a .blend and a BVH are written.
4. The .blend is opened again and checked against the ground truth: tracking error in pixels
   per joint (median and max) and 3D error in centimetres (seed eq. 4.13: mean joint distance
   relative to the root, on normalised poses, the truth re-posed on the knowledge base's
   skeleton as in ``core.evaluation.video``). One frame with the projected skeleton drawn over it is
   saved as PNG. Figures go to stdout and ``summary.json``.

The data folder is ``$POSE_FROM_VIDEO_MOCAP``, else ``../shared/data`` beside the checkout.
"""

import argparse
import importlib.util
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def _install_standalone() -> None:
    """Make the checkout's add-on importable (``pose_from_video/_standalone.py``)."""
    path = ROOT / "pose_from_video" / "_standalone.py"
    spec = importlib.util.spec_from_file_location("_pose_from_video_standalone", path)
    standalone = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(standalone)
    standalone.install()


_install_standalone()

DEMO_CLIP = "cmu_02_01"  # the clip id of every conversion of CMU 02_01
LIBRARY = ("deepmimic", "cmu_bvh/daz")
SKELETON_BGR = (20, 140, 255)  # orange: the reconstruction, projected
TRACK_BGR = (255, 255, 0)  # cyan: Blender's tracks
TRUTH_BGR = (255, 255, 255)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default=str(ROOT / "out" / "demo"), help="output folder")
    p.add_argument(
        "--kb", default=str(ROOT / "out" / "kb_demo_video"), help="knowledge base (built if absent)"
    )
    p.add_argument("--frames", type=int, default=60, help="frames to render")
    p.add_argument("--first-frame", type=int, default=10, help="first MoCap frame rendered")
    p.add_argument("--size", type=int, nargs=2, default=[480, 360], help="video width height")
    p.add_argument("--azimuth", type=float, default=60.0, help="camera, from the walk direction")
    p.add_argument("--elevation", type=float, default=10.0, help="camera above the horizon")
    p.add_argument("--no-body", action="store_true", help="spheres only, no stick figure")
    p.add_argument("--preset", default="pfv", help="solver preset")
    p.add_argument("--k", type=int, default=None, help="poses retrieved per frame")
    p.add_argument("--overlay-frame", type=int, default=None, help="0-based (default: middle)")
    return p.parse_args(argv)


def say(message: str) -> None:
    print(f"demo: {message}", file=sys.stderr, flush=True)


def ensure_kb(kb: Path, data: Path) -> None:
    """Build the demo's knowledge base with the core command line unless it is cached."""
    if (kb / "meta.json").is_file():
        say(f"knowledge base cached in {kb}")
        return
    library = [str(data / part) for part in LIBRARY]
    missing = [p for p in library if not Path(p).is_dir()]
    if missing:
        raise SystemExit(
            f"error: expected the MoCap folders {missing} (set $POSE_FROM_VIDEO_MOCAP)"
        )
    say(f"building the knowledge base from {', '.join(LIBRARY)} without {DEMO_CLIP} ...")
    command = [sys.executable, "-m", "core", "kb", "build", "--mocap", *library]
    command += ["--exclude", DEMO_CLIP, "--out", str(kb)]
    log = kb.with_suffix(".json")
    with open(log, "w") as f:
        subprocess.run(command, cwd=ROOT, check=True, stdout=f)


def tracking_errors(tracks, video) -> np.ndarray:
    """(n_frames, n_joints) pixel distances of the tracks to the truth, NaN where lost."""
    cols = [video.joint_names.index(n) for n in tracks.joint_names]
    return np.linalg.norm(tracks.points - video.points[:, cols], axis=-1)


def error_3d(kb_path: Path, video, result, bvh: Path) -> dict:
    """Eq. 4.13 against the ground truth, on normalised poses (as ``core.evaluation.video``)."""
    from core.evaluation.metrics import per_frame_joint_error_cm, per_joint_error_cm
    from core.evaluation.video import check_held_out, normalised_truth
    from core.ingest.mocap import load_clip
    from core.knowledge.knowledge_base import load_knowledge_base

    kb = load_knowledge_base(kb_path)
    clip = load_clip(bvh, fps=kb.settings.fps)
    check_held_out(kb, [clip])
    truth = normalised_truth(kb, clip)[video.mocap_frames]
    per_frame = per_frame_joint_error_cm(result.normalised, truth)
    per_joint = per_joint_error_cm(result.normalised, truth)
    return {
        "mean_cm": float(per_frame.mean()),
        "median_frame_cm": float(np.median(per_frame)),
        "max_frame_cm": float(per_frame.max()),
        "per_joint_cm": {
            n: round(float(e), 2) for n, e in zip(kb.joint_names, per_joint, strict=True)
        },
    }


def save_overlay(path: Path, video, frame: int, obj, tracks) -> None:
    """The frame with the reconstruction's projected skeleton (orange), the tracked markers
    (cyan circles) and the true marker centres (white dots)."""
    import cv2

    from pose_from_video import overlay
    from pose_from_video.video import result_link

    image = cv2.imread(str(video.frame_path(frame)))
    scale = 2  # drawn at twice the size, so thin lines stay readable
    image = cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
    found = result_link.projection_at(obj, frame)
    if found is None:
        raise SystemExit(f"error: the result stores no projection for frame {frame}")
    for a, b in overlay.skeleton_segments(*found):
        pa, pb = (tuple(int(round(v * scale)) for v in p) for p in (a, b))
        cv2.line(image, pa, pb, SKELETON_BGR, 2, cv2.LINE_AA)
    ring = int(round(scale * video.marker_radius_px)) + 5  # just outside the sphere
    for x, y in tracks.points[frame]:
        if np.isfinite(x):
            centre = (int(round(x * scale)), int(round(y * scale)))
            cv2.circle(image, centre, ring, TRACK_BGR, 2, cv2.LINE_AA)
    for x, y in video.points[frame]:
        cv2.circle(image, (int(round(x * scale)), int(round(y * scale))), 2, TRUTH_BGR, -1)
    text = f"frame {frame + 1}: reconstruction (orange), tracks (cyan), truth (white)"
    cv2.putText(image, text, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (230, 230, 230), 1)
    cv2.imwrite(str(path), image)


def render(args: argparse.Namespace, out: Path):
    """The demo video (a RenderedVideo) and its first-frame markers file."""
    from core.formats.markers import Markers, write_markers
    from pose_from_video import cli, demo_render

    say(f"rendering {args.frames} frames of {demo_render.DEFAULT_BVH.name} with Workbench ...")
    with cli.stdout_to_stderr():  # Blender prints a line per saved frame
        settings = demo_render.RenderSettings(
            n_frames=args.frames,
            size=tuple(args.size),
            first_frame=args.first_frame,
            azimuth_deg=args.azimuth,
            elevation_deg=args.elevation,
            body=not args.no_body,
        )
        video = demo_render.render_figure_video(out / "frames", settings)
    # Markers from the truth on the first frame only; the tracker's pattern a little larger
    # than the largest sphere, so it holds the sphere's outline (a uniform patch cannot be
    # tracked).
    pattern = max(15, int(np.ceil(2.7 * video.marker_radius_px)) | 1)
    markers = Markers(
        0,
        video.joint_names,
        video.points[0],
        video.image_size,
        pattern_size=pattern,
        channels=demo_render.TRACKING_CHANNELS,
    )
    write_markers(out / "markers.json", markers)
    return video


def reconstruct(args: argparse.Namespace, video, kb_path: Path, out: Path) -> int:
    """The batch command on the video and its markers; its exit code."""
    from pose_from_video import cli

    command = ["reconstruct", "--clip", str(video.first_frame)]
    command += ["--markers", str(out / "markers.json"), "--kb", str(kb_path)]
    command += ["--out", str(out / "result.blend"), "--bvh", str(out / "result.bvh")]
    command += ["--fps", str(video.fps), "--preset", args.preset]
    if args.k:
        command += ["--k", str(args.k)]
    say("pose_from_video/cli.py " + " ".join(command))
    with cli.stdout_to_stderr():
        return cli.main(command)


def measure(args: argparse.Namespace, video, kb_path: Path, out: Path) -> dict:
    """Open the saved .blend (the file, not the session) and measure it against the truth;
    save the overlay PNG. The summary's figures and files."""
    import bpy

    from pose_from_video import armature, cli, demo_render
    from pose_from_video.video import bridge

    with cli.stdout_to_stderr():
        bpy.ops.wm.open_mainfile(filepath=str(out / "result.blend"))
    clip = bpy.data.movieclips[0]
    obj = next(o for o in bpy.data.objects if armature.is_result_armature(o))
    tracks = bridge.tracks_from_clip(clip, video.joint_names, fps=video.fps)
    errors = tracking_errors(tracks, video)
    result = armature.result_from_armature(obj)
    frame = video.n_frames // 2 if args.overlay_frame is None else args.overlay_frame
    overlay_png = out / f"overlay_{frame + 1:04d}.png"
    save_overlay(overlay_png, video, frame, obj, tracks)
    finite = np.isfinite(errors)
    first = int(video.mocap_frames[0])
    return {
        "clip": f"{demo_render.DEFAULT_BVH} frames {first}..{first + video.n_frames - 1}",
        "video": {"frames": video.n_frames, "size": list(video.image_size), "fps": video.fps},
        "tracking": {
            name: {
                "median_px": round(float(np.nanmedian(errors[:, j])), 3),
                "max_px": round(float(np.nanmax(errors[:, j])), 3),
                "frames_lost": int((~finite[:, j]).sum()),
            }
            for j, name in enumerate(tracks.joint_names)
        },
        "tracking_within_2px": round(float(np.mean(np.where(finite, errors, np.inf) < 2.0)), 4),
        "error_3d": error_3d(kb_path, video, result, demo_render.DEFAULT_BVH),
        "mean_residual_px": round(armature.result_summary(obj)["mean_residual_px"], 3),
        "files": {
            "blend": str(out / "result.blend"),
            "bvh": str(out / "result.bvh"),
            "overlay": str(overlay_png),
            "markers": str(out / "markers.json"),
        },
    }


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    t0 = time.perf_counter()
    out, kb_path = Path(args.out).resolve(), Path(args.kb).resolve()
    out.mkdir(parents=True, exist_ok=True)
    # A Blender user folder of the demo's own: nothing is written to the user's config.
    os.environ.setdefault("BLENDER_USER_RESOURCES", str(out / "blender_user"))
    from pose_from_video.paths import shared_data_dir

    ensure_kb(kb_path, shared_data_dir())
    t_kb = time.perf_counter()
    video = render(args, out)
    t_render = time.perf_counter()
    code = reconstruct(args, video, kb_path, out)
    if code != 0:
        return code
    t_solve = time.perf_counter()
    summary = measure(args, video, kb_path, out)
    summary["seconds"] = {
        "knowledge_base": round(t_kb - t0, 1),
        "render": round(t_render - t_kb, 1),
        "track_and_solve": round(t_solve - t_render, 1),
        "total": round(time.perf_counter() - t0, 1),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    print_summary(summary)
    return 0


def print_summary(s: dict) -> None:
    print(
        f"\nDemo: {s['clip']} ({s['video']['frames']} frames, {s['video']['size'][0]} x "
        f"{s['video']['size'][1]}), held out of the knowledge base"
    )
    print("Tracking error vs ground truth (px):")
    for name, t in s["tracking"].items():
        lost = f", lost on {t['frames_lost']} frames" if t["frames_lost"] else ""
        print(f"  {name:12s} median {t['median_px']:6.2f}  max {t['max_px']:6.2f}{lost}")
    print(f"  {s['tracking_within_2px']:.0%} of marker-frames within 2 px")
    e = s["error_3d"]
    print(
        f"3D error (eq. 4.13, root-relative, normalised poses): mean {e['mean_cm']:.1f} cm "
        f"(per frame median {e['median_frame_cm']:.1f}, max {e['max_frame_cm']:.1f})"
    )
    print(f"Reprojection residual: {s['mean_residual_px']:.2f} px")
    sec = s["seconds"]
    print(
        f"Run time: {sec['total']:.0f} s (knowledge base {sec['knowledge_base']:.0f}, render "
        f"{sec['render']:.0f}, track + solve + save {sec['track_and_solve']:.0f})"
    )
    for what, path in s["files"].items():
        print(f"  {what:8s} {path}")


if __name__ == "__main__":
    sys.exit(main())
