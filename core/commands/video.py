"""``solve video`` and ``evaluate video``: 2D tracks to 3D motion (seed ch. 4/5) and the
protocols on held-out clips, for people and quadrupeds."""

import argparse
import time
from pathlib import Path

from .. import checks
from ..errors import InputError
from ..outputs import outputs
from .common import (
    check_args,
    check_outputs,
    check_result,
    json_text,
    print_json,
    progress_printer,
    with_intrinsics,
)


def solve_video(args: argparse.Namespace) -> int:
    import numpy as np

    from ..formats.tracks import read_tracks
    from ..knowledge.knowledge_base import load_knowledge_base
    from ..quadruped.commands import check_species, kb_species
    from ..solve.config import load_solver_config
    from ..solve.video import solve_motion

    check_outputs([args.out, args.bvh], "result")
    check_args(args, k=(1, checks.MAX_NEIGHBOURS))
    # the human solver's settings are checked first: a bad --config is named before the --kb
    config = with_intrinsics(load_solver_config(args.config).with_k(args.k), args)
    if kb_species(args.kb) != "human":
        return _solve_video_quadruped(args)
    tracks = read_tracks(Path(args.tracks))
    check_species(tracks, "human", args.tracks, args.kb)
    kb = load_knowledge_base(Path(args.kb))
    result = solve_motion(kb, tracks, config, progress=progress_printer(args.progress))
    check_result(result.positions, "the solved positions")
    with outputs([args.out, args.bvh], "result") as (npz, bvh):
        result.save_npz(npz)
        if bvh is not None:
            result.save_bvh(bvh)
    seen = np.isfinite(result.residual_px)
    summary = {
        "out": str(args.out),
        "bvh": args.bvh,
        "n_frames": int(result.positions.shape[0]),
        "config": config.name,
        "k": config.k,
        "mean_residual_px": float(np.mean(result.residual_px[seen])) if seen.any() else None,
        "seconds": {k: round(v, 3) for k, v in result.seconds.items()},
        "fps": result.positions.shape[0] / result.seconds["total"],
    }
    print_json(summary)
    return 0


def _solve_video_quadruped(args: argparse.Namespace) -> int:
    from dataclasses import replace

    import numpy as np

    from ..quadruped.commands import result_arrays, solve_tracks
    from ..quadruped.reconstruction import QuadrupedSolverConfig

    if args.bvh is not None:
        raise InputError(
            f"expected no --bvh with the quadruped knowledge base {args.kb} (its result is "
            f"markers, not a skeleton), got {args.bvh}"
        )
    config = QuadrupedSolverConfig() if args.k is None else QuadrupedSolverConfig(k=args.k)
    config = replace(config, focal_px=args.focal_px, scale=args.scale)  # checked by the caller
    t0 = time.perf_counter()
    result, tracks, kb = solve_tracks(args.kb, args.tracks, config)
    seconds = time.perf_counter() - t0
    check_result(result.solve.positions, "the solved positions")
    check_result(result.world, "the world positions")
    with outputs([args.out], "result") as (npz,):
        with open(npz, "wb") as f:
            np.savez(f, **result_arrays(result, tracks, kb))
    summary = {
        "out": str(args.out),
        "species": kb.marker_set.name,
        "n_frames": int(len(result.world)),
        "n_solved": int(result.solve.solved.sum()),
        "n_markers": kb.marker_set.n_markers,
        "n_known": 0 if result.known is None else len(result.known.frames),
        "mean_residual_px": float(np.nanmean(result.residual)),
        "root_travel_m": float(
            np.linalg.norm(np.diff(result.root_trajectory, axis=0), axis=1).sum()
        ),
        "seconds": round(seconds, 3),
        "fps": len(result.world) / seconds,
    }
    print_json(summary)
    return 0


def _evaluate_video_quadruped(args: argparse.Namespace) -> int:
    from ..quadruped.commands import evaluate_clips, write_report_heatmap
    from ..quadruped.reconstruction import QuadrupedSolverConfig

    check_args(args, frames=(1, checks.MAX_FRAMES))
    config = QuadrupedSolverConfig() if args.k is None else QuadrupedSolverConfig(k=args.k)
    report = evaluate_clips(
        args.kb,
        args.clips,
        args.views,
        args.frames,
        float(args.noise[0]),
        config,
        progress_printer(args.progress),
        "all" if args.tracked is None else args.tracked,
        root_motion=not args.static_root,
    )
    with outputs([args.json, args.heatmap], "evaluation") as (tmp_json, tmp_png):
        tmp_json.write_text(json_text(report))
        if tmp_png is not None:
            write_report_heatmap(report, tmp_png)
    print_json(report["summary"])
    return 0


def evaluate_video(args: argparse.Namespace) -> int:
    import numpy as np

    from ..evaluation.video import draw_heatmap, evaluate_video, parse_views
    from ..ingest.mocap import load_clip
    from ..knowledge.knowledge_base import load_knowledge_base
    from ..quadruped.commands import kb_species
    from ..solve.config import load_solver_config

    sources = [checks.existing_file(c, "MoCap") for c in args.clips]
    check_outputs([args.json, args.heatmap], "evaluation")
    check_args(args, k=(1, checks.MAX_NEIGHBOURS), noise=(0.0, 1e4), seed=(0, 2**63 - 1))
    if kb_species(args.kb) != "human":
        return _evaluate_video_quadruped(args)
    config = load_solver_config(args.config).with_k(args.k)
    kb = load_knowledge_base(Path(args.kb))
    clips = [load_clip(c, fps=kb.settings.fps) for c in sources]
    result = evaluate_video(
        kb,
        clips,
        parse_views(args.views),
        config,
        noises=tuple(args.noise),
        seed=args.seed,
        progress=progress_printer(args.progress),
        tracked="F5" if args.tracked is None else args.tracked,
    )
    with outputs([args.json, args.heatmap], "evaluation") as (tmp_json, tmp_png):
        tmp_json.write_text(json_text(result))
        if tmp_png is not None:
            draw_heatmap(
                np.asarray(result["grid_cm"])[0],
                result["azimuths"],
                result["elevations"],
                tmp_png,
                title=f"{config.name}: mean joint error (cm), noise {result['noises'][0]} px",
            )
    print_json(result["summary"])
    return 0
