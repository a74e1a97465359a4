"""Real inputs of every format, from the shared data, for the hostile-input tests and the fuzz
suite to corrupt: tracks (with a known 3D pose), markers, OpenPose frames, COCO keypoint
results, BlazePose landmarks, BVH, DeepMimic and ASF/AMC, each small enough to read in
milliseconds."""

import functools
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from core.body.canonical import CANONICAL_JOINTS
from core.evaluation.synthetic import SyntheticConfig, synthesize_tracks
from core.formats.markers import Markers, dict_from_markers
from core.formats.openpose import BODY_25
from core.formats.tracks import dict_from_tracks
from core.ingest.mocap import load_clip

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data"
WALK = DATA / "deepmimic" / "humanoid3d_walk.txt"  # DeepMimic, 39 frames at 30 Hz
BANDAI = DATA / "human_other" / "bandai_namco_1" / "dataset-1_walk_normal_001.bvh"  # 195 frames
ASF = DATA / "hdm05" / "HDM_bd.asf"
AMC = DATA / "hdm05" / "HDM_bd_squat1Reps_001_120.amc"
needs_data = pytest.mark.skipif(
    not (WALK.is_file() and BANDAI.is_file() and AMC.is_file()),
    reason=f"shared MoCap data not found under {DATA}",
)
F5 = ("head", "left_wrist", "right_wrist", "left_ankle", "right_ankle")


@functools.cache
def walk_positions() -> np.ndarray:
    """(39, 19, 3) canonical positions of the real DeepMimic walk, metres, Z up."""
    return load_clip(WALK).positions


def tracks_dict(n_frames: int = 12, known: bool = True) -> dict:
    """A ``pose_from_video.tracks/1`` object of the real walk seen from 30 degrees (F5, pixels),
    with its first frame's 3D pose as ``known_3d`` when ``known``."""
    pos = walk_positions()[:n_frames]
    config = SyntheticConfig(azimuth_deg=30.0, elevation_deg=10.0, keyframes=(0,))
    d = dict_from_tracks(synthesize_tracks(pos, CANONICAL_JOINTS, config))
    if known:
        d["known_3d"] = {
            "joints": list(CANONICAL_JOINTS),
            "frames": [0],
            "points": [pos[0].tolist()],
        }
    return d


def markers_dict() -> dict:
    """A ``pose_from_video.markers/1`` object: the real walk's F5 joints on its frame 0."""
    d = tracks_dict(1, known=False)
    points = np.array(d["frames"][0], dtype=float)
    return dict_from_markers(Markers(0, F5, points, tuple(d["image_size"]), pattern_size=15))


def openpose_frames(n_frames: int = 4) -> list[dict]:
    """OpenPose BODY_25 files (one object per frame) of the real walk: the 17 canonical joints
    at their keypoints, confidence 0.9; eyes, ears, small toes and heels not found (0, 0, 0)."""
    pos = walk_positions()[:n_frames]
    config = SyntheticConfig(azimuth_deg=30.0, elevation_deg=10.0, joints=CANONICAL_JOINTS)
    points = synthesize_tracks(pos, CANONICAL_JOINTS, config).points
    frames = []
    for t in range(n_frames):
        keypoints = np.zeros((25, 3))
        for k, joint in BODY_25.items():
            keypoints[k] = [*points[t, CANONICAL_JOINTS.index(joint)], 0.9]
        person = {"person_id": [-1], "pose_keypoints_2d": keypoints.ravel().tolist()}
        frames.append({"version": 1.3, "people": [person]})
    return frames


def projected_walk(n_frames: int = 4, az: float = 30.0) -> np.ndarray:
    """(n_frames, 19, 2) pixels of the real walk's canonical joints, 1280 x 720, from ``az``."""
    pos = walk_positions()[:n_frames]
    config = SyntheticConfig(azimuth_deg=az, elevation_deg=10.0, joints=CANONICAL_JOINTS)
    return synthesize_tracks(pos, CANONICAL_JOINTS, config).points


def _face(head: np.ndarray, neck: np.ndarray, offsets) -> np.ndarray:
    """Points around the head (2,): ``offsets`` (n, 2) in head-neck lengths, x right, y up the
    head."""
    up = head - neck
    side = np.array([-up[1], up[0]])
    return head + np.asarray(offsets, float) @ np.stack([side, up])


def coco_results(n_frames: int = 4, seed: int = 0) -> list[dict]:
    """COCO keypoint results (a detector's, the form COCO's evaluation takes) of the real walk:
    one person per image id 1..n_frames, the 13 mapped joints at the projection, eyes and ears
    around the head, scores in [0.55, 0.98]."""
    from core.formats.coco import COCO_17

    rng = np.random.default_rng(seed)
    points = projected_walk(n_frames)
    c = CANONICAL_JOINTS.index
    out = []
    for t in range(n_frames):
        kp = np.zeros((17, 3))
        for k, joint in COCO_17.items():
            kp[k, :2] = points[t, c(joint)]
        eyes_ears = [(-0.15, 0.1), (0.15, 0.1), (-0.35, 0.0), (0.35, 0.0)]
        kp[1:5, :2] = _face(points[t, c("head")], points[t, c("neck")], eyes_ears)
        kp[:, 2] = rng.uniform(0.55, 0.98, 17).round(3)
        out.append(
            {
                "image_id": t + 1,
                "category_id": 1,
                "keypoints": kp.round(2).ravel().tolist(),
                "score": 0.9,
            }
        )
    return out


def blazepose_landmarks(n_frames: int = 4, seed: int = 0) -> np.ndarray:
    """(n_frames, 33, 4) BlazePose landmarks of the real walk: x, y normalised to 1280 x 720,
    z, visibility in [0.5, 0.99]; face points around the head, hand points at the wrists, heels
    at the ankles, foot indices at the feet."""
    from core.formats.blazepose import BLAZEPOSE_33, LANDMARKS

    rng = np.random.default_rng(seed)
    points = projected_walk(n_frames)
    c = CANONICAL_JOINTS.index
    out = np.zeros((n_frames, 33, 4))
    for t in range(n_frames):
        p = {n: points[t, c(n)] for n in CANONICAL_JOINTS}
        for k, joint in BLAZEPOSE_33.items():
            out[t, k, :2] = p[joint]
        face = [(-0.1, 0.1), (-0.15, 0.1), (-0.2, 0.1), (0.1, 0.1), (0.15, 0.1), (0.2, 0.1)]
        face += [(-0.35, 0.0), (0.35, 0.0), (-0.1, -0.2), (0.1, -0.2)]
        out[t, 1:11, :2] = _face(p["head"], p["neck"], face)
        for k, name in enumerate(LANDMARKS):
            for side in ("left", "right"):
                if name in (f"{side}_pinky", f"{side}_index", f"{side}_thumb"):
                    out[t, k, :2] = p[f"{side}_wrist"] + rng.normal(0, 3, 2)
                elif name == f"{side}_heel":
                    out[t, k, :2] = p[f"{side}_ankle"] + [0, 4]
                elif name == f"{side}_foot_index":
                    out[t, k, :2] = p[f"{side}_foot"]
    out[..., :2] /= (1280.0, 720.0)
    out[..., 2] = rng.normal(0, 0.1, (n_frames, 33))
    out[..., 3] = rng.uniform(0.5, 0.99, (n_frames, 33))
    return out.round(6)


def blazepose_json(n_frames: int = 4) -> dict:
    """MediaPipe-style JSON of ``blazepose_landmarks``: frames of ``pose_landmarks`` objects."""
    marks = blazepose_landmarks(n_frames)
    frames = [
        {
            "frame": t,
            "pose_landmarks": [
                {"x": m[0], "y": m[1], "z": m[2], "visibility": m[3]} for m in marks[t].tolist()
            ],
        }
        for t in range(n_frames)
    ]
    return {"image_size": [1280, 720], "fps": 30.0, "frames": frames}


def blazepose_csv(n_frames: int = 4, wide: bool = False) -> str:
    """``blazepose_landmarks`` as CSV: one row per landmark (frame, landmark, x, y, z,
    visibility), or with ``wide`` one row per frame (frame, x0, y0, z0, visibility0, ...)."""
    marks = blazepose_landmarks(n_frames)
    if wide:
        head = ["frame"] + [f"{a}{k}" for k in range(33) for a in ("x", "y", "z", "visibility")]
        rows = [[str(t)] + [repr(v) for v in marks[t].ravel().tolist()] for t in range(n_frames)]
    else:
        head = ["frame", "landmark", "x", "y", "z", "visibility"]
        rows = [
            [str(t), str(k)] + [repr(v) for v in marks[t, k].tolist()]
            for t in range(n_frames)
            for k in range(33)
        ]
    return "\n".join(",".join(r) for r in [head, *rows]) + "\n"


def write_openpose(folder: Path, frames: list) -> Path:
    """One ``clip_<t>_keypoints.json`` per frame object (a str is written as it is, see
    ``_bytes``)."""
    folder.mkdir(parents=True, exist_ok=True)
    for t, f in enumerate(frames):
        text = f if isinstance(f, str) else json.dumps(f)
        (folder / f"clip_{t:012d}_keypoints.json").write_bytes(_bytes(text))
    return folder


def bvh_text(n_frames: int = 8) -> str:
    """The real Bandai Namco walk (22 joints, cm, Y up) cut to its first ``n_frames`` frames."""
    lines = BANDAI.read_text(encoding="utf-8").splitlines()
    m = next(i for i, s in enumerate(lines) if s.strip() == "MOTION")
    head = lines[: m + 1] + [f"Frames: {n_frames}", lines[m + 2]]
    return "\n".join(head + lines[m + 3 : m + 3 + n_frames]) + "\n"


def deepmimic_dict(n_frames: int = 8) -> dict:
    """The real DeepMimic walk cut to its first ``n_frames`` frames."""
    d = json.loads(WALK.read_text(encoding="utf-8"))
    return {"Loop": d["Loop"], "Frames": d["Frames"][:n_frames]}


def amc_text(n_frames: int = 6) -> str:
    """A real HDM05 squat (AMC on HDM_bd.asf) cut to its first ``n_frames`` frames."""
    lines = AMC.read_text(encoding="utf-8", errors="replace").splitlines()
    stop = next(i for i, s in enumerate(lines) if s.strip() == str(n_frames + 1))
    return "\n".join(lines[:stop]) + "\n"


def write_asf_amc(folder: Path, amc: str, asf: str | None = None) -> Path:
    """``HDM_bd.asf`` (the real one unless ``asf`` text is given) and an AMC take beside it."""
    folder.mkdir(parents=True, exist_ok=True)
    if asf is None:
        shutil.copyfile(ASF, folder / ASF.name)
    else:
        (folder / ASF.name).write_bytes(_bytes(asf))
    path = folder / "HDM_bd_squat1Reps_001_120.amc"
    path.write_bytes(_bytes(amc))
    return path


def _bytes(text: str) -> bytes:
    """UTF-8, but a lone surrogate such as '\\udcff' becomes the byte it stands for (0xff): a
    file that is not UTF-8."""
    return text.encode("utf-8", "surrogateescape")
