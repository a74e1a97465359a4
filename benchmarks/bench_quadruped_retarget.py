"""Quadruped retargeting figures: MANN dog clips onto Rigify's animal rigs and the MANN skeleton.

Prints a markdown table (pasted into benchmarks/QUADRUPED_RETARGET_RESULTS.md); asserts
nothing. Per source clip and target rig: the root scale (the legs' ratio), how far the rig's
paws are from the source paws mapped onto it (``tests/blender/helpers_quadruped.paw_errors``,
as % of the rig's elbow-to-paw length and in cm): without foot locking (the legs reach every
goal: it measures the IK) and with it (how far locking holds the paws off the source's), and
the paws' slide over the source's contacts (mean horizontal travel per contact, cm) without
and with locking, all read from the rigs' *evaluated* poses.

    python benchmarks/bench_quadruped_retarget.py [--frames 120] [--clips D1_009_KAN01_001 ...]
        [--rigs wolf horse cat wolf_generated mann_dog]

The target MANN skeleton comes from clip D1_001; the source clips are others.
"""

import os
import sys
import tempfile
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="pfv-bench-"))

import argparse  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks.addon import install as install_addon  # noqa: E402

# clip: its first frame at 30 fps (dog_clips_info.txt's trim start: the dog stands before it)
CLIPS = {"D1_009_KAN01_001": 0, "D1_010_KAN01_001": 200, "D1_047_KAN01_001": 164}


def _row(clip, kind, n_frames, contact: dict) -> str:
    import bpy

    from core.quadruped.readers import read_quadruped
    from tests.blender import helpers_quadruped as hq

    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    data = read_quadruped(hq.MANN / f"{clip}.bvh")
    first = CLIPS.get(clip, 0)
    source_obj = hq.marker_armature(data.positions[first : first + n_frames], data.fps)
    target = hq.build_rig(kind)
    source, _, free, bone_map = hq.retarget(source_obj, target, foot_lock=False, **contact)
    free_error = hq.paw_errors(source, target, bone_map)
    _, free_paws = hq.evaluated_legs(target, bone_map, source.frames)
    _, _, locked, _ = hq.retarget(source_obj, target, foot_lock=True, **contact)
    error = hq.paw_errors(source, target, bone_map)
    _, locked_paws = hq.evaluated_legs(target, bone_map, source.frames)
    leg = hq.leg_lengths(target, bone_map).mean()
    before = hq.slide_cm(free_paws, locked.contacts)
    after = hq.slide_cm(locked_paws, locked.contacts)
    pct = 100.0 * error / leg
    return (
        f"| {clip} ({data.meta.get('label', '')}, from {first}) | {kind} | {bone_map.preset} | "
        f"{free.scale:.2f} | {100 * leg:.1f} | {100 * free_error.max() / leg:.2f} | "
        f"{np.median(pct):.2f} | {np.percentile(pct, 95):.2f} | "
        f"{pct.max():.2f} ({100 * error.max():.2f} cm) | "
        f"{locked.contacts.mean():.2f} | {before.mean():.2f} | {after.mean():.3f} |"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=120)
    parser.add_argument("--clips", nargs="+", default=list(CLIPS))
    parser.add_argument("--rigs", nargs="+", default=None)
    parser.add_argument("--contact-height", type=float, default=None, help="metres")
    parser.add_argument("--contact-speed", type=float, default=None, help="m/s")
    args = parser.parse_args()
    install_addon()
    import importlib

    import bpy

    from tests.blender.helpers_quadruped import RIGS

    contact = {
        k: v
        for k, v in (("contact_height", args.contact_height), ("contact_speed", args.contact_speed))
        if v is not None
    }
    print(f"bpy {bpy.app.version_string}, {args.frames} frames at 30 fps per clip, {contact}")
    importlib.import_module("addon_utils").enable("rigify", default_set=True)
    print(
        "| source clip | rig | preset | root scale | leg cm | paw error free max % | "
        "paw error locked median % | 95 % | max % | contact share | slide free cm | "
        "slide locked cm |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for clip in args.clips:
        for kind in args.rigs or RIGS:
            print(_row(clip, kind, args.frames, contact), flush=True)


if __name__ == "__main__":
    main()
