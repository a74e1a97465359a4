"""``kb build``, ``kb info`` and ``evaluate retrieval``: knowledge bases of people and quadrupeds
(``core.quadruped.commands``), written all or nothing."""

import argparse
import sys
import time
from pathlib import Path

from .. import checks
from ..errors import InputError
from ..outputs import outputs
from .common import (
    check_args,
    json_text,
    print_json,
)


def kb_build(args: argparse.Namespace) -> int:
    from ..ingest.inventory import library_messages
    from ..ingest.mocap import discover_mocap, load_library
    from ..knowledge.knowledge_base import (
        KBSettings,
        build_knowledge_base,
        inputs_digest,
        load_knowledge_base,
        save_knowledge_base,
    )

    out = checks.output_folder(args.out, "knowledge-base")
    _replaceable_kb(out)
    check_args(args, fps=checks.FPS_RANGE, az_step=(1.0, 360.0), el_step=(1.0, 90.0))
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
    print_json(summary)
    return 0


def _kb_build_quadruped(args: argparse.Namespace) -> int:
    from ..formats.marker_sets import check_marker_set
    from ..quadruped.commands import build_kb

    species = check_marker_set(args.species)
    el_step = 10.0 if args.el_step is None else args.el_step  # ch. 8.3.2: elevation 0-10-90
    summary = build_kb(args.mocap, args.out, species, args.fps, args.az_step, el_step, args.exclude)
    print_json(summary)
    return 0


def _replaceable_kb(folder: Path) -> None:
    """InputError unless ``folder`` is new, empty or a knowledge base: building replaces it
    whole, and a folder of other files is not ours to delete."""
    if folder.is_dir() and not (folder / "meta.json").is_file() and any(folder.iterdir()):
        raise InputError(
            f"{folder}: expected a new path, an empty folder or a knowledge-base folder (with "
            "meta.json) to replace, got a folder of other files"
        )


def kb_info(args: argparse.Namespace) -> int:
    from ..knowledge.knowledge_base import load_knowledge_base
    from ..quadruped.commands import kb_info, kb_species

    if kb_species(args.kb) != "human":
        print_json(kb_info(args.kb))
        return 0
    print_json(load_knowledge_base(Path(args.kb)).info())
    return 0


def evaluate_retrieval(args: argparse.Namespace) -> int:
    from ..evaluation.video import RetrievalProtocol, evaluate_retrieval, parse_views
    from ..ingest.mocap import load_clip
    from ..knowledge.knowledge_base import load_knowledge_base

    sources = [checks.existing_file(c, "MoCap") for c in args.clips]
    if args.json:
        checks.output_file(args.json, "JSON")
    k = (1, checks.MAX_NEIGHBOURS)
    check_args(args, k=k, k_hat=k, noise=(0.0, 1e4), hit_cm=(0.0, 1e4))
    check_args(args, seed=(0, 2**63 - 1))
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
            tmp.write_text(json_text(result))
    print_json(result["summary"])
    return 0
