"""Why does the video solve land further from the truth than the mean of its own neighbours?

Per held-out clip and view (noise 0, F5 tracks like ``python -m core evaluate video``) it prints
the mean joint error (cm, eq. 4.13 on normalised poses) of:

- ``base``: the naive baseline, the unweighted mean of the K neighbours (as evaluate reports);
- ``wmean``: their weighted mean (the solve's weights: OLNG ** weight_power), one view;
- ``best``: the nearest of the K neighbours to the truth (what retrieval delivered at best);
- ``top2d``: the neighbour whose own F5 projection fits the tracks best; ``corr2d``: per frame
  the correlation over the K neighbours of that 2D misfit with the 3D error (near 0: the tracks
  cannot tell the right neighbours from the wrong ones);
- ``span``: the truth projected on each frame's local PCA model (what the model can express);
- ``solve``: the solve with the estimated camera (``--config``, overrides by ``--set``);
- ``el*``: the same solve with the true elevation; ``cam*``: true elevation and azimuth;

and, per term, the solve's mean frame energy at its solution and at the truth's projection on
the same frame's model (same previous frames, camera and root offset refitted in closed form):
if the truth costs more than the solution, the energy prefers the wrong pose (the weights or the
camera are wrong); if less, the optimiser stops short. Prints figures; asserts nothing.

    nice -n 10 /tmp/venvs/py313/bin/python benchmarks/solve_diagnostics.py \\
        --kb out/kb_hdm_only_take_out --classes squat1Reps depositFloorR --views az90,el40
"""

import argparse
import json
import os
import sys
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy loads OpenBLAS

import numpy as np  # noqa: E402
from scipy.optimize import least_squares  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from core.body import quaternion as quat  # noqa: E402
from core.body.canonical import CANONICAL_JOINTS  # noqa: E402
from core.body.projection import camera_axes  # noqa: E402
from core.evaluation.synthetic import F5, SyntheticConfig, synthesize_tracks  # noqa: E402
from core.evaluation.video import check_held_out, normalised_truth, parse_views  # noqa: E402
from core.ingest.mocap import load_clip  # noqa: E402
from core.knowledge.knowledge_base import load_knowledge_base, normalise_rotations  # noqa: E402
from core.solve import video as video_mod  # noqa: E402
from core.solve.config import load_solver_config  # noqa: E402
from core.solve.energies import EnergyWeights  # noqa: E402
from core.solve.neighbours import (  # noqa: E402
    aligned_positions,
    heading_quat,
    neighbour_mean,
    retrieve,  # noqa: E402
)

DATA = ROOT.parent / "shared" / "data"
TERMS = ("prior", "pose", "control", "smooth", "camera")


def error_cm(a: np.ndarray, b: np.ndarray) -> float:
    return float(100.0 * np.linalg.norm(a - b, axis=-1).mean())


def configured(name: str, sets: list[str]):
    """The solver config ``name`` with ``key=value`` overrides (``weights.control=1``)."""
    config = load_solver_config(name)
    for item in sets:
        key, value = item.split("=", 1)
        if key.startswith("weights."):
            w = config.weights
            config = replace(config, weights=EnergyWeights(**{**w.__dict__, key[8:]: float(value)}))
        else:
            old = getattr(config, key)
            cast = type(old) if old is not None else float
            config = replace(config, **{key: cast(value) if cast is not bool else value == "1"})
    return config


def term_energies(problem, x: np.ndarray) -> dict:
    """Energy of each term block at parameters x (P,)."""
    r = problem.residuals(x[None])[0]
    k = len(problem.nb_weights)
    n_ctrl = 2 * int(problem._present.sum()) if problem.control_case == 2 else 0
    if problem.variant == "ch4":
        sizes = [problem.model.n_components, len(problem._pos_basis), n_ctrl]
    else:
        sizes = [k, k, n_ctrl]
    if problem.prev1 is not None and problem.prev2 is not None:
        kernel = problem.variant == "ch5" and problem.nb_accel is not None
        sizes.append(k if kernel else problem.prev1.size)
    else:
        sizes.append(0)
    sizes.append(4)
    out, row = {}, 0
    for name, n in zip(TERMS, sizes, strict=True):
        out[name] = float(np.sum(r[row : row + n] ** 2))
        row += n
    return out


class Probe:
    """Wraps the solver's per-frame fit: records per-term energies at the solution and at the
    truth's projection on the frame's local model, and the span error."""

    def __init__(self, kb, truth_rot: np.ndarray, rel_az: np.ndarray, truth_pos: np.ndarray):
        self.kb, self.truth_rot, self.rel_az, self.truth_pos = kb, truth_rot, rel_az, truth_pos
        self.at_solution, self.at_truth, self.span = [], [], []
        self._orig_problem = video_mod._frame_problem

    def __enter__(self):
        probe = self

        def frame_problem(fit, t, p, c, w):
            problem, prev1, prev2 = probe._orig_problem(fit, t, p, c, w)
            probe._record(fit, t, problem)
            return problem, prev1, prev2

        video_mod._frame_problem = frame_problem
        return self

    def __exit__(self, *exc):
        video_mod._frame_problem = self._orig_problem

    def _record(self, fit, t, problem):
        model, v = problem.model, problem.model.n_components
        q = np.array(self.truth_rot[t])
        # the truth in the frame's model frame: camera at the estimated azimuth A sees it
        # from the true relative azimuth, so its heading there is A - rel_az
        q[0] = quat.multiply(heading_quat(np.array(fit.camera.azimuth[t] - self.rel_az[t])), q[0])
        x = np.zeros(problem.n_params)
        x[:v] = model.coefficients(q)
        _, pos = problem.pose(x[None])

        def camera_only(cam):  # the pose held at the truth, its root offset, turn and scale fitted
            return problem.residual_vector(np.concatenate([x[:v], cam]))

        x[v:] = least_squares(camera_only, np.zeros(4), method="lm").x
        self.at_truth.append(term_energies(problem, x))
        self._pending = (problem, t)
        spanned = np.array(pos[0])
        turn = heading_quat(np.array(-(fit.camera.azimuth[t] - self.rel_az[t])))
        self.span.append(error_cm(quat.rotate(turn[None], spanned), self.truth_pos[t]))

    def solution(self, problem, x):
        self.at_solution.append(term_energies(problem, x))


def probed_fit(probe: Probe):
    """video._fit_frame, also recording the energies at the LM's solution."""
    orig = video_mod._fit_frame

    def fit_frame(fit, t, p, c, w):
        captured = {}
        orig_ls = video_mod.least_squares

        def ls(*a, **kw):
            res = orig_ls(*a, **kw)
            captured["x"] = res.x
            return res

        video_mod.least_squares = ls
        try:
            orig(fit, t, p, c, w)
        finally:
            video_mod.least_squares = orig_ls
        probe.solution(probe._pending[0], captured["x"])

    return orig, fit_frame


def true_camera(rel_az: np.ndarray, elevation: float, azimuth: bool):
    """video.estimate_camera with the true elevation (and, if azimuth, the true azimuth)."""
    orig = video_mod.estimate_camera

    def estimate(kb, tracks, nb, config):
        cam = orig(kb, tracks, nb, config)
        az = np.array(rel_az) % 360.0 if azimuth else cam.azimuth
        el = np.full_like(cam.elevation, elevation)
        # the scale and root follow the view: refit them with the true one
        from core.solve.camera import VideoCamera, fit_scale_and_root

        fidx = kb.joint_indices(tracks.joint_names)
        model = np.zeros((len(nb), len(fidx), 3))
        for t in range(len(nb)):
            if nb.valid[t]:
                pos = aligned_positions(kb, nb.poses[t], nb.cameras[t], az[t])
                wt = nb.weights[t] + 1e-6
                model[t] = np.einsum("k,kjd->jd", wt / wt.sum(), pos[:, fidx])
        scale, root = fit_scale_and_root(tracks.image_up(), model, az, el, scale=config.scale)
        return VideoCamera(az, el, scale, root)

    return orig, estimate


def weighted_mean(kb, nb) -> np.ndarray:
    """Per frame the weighted mean of the neighbours (weights as the solve uses them)."""
    out = np.empty((len(nb),) + tuple(kb.positions.shape[1:]))
    for t in range(len(nb)):
        az = np.radians(kb.cameras[nb.cameras[t], 0])
        w = nb.weights[t] + 1e-6
        centre = np.degrees(np.arctan2((w * np.sin(az)).sum(), (w * np.cos(az)).sum()))
        pos = aligned_positions(kb, nb.poses[t], nb.cameras[t], centre)
        out[t] = np.einsum("k,kjd->jd", w / w.sum(), pos)
    return out


def two_d_evidence(kb, nb, points: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """How much the tracks say about which neighbour is right: per frame, the correlation over
    the K neighbours between each one's own 2D misfit (its F5 joints seen by its own camera,
    scale and offset fitted) and its 3D error; and the 3D error (cm) of the best-fitting one."""
    fidx = kb.joint_indices(F5)
    corr, top = [], []
    for t in np.flatnonzero(nb.valid):
        p, c = nb.poses[t], nb.cameras[t]
        axes = camera_axes(kb.cameras[c, 0], kb.cameras[c, 1])  # (K, 2, 3)
        proj = np.einsum("knd,ked->kne", np.asarray(kb.positions[p][:, fidx], float), axes)
        x = points[t] - points[t].mean(0)
        pc = proj - proj.mean(1, keepdims=True)
        s = np.einsum("kne,ne->k", pc, x) / np.einsum("kne,kne->k", pc, pc)
        misfit = np.sqrt(((s[:, None, None] * pc - x) ** 2).sum(-1).mean(-1))
        e3 = np.linalg.norm(kb.positions[p] - truth[t], axis=-1).mean(-1)
        corr.append(np.corrcoef(misfit, e3)[0, 1])
        top.append(100 * e3[np.argmin(misfit)])
    return float(np.nanmean(corr)), float(np.mean(top))


def solve_err(kb, tracks, config, nb, truth, probe=None) -> tuple[float, float]:
    """(error cm, mean elevation error deg) of one solve."""
    if probe is None:
        res = video_mod.solve_motion(kb, tracks, config, neighbours=nb)
    else:
        orig, wrapped = probed_fit(probe)
        video_mod._fit_frame = wrapped
        try:
            with probe:
                res = video_mod.solve_motion(kb, tracks, config, neighbours=nb)
        finally:
            video_mod._fit_frame = orig
    el = tracks.meta["camera"]["elevation_deg"]
    return error_cm(res.normalised, truth), float(np.mean(np.abs(res.camera[:, 1] - el)))


def one_view(kb, clip, truth, config, az, el, energies: bool, cams: bool = True) -> dict:
    synth = SyntheticConfig(joints=F5, azimuth_deg=float(az), elevation_deg=float(el), fps=clip.fps)
    tracks = synthesize_tracks(clip.positions, CANONICAL_JOINTS, synth)
    nb = retrieve(kb, tracks, config)
    ok = nb.valid
    heading = np.degrees(quat.yaw_about_z(clip.local_rotations()[:, 0]))
    rel_az = az - heading
    row = {"clip": clip.name, "azimuth": float(az), "elevation": float(el)}
    row["base"] = error_cm(neighbour_mean(kb, nb.poses[ok], nb.cameras[ok]), truth[ok])
    row["wmean"] = error_cm(weighted_mean(kb, nb)[ok], truth[ok])
    d = np.linalg.norm(kb.positions[nb.poses[ok]] - truth[ok][:, None], axis=-1).mean(-1)
    row["best"] = float(100 * d.min(axis=1).mean())
    row["corr2d"], row["top2d"] = two_d_evidence(kb, nb, tracks.image_up(), truth)
    truth_rot = normalise_rotations(clip.local_rotations())
    probe = Probe(kb, truth_rot, rel_az, truth) if energies else None
    row["solve"], row["el_err_deg"] = solve_err(kb, tracks, config, nb, truth, probe)
    if probe is not None:
        row["span"] = float(np.mean(probe.span))
        row["E_solution"] = {k: float(np.mean([e[k] for e in probe.at_solution])) for k in TERMS}
        row["E_truth"] = {k: float(np.mean([e[k] for e in probe.at_truth])) for k in TERMS}
        row["truth_cheaper"] = float(
            np.mean(
                [
                    sum(a.values()) < sum(b.values())
                    for a, b in zip(probe.at_truth, probe.at_solution, strict=True)
                ]
            )
        )
    for name, az_too in (("el*", False), ("cam*", True)) if cams else ():
        orig, est = true_camera(rel_az, float(el), az_too)
        video_mod.estimate_camera = est
        try:
            row[name] = solve_err(kb, tracks, config, nb, truth)[0]
        finally:
            video_mod.estimate_camera = orig
    return row


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--kb", type=Path, default=ROOT / "out" / "kb_hdm_only_take_out")
    ap.add_argument("--classes", nargs="*", default=["squat1Reps"])
    ap.add_argument("--take", default="bd_{}_001", help="HDM05 take pattern, {} = class")
    ap.add_argument("--paths", nargs="*", default=[], type=Path, help="other held-out clips")
    ap.add_argument("--views", default="az90,el40")
    ap.add_argument("--config", default="pfv")
    ap.add_argument("--set", nargs="*", default=[], help="config overrides key=value")
    ap.add_argument("--no-energies", action="store_true")
    ap.add_argument("--no-true-camera", action="store_true")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    kb = load_knowledge_base(args.kb)
    config = configured(args.config, args.set)
    rows = []
    cols = ["base", "wmean", "best", "top2d", "corr2d", "span", "solve", "el*", "cam*"]
    cols.append("el_err_deg")
    print(f"{'clip':>34s} {'view':>7s} " + " ".join(f"{c:>6s}" for c in cols), flush=True)
    paths = [DATA / "hdm05" / f"HDM_{args.take.format(c)}_120.amc" for c in args.classes]
    for path in paths + list(args.paths):
        cls = path.stem
        clip = load_clip(path, fps=kb.settings.fps)
        check_held_out(kb, [clip])
        truth = normalised_truth(kb, clip)
        for az, el in parse_views(args.views):
            row = one_view(
                kb, clip, truth, config, az, el, not args.no_energies, not args.no_true_camera
            )
            rows.append(row)
            vals = " ".join(f"{row.get(c, float('nan')):6.2f}" for c in cols)
            print(f"{cls:>34s} {az:3.0f}/{el:2.0f} {vals}", flush=True)
            if "E_truth" in row:
                et, es = row["E_truth"], row["E_solution"]
                print(
                    "    energy at truth / solution: "
                    + "  ".join(f"{k} {et[k]:.4f}/{es[k]:.4f}" for k in TERMS)
                    + f"  (truth cheaper in {100 * row['truth_cheaper']:.0f}% of frames)",
                    flush=True,
                )
    for c in cols:
        vals = [r[c] for r in rows if c in r]
        if vals:
            print(f"mean {c}: {np.mean(vals):.2f}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"config": args.set, "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
