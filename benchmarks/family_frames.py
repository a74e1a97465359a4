"""How far two conversions of the same CMU trial disagree, and how much one constant joint-frame
correction per joint would remove.

The shared data hold 18 CMU trials both as cgspeed Daz BVH and as DeepMimic retargets. Loaded
onto the canonical skeleton and normalised on one skeleton (the knowledge base's average offsets,
as ``evaluate video`` scores its truth), the two versions of a trial differ by several cm mean
joint error. This prints that difference per trial, then fits, on half of the trials, one constant
rotation per joint (DeepMimic frame -> Daz frame, in the joint's own frame, heading removed) and
prints the difference left on the other half. Prints figures; asserts nothing.

    .venv/bin/python benchmarks/family_frames.py --kb out/kb_eval

(``out/kb_eval`` is built by the first command of ``benchmarks/VIDEO_RESULTS.md``; only its
average offsets are used.) The two test trials of the video protocol, 02_01 and 13_11, are left
out of both halves.
"""

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from core import quaternion as quat  # noqa: E402
from core.canonical import CANONICAL_JOINTS, CANONICAL_PARENTS  # noqa: E402
from core.knowledge_base import (  # noqa: E402
    load_knowledge_base,
    normalise_rotations,
    normalised_positions,
)
from core.mocap import load_clip  # noqa: E402
from core.skeleton import local_from_global_rotations  # noqa: E402

DATA = ROOT.parent / "shared" / "data"
# 07_06 is left out too: its two versions are 35 frames apart in time (the others 0-1).
TRIALS = (
    "02_02 02_03 02_04 07_03 07_05 07_07 07_11 08_07 09_04 09_06 09_07 13_13 13_40 13_41 13_42"
).split()


def unyawed(g: np.ndarray) -> np.ndarray:
    """Global rotations (n, 19, 4) with the root's heading removed from every joint."""
    yaw = quat.yaw_about_z(g[:, 0])
    undo = quat.from_axis_angle(np.array([0.0, 0.0, 1.0]), -yaw)
    return quat.multiply(undo[:, None], g)


def mean_rotation(q: np.ndarray) -> np.ndarray:
    """(4,) the rotation nearest on average to quaternions q (M, 4) (largest eigenvector)."""
    _, vectors = np.linalg.eigh(q.T @ q)
    m = vectors[:, -1]
    return m * np.sign(m[0])


def normalised(g: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Normalised positions (n, 19, 3) of global rotations g on ``offsets``."""
    local = quat.canonical_hemisphere(local_from_global_rotations(CANONICAL_PARENTS, g), axis=0)
    return normalised_positions(normalise_rotations(local), offsets)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--kb", type=Path, required=True, help="a knowledge base (its offsets)")
    args = ap.parse_args()
    offsets = np.asarray(load_knowledge_base(args.kb).offsets)
    pairs = {}
    for trial in TRIALS:
        daz = load_clip(DATA / "cmu_bvh" / "daz" / f"{trial}.bvh")
        dm = load_clip(DATA / "cmu_deepmimic" / f"{trial}.txt")
        n = min(daz.n_frames, dm.n_frames)
        pairs[trial] = (unyawed(daz.global_rotations[:n]), unyawed(dm.global_rotations[:n]))
    fit, test = TRIALS[0::2], TRIALS[1::2]
    correction = np.array(
        [
            mean_rotation(
                np.concatenate(
                    [
                        quat.multiply(quat.conjugate(b[:, j]), a[:, j])
                        for a, b in (pairs[t] for t in fit)
                    ]
                )
            )
            for j in range(len(CANONICAL_JOINTS))
        ]
    )
    degrees = np.degrees(2.0 * np.arccos(np.clip(np.abs(correction[:, 0]), 0.0, 1.0)))
    print("correction per joint, degrees (fitted on " + " ".join(fit) + "):")
    print("  " + ", ".join(f"{n} {d:.1f}" for n, d in zip(CANONICAL_JOINTS, degrees, strict=True)))
    print("\n| half | trial | frames | Daz vs DeepMimic cm | after the correction cm |")
    print("|---|---|---:|---:|---:|")
    for half, trials in (("fit", fit), ("held out", test)):
        before, after = [], []
        for t in trials:
            a, b = pairs[t]
            pa = normalised(a, offsets)
            e0 = 100 * np.linalg.norm(pa - normalised(b, offsets), axis=-1).mean()
            fixed = normalised(quat.multiply(b, correction[None]), offsets)
            e1 = 100 * np.linalg.norm(pa - fixed, axis=-1).mean()
            before.append(e0)
            after.append(e1)
            print(f"| {half} | {t} | {len(a)} | {e0:.2f} | {e1:.2f} |")
        print(f"| {half} | mean | | {np.mean(before):.2f} | {np.mean(after):.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
