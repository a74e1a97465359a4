"""Where the quadruped solve loses: floors per gait on held-out dog clips (seed ch. 8 protocol).

For every clip and view of ``--views`` (coarse: azimuth 0-30-180 x elevation 0-20-60), in cm
(mean marker distance on normalised poses, as ``python -m core evaluate video``), per gait:

- ``floor3d``: the nearest knowledge-base pose in 3D (is there a close pose at all?);
- ``knn_best`` / ``knn_median``: the best and the median of the K = 256 retrieved poses (2D kNN
  on F5): does retrieval find the close poses?;
- ``baseline``: the mean of those K (the naive baseline); ``lng_mean``: their LNG-weighted mean;
- ``pca_span``: the truth projected on the solve's PCA model (voted view): what the model could
  express if told the right coefficients;
- ``solve_F5`` / ``solve_all``: the solve with the head and paws tracked (the seed's) and with
  every marker tracked;
- ``d_az`` / ``d_el``: the voted view's error (degrees).

Prints a markdown table; asserts nothing. The knowledge base is ``--kb`` (built if missing, the
41 MANN clips minus ``--exclude``, which must name the clips).

    python benchmarks/quadruped_floors.py --kb /tmp/pfv_quadruped_kb_val \\
        --clips D1_009_KAN01_002 D1_010_KAN01_004 D1_005_KAN01_001 \\
        --exclude D1_007_KAN01_001 D1_009_KAN01_001 D1_010_KAN01_001 D1_004_KAN01_001 \\
                  D1_009_KAN01_002 D1_010_KAN01_004 D1_005_KAN01_001
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import sys  # noqa: E402
from collections import defaultdict  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from scipy.spatial import cKDTree  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from core.quadruped import reconstruction as rec  # noqa: E402
from core.quadruped.evaluation import per_frame_error_cm, synthetic_tracks  # noqa: E402
from core.quadruped.gait import GAITS, gait_labels  # noqa: E402
from core.quadruped.knowledge_base import QuadrupedKBSettings, load_or_build  # noqa: E402
from core.quadruped.marker_model import fit_marker_model  # noqa: E402
from core.quadruped.normalisation import normalise_poses, rotation_z  # noqa: E402
from core.quadruped.readers import read_quadruped  # noqa: E402
from core.quadruped.retrieval import lng_select  # noqa: E402
from core.solve.camera import vote_views  # noqa: E402

MANN = ROOT.parent / "shared" / "data" / "quadruped" / "mann_dog_bvh"
COARSE = ((0.0, 30.0, 60.0, 90.0, 120.0, 150.0, 180.0), (0.0, 20.0, 40.0, 60.0))
KEYS = ("floor3d", "knn_best", "knn_median", "baseline", "lng_mean", "pca_span", "solve_F5",
        "solve_all", "d_az", "d_el")  # fmt: skip


def nearest_floor(positions: np.ndarray, tree: cKDTree, truth: np.ndarray) -> np.ndarray:
    """(M,) cm to the nearest knowledge-base pose (the best of 32 by flat distance)."""
    _, ii = tree.query(truth.reshape(len(truth), -1), k=32)
    pairs = zip(ii, truth, strict=True)
    return np.array([per_frame_error_cm(positions[i], t[None]).min() for i, t in pairs])


def span_error(kb, sel, az, el, truth, view_az, config) -> np.ndarray:
    """(M,) cm from the truth to its projection on each frame's PCA model."""
    out = np.zeros(len(truth))
    for t in range(len(truth)):
        ok = rec._in_view(kb, sel.poses[t], sel.cameras[t], az[t], el[t], config)
        nb = rec.aligned_neighbours(kb, sel.poses[t, ok], sel.cameras[t, ok], az[t])
        model = fit_marker_model(nb, sel.weights[t, ok], config.n_components)
        turned = truth[t] @ rotation_z(np.radians(az[t] - view_az)).T
        pose = normalise_poses(model.pose(model.coefficients(turned))[None], kb.marker_set)[0]
        out[t] = per_frame_error_cm(pose, truth[t][None])[0]
    return out


def view_rows(kb, positions, truth, a, e) -> dict:
    """Every measure of one clip seen from (a, e) degrees, (M,) each."""
    config = rec.QuadrupedSolverConfig().resolved(0, 5)  # the F5 model (V = 6) for the span
    tracks = synthetic_tracks(truth, a, e)
    feat = rec.check_tracks(kb, tracks, kb.marker_names)
    poses, cams, dist, valid = rec.retrieve_neighbours(kb, feat, config.k)
    errs = [per_frame_error_cm(positions[p], t[None]) for p, t in zip(poses, truth, strict=True)]
    sel = lng_select(kb, poses, dist, cams, config.window, config.k_hat, valid)
    w = sel.weights + 1e-6
    lng = np.einsum("mk,mkjd->mjd", w / w.sum(1, keepdims=True), positions[sel.poses])
    az, el = vote_views(kb.cameras, sel.cameras, sel.weights, valid)
    f5 = kb.marker_set.index(next(iter(kb.feature_joints.values())))
    names = [kb.marker_names[i] for i in f5]
    solve_f5 = rec.solve_quadruped(kb, tracks[:, f5], names, rec.QuadrupedSolverConfig())
    solve_all = rec.solve_quadruped(kb, tracks, kb.marker_names, rec.QuadrupedSolverConfig())
    return {
        "knn_best": np.array([x.min() for x in errs]),
        "knn_median": np.array([np.median(x) for x in errs]),
        "baseline": per_frame_error_cm(positions[poses].mean(axis=1), truth),
        "lng_mean": per_frame_error_cm(lng, truth),
        "pca_span": span_error(kb, sel, az, el, truth, a, config),
        "solve_F5": per_frame_error_cm(solve_f5.positions, truth),
        "solve_all": per_frame_error_cm(solve_all.positions, truth),
        "d_az": np.abs((az - a + 180.0) % 360.0 - 180.0),
        "d_el": np.abs(el - e),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kb", type=Path, required=True, help="cache folder of the knowledge base")
    ap.add_argument("--clips", nargs="+", required=True, help="held-out MANN clip names")
    ap.add_argument("--exclude", nargs="+", required=True, help="clips left out of the kb")
    ap.add_argument("--frames", type=int, default=300)
    args = ap.parse_args()
    missing = sorted(set(args.clips) - set(args.exclude))
    if missing:
        sys.exit(f"error: expected the test clips among --exclude, got {missing} outside it")
    kb, _ = load_or_build([MANN], args.kb, QuadrupedKBSettings(exclude=tuple(args.exclude)))
    positions = np.asarray(kb.positions, dtype=np.float64)
    tree = cKDTree(positions.reshape(len(positions), -1))
    acc = defaultdict(lambda: defaultdict(float))
    for name in args.clips:
        clip = read_quadruped(MANN / f"{name}.bvh")
        truth = normalise_poses(clip.positions[: args.frames], kb.marker_set)[0]
        gaits = gait_labels(clip.positions[: args.frames], kb.marker_set, clip.fps)
        floor = nearest_floor(positions, tree, truth)
        for a in COARSE[0]:
            for e in COARSE[1]:
                rows = {"floor3d": floor, **view_rows(kb, positions, truth, a, e)}
                for g in (*GAITS, "all"):
                    m = gaits == g if g != "all" else np.ones(len(truth), bool)
                    acc[g]["n"] += m.sum()
                    for k in KEYS:
                        acc[g][k] += rows[k][m].sum()
        print(f"{name}: done", file=sys.stderr, flush=True)
    print("| gait | frames x views | " + " | ".join(KEYS) + " |")
    print("|---|---:|" + "---:|" * len(KEYS))
    for g, d in acc.items():
        if d["n"]:
            cells = " | ".join(f"{d[k] / d['n']:.2f}" for k in KEYS)
            print(f"| {g} | {int(d['n'])} | {cells} |")


if __name__ == "__main__":
    main()
