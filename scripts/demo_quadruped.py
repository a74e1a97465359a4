"""The quadruped demo (seed ch. 8), end to end in Blender (the bpy module)::

    .venv/bin/python scripts/demo_quadruped.py [--frames 40] [--out out/demo_quadruped]
    bash scripts/demo.sh --quadruped                       (the same)

1. A dog knowledge base from the MANN dog BVH clips (``../shared/data/quadruped/mann_dog_bvh``)
   without the demo's clip (held out by clip id), built once and cached in ``out/``
   (``core.quadruped.knowledge_base.load_or_build``; camera grid azimuth 0-10-350 x elevation
   0-10-40).
2. A Workbench video of a quadruped mannequin walking that clip: a capsule between the markers
   of every bone of the dog marker set, the head and the four paws coloured spheres
   (``pose_from_video/demo_quadruped.py``), seen by a fixed orthographic camera 20 degrees off
   the dog's right side, 10 degrees above the horizon.
3. In a Movie Clip of those frames, the head and paw markers placed from the truth on the
   first frame only (``video.bridge.add_joint_tracks`` with the dog marker set), then the add-on's
   operators: *Track Joint Markers* (Blender's tracker) and *Reconstruct Motion* with the
   knowledge-base folder set on the scene (its species, dog, taken from its meta) - a new
   marker armature with a baked action.
4. The marker armature retargeted onto Rigify's wolf metarig (built headless).
5. Figures against the truth: the tracking error in pixels per marker (median, max), the 3D
   error in centimetres (the seed's mean per-marker distance on normalised poses, eq. 4.13, all
   17 markers) and, from the same tracks, the naive baseline's (per frame the mean of the K
   nearest knowledge-base poses). PNGs: ``overlay_<frame>.png`` (a frame with the
   reconstruction's projected markers joined by the marker set's bones, the tracks and the
   truth) and ``rig_<frame>.png`` (the wolf and the marker armature at that frame). Figures to
   stdout and ``summary.json``; the scene in ``result.blend``.

The data folder is ``$POSE_FROM_VIDEO_MOCAP``, else ``../shared/data`` beside the checkout.
"""

import argparse
import importlib.util
import json
import os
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

DEMO_CLIP = "D1_007_KAN01_001"  # dog_walk00, a held-out test clip of benchmarks/QUADRUPED_RESULTS
SKELETON_BGR = (20, 140, 255)  # orange: the reconstruction, projected
TRACK_BGR = (255, 255, 0)  # cyan: Blender's tracks
TRUTH_BGR = (255, 255, 255)
WOLF_RGB = (0.75, 0.45, 0.15)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default=str(ROOT / "out" / "demo_quadruped"), help="output folder")
    p.add_argument(
        "--kb", default=str(ROOT / "out" / "kb_demo_dog"), help="knowledge base (built if absent)"
    )
    p.add_argument("--clip", default=DEMO_CLIP, help="the MANN clip to render (held out)")
    p.add_argument("--frames", type=int, default=40, help="frames to render")
    p.add_argument("--first-frame", type=int, default=60, help="first clip frame (30 fps)")
    p.add_argument("--size", type=int, nargs=2, default=[640, 360], help="video width height")
    p.add_argument("--azimuth", type=float, default=20.0, help="camera, from the right side")
    p.add_argument("--elevation", type=float, default=10.0, help="camera above the horizon")
    p.add_argument("--overlay-frame", type=int, default=None, help="0-based (default: middle)")
    return p.parse_args(argv)


def say(message: str) -> None:
    print(f"demo: {message}", file=sys.stderr, flush=True)


def ensure_kb(folder: Path, library: Path, clip_id: str):
    """The demo's dog knowledge base without ``clip_id``: loaded from ``folder`` if cached."""
    from core.quadruped.knowledge_base import QuadrupedKBSettings, load_or_build

    if not library.is_dir():
        raise SystemExit(
            f"error: expected the MANN dog folder {library} (set $POSE_FROM_VIDEO_MOCAP)"
        )
    settings = QuadrupedKBSettings(az_step=10.0, el_step=10.0, el_max=40.0, exclude=(clip_id,))
    kb, built = load_or_build([library], folder, settings)
    say(f"knowledge base {'built' if built else 'cached'} in {folder}: {kb.n_poses} poses")
    return kb


def render(args: argparse.Namespace, out: Path, library: Path):
    from pose_from_video import cli, demo_quadruped

    say(f"rendering {args.frames} frames of {args.clip} with Workbench ...")
    settings = demo_quadruped.QuadrupedRenderSettings(
        n_frames=args.frames,
        size=tuple(args.size),
        clip=library / f"{args.clip}.bvh",
        first_frame=args.first_frame,
        azimuth_deg=args.azimuth,
        elevation_deg=args.elevation,
    )
    with cli.stdout_to_stderr():  # Blender prints a line per saved frame
        return demo_quadruped.render_quadruped_video(out / "frames", settings)


def error_3d(kb, video, obj, tracks) -> dict:
    """The seed's mean per-marker 3D error (cm) of the solve and of the naive baseline from the
    same tracks, both normalised as the truth (withers at the origin, heading removed)."""
    from core.quadruped.evaluation import check_held_out, per_frame_error_cm
    from core.quadruped.normalisation import normalise_poses
    from core.quadruped.readers import read_quadruped
    from core.quadruped.reconstruction import naive_baseline
    from pose_from_video.quadruped.armature import stored_marker_positions

    check_held_out(kb, [read_quadruped(video_clip_path(video))])
    ms = kb.marker_set
    truth = normalise_poses(video.positions, ms)[0]
    solved, _ = stored_marker_positions(obj)
    solve = per_frame_error_cm(normalise_poses(solved, ms)[0], truth)
    base = per_frame_error_cm(naive_baseline(kb, tracks.image_up(), tracks.joint_names), truth)
    return {
        "mean_cm": round(float(solve.mean()), 3),
        "max_frame_cm": round(float(solve.max()), 3),
        "baseline_mean_cm": round(float(base.mean()), 3),
        "better_than_baseline": round(float(1.0 - solve.mean() / base.mean()), 3),
    }


def video_clip_path(video) -> Path:
    from pose_from_video.paths import shared_data_dir

    return shared_data_dir() / "quadruped" / "mann_dog_bvh" / f"{video.clip_id}.bvh"


def save_overlay(path: Path, video, frame: int, obj, tracks) -> None:
    """The frame with the reconstruction's projected markers joined by the marker set's bones
    (orange), the tracked markers (cyan circles) and the true marker centres (white dots)."""
    import cv2

    from pose_from_video import overlay
    from pose_from_video.video import result_link

    image = cv2.imread(str(video.frame_path(frame)))
    found = result_link.projection_at(obj, frame)
    if found is None:
        raise SystemExit(f"error: the result stores no projection for frame {frame}")
    for a, b in overlay.skeleton_segments(*found):
        pa, pb = (tuple(int(round(v)) for v in p) for p in (a, b))
        cv2.line(image, pa, pb, SKELETON_BGR, 2, cv2.LINE_AA)
    ring = int(round(video.marker_radius_px)) + 4
    for x, y in tracks.points[frame]:
        if np.isfinite(x):
            cv2.circle(image, (int(round(x)), int(round(y))), ring, TRACK_BGR, 1, cv2.LINE_AA)
    for x, y in video.points[frame]:
        cv2.circle(image, (int(round(x)), int(round(y))), 2, TRUTH_BGR, -1)
    text = f"frame {frame + 1}: reconstruction (orange), tracks (cyan), truth (white)"
    cv2.putText(image, text, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (230, 230, 230), 1)
    cv2.imwrite(str(path), image)


def wolf_summary(wolf, bone_map, obj, retarget) -> dict:
    """The wolf's motion: its paws' travel against the reconstructed paws' (times the root
    scale the retarget fitted), and the paws' slide before and after foot locking."""
    from pose_from_video import demo_quadruped
    from pose_from_video.quadruped.armature import marker_set_of, stored_marker_positions

    solved, frames = stored_marker_positions(obj)
    ms = marker_set_of(obj)
    paths = demo_quadruped.paw_travel(wolf, bone_map, frames)
    out = {"preset": retarget["preset"], "root_scale": round(float(retarget["root_scale"]), 3)}
    for (leg, path), paw in zip(paths.items(), ms.paws, strict=True):
        source = solved[-1, ms.markers.index(paw), :2] - solved[0, ms.markers.index(paw), :2]
        before, after = retarget["skate_cm"][leg]
        out[leg] = {
            "bone": bone_map.legs[leg][-1][-1],
            "travel_m": round(float(np.linalg.norm(path[-1, :2] - path[0, :2])), 3),
            "markers_travel_x_scale_m": round(
                float(np.linalg.norm(source) * retarget["root_scale"]), 3
            ),
            "slide_cm": [round(float(before), 2), round(float(after), 2)],
        }
    return out


def tracking_summary(tracks, video) -> dict:
    errors = np.linalg.norm(tracks.points - video.points, axis=-1)
    finite = np.isfinite(errors)
    return {
        "per_marker": {
            name: {
                "median_px": round(float(np.nanmedian(errors[:, j])), 3),
                "max_px": round(float(np.nanmax(errors[:, j])), 3),
                "frames_lost": int((~finite[:, j]).sum()),
            }
            for j, name in enumerate(tracks.joint_names)
        },
        "median_px": round(float(np.nanmedian(errors)), 3),
        "within_2px": round(float(np.mean(np.where(finite, errors, np.inf) < 2.0)), 4),
    }


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    t0 = time.perf_counter()
    out, kb_folder = Path(args.out).resolve(), Path(args.kb).resolve()
    out.mkdir(parents=True, exist_ok=True)
    # A Blender user folder of the demo's own: nothing is written to the user's config.
    os.environ.setdefault("BLENDER_USER_RESOURCES", str(out / "blender_user"))
    import bpy

    import pose_from_video
    from pose_from_video import cli, demo_quadruped
    from pose_from_video.paths import shared_data_dir

    library = shared_data_dir() / "quadruped" / "mann_dog_bvh"
    kb = ensure_kb(kb_folder, library, args.clip)
    t_kb = time.perf_counter()
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    pose_from_video.register()
    video = render(args, out, library)
    t_render = time.perf_counter()
    with cli.stdout_to_stderr():
        clip, tracks, obj = demo_quadruped.track_and_reconstruct(video, kb_folder)
    t_solve = time.perf_counter()
    with cli.stdout_to_stderr():
        wolf, retarget, bone_map = demo_quadruped.retarget_onto_wolf(obj)
    t_retarget = time.perf_counter()
    frame = video.n_frames // 2 if args.overlay_frame is None else args.overlay_frame
    overlay_png = out / f"overlay_{frame + 1:04d}.png"
    save_overlay(overlay_png, video, frame, obj, tracks)
    rig_png = out / f"rig_{frame + 1:04d}.png"
    with cli.stdout_to_stderr():
        demo_quadruped.render_armature_png(rig_png, [(wolf, WOLF_RGB)], clip.frame_start + frame)
        bpy.ops.wm.save_as_mainfile(filepath=str(out / "result.blend"))
    summary = {
        "clip": f"{args.clip} frames {args.first_frame}..{args.first_frame + args.frames - 1}",
        "video": {"frames": video.n_frames, "size": list(video.image_size), "fps": video.fps},
        "knowledge_base": {"folder": str(kb_folder), "poses": int(kb.n_poses)},
        "tracking": tracking_summary(tracks, video),
        "error_3d": error_3d(kb, video, obj, tracks),
        "wolf": wolf_summary(wolf, bone_map, obj, retarget),
        "files": {
            "overlay": str(overlay_png),
            "rig": str(rig_png),
            "blend": str(out / "result.blend"),
        },
        "seconds": {
            "knowledge_base": round(t_kb - t0, 1),
            "render": round(t_render - t_kb, 1),
            "track_and_solve": round(t_solve - t_render, 1),
            "retarget": round(t_retarget - t_solve, 1),
            "total": round(time.perf_counter() - t0, 1),
        },
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    print_summary(summary)
    return 0


def print_summary(s: dict) -> None:
    print(
        f"\nQuadruped demo: {s['clip']} ({s['video']['frames']} frames, {s['video']['size'][0]} x "
        f"{s['video']['size'][1]}), held out of the knowledge base ({s['knowledge_base']['poses']} "
        "poses)"
    )
    print("Tracking error vs ground truth (px):")
    for name, t in s["tracking"]["per_marker"].items():
        lost = f", lost on {t['frames_lost']} frames" if t["frames_lost"] else ""
        print(f"  {name:16s} median {t['median_px']:6.2f}  max {t['max_px']:6.2f}{lost}")
    print(f"  {s['tracking']['within_2px']:.0%} of marker-frames within 2 px")
    e = s["error_3d"]
    print(
        f"3D error (mean per marker, 17 markers, normalised poses): {e['mean_cm']:.2f} cm "
        f"(max frame {e['max_frame_cm']:.2f}); naive baseline {e['baseline_mean_cm']:.2f} cm"
    )
    w = s["wolf"]
    print(f"Rigify wolf metarig (preset {w['preset']}, root scale {w['root_scale']:.2f}):")
    for leg in ("left_front", "right_front", "left_hind", "right_hind"):
        r = w[leg]
        print(
            f"  {r['bone']:14s} travels {r['travel_m']:.2f} m (markers x scale "
            f"{r['markers_travel_x_scale_m']:.2f} m), slide {r['slide_cm'][0]:.1f} -> "
            f"{r['slide_cm'][1]:.1f} cm"
        )
    sec = s["seconds"]
    print(
        f"Run time: {sec['total']:.0f} s (knowledge base {sec['knowledge_base']:.0f}, render "
        f"{sec['render']:.0f}, track + solve {sec['track_and_solve']:.0f}, retarget "
        f"{sec['retarget']:.0f})"
    )
    for what, path in s["files"].items():
        print(f"  {what:8s} {path}")


if __name__ == "__main__":
    sys.exit(main())
