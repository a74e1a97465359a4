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

This module builds the parser and runs a command; the handlers are in ``core.commands`` (kb,
tracks, video, image; ``common`` has the checks and the JSON output they share).
"""

import argparse
import sys

from .commands import image, kb, tracks, video
from .errors import InputError
from .parallel import usable_cores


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

    kbs = sub.add_parser("kb", help="build or inspect a knowledge base")
    kb_sub = kbs.add_subparsers(dest="kb_command", required=True)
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
    b.set_defaults(func=kb.kb_build)


def _add_kb_info(commands: argparse._SubParsersAction) -> None:
    i = commands.add_parser("info", help="print a knowledge base's summary as JSON")
    i.add_argument("kb")
    i.set_defaults(func=kb.kb_info)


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
    s.set_defaults(func=tracks.synth)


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
    t.set_defaults(func=tracks.tracks_import)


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
    v.set_defaults(func=video.solve_video)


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
    im.set_defaults(func=image.solve_image)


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
    r.set_defaults(func=kb.evaluate_retrieval)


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
    vv.set_defaults(func=video.evaluate_video)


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
    ei.set_defaults(func=image.evaluate_image)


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
