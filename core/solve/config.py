"""Solver settings: the video solver's :class:`SolverConfig` and the image solver's
:class:`ImageConfig`, and their presets (``presets/solver/*.toml``).

All kinds of preset share the folder; an image-solver preset declares
``format = "pose_from_video.image_solver/1"``, a robust image-solver preset (ch. 7.4,
:class:`RobustImageConfig`) ``"pose_from_video.robust_image_solver/1"``, a video-solver preset
has no ``format``. Both are
read through the one preset loader (``core.presets.load_preset``), which checks every key's
type and names the file and the field of anything wrong.
"""

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .. import checks
from ..errors import InputError
from ..presets import (
    BOOLEAN,
    PRESETS_DIR,
    STRING,
    STRINGS,
    Table,
    Value,
    integer,
    load_preset,
    number,
    one_of,
    read_toml,
)
from .energies import EnergyWeights

SOLVER_PRESETS = PRESETS_DIR / "solver"
"""The folder of the solver presets (video and image)."""

IMAGE_SOLVER_FORMAT = "pose_from_video.image_solver/1"
"""The ``format`` of presets/solver/*.toml files that configure the single-image solver."""


@dataclass(frozen=True)
class SolverConfig:
    """Video-solver settings (presets/solver/*.toml)."""

    name: str = "ch5"
    variant: str = "ch5"
    k: int = 4096
    k_hat: int = 256
    use_olng: bool = True
    window: int = 8
    two_way: bool = False  # OLNG scores paths back and ahead (offline; selection.select_neighbours)
    n_components: int = 32
    control_case: int = 2
    keyframe_weight: float = 10.0
    max_nfev: int = 30
    ftol: float = 1e-8  # least_squares' relative cost-change tolerance (its default)
    xtol: float = 1e-8  # least_squares' relative step tolerance (its default)
    weight_power: float = 1.0  # neighbour weights: eq. 5.5's to this power (> 1: sharper)
    warm_start: str = "previous"  # LM start: "previous" result or the "best" of a few (_start)
    x_scale: str | float = 1.0  # least_squares' x_scale: 1.0 or "jac" (MINPACK's own scaling)
    weights: EnergyWeights = field(default_factory=lambda: EnergyWeights(0.3, 0.2, 0.1, 0.07))
    focal_px: float | None = None  # None: 1.2 x image width (about a 45 degree lens)
    scale: float | None = None  # a known pixels-per-metre scale
    camera_sigma: float = 2.0
    kernel_neighbours: int = 64  # ch. 5 kernel terms use the best-weighted neighbours only
    # Neighbours whose body tilt (the root's up axis from vertical) is far from the previous
    # result's lose weight, exp(-(difference / tilt_gate_deg)^2); None: no gate (the seed).
    tilt_gate_deg: float | None = None
    # Likewise for the heading (the root's turn about the vertical, in this frame's view): a
    # person does not turn by tens of degrees between two frames, though the five F5 points of
    # a figure turned by 30 degrees project much alike. None: no gate (the seed).
    heading_gate_deg: float | None = None
    # Motion windows (core/knowledge/motion_window.py): the kNN rows reranked by how their clip
    # moves over frames -motion_window ... +motion_window (every motion_step) against the
    # tracks; 0: off (the seed). With the OLNG the best motion_pool rows go on to it, without it
    # the best k_hat are kept, weighted by their motion distance.
    motion_window: int = 0
    motion_step: int = 5
    motion_pool: int = 1024
    # ... only for tracks whose largest feature set has at most this many joints (F5): with 14
    # tracked joints the single frame says enough and the windows lose (validation, F14 tracks:
    # 6.48 cm without them, 6.85 with; benchmarks/REAL_CLIP_RESULTS.md)
    motion_joints: int = 5
    # Frames retrieved and kept at a time (core/solve/windows.py): memory is bounded by this, not
    # by the clip's length (about 0.2 MiB per frame of it at k = 4096); the result is the same.
    stream_frames: int = 256

    def with_k(self, k: int | None) -> "SolverConfig":
        """These settings retrieving ``k`` poses per frame (and keeping at most k); None: as is."""
        if k is None:
            return self
        return replace(self, k=k, k_hat=min(self.k_hat, k))


FOCAL_PX_RANGE = (1.0, 1e6)
"""A known focal length, pixels (a lens of 45 degrees on a 1280 px image: about 1500)."""
SCALE_RANGE = (1.0, 1e6)
"""A known scale at the subject, pixels per metre (a person of 300 px: about 170)."""
_COUNT_K = integer(1, checks.MAX_NEIGHBOURS)  # the command line's --k has the same bound
_KEPT = integer(1, 16_384)  # neighbours kept per frame: each enters the local model
_KERNEL = integer(1, 4_096)  # neighbours in each evaluation of a kernel energy
_NFEV = integer(1, 200)
_COMPONENTS = integer(1, 1_000)
_WEIGHT = number(0.0, 1e6)
_TOLERANCE = number(1e-15, 1.0)

VIDEO_SOLVER_SCHEMA = Table(
    keys={
        "name": STRING,
        "variant": one_of("ch4", "ch5"),
        "k": _COUNT_K,
        "k_hat": _KEPT,
        "use_olng": BOOLEAN,
        "window": integer(1, 1_000),
        "two_way": BOOLEAN,
        "n_components": _COMPONENTS,
        "control_case": one_of(1, 2),
        "keyframe_weight": _WEIGHT,
        "max_nfev": _NFEV,
        "ftol": _TOLERANCE,
        "xtol": _TOLERANCE,
        "weight_power": number(1e-3, 100.0),
        "warm_start": one_of("previous", "best"),
        "x_scale": Value(
            "'jac' or a number in [1e-12, 1e+12]",
            lambda x: x == "jac" or number(1e-12, 1e12).accepts(x),
        ),
        "weights": Table(
            keys={k: _WEIGHT for k in EnergyWeights.__dataclass_fields__},
            required=tuple(EnergyWeights.__dataclass_fields__),
        ),
        "focal_px": number(*FOCAL_PX_RANGE, "pixels"),
        "scale": number(*SCALE_RANGE, "pixels per metre"),
        "camera_sigma": number(1e-3, 1e4, "frames"),
        "kernel_neighbours": _KERNEL,
        "tilt_gate_deg": number(1e-3, 360.0, "degrees"),
        "heading_gate_deg": number(1e-3, 360.0, "degrees"),
        "motion_window": integer(0, 300),
        "motion_step": integer(1, 300),
        "motion_pool": _KEPT,
        "motion_joints": integer(1, 1000),
        "stream_frames": integer(1, 1_000_000),
    },
    required=("weights",),
)
"""A video-solver preset: the fields of :class:`SolverConfig`, ``[weights]`` as EnergyWeights."""


def video_solver_presets() -> list[str]:
    """Names of the video-solver presets in presets/solver (image-solver presets left out)."""
    return [
        p.stem
        for p in sorted(SOLVER_PRESETS.glob("*.toml"))
        if read_toml(p, "solver preset").get("format") is None
    ]


def load_solver_config(name_or_path: str) -> SolverConfig:
    """A video-solver preset by name (ch4, ch5, pfv) or TOML path."""
    path = Path(name_or_path)
    known = video_solver_presets()
    if not path.suffix:
        path = SOLVER_PRESETS / f"{name_or_path}.toml"
    if not path.is_file() or (not Path(name_or_path).suffix and path.stem not in known):
        raise InputError(
            f"expected a solver preset of {known} or a TOML file, got {name_or_path!r}"
        )
    d = load_preset(path, VIDEO_SOLVER_SCHEMA, "solver preset")
    weights = EnergyWeights(**d.pop("weights"))
    return SolverConfig(**d, weights=weights)


@dataclass(frozen=True)
class ImageConfig:
    """Settings of the image solver (presets/solver/image.toml)."""

    name: str = "image"
    feature_sets: tuple[str, ...] = ("F5", "F7", "F9", "F11", "F14")
    k: int = 256
    n_components: int = 24
    max_nfev: int = 6
    camera_max_nfev: int = 10
    camera_neighbours: int = 64
    search_eps: float = 2.0
    kernel_neighbours: int = 64
    check_mirror: bool = True
    switch_ratio: float = 0.6
    tie_ratio: float = 1.25
    mirror_camera_nfev: int | None = None  # camera LM evaluations of the swapped reading
    alternative_max_nfev: int | None = None  # pose-fit LM evaluations of the offered alternative
    weights: tuple[float, float, float] = (0.8, 1.4, 1.8)  # angles, positions, projection
    joint_dof: dict = field(default_factory=dict)  # joint name -> degrees of freedom
    # The lift onto the 2D joints after the fit (``lift``): Gauss-Newton steps (0: no lift),
    # its tolerances, and how many neighbours (those whose projection fits best) are lifted
    # as well, the cheapest lift kept.
    lift_iterations: int = 0
    lift_sigma_2d: float = 0.1
    lift_sigma_rotation: float = 0.3
    lift_sigma_length: float = 0.2
    lift_starts: int = 0
    lift_start_iterations: int = 8
    lift_robust: float = float("inf")  # the Cauchy kernel's c (lift.LiftSettings.robust)
    lift_fallback: float = float("inf")  # keep the fit when the lift misses a joint by more
    # than this share of the 2D joints' rms radius
    lift_consensus: float = 0.0  # > 0: the lifts blended, weights exp(-(cost - min) / this)

    def joint_weights(self, joint_names) -> np.ndarray:
        """(J,) DoF weights over their mean; ones where the preset gives no DoF."""
        dof = np.array([float(self.joint_dof.get(n, 1.0)) for n in joint_names])
        return dof / dof.mean()


_IMAGE_WEIGHTS = ("angles", "positions", "projection")
IMAGE_SOLVER_SCHEMA = Table(
    keys={
        "name": STRING,
        "feature_sets": STRINGS,
        "k": _COUNT_K,
        "n_components": _COMPONENTS,
        "max_nfev": _NFEV,
        "camera_max_nfev": _NFEV,
        "camera_neighbours": _KERNEL,
        "search_eps": number(0.0, 1e3),
        "kernel_neighbours": _KERNEL,
        "check_mirror": BOOLEAN,
        "switch_ratio": number(1e-6, 1e6),
        "tie_ratio": number(1e-6, 1e6),
        "mirror_camera_nfev": _NFEV,
        "alternative_max_nfev": _NFEV,
        "weights": Table(keys={k: _WEIGHT for k in _IMAGE_WEIGHTS}, required=_IMAGE_WEIGHTS),
        "joint_dof": Table(values=number(1e-3, 1e3)),
        "lift_iterations": integer(0, 200),
        "lift_sigma_2d": number(1e-4, 1e3),
        "lift_sigma_rotation": number(1e-4, 1e3),
        "lift_sigma_length": number(1e-4, 1e3),
        "lift_starts": integer(0, 256),
        "lift_start_iterations": _NFEV,
        "lift_robust": number(1e-3, 1e6),
        "lift_fallback": number(0.0, 1e6),
        "lift_consensus": number(0.0, 1e6),
    },
    required=("weights",),
)
"""An image-solver preset (``format = "pose_from_video.image_solver/1"``): the fields of
:class:`ImageConfig`, ``[weights]`` angles, positions, projection."""


def load_image_config(name_or_path: str = "image") -> ImageConfig:
    """The image-solver preset by name (``image``) or TOML path."""
    path = Path(name_or_path)
    if not path.suffix:
        path = SOLVER_PRESETS / f"{name_or_path}.toml"
    if not path.is_file():
        raise InputError(f"expected an image-solver preset name or TOML file, got {name_or_path!r}")
    d = load_preset(path, IMAGE_SOLVER_SCHEMA, "image-solver preset", format=IMAGE_SOLVER_FORMAT)
    w = d.pop("weights")
    d["feature_sets"] = tuple(d.get("feature_sets", ImageConfig.feature_sets))
    return ImageConfig(**d, weights=tuple(float(w[k]) for k in _IMAGE_WEIGHTS))


ROBUST_IMAGE_SOLVER_FORMAT = "pose_from_video.robust_image_solver/1"
_ROBUST_WEIGHTS = ("projection", "retrieved", "anthropometric")


@dataclass(frozen=True)
class RobustImageConfig:
    """Settings of the robust image solver (seed ch. 7.4; presets/solver/image_robust.toml).

    joint_sets: {family: knowledge-base feature sets, first complete one used}, e.g. upper ->
    (upper, upper14); unary_sigma: the width of a joint's evidence (eq. 7.13) as a share of the
    2D pose's rms radius; outlier_floor: the evidence below which a joint counts as wrong
    (eq. 7.12); weights: w_p, w_r, w_a of eq. 7.3; final_fit: "energies" (eq. 7.9) or "ch6"
    (the ch. 6 solve, preset ``image``, of the refined 2D pose x_hat); redetections: with a
    detector's heat maps (``solve.redetection``), how often the 2D pose is detected again with
    binaries from the kept retrieved poses and the whole solve re-run (sec. 7.4.3: 1 is the
    seed's two iterations; the preset: 0, it lowers PCK on LSP photos);
    redetect_binary_weight: those binaries' weight against the log unaries;
    retrieval_min_confidence: a given joint of lower confidence is left out of the retrieval
    (the knowledge base's largest feature set without it, when it has one) and counts in the
    fit by its confidence only.
    """

    name: str = "image_robust"
    joint_sets: dict = field(
        default_factory=lambda: {
            "upper": ("upper", "upper14"),
            "lower": ("lower", "lower14"),
            "left": ("left", "left14"),
            "right": ("right", "right14"),
            "all": ("all", "F14"),
        }
    )
    k: int = 256
    k_w: int = 64
    merge: str = "inferred"
    n_components: int = 18
    iterations: int = 2
    search_eps: float = 2.0
    camera_neighbours: int = 64
    camera_max_nfev: int = 10
    max_iter: int = 60
    final_fit: str = "energies"
    unary_sigma: float = 0.15
    outlier_floor: float = 0.05
    redetections: int = 0
    redetect_binary_weight: float = 1.0
    weights: tuple[float, float, float] = (0.55, 0.35, 0.065)  # projection, retrieved, limbs
    method: str = "sets"  # "sets": ch. 7.4 as above; "limbs": solve.limb_outliers
    limb_threshold: float = 4.0
    max_limbs: int = 2
    limb_sets: tuple[str, ...] = ("upper14", "lower14", "left14", "right14")
    retrieval_min_confidence: float = 0.0


ROBUST_IMAGE_SOLVER_SCHEMA = Table(
    keys={
        "name": STRING,
        "joint_sets": Table(values=STRINGS, non_empty=True),
        "k": _COUNT_K,
        "k_w": _KERNEL,
        "merge": one_of("all", "inferred"),
        "n_components": _COMPONENTS,
        "iterations": integer(1, 1_000),
        "search_eps": number(0.0, 1e3),
        "camera_neighbours": _KERNEL,
        "camera_max_nfev": _NFEV,
        "max_iter": _NFEV,
        "final_fit": one_of("energies", "ch6"),
        "unary_sigma": number(1e-6, 1e3),
        "outlier_floor": number(1e-9, 1.0),
        "redetections": integer(0, 10),
        "redetect_binary_weight": number(1e-6, 1e3),
        "method": one_of("sets", "limbs"),
        "limb_threshold": number(0.0, 1e6),
        "max_limbs": integer(0, 4),
        "limb_sets": STRINGS,
        "retrieval_min_confidence": number(0.0, 1.0),
        "weights": Table(keys={k: _WEIGHT for k in _ROBUST_WEIGHTS}, required=_ROBUST_WEIGHTS),
    },
    required=("weights", "joint_sets"),
)
"""A robust image-solver preset: the fields of :class:`RobustImageConfig`, ``[joint_sets]``
family = [feature set, ...], ``[weights]`` projection, retrieved, anthropometric."""


def load_robust_image_config(name_or_path: str = "image_robust") -> RobustImageConfig:
    """The robust image-solver preset by name (``image_robust``) or TOML path."""
    path = Path(name_or_path)
    if not path.suffix:
        path = SOLVER_PRESETS / f"{name_or_path}.toml"
    if not path.is_file():
        raise InputError(
            f"expected a robust image-solver preset name or TOML file, got {name_or_path!r}"
        )
    d = load_preset(
        path,
        ROBUST_IMAGE_SOLVER_SCHEMA,
        "robust image-solver preset",
        format=ROBUST_IMAGE_SOLVER_FORMAT,
    )
    w = d.pop("weights")
    d["joint_sets"] = {k: tuple(v) for k, v in d["joint_sets"].items()}
    if "limb_sets" in d:
        d["limb_sets"] = tuple(d["limb_sets"])
    return RobustImageConfig(**d, weights=tuple(float(w[k]) for k in _ROBUST_WEIGHTS))
