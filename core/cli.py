"""Command line: ``python -m core <command> ...`` (run from the repo root).

Commands: ``kb build``, ``kb info``, ``synth``, ``tracks import``, ``solve video``,
``solve image``, ``evaluate retrieval``, ``evaluate video``, ``evaluate image``. ``kb build
--species dog`` builds a quadruped knowledge base; ``synth``, ``solve video`` and ``evaluate
video`` then take its species from the knowledge base (``core.quadruped.commands``). Every
failure prints one line ``error: ...`` on stderr and exits non-zero; Ctrl-C exits 130. Paths and
numbers are checked before any work (``core.checks``: an input file that is a file, an output in
a writable folder, numbers finite and in range), and a command writes all its outputs or none
(``core.outputs``): each goes to a temporary file renamed into place only when every output has
been written.
"""

import argparse
import json
import math
import sys
import time
from pathlib import Path

from . import checks
from .errors import InputError
from .outputs import outputs
from .parallel import usable_cores


def _kb_build(args: argparse.Namespace) -> int:
    from .ingest.inventory import library_messages
    from .ingest.mocap import discover_mocap, load_library
    from .knowledge.knowledge_base import (
        KBSettings,
        build_knowledge_base,
        inputs_digest,
        load_knowledge_base,
        save_knowledge_base,
    )

    out = checks.output_folder(args.out, "knowledge-base")
    _replaceable_kb(out)
    _check_args(args, fps=checks.FPS_RANGE, az_step=(1.0, 360.0), el_step=(1.0, 90.0))
    if args.species != "human":
        return _kb_build_quadruped(args)
    settings = KBSettings(
        fps=args.fps,
        az_step=args.az_step,
        el_step=15.0 if args.el_step is None else args.el_step,
        features=tuple(args.features),
        mirror=args.mirror,
        exclude=tuple(args.exclude),
        normalisation=args.normalisation,
    )
    t0 = time.perf_counter()
    files = discover_mocap(args.mocap)
    clips, skipped = load_library(
        args.mocap, fps=settings.fps, exclude=settings.exclude, workers=args.workers
    )
    t_load = time.perf_counter() - t0
    for line in library_messages(args.mocap, files, skipped):
        print(f"kb build: {line}", file=sys.stderr)

    def progress(fraction: float, message: str) -> None:
        if args.progress:
            print(f"[{fraction:5.1%}] {message}", file=sys.stderr)

    kb = build_knowledge_base(clips, settings, progress=progress)
    kb.meta["skipped"] = skipped
    t_build = time.perf_counter() - t0 - t_load
    save_knowledge_base(kb, out, inputs_digest(files, settings))
    info = load_knowledge_base(out).info()
    summary = {
        "out": str(args.out),
        "n_files": len(files),
        "n_clips_loaded": len(clips),
        "n_skipped": len(skipped),
        "skipped": [{"path": p, "reason": r} for p, r in skipped],
        "seconds_load": round(t_load, 2),
        "seconds_build": round(t_build, 2),
        **info,
    }
    _print_json(summary)
    return 0


def _kb_build_quadruped(args: argparse.Namespace) -> int:
    from .formats.marker_sets import check_marker_set
    from .quadruped.commands import build_kb

    species = check_marker_set(args.species)
    el_step = 10.0 if args.el_step is None else args.el_step  # ch. 8.3.2: elevation 0-10-90
    summary = build_kb(args.mocap, args.out, species, args.fps, args.az_step, el_step, args.exclude)
    _print_json(summary)
    return 0


def _replaceable_kb(folder: Path) -> None:
    """InputError unless ``folder`` is new, empty or a knowledge base: building replaces it
    whole, and a folder of other files is not ours to delete."""
    if folder.is_dir() and not (folder / "meta.json").is_file() and any(folder.iterdir()):
        raise InputError(
            f"{folder}: expected a new path, an empty folder or a knowledge-base folder (with "
            "meta.json) to replace, got a folder of other files"
        )


def _kb_info(args: argparse.Namespace) -> int:
    from .knowledge.knowledge_base import load_knowledge_base
    from .quadruped.commands import kb_info, kb_species

    if kb_species(args.kb) != "human":
        _print_json(kb_info(args.kb))
        return 0
    _print_json(load_knowledge_base(Path(args.kb)).info())
    return 0


def _synth(args: argparse.Namespace) -> int:
    import numpy as np

    from .body.canonical import CANONICAL_JOINTS
    from .evaluation.synthetic import SyntheticConfig, synthesize_tracks
    from .formats.tracks import write_tracks
    from .ingest.mocap import load_clip

    source = checks.existing_file(args.bvh, "MoCap")
    checks.output_file(args.out, "tracks")
    _check_args(args, fps=checks.FPS_RANGE, az=(-360.0, 360.0), el=(-90.0, 90.0), noise=(0.0, 1e4))
    _check_args(args, drop=(0.0, 1.0), scale=(1e-6, 1e6), image_size=(1, checks.MAX_IMAGE_SIDE))
    _check_args(args, seed=(0, 2**63 - 1))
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
    _print_json(summary, indent=None)
    return 0


def _tracks_import(args: argparse.Namespace) -> int:
    import numpy as np

    from .formats.keypoint_files import read_keypoint_file
    from .formats.tracks import write_tracks

    source = Path(args.source)
    if not source.is_dir():
        checks.existing_file(source, "keypoint")
    checks.output_file(args.out, "tracks")
    _check_args(args, fps=checks.FPS_RANGE, min_confidence=(0.0, 1.0))
    _check_args(args, image_size=(1, checks.MAX_IMAGE_SIDE))
    size = tuple(args.image_size) if args.image_size else None
    tracks = read_keypoint_file(source, size, args.fps, args.min_confidence, args.format)
    with outputs([args.out], "tracks") as (tmp,):
        write_tracks(tmp, tracks)
    w = tracks.point_weights()
    seen = np.isfinite(tracks.points[..., 0])
    _print_json(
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
    from .formats.marker_sets import check_marker_set
    from .formats.tracks import write_tracks
    from .quadruped.commands import synth_tracks

    species = check_marker_set(args.species)
    size = tuple(args.image_size)
    tracks = synth_tracks(source, species, args.az, args.el, args.noise, args.fps, size, args.seed)
    with outputs([args.out], "tracks") as (tmp,):
        write_tracks(tmp, tracks)
    summary = {"out": str(args.out), "species": species, "n_frames": tracks.n_frames}
    _print_json({**summary, "joints": list(tracks.joint_names), "camera": tracks.meta["camera"]})
    return 0


def _evaluate_retrieval(args: argparse.Namespace) -> int:
    from .evaluation.video import RetrievalProtocol, evaluate_retrieval, parse_views
    from .ingest.mocap import load_clip
    from .knowledge.knowledge_base import load_knowledge_base

    sources = [checks.existing_file(c, "MoCap") for c in args.clips]
    if args.json:
        checks.output_file(args.json, "JSON")
    k = (1, checks.MAX_NEIGHBOURS)
    _check_args(args, k=k, k_hat=k, noise=(0.0, 1e4), hit_cm=(0.0, 1e4))
    _check_args(args, seed=(0, 2**63 - 1))
    kb = load_knowledge_base(Path(args.kb))
    clips = [load_clip(c, fps=kb.settings.fps) for c in sources]
    protocol = RetrievalProtocol(
        feature_sets=tuple(args.features),
        k=args.k,
        k_hat=args.k_hat,
        noise_px=args.noise,
        hit_cm=args.hit_cm,
        seed=args.seed,
    )
    result = evaluate_retrieval(kb, clips, parse_views(args.views), protocol)
    with outputs([args.json], "JSON") as (tmp,):
        if tmp is not None:
            tmp.write_text(_json_text(result))
    _print_json(result["summary"])
    return 0


def _progress_printer(enabled: bool):
    def progress(fraction: float, message: str) -> None:
        if enabled:
            print(f"[{fraction:5.1%}] {message}", file=sys.stderr)

    return progress


def _with_intrinsics(config, args: argparse.Namespace):
    """The solver config with a known focal length / scale from the command line, if given."""
    from dataclasses import replace

    from .solve.config import FOCAL_PX_RANGE, SCALE_RANGE

    _check_args(args, focal_px=FOCAL_PX_RANGE, scale=SCALE_RANGE)
    return replace(
        config,
        focal_px=args.focal_px if args.focal_px is not None else config.focal_px,
        scale=args.scale if args.scale is not None else config.scale,
    )


def _solve_video(args: argparse.Namespace) -> int:
    import numpy as np

    from .formats.tracks import read_tracks
    from .knowledge.knowledge_base import load_knowledge_base
    from .quadruped.commands import check_species, kb_species
    from .solve.config import load_solver_config
    from .solve.video import solve_motion

    _check_outputs([args.out, args.bvh], "result")
    _check_args(args, k=(1, checks.MAX_NEIGHBOURS))
    # the human solver's settings are checked first: a bad --config is named before the --kb
    config = _with_intrinsics(load_solver_config(args.config).with_k(args.k), args)
    if kb_species(args.kb) != "human":
        return _solve_video_quadruped(args)
    tracks = read_tracks(Path(args.tracks))
    check_species(tracks, "human", args.tracks, args.kb)
    kb = load_knowledge_base(Path(args.kb))
    result = solve_motion(kb, tracks, config, progress=_progress_printer(args.progress))
    _check_result(result.positions, "the solved positions")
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
    _print_json(summary)
    return 0


def _solve_video_quadruped(args: argparse.Namespace) -> int:
    from dataclasses import replace

    import numpy as np

    from .quadruped.commands import result_arrays, solve_tracks
    from .quadruped.reconstruction import QuadrupedSolverConfig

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
    _check_result(result.solve.positions, "the solved positions")
    _check_result(result.world, "the world positions")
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
    _print_json(summary)
    return 0


def _evaluate_video_quadruped(args: argparse.Namespace) -> int:
    from .quadruped.commands import evaluate_clips, write_report_heatmap
    from .quadruped.reconstruction import QuadrupedSolverConfig

    _check_args(args, frames=(1, checks.MAX_FRAMES))
    config = QuadrupedSolverConfig() if args.k is None else QuadrupedSolverConfig(k=args.k)
    report = evaluate_clips(
        args.kb,
        args.clips,
        args.views,
        args.frames,
        float(args.noise[0]),
        config,
        _progress_printer(args.progress),
        "all" if args.tracked is None else args.tracked,
        root_motion=not args.static_root,
    )
    with outputs([args.json, args.heatmap], "evaluation") as (tmp_json, tmp_png):
        tmp_json.write_text(_json_text(report))
        if tmp_png is not None:
            write_report_heatmap(report, tmp_png)
    _print_json(report["summary"])
    return 0


def _evaluate_video(args: argparse.Namespace) -> int:
    import numpy as np

    from .evaluation.video import draw_heatmap, evaluate_video, parse_views
    from .ingest.mocap import load_clip
    from .knowledge.knowledge_base import load_knowledge_base
    from .quadruped.commands import kb_species
    from .solve.config import load_solver_config

    sources = [checks.existing_file(c, "MoCap") for c in args.clips]
    _check_outputs([args.json, args.heatmap], "evaluation")
    _check_args(args, k=(1, checks.MAX_NEIGHBOURS), noise=(0.0, 1e4), seed=(0, 2**63 - 1))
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
        progress=_progress_printer(args.progress),
        tracked="F5" if args.tracked is None else args.tracked,
    )
    with outputs([args.json, args.heatmap], "evaluation") as (tmp_json, tmp_png):
        tmp_json.write_text(_json_text(result))
        if tmp_png is not None:
            draw_heatmap(
                np.asarray(result["grid_cm"])[0],
                result["azimuths"],
                result["elevations"],
                tmp_png,
                title=f"{config.name}: mean joint error (cm), noise {result['noises'][0]} px",
            )
    _print_json(result["summary"])
    return 0


def _solve_image(args: argparse.Namespace) -> int:
    from collections import Counter

    import numpy as np

    from .formats.tracks import read_tracks
    from .knowledge.knowledge_base import load_knowledge_base
    from .solve.config import load_image_config, load_robust_image_config
    from .solve.image import solve_images
    from .solve.robust_image import solve_images_robust

    if args.detect is not None:
        return _solve_image_detected(args)
    _check_outputs([args.out], "result")
    kb = load_knowledge_base(Path(args.kb))
    tracks = read_tracks(Path(args.joints))
    if tracks.marker_set != "human":
        raise InputError(
            f"{args.joints}: expected marker_set 'human' (single images are solved for humans "
            f"only), got {tracks.marker_set!r}"
        )
    if args.robust:  # the file's per-point weights are the joints' confidences (clicks: 1)
        config = load_robust_image_config(args.robust_config)
        conf = tracks.point_weights() if tracks.weights is not None else None
        result = solve_images_robust(
            kb, tracks, config, confidences=conf, progress=_progress_printer(args.progress)
        )
    else:
        config = load_image_config(args.config)
        result = solve_images(kb, tracks, config, progress=_progress_printer(args.progress))
    a = result.arrays()
    _check_result(a["positions"], "the solved poses")
    with outputs([args.out], "result") as (tmp,):
        result.save_npz(tmp)
    summary = {
        "out": str(args.out),
        "n_images": len(result.poses),
        "config": config.name,
        "feature_sets": dict(Counter(a["feature_set"].tolist())),
        "n_ambiguous": int(a["ambiguous"].sum()),
        "n_swapped": int(a["swapped"].sum()),
        "mean_residual_px": float(np.mean(a["residual_px"])),
        "seconds_per_image": float(np.mean(a["seconds"])),
    }
    _print_json(summary)
    return 0


def _solve_image_detected(args: argparse.Namespace) -> int:
    """``solve image --detect``: photos -> the shipped detector -> the robust solve with
    re-detection (seed ch. 7.4.3); the .npz adds ``detected_px`` (n_images, 1 + redetections,
    14, 2) pixels (y down) and ``detected_confidence`` (n_images, 1 + redetections, 14)."""
    import dataclasses

    import numpy as np

    from .detect.joints import detect_canonical
    from .knowledge.knowledge_base import load_knowledge_base
    from .solve.config import load_robust_image_config
    from .solve.image import ImageBatchResult
    from .solve.redetection import solve_image_redetected

    images = [checks.existing_file(i, "image") for i in args.detect]
    _check_outputs([args.out], "result")
    config = load_robust_image_config(args.robust_config)
    if args.redetect is not None:
        _check_args(args, redetect=(0, 10))
        config = dataclasses.replace(config, redetections=args.redetect)
    kb = load_knowledge_base(Path(args.kb))
    found = [detect_canonical(i) for i in images]  # every image checked before any solve
    done, report = [], _progress_printer(args.progress)
    for k, f in enumerate(found):
        done.append(solve_image_redetected(kb, f, config=config))
        if report is not None:
            report((k + 1) / len(found), f"image {k + 1}/{len(found)}")
    result = ImageBatchResult(
        [d.pose for d in done], tuple(kb.joint_names), np.asarray(kb.parents), kb.offsets
    )
    a = result.arrays()
    _check_result(a["positions"], "the solved poses")
    a["detected_px"] = np.array([[d.positions for d in r.detections] for r in done])
    a["detected_confidence"] = np.array([[d.relative for d in r.detections] for r in done])
    a["images"] = np.array([str(i) for i in images])
    with outputs([args.out], "result") as (tmp,), open(tmp, "wb") as handle:
        np.savez(handle, **a)  # a handle: savez would add ".npz" to the temporary name
    _print_json(
        {
            "out": str(args.out),
            "n_images": len(done),
            "config": config.name,
            "redetections": config.redetections,
            "joint_sets": [r.pose.joint_set for r in done],
            "seconds_per_image": {
                stage: float(np.mean([r.stage_seconds[stage] for r in done]))
                for stage in ("solve", "redetect")
            },
        }
    )
    return 0


def _evaluate_image(args: argparse.Namespace) -> int:
    from .evaluation.corruption import evaluate_corruption
    from .evaluation.image import evaluate_image
    from .ingest.mocap import load_clip
    from .knowledge.knowledge_base import load_knowledge_base
    from .solve.config import load_image_config, load_robust_image_config

    sources = [checks.existing_file(c, "MoCap") for c in args.clips]
    _check_outputs([args.json], "evaluation")
    _check_args(args, n=(1, 10**6), noise=(0.0, 1e4), seed=(0, 2**63 - 1))
    kb = load_knowledge_base(Path(args.kb))
    clips = [load_clip(c, fps=kb.settings.fps) for c in sources]
    if args.corruption is not None:
        result = evaluate_corruption(
            kb,
            clips,
            n=args.n,
            levels=tuple(args.corruption),
            noise=float(args.noise[0]),
            image_config=load_image_config(args.config),
            robust_config=load_robust_image_config(args.robust_config),
            seed=args.seed,
            progress=_progress_printer(args.progress),
        )
        with outputs([args.json], "evaluation") as (tmp,):
            tmp.write_text(_json_text(result))
        _print_json(result["levels"])
        return 0
    result = evaluate_image(
        kb,
        clips,
        n=args.n,
        noises=tuple(args.noise),
        config=load_image_config(args.config),
        joints=tuple(args.joints) if args.joints else None,
        seed=args.seed,
        progress=_progress_printer(args.progress),
    )
    with outputs([args.json], "evaluation") as (tmp,):
        tmp.write_text(_json_text(result))
    keys = (
        "rec_err",
        "rec_rate",
        "baseline_rec_err",
        "baseline_rec_rate",
        "ms_per_image",
        "cpu_ms_per_image",
        "ambiguous",
        "swapped",
    )
    summary = {lv: {k: r[k] for k in keys} for lv, r in result["levels"].items()}
    _print_json(summary)
    return 0


def _check_args(args: argparse.Namespace, **ranges: tuple) -> None:
    """InputError naming the flag of the first argument outside its (low, high) range: floats
    must be finite (argparse takes "nan" and "1e999"), ints must be whole; None is not given."""
    for name, (lo, hi) in ranges.items():
        value = getattr(args, name)
        flag = "--" + name.replace("_", "-")
        for v in value if isinstance(value, list) else [value]:
            if isinstance(v, int):
                checks.bounded_int(v, flag, lo, hi)
            elif v is not None:
                checks.finite_number(v, flag, lo, hi)


def _check_outputs(paths: list, what: str) -> None:
    """The outputs a command will write, checked before its work (``checks.output_file``)."""
    for p in paths:
        if p is not None:
            checks.output_file(p, what)


def _check_result(positions, what: str) -> None:
    """InputError unless a solver's positions are finite metres within ``checks.MAX_METRES``:
    a result from degenerate input is refused, not written."""
    checks.finite_array(positions, what, checks.MAX_METRES, "m")


def _json_safe(value: object) -> object:
    """``value`` with every NaN or infinity replaced by None: JSON has no such numbers."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    return value


def _json_text(value: object, indent: int | None = 1) -> str:
    return json.dumps(_json_safe(value), indent=indent, allow_nan=False, default=str)


def _print_json(value: object, indent: int | None = 1) -> None:
    print(_json_text(value, indent))


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}")
    return value


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``python -m core``: one small function adds each sub-command."""
    p = argparse.ArgumentParser(prog="python -m core", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)

    kb = sub.add_parser("kb", help="build or inspect a knowledge base")
    kb_sub = kb.add_subparsers(dest="kb_command", required=True)
    _add_kb_build(kb_sub)
    _add_kb_info(kb_sub)

    _add_synth(sub)

    tr = sub.add_parser("tracks", help="2D track files")
    tr_sub = tr.add_subparsers(dest="tracks_command", required=True)
    _add_tracks_import(tr_sub)

    so = sub.add_parser("solve", help="reconstruct 3D motion")
    so_sub = so.add_subparsers(dest="solve_command", required=True)
    _add_solve_video(so_sub)
    _add_solve_image(so_sub)

    ev = sub.add_parser("evaluate", help="evaluation protocols on held-out clips")
    ev_sub = ev.add_subparsers(dest="evaluate_command", required=True)
    _add_evaluate_retrieval(ev_sub)
    _add_evaluate_video(ev_sub)
    _add_evaluate_image(ev_sub)
    return p


# The sub-command parsers, in the order ``--help`` lists them. ``commands`` is the
# ``add_subparsers`` object of the parent command.


def _add_kb_build(commands: argparse._SubParsersAction) -> None:
    b = commands.add_parser("build", help="build a knowledge base from MoCap files or folders")
    b.add_argument("--mocap", nargs="+", required=True, help="MoCap files or folders")
    b.add_argument("--out", required=True, help="knowledge-base folder to write")
    b.add_argument("--fps", type=float, default=30.0)
    b.add_argument("--az-step", type=float, default=10.0, help="azimuth step, degrees")
    b.add_argument(
        "--el-step", type=float, default=None, help="elevation step, degrees (15; dog: 10)"
    )
    b.add_argument(
        "--species",
        default="human",
        help="human (MoCap skeletons) or a quadruped marker set of presets/quadruped (dog)",
    )
    b.add_argument("--features", nargs="+", default=["F5"], help="feature sets to project")
    b.add_argument("--mirror", action="store_true", help="add left/right mirrored poses")
    b.add_argument(
        "--exclude",
        nargs="*",
        default=[],
        help="globs on path, file name, clip id (cmu_02_01) or subject (cmu_02)",
    )
    b.add_argument("--normalisation", default="rms", choices=["rms", "height", "centre"])
    b.add_argument(
        "--workers",
        type=_positive_int,
        default=usable_cores(),
        help="processes loading MoCap files at once (default: the usable cores)",
    )
    b.add_argument("--progress", action="store_true", help="progress lines on stderr")
    b.set_defaults(func=_kb_build)


def _add_kb_info(commands: argparse._SubParsersAction) -> None:
    i = commands.add_parser("info", help="print a knowledge base's summary as JSON")
    i.add_argument("kb")
    i.set_defaults(func=_kb_info)


def _add_synth(commands: argparse._SubParsersAction) -> None:
    s = commands.add_parser("synth", help="synthesise 2D tracks of a MoCap clip")
    s.add_argument("--bvh", required=True, help="a BVH or DeepMimic motion file")
    s.add_argument("--az", type=float, required=True, help="camera azimuth, degrees")
    s.add_argument("--el", type=float, required=True, help="camera elevation, degrees")
    s.add_argument("--noise", type=float, default=0.0, help="Gaussian pixel noise std")
    s.add_argument("--drop", type=float, default=0.0, help="probability a point is missing")
    s.add_argument("--scale", type=float, default=None, help="pixels per metre (default: fit)")
    s.add_argument("--image-size", type=int, nargs=2, default=[1280, 720])
    s.add_argument(
        "--model",
        default="orthographic",
        choices=["orthographic", "weak_perspective", "perspective"],
    )
    s.add_argument(
        "--distance",
        type=float,
        default=6.0,
        help="(weak) perspective: camera distance from the clip's mean root, metres (6)",
    )
    s.add_argument(
        "--joints",
        nargs="+",
        default=["head", "left_wrist", "right_wrist", "left_ankle", "right_ankle"],
    )
    s.add_argument("--fps", type=float, default=30.0)
    s.add_argument("--seed", type=int, default=0)
    s.add_argument(
        "--species",
        default="human",
        help="human, or a quadruped marker set (dog): its normalised markers, every marker",
    )
    s.add_argument("--out", required=True)
    s.set_defaults(func=_synth)


def _add_tracks_import(commands: argparse._SubParsersAction) -> None:
    t = commands.add_parser(
        "import", help="a 2D detector's keypoints (COCO, BlazePose, OpenPose) -> tracks file"
    )
    t.add_argument(
        "source", help="COCO keypoint JSON, BlazePose JSON/CSV, or an OpenPose folder or file"
    )
    t.add_argument("--out", required=True, help="pose_from_video.tracks/1 JSON to write")
    t.add_argument(
        "--format", default="auto", choices=["auto", "coco", "blazepose", "openpose", "tracks"]
    )
    t.add_argument(
        "--image-size",
        type=int,
        nargs=2,
        default=None,
        metavar=("W", "H"),
        help="pixels; needed by OpenPose, COCO results and normalised BlazePose without one",
    )
    t.add_argument("--fps", type=float, default=30.0, help="frames per second (30)")
    t.add_argument(
        "--min-confidence", type=float, default=0.1, help="keypoints below it are missing (0.1)"
    )
    t.set_defaults(func=_tracks_import)


def _add_solve_video(commands: argparse._SubParsersAction) -> None:
    v = commands.add_parser("video", help="2D tracks of a video -> full-body motion")
    v.add_argument("--kb", required=True)
    v.add_argument("--tracks", required=True, help="pose_from_video.tracks/1 JSON")
    v.add_argument("--out", required=True, help="result .npz")
    v.add_argument(
        "--config", default="pfv", help="solver preset (pfv, ch5, ch4) or TOML file (pfv)"
    )
    v.add_argument("--k", type=int, default=None, help="neighbours retrieved (preset default)")
    v.add_argument(
        "--focal-px",
        type=float,
        default=None,
        help="known focal length in pixels (default 1.2 x image width): depth from scale change",
    )
    v.add_argument(
        "--scale",
        type=float,
        default=None,
        help="known pixels per metre at the subject (default: estimated per frame)",
    )
    v.add_argument("--bvh", default=None, help="also write a BVH file (Y up, metres)")
    v.add_argument("--progress", action="store_true", help="progress lines on stderr")
    v.set_defaults(func=_solve_video)


def _add_solve_image(commands: argparse._SubParsersAction) -> None:
    im = commands.add_parser("image", help="2D joints of images (one per frame) -> 3D poses")
    im.add_argument("--kb", required=True, help="knowledge base with F5/F7/F9/F11/F14")
    given = im.add_mutually_exclusive_group(required=True)
    given.add_argument("--joints", help="pose_from_video.tracks/1 JSON")
    given.add_argument(
        "--detect",
        nargs="+",
        metavar="IMAGE",
        help="photos: the shipped 2D detector, then the robust solve with re-detection "
        "(seed ch. 7.4.3; a KB with F14 upper14 lower14 left14 right14)",
    )
    im.add_argument("--out", required=True, help="result .npz")
    im.add_argument("--config", default="image", help="image-solver preset or TOML file")
    im.add_argument(
        "--robust",
        action="store_true",
        help="retrieval on joint sets (ch. 7.4), robust to wrong joints",
    )
    im.add_argument("--robust-config", default="image_robust", help="robust preset or TOML file")
    im.add_argument(
        "--redetect",
        type=int,
        default=None,
        help="with --detect: re-detections (default: the robust preset's redetections)",
    )
    im.add_argument("--progress", action="store_true", help="progress lines on stderr")
    im.set_defaults(func=_solve_image)


def _add_evaluate_retrieval(commands: argparse._SubParsersAction) -> None:
    r = commands.add_parser("retrieval", help="kNN vs OLNG retrieval hit rates")
    r.add_argument("--kb", required=True)
    r.add_argument("--clips", nargs="+", required=True, help="held-out MoCap files")
    r.add_argument(
        "--views",
        default="az25:205:60,el5:65:30",
        help="'seed', 'az0:180:5,el0:90:10' or 'az30,el15'",
    )
    r.add_argument("--features", nargs="+", default=["F5"])
    r.add_argument("--k", type=int, default=256)
    r.add_argument("--k-hat", type=int, default=64)
    r.add_argument("--noise", type=float, default=0.0)
    r.add_argument("--hit-cm", type=float, default=5.0)
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--json", default=None, help="write all rows here")
    r.set_defaults(func=_evaluate_retrieval)


def _add_evaluate_video(commands: argparse._SubParsersAction) -> None:
    vv = commands.add_parser("video", help="the seed's video protocol: mean joint error (cm)")
    vv.add_argument("--kb", required=True)
    vv.add_argument("--clips", nargs="+", required=True, help="held-out MoCap files")
    vv.add_argument("--views", default="seed", help="'seed' or 'az0:180:5,el0:90:10'")
    vv.add_argument("--noise", type=float, nargs="+", default=[0.0], help="pixel noise std")
    vv.add_argument("--config", default="pfv", help="solver preset or TOML file (pfv)")
    vv.add_argument("--k", type=int, default=None)
    vv.add_argument(
        "--tracked",
        default=None,
        help="joints tracked in the synthetic clips: a feature set (F5, the seed's, the human "
        "default) or, for quadrupeds, 'all' markers (their default)",
    )
    vv.add_argument("--seed", type=int, default=0)
    vv.add_argument(
        "--frames", type=int, default=None, help="quadruped: each clip's first frames (all)"
    )
    vv.add_argument(
        "--static-root",
        action="store_true",
        help="quadruped: keep the withers on the image centre under one orthographic scale (the "
        "seed's protocol) instead of following the clip's path through a weak perspective camera",
    )
    vv.add_argument("--json", required=True)
    vv.add_argument("--heatmap", default=None, help="PNG of error over azimuth x elevation")
    vv.add_argument("--progress", action="store_true")
    vv.set_defaults(func=_evaluate_video)


def _add_evaluate_image(commands: argparse._SubParsersAction) -> None:
    ei = commands.add_parser("image", help="the seed's single-image protocol: rec_err, rec_rate")
    ei.add_argument("--kb", required=True)
    ei.add_argument("--clips", nargs="+", required=True, help="held-out MoCap files")
    ei.add_argument("--n", type=int, default=2000, help="images per noise level")
    ei.add_argument(
        "--noise", type=float, nargs="+", default=[0.0], help="noise std / 2D pose size"
    )
    ei.add_argument("--joints", nargs="+", default=None, help="given joints (default F14)")
    ei.add_argument("--config", default="image")
    ei.add_argument(
        "--corruption",
        type=int,
        nargs="+",
        default=None,
        help="corrupted limbs per image, e.g. 0 1 2: ch6 vs robust vs baseline (noise: the first)",
    )
    ei.add_argument("--robust-config", default="image_robust")
    ei.add_argument("--seed", type=int, default=0)
    ei.add_argument("--json", required=True)
    ei.add_argument("--progress", action="store_true")
    ei.set_defaults(func=_evaluate_image)


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit code."""
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except InputError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except FileNotFoundError as e:
        print(f"error: file not found: {e.filename}", file=sys.stderr)
        return 2
    except OSError as e:  # a disk that is full, a permission changed while running
        where = f"{e.filename}: " if e.filename else ""
        print(f"error: {where}{e.strerror or e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("cancelled", file=sys.stderr)
        return 130
