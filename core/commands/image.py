"""``solve image`` (clicked or detected joints, seed ch. 6/7) and ``evaluate image`` (the
single-image protocols, the corruption protocol)."""

import argparse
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
)


def solve_image(args: argparse.Namespace) -> int:
    from collections import Counter

    import numpy as np

    from ..formats.tracks import read_tracks
    from ..knowledge.knowledge_base import load_knowledge_base
    from ..solve.config import load_image_config, load_robust_image_config
    from ..solve.image import solve_images
    from ..solve.robust_image import solve_images_robust

    if args.detect is not None:
        return _solve_image_detected(args)
    check_outputs([args.out], "result")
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
            kb, tracks, config, confidences=conf, progress=progress_printer(args.progress)
        )
    else:
        config = load_image_config(args.config)
        result = solve_images(kb, tracks, config, progress=progress_printer(args.progress))
    a = result.arrays()
    check_result(a["positions"], "the solved poses")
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
    print_json(summary)
    return 0


def _solve_image_detected(args: argparse.Namespace) -> int:
    """``solve image --detect``: photos -> the shipped detector -> the robust solve with
    re-detection (seed ch. 7.4.3); the .npz adds ``detected_px`` (n_images, 1 + redetections,
    14, 2) pixels (y down) and ``detected_confidence`` (n_images, 1 + redetections, 14)."""
    import dataclasses

    import numpy as np

    from ..detect.joints import detect_canonical
    from ..knowledge.knowledge_base import load_knowledge_base
    from ..solve.config import load_robust_image_config
    from ..solve.image import ImageBatchResult
    from ..solve.redetection import solve_image_redetected

    images = [checks.existing_file(i, "image") for i in args.detect]
    check_outputs([args.out], "result")
    config = load_robust_image_config(args.robust_config)
    if args.redetect is not None:
        check_args(args, redetect=(0, 10))
        config = dataclasses.replace(config, redetections=args.redetect)
    kb = load_knowledge_base(Path(args.kb))
    found = [detect_canonical(i) for i in images]  # every image checked before any solve
    done, report = [], progress_printer(args.progress)
    for k, f in enumerate(found):
        done.append(solve_image_redetected(kb, f, config=config))
        if report is not None:
            report((k + 1) / len(found), f"image {k + 1}/{len(found)}")
    result = ImageBatchResult(
        [d.pose for d in done], tuple(kb.joint_names), np.asarray(kb.parents), kb.offsets
    )
    a = result.arrays()
    check_result(a["positions"], "the solved poses")
    a["detected_px"] = np.array([[d.positions for d in r.detections] for r in done])
    a["detected_confidence"] = np.array([[d.relative for d in r.detections] for r in done])
    a["images"] = np.array([str(i) for i in images])
    with outputs([args.out], "result") as (tmp,), open(tmp, "wb") as handle:
        np.savez(handle, **a)  # a handle: savez would add ".npz" to the temporary name
    print_json(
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


def evaluate_image(args: argparse.Namespace) -> int:
    from ..evaluation.corruption import evaluate_corruption
    from ..evaluation.image import evaluate_image
    from ..ingest.mocap import load_clip
    from ..knowledge.knowledge_base import load_knowledge_base
    from ..solve.config import load_image_config, load_robust_image_config

    sources = [checks.existing_file(c, "MoCap") for c in args.clips]
    check_outputs([args.json], "evaluation")
    check_args(args, n=(1, 10**6), noise=(0.0, 1e4), seed=(0, 2**63 - 1))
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
            progress=progress_printer(args.progress),
        )
        with outputs([args.json], "evaluation") as (tmp,):
            tmp.write_text(json_text(result))
        print_json(result["levels"])
        return 0
    result = evaluate_image(
        kb,
        clips,
        n=args.n,
        noises=tuple(args.noise),
        config=load_image_config(args.config),
        joints=tuple(args.joints) if args.joints else None,
        seed=args.seed,
        progress=progress_printer(args.progress),
    )
    with outputs([args.json], "evaluation") as (tmp,):
        tmp.write_text(json_text(result))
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
    print_json(summary)
    return 0
