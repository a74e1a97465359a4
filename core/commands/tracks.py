"""``synth`` and ``tracks import``: synthetic 2D tracks of a MoCap clip, and track files from any
detector's keypoints."""

import argparse
from pathlib import Path

from .. import checks
from ..outputs import outputs
from .common import (
    check_args,
    print_json,
)


def synth(args: argparse.Namespace) -> int:
    import numpy as np

    from ..body.canonical import CANONICAL_JOINTS
    from ..evaluation.synthetic import SyntheticConfig, synthesize_tracks
    from ..formats.tracks import write_tracks
    from ..ingest.mocap import load_clip

    source = checks.existing_file(args.bvh, "MoCap")
    checks.output_file(args.out, "tracks")
    check_args(args, fps=checks.FPS_RANGE, az=(-360.0, 360.0), el=(-90.0, 90.0), noise=(0.0, 1e4))
    check_args(args, drop=(0.0, 1.0), scale=(1e-6, 1e6), image_size=(1, checks.MAX_IMAGE_SIDE))
    check_args(args, seed=(0, 2**63 - 1))
    if args.species != "human":
        return _synth_quadruped(args, source)
    clip = load_clip(source, fps=args.fps)
    config = SyntheticConfig(
        joints=tuple(args.joints),
        azimuth_deg=args.az,
        elevation_deg=args.el,
        scale=args.scale,
        image_size=tuple(args.image_size),
        model=args.model,
        distance=args.distance,
        noise_px=args.noise,
        drop_rate=args.drop,
        fps=args.fps,
    )
    tracks = synthesize_tracks(
        clip.positions, CANONICAL_JOINTS, config, rng=np.random.default_rng(args.seed)
    )
    with outputs([args.out], "tracks") as (tmp,):
        write_tracks(tmp, tracks)
    summary = {
        "out": str(args.out),
        "n_frames": tracks.n_frames,
        "joints": list(tracks.joint_names),
        "camera": tracks.meta.get("camera"),
    }
    print_json(summary, indent=None)
    return 0


def tracks_import(args: argparse.Namespace) -> int:
    import numpy as np

    from ..formats.keypoint_files import read_keypoint_file
    from ..formats.tracks import write_tracks

    source = Path(args.source)
    if not source.is_dir():
        checks.existing_file(source, "keypoint")
    checks.output_file(args.out, "tracks")
    check_args(args, fps=checks.FPS_RANGE, min_confidence=(0.0, 1.0))
    check_args(args, image_size=(1, checks.MAX_IMAGE_SIDE))
    size = tuple(args.image_size) if args.image_size else None
    tracks = read_keypoint_file(source, size, args.fps, args.min_confidence, args.format)
    with outputs([args.out], "tracks") as (tmp,):
        write_tracks(tmp, tracks)
    w = tracks.point_weights()
    seen = np.isfinite(tracks.points[..., 0])
    print_json(
        {
            "out": str(args.out),
            "source": tracks.meta.get("source", "tracks"),
            "model": tracks.meta.get("model"),
            "n_frames": tracks.n_frames,
            "image_size": list(tracks.image_size),
            "joints": list(tracks.joint_names),
            "frames_with_person": int(seen.any(axis=1).sum()),
            "points_seen": round(float(seen.mean()), 4),
            "mean_weight": round(float(w[seen].mean()), 4) if seen.any() else None,
        }
    )
    return 0


def _synth_quadruped(args: argparse.Namespace, source: Path) -> int:
    from ..formats.marker_sets import check_marker_set
    from ..formats.tracks import write_tracks
    from ..quadruped.commands import synth_tracks

    species = check_marker_set(args.species)
    size = tuple(args.image_size)
    tracks = synth_tracks(source, species, args.az, args.el, args.noise, args.fps, size, args.seed)
    with outputs([args.out], "tracks") as (tmp,):
        write_tracks(tmp, tracks)
    summary = {"out": str(args.out), "species": species, "n_frames": tracks.n_frames}
    print_json({**summary, "joints": list(tracks.joint_names), "camera": tracks.meta["camera"]})
    return 0
