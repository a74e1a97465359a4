"""Lifting a pose onto its image: every joint rotation and the bone proportions set free.

The ch. 6 fit (``image``) keeps the pose in the span of a PCA model of its neighbours and pulls
it towards them with as much weight as towards the 2D joints, so the fitted pose misses its own
image by ~6 % of the figure's size, and its bones are the knowledge base's one skeleton while
the person's may be broader or longer (the DeepMimic skeleton's shoulders are 39 % wider than
the canonical ones). The lift starts at a pose in the image's camera frame and minimises, by
Gauss-Newton steps with Levenberg damping and analytic derivatives,

    sum_i |w_i (M X_i - x_i)|^2 / (sigma_2d r)^2  +  |delta|^2 / sigma_rot^2
        + |l|^2 / sigma_len^2  +  (log-scale / 0.1)^2  +  |t / r|^2

over one rotation increment delta_j (body frame, radians) per joint, log-length changes l of the
bone groups :data:`BONE_GROUPS` (left and right alike), the camera's log-scale and the image
offset t (r: the 2D joints' rms radius). The prior keeps the depth the start had; the 2D term
moves what the camera sees. Starting from several poses (the fit and the neighbours whose own
projection fits the 2D joints best) and keeping the cheapest lift picks between depth layouts
that the fit averaged (``image.solve_image``, ``lift_starts``).
"""

from dataclasses import dataclass

import numpy as np

from ..body import quaternion as quat
from ..body.projection import camera_axes
from ..body.skeleton import ancestor_matrix, forward_kinematics_matrices, position_jacobian
from ..errors import InputError

BONE_GROUPS: tuple[tuple[str, ...], ...] = (
    ("spine", "chest"),
    ("neck",),
    ("head",),
    ("left_shoulder", "right_shoulder"),
    ("left_elbow", "right_elbow"),
    ("left_wrist", "right_wrist"),
    ("left_hip", "right_hip"),
    ("left_knee", "right_knee"),
    ("left_ankle", "right_ankle"),
    ("left_foot", "right_foot"),
)
"""Bones (named by their child joint) whose length changes together in a lift."""

_SCALE_SIGMA = 0.1  # the camera's log-scale may change by ~10 %


@dataclass(frozen=True)
class LiftSettings:
    """sigma_2d: the 2D term's tolerance, share of the 2D joints' rms radius; sigma_rotation:
    radians per joint; sigma_length: log bone length; iterations: Gauss-Newton steps;
    robust: a joint's 2D term is c^2 log(1 + d^2 / c^2) (Cauchy) for its distance d in units
    of sigma_2d, c = ``robust`` (inf: d^2): a joint far off, a wrong click, then pulls with
    a force that falls off instead of growing with its distance."""

    sigma_2d: float = 0.1
    sigma_rotation: float = 0.3
    sigma_length: float = 0.2
    iterations: int = 5
    robust: float = np.inf


@dataclass(frozen=True, eq=False)
class Lifted:
    """A lifted pose: rotations (J, 4) local, positions (J, 3) root at the origin, in the
    frame of the camera at azimuth 0 and the start's elevation, on the lifted bone lengths;
    skeleton_positions (J, 3): the rotations on the given (unscaled) offsets; scale (pixels per
    metre) and root_px (2,) of the camera; cost: the minimised sum of squares; residual_px:
    (n,) pixel distance of each given joint's projection (lifted lengths) from it."""

    rotations: np.ndarray
    positions: np.ndarray
    skeleton_positions: np.ndarray
    scale: float
    root_px: np.ndarray
    cost: float
    residual_px: np.ndarray


def _rotvec_quat(v: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) of rotation vectors (..., 3)."""
    angle = np.linalg.norm(v, axis=-1, keepdims=True)
    s = np.where(angle > 1e-12, np.sin(0.5 * angle) / np.maximum(angle, 1e-12), 0.5)
    return np.concatenate([np.cos(0.5 * angle), s * v], axis=-1)


def group_matrix(joint_names) -> np.ndarray:
    """(J, G) 0/1: joint j's bone (from its parent) belongs to group g of BONE_GROUPS."""
    names = list(joint_names)
    g = np.zeros((len(names), len(BONE_GROUPS)))
    for k, group in enumerate(BONE_GROUPS):
        for n in group:
            if n in names:
                g[names.index(n), k] = 1.0
    return g


@dataclass(frozen=True, eq=False)
class _Lift:
    """One image's lift problem (see the module notes)."""

    parents: np.ndarray
    offsets: np.ndarray  # (J, 3), root 0
    groups: np.ndarray  # (J, G)
    subtree: np.ndarray  # (J, J): [j, a] = 1 when a is j or one of its ancestors
    axes: np.ndarray  # (2, 3)
    points: np.ndarray  # (n, 2) pixels
    feature_idx: np.ndarray
    weight: np.ndarray  # (n,) w_i / (sigma_2d r)
    radius: float
    settings: LiftSettings

    def evaluate(self, q, lengths, log_scale, offset, scale, root_px, jacobian: bool):
        """Residuals (R,) and, with ``jacobian``, their derivatives (R, P) at the state."""
        s = self.settings
        bones = self.offsets * np.exp(self.groups @ lengths)[:, None]
        pos, mats = forward_kinematics_matrices(self.parents, q, bones)
        f = self.feature_idx
        sc = scale * np.exp(log_scale)
        proj = sc * pos[f] @ self.axes.T + root_px + offset * self.radius
        e = (proj - self.points) * self.weight[:, None]
        prior = np.concatenate([lengths / s.sigma_length, [log_scale / _SCALE_SIGMA], offset])
        if not jacobian:
            return e.ravel(), prior, pos, proj
        n_j = len(self.parents)
        rates = np.zeros((n_j, 3, 3 * n_j))
        rates[np.repeat(np.arange(n_j), 3), np.tile(np.arange(3), n_j), np.arange(3 * n_j)] = 1.0
        d_rot = position_jacobian(self.parents, pos, mats, rates)[f]  # (n, 3, 3J)
        bone_vec = pos - np.where(self.parents[:, None] >= 0, pos[self.parents], pos)
        d_len = np.einsum("ja,ac,ag->jcg", self.subtree[f], bone_vec, self.groups)  # (n, 3, G)
        w = (sc * self.weight)[:, None, None]
        j_rot = w * np.einsum("rc,ncp->nrp", self.axes, d_rot)
        j_len = w * np.einsum("rc,ncp->nrp", self.axes, d_len)
        j_scale = (sc * pos[f] @ self.axes.T * self.weight[:, None])[..., None]
        j_off = np.zeros((len(f), 2, 2))
        j_off[:, 0, 0] = j_off[:, 1, 1] = self.radius * self.weight
        jac = np.concatenate([j_rot, j_len, j_scale, j_off], axis=2).reshape(2 * len(f), -1)
        return e.ravel(), prior, pos, proj, jac


def lift_pose(
    parents: np.ndarray,
    offsets: np.ndarray,
    joint_names,
    rotations: np.ndarray,
    elevation: float,
    scale: float,
    root_px: np.ndarray,
    points: np.ndarray,
    feature_idx: np.ndarray,
    weights: np.ndarray | None = None,
    settings: LiftSettings | None = None,
) -> Lifted:
    """Lift a pose onto the image's 2D joints (see the module notes).

    Parameters
    ----------
    parents : (J,) the skeleton's parents; offsets : (J, 3) its bone offsets.
    joint_names : J names (for :data:`BONE_GROUPS`).
    rotations : (J, 4) the start's local rotations, the root's heading such that the camera at
        azimuth 0 and ``elevation`` sees the image.
    scale, root_px : the start's camera: pixels per metre, (2,) the root's pixel position.
    points : (n, 2) image (right, up) pixels of the joints ``feature_idx`` (n,).
    weights : (n,) per-joint weights >= 0 (0: the joint does not count), default 1.
    settings : default :class:`LiftSettings`.

    Returns
    -------
    The cheapest state reached, a :class:`Lifted`.
    """
    s = settings or LiftSettings()
    x = np.asarray(points, dtype=np.float64)
    f = np.asarray(feature_idx)
    if x.shape != (len(f), 2) or not np.isfinite(x).all():
        raise InputError(f"expected ({len(f)}, 2) finite 2D joints to lift onto, got {x.shape}")
    w = np.ones(len(f)) if weights is None else np.asarray(weights, dtype=np.float64)
    on = w > 0
    radius = float(np.sqrt(np.mean(np.sum((x[on] - x[on].mean(axis=0)) ** 2, axis=1))))
    if on.sum() < 2 or radius < 1e-9:
        raise InputError("expected at least two distinct weighted 2D joints to lift onto")
    parents = np.asarray(parents, dtype=np.int64)
    anc = ancestor_matrix(parents)
    off = np.array(offsets, dtype=np.float64)
    off[0] = 0.0
    problem = _Lift(
        parents=parents,
        offsets=off,
        groups=group_matrix(joint_names),
        subtree=anc + np.eye(len(parents)),
        axes=camera_axes(0.0, elevation),
        points=x,
        feature_idx=f,
        weight=w / (s.sigma_2d * radius),
        radius=radius,
        settings=s,
    )
    return _gauss_newton(problem, np.asarray(rotations, dtype=np.float64), scale, root_px)


def _gauss_newton(problem: _Lift, q0: np.ndarray, scale: float, root_px) -> Lifted:
    s = problem.settings
    n_j, n_g = len(q0), problem.groups.shape[1]
    q, turned = q0.copy(), np.zeros(3 * n_j)  # turned: the summed rotation increments
    lengths, log_scale, offset = np.zeros(n_g), 0.0, np.zeros(2)
    root_px = np.asarray(root_px, dtype=np.float64)

    c2 = s.robust**2

    def data_cost(e: np.ndarray) -> float:
        d2 = np.sum(e.reshape(-1, 2) ** 2, axis=1)
        return float(np.sum(d2) if np.isinf(c2) else np.sum(c2 * np.log1p(d2 / c2)))

    def total(state):
        q_, turned_, lengths_, log_scale_, offset_ = state
        e, prior, pos, proj = problem.evaluate(
            q_, lengths_, log_scale_, offset_, scale, root_px, False
        )
        return (
            data_cost(e) + float(prior @ prior + turned_ @ turned_ / s.sigma_rotation**2),
            pos,
            proj,
        )

    state = (q, turned, lengths, log_scale, offset)
    cost, pos, proj = total(state)
    damping = 1e-3
    for _ in range(s.iterations):
        e, prior, _, _, jac = problem.evaluate(q, lengths, log_scale, offset, scale, root_px, True)
        if not np.isinf(c2):  # iteratively reweighted: the Cauchy kernel's weight per joint
            irls = np.repeat(1.0 / np.sqrt(1.0 + np.sum(e.reshape(-1, 2) ** 2, axis=1) / c2), 2)
            e, jac = e * irls, jac * irls[:, None]
        n_rot = 3 * n_j
        # prior residuals: turned / sigma_rot (derivative 1 / sigma_rot), the others diagonal
        r = np.concatenate([e, turned / s.sigma_rotation, prior])
        d_prior = np.concatenate(
            [
                np.full(n_rot, 1.0 / s.sigma_rotation),
                np.full(n_g, 1.0 / s.sigma_length),
                [1.0 / _SCALE_SIGMA],
                [1.0, 1.0],
            ]
        )
        g = jac.T @ e + d_prior * r[len(e) :]
        h = jac.T @ jac + np.diag(d_prior**2)
        for _ in range(6):  # Levenberg: raise the damping until the step lowers the cost
            step = -np.linalg.solve(h + damping * np.diag(np.diag(h)), g)
            rot, rest = step[:n_rot], step[n_rot:]
            trial = (
                quat.multiply(q, _rotvec_quat(rot.reshape(n_j, 3))),
                turned + rot,
                lengths + rest[:n_g],
                log_scale + rest[n_g],
                offset + rest[n_g + 1 :],
            )
            c, p, pr = total(trial)
            if c < cost:
                state, cost, pos, proj = trial, c, p, pr
                q, turned, lengths, log_scale, offset = state
                damping = max(damping / 10.0, 1e-7)
                break
            damping *= 10.0
        else:
            break
    sc = scale * np.exp(log_scale)
    return Lifted(
        rotations=q,
        positions=pos,
        skeleton_positions=forward_kinematics_matrices(problem.parents, q, problem.offsets)[0],
        scale=float(sc),
        root_px=root_px + offset * problem.radius,
        cost=cost,
        residual_px=np.linalg.norm(proj - problem.points, axis=1),
    )
