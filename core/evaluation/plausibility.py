"""Plausibility of a video solve where no 3D truth exists (a real clip): figures from the motion
itself and from a 2D reference (a neural detector's joints, the pseudo-truth).

Each function takes world joint positions ``(F, J, 3)`` (metres, Z up, as ``SolveResult``) with
their joint names, or image points in pixels (x right, y down, NaN where missing):

- ``bone_length_spread``: how much each bone's length varies (a skeleton solve keeps it 0);
- ``heading_deg`` / ``heading_steps_deg``: the hips' heading per frame and its frame-to-frame
  steps (a person who does not turn keeps them small);
- ``trunk_tilt_deg``: the angle of the trunk (hip midpoint to neck) from the vertical;
- ``jitter_mm``: the mean second difference of the root-relative joints (mm per frame²);
- ``foot_skate_cm_s``: the horizontal speed of a foot while it is on the ground;
- ``projected_points`` and ``agreement``: the solve's joints in the image, and the share of
  reference points within a fraction of the body height of them (for joints that were not
  tracked: "the untracked joints project onto the person").
"""

import numpy as np

from ..errors import InputError


def _index(joint_names, name: str, what: str = "joint_names") -> int:
    names = list(joint_names)
    if name not in names:
        raise InputError(f"{what}: expected a joint {name!r}, got {names}")
    return names.index(name)


def bone_length_spread(positions: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """(J - 1,) per bone (joint j > 0 to its parent), the coefficient of variation of its length
    over the frames, in %; NaN for a bone of zero mean length."""
    p = np.asarray(positions, dtype=np.float64)
    child = np.flatnonzero(np.asarray(parents) >= 0)
    length = np.linalg.norm(p[:, child] - p[:, np.asarray(parents)[child]], axis=-1)
    mean = np.nanmean(length, axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(mean > 1e-9, 100.0 * np.nanstd(length, axis=0) / mean, np.nan)


def heading_deg(positions: np.ndarray, joint_names) -> np.ndarray:
    """(F,) the facing direction about Z in degrees: the horizontal normal of the hips' left-to-
    right vector (0 = facing +Y... any fixed origin: only its changes are used)."""
    p = np.asarray(positions, dtype=np.float64)
    across = p[:, _index(joint_names, "right_hip")] - p[:, _index(joint_names, "left_hip")]
    return np.degrees(np.arctan2(across[:, 1], across[:, 0]))


def heading_steps_deg(positions: np.ndarray, joint_names) -> np.ndarray:
    """(F - 1,) the absolute heading change between consecutive frames, degrees in [0, 180]."""
    return _steps(heading_deg(positions, joint_names))


def _steps(heading: np.ndarray) -> np.ndarray:
    step = np.diff(heading)
    return np.abs((step + 180.0) % 360.0 - 180.0)


def trunk_tilt_deg(positions: np.ndarray, joint_names) -> np.ndarray:
    """(F,) the angle in degrees between the vertical and the trunk, from the hips' midpoint to
    the neck."""
    p = np.asarray(positions, dtype=np.float64)
    hips = 0.5 * (p[:, _index(joint_names, "left_hip")] + p[:, _index(joint_names, "right_hip")])
    trunk = p[:, _index(joint_names, "neck")] - hips
    cos = trunk[:, 2] / np.maximum(np.linalg.norm(trunk, axis=-1), 1e-12)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def jitter_mm(positions: np.ndarray, root: int = 0) -> float:
    """The mean norm of the second difference of the root-relative joints, mm per frame²
    (a smooth motion at 30 fps has a few mm; frame-to-frame noise shows as more)."""
    p = np.asarray(positions, dtype=np.float64)
    if len(p) < 3:
        raise InputError(f"expected at least 3 frames for jitter, got {len(p)}")
    rel = p - p[:, root : root + 1]
    return float(1000.0 * np.nanmean(np.linalg.norm(np.diff(rel, n=2, axis=0), axis=-1)))


def foot_skate_cm_s(
    positions: np.ndarray, joint_names, fps: float, contact_m: float = 0.03
) -> float:
    """The mean horizontal speed (cm/s) of the ankles on frames where an ankle is within
    ``contact_m`` of its lowest height in the clip (planted): 0 for feet that never slide. A
    comparative figure: a real MoCap walk (CMU 02_01) gives 48 cm/s, as the ankle rolls over
    heel and toe while the foot is down; a foot that stands still gives ~0."""
    p = np.asarray(positions, dtype=np.float64)
    speeds = []
    for name in ("left_ankle", "right_ankle"):
        a = p[:, _index(joint_names, name)]
        planted = a[:, 2] <= np.nanmin(a[:, 2]) + contact_m
        both = planted[1:] & planted[:-1]
        v = np.linalg.norm(np.diff(a[:, :2], axis=0), axis=-1) * fps
        speeds.append(v[both])
    v = np.concatenate(speeds)
    return float(100.0 * v.mean()) if len(v) else float("nan")


def projected_points(result, joint_names, image_size: tuple[int, int]) -> np.ndarray:
    """(F, n, 2) pixels (x right, y down) of the joints ``joint_names`` of a ``SolveResult``
    through its per-frame camera (``SolveResult.projected_px``)."""
    idx = [_index(result.joint_names, n, "result joint_names") for n in joint_names]
    return result.projected_px(image_size)[:, idx]


def body_height_px(reference: np.ndarray) -> np.ndarray:
    """(F,) the reference person's height in the image: the vertical extent of their points,
    pixels (NaN on a frame without points)."""
    y = np.asarray(reference, dtype=np.float64)[..., 1]
    out = np.full(len(y), np.nan)
    seen = np.isfinite(y).any(axis=1)
    out[seen] = np.nanmax(y[seen], axis=1) - np.nanmin(y[seen], axis=1)
    return out


def agreement(points: np.ndarray, reference: np.ndarray, fraction: float = 0.05) -> np.ndarray:
    """(n,) per joint, the share of the frames with a reference point where ``points`` (F, n, 2)
    lie within ``fraction`` of the body height of it (NaN for a joint never in the reference).
    A missing point counts as a miss."""
    ref = np.asarray(reference, dtype=np.float64)
    pts = np.asarray(points, dtype=np.float64)
    if pts.shape != ref.shape:
        raise InputError(f"expected points of the reference's shape {ref.shape}, got {pts.shape}")
    height = np.nanmedian(body_height_px(ref))
    seen = np.isfinite(ref).all(axis=-1)
    err = np.linalg.norm(pts - ref, axis=-1)
    near = np.where(np.isfinite(err), err <= fraction * height, False) & seen
    count = seen.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, near.sum(axis=0) / count, np.nan)


def _unwrapped(deg: np.ndarray) -> np.ndarray:
    return np.degrees(np.unwrap(np.radians(deg)))


def summary(result) -> dict:
    """The motion-only figures of a ``SolveResult`` (no reference), rounded for a report."""
    names = result.joint_names
    heading = heading_deg(result.positions, names)
    steps = _steps(heading)
    tilt = trunk_tilt_deg(result.positions, names)
    spread = bone_length_spread(result.positions, result.parents)
    return {
        "frames": int(len(result.positions)),
        "bone_length_cv_max_pct": round(float(np.nanmax(spread)), 3),
        "heading_step_max_deg": round(float(steps.max()), 1),
        "heading_step_p95_deg": round(float(np.percentile(steps, 95)), 1),
        "heading_steps_over_15deg": int((steps > 15.0).sum()),
        "heading_range_deg": round(float(np.ptp(_unwrapped(heading))), 1),
        "trunk_tilt_median_deg": round(float(np.median(tilt)), 1),
        "trunk_tilt_max_deg": round(float(tilt.max()), 1),
        "jitter_mm": round(jitter_mm(result.positions), 2),
        "foot_skate_cm_s": round(foot_skate_cm_s(result.positions, names, result.fps), 1),
    }
