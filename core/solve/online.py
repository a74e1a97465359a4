"""The video solve's neighbours and camera, one frame at a time: the hook a 2D tracker reads.

``solve_motion`` retrieves every frame's neighbours at once (``neighbours.retrieve``: kNN, then
the OLNG over the whole clip) and estimates the camera over the clip. A tracker needs the same
two things while the tracks are still being made, frame by frame: :class:`OnlineNeighbours`
takes frame t's tracked points, retrieves its K nearest (pose, camera) rows with the same
retrievers, keeps the K_hat best by the same online lazy neighbourhood graph (eq. 5.5 weights to
``config.weight_power``) and refits the scaled orthographic camera (scale and root image
position, as ``camera.fit_scale_and_root`` does per frame, causally smoothed). :meth:`predict`
then projects the neighbours one clip frame on into the next image frame: the seed's projected
K_hat (ch. 5.2), the high-level prior of the pose-prior tracker (``core.tracking``).

Each neighbour is projected by the virtual camera that retrieved it (the view under which its 2D
features matched), scaled and placed by the fitted camera.
"""

from dataclasses import dataclass

import numpy as np

from ..body.projection import camera_axes
from ..errors import InputError
from ..knowledge.knowledge_base import KnowledgeBase
from ..knowledge.olng import OnlineLazyNeighbourhoodGraph
from ..knowledge.retrieval import query_tracks
from .config import SolverConfig
from .neighbours import advanced_poses, retriever_for

_SCALE_SMOOTHING = 0.3  # weight of a new frame's scale in the running estimate
_VELOCITY_SMOOTHING = 0.5  # the same for the root's image velocity


@dataclass(frozen=True, eq=False)
class ProjectedNeighbours:
    """The K_hat neighbours of a frame projected into its image.

    points : (K, n, 2) pixels (x right, y down) of the tracked joints, one row per neighbour.
    weights : (K,) their weights (sum 1).
    scale : pixels per metre of the camera used.
    """

    points: np.ndarray
    weights: np.ndarray
    scale: float


class OnlineNeighbours:
    """Frame-by-frame K_hat neighbours and camera of one clip (see the module docstring).

    Parameters
    ----------
    kb : the knowledge base.
    joint_names : the tracked joints (canonical names), the columns of every ``push``.
    image_size : (width, height) pixels.
    config : the solve's settings (k, k_hat, use_olng, window, weight_power).
    """

    def __init__(
        self,
        kb: KnowledgeBase,
        joint_names: tuple[str, ...],
        image_size: tuple[int, int],
        config: SolverConfig,
    ) -> None:
        names = tuple(joint_names)
        usable = {n: j for n, j in kb.feature_joints.items() if set(j) <= set(names)}
        if not usable:
            sets = {n: list(j) for n, j in kb.feature_joints.items()}
            raise InputError(
                f"expected tracked joints covering a knowledge-base feature set {sets}, "
                f"got {list(names)}"
            )
        self.kb = kb
        self.joint_names = names
        self.height = float(image_size[1])
        self.retrievers = {n: retriever_for(kb, n) for n in usable}
        self.k = min(config.k, min(r.n_rows for r in self.retrievers.values()))
        self.k_hat = min(config.k_hat, self.k)
        self.power = config.weight_power if config.use_olng else 0.0
        self.graph = (
            OnlineLazyNeighbourhoodGraph(kb, window=config.window, k_hat=self.k_hat)
            if config.use_olng
            else None
        )
        self.fidx = kb.joint_indices(names)
        self.poses: np.ndarray | None = None  # (K,) the last frame's neighbours
        self.cameras: np.ndarray | None = None
        self.weights: np.ndarray | None = None
        self.scale: float | None = None
        self.root: np.ndarray | None = None  # (2,) image (right, up) root position, pixels
        self.velocity = np.zeros(2)

    def push(self, points_px: np.ndarray) -> bool:
        """Frame t's tracked points (n, 2) pixels (x right, y down; NaN where lost): retrieve its
        neighbours and refit the camera. False when the frame has no complete feature set (the
        last neighbours then play on in their clips)."""
        pts = np.array(points_px, dtype=np.float64)
        if pts.shape != (len(self.joint_names), 2):
            raise InputError(
                f"expected points of shape ({len(self.joint_names)}, 2), got {pts.shape}"
            )
        up = pts.copy()
        up[:, 1] = self.height - up[:, 1]
        nb = query_tracks(self.retrievers, up[None], self.joint_names, self.k)
        found = bool(nb.valid[0])
        if found:
            poses, cameras = nb.poses[0], nb.cameras[0]
            if self.graph is not None:
                sel = self.graph.push(poses, cameras, nb.distances[0])
                poses, cameras, w = sel.poses[0], sel.cameras[0], sel.weights[0] ** self.power
            else:
                poses, cameras, w = poses[: self.k_hat], cameras[: self.k_hat], None
            w = np.ones(len(poses)) if w is None or not np.any(w > 0) else w
            self.poses, self.cameras, self.weights = poses, cameras, w / w.sum()
        elif self.poses is not None:
            self.poses = advanced_poses(self.kb, self.poses, 1)
        if self.poses is not None:
            self._fit_camera(up)
        return found

    def predict(self, steps: int = 1) -> ProjectedNeighbours | None:
        """The last frame's neighbours ``steps`` clip frames on, projected by the camera with the
        root moved on at its image velocity; None before a frame had neighbours."""
        if self.poses is None or self.scale is None:
            return None
        poses = advanced_poses(self.kb, self.poses, steps)
        proj = self._project(poses, self.cameras)  # (K, n, 2) metres, (right, up)
        up = self.scale * proj + (self.root + steps * self.velocity)
        px = up.copy()
        px[..., 1] = self.height - up[..., 1]
        return ProjectedNeighbours(px, self.weights.copy(), float(self.scale))

    def mean_pixels(self, joint_names: tuple[str, ...]) -> np.ndarray | None:
        """(m, 2) pixels (x right, y down) of any joints of the current frame's neighbours, their
        weighted mean through the fitted camera (the tracked ones or not: where the elbows and
        feet of the retrieved poses fall); None before a frame had neighbours."""
        if self.poses is None or self.scale is None:
            return None
        proj = self._project(self.poses, self.cameras, self.kb.joint_indices(joint_names))
        up = self.scale * np.einsum("k,kni->ni", self.weights, proj) + self.root
        return np.stack([up[:, 0], self.height - up[:, 1]], axis=-1)

    def _project(self, poses: np.ndarray, cameras: np.ndarray, joints=None) -> np.ndarray:
        idx = self.fidx if joints is None else joints
        pos = np.asarray(self.kb.positions[poses][:, idx], dtype=np.float64)
        cam = self.kb.cameras[cameras]
        axes = camera_axes(cam[:, 0], cam[:, 1])  # (K, 2, 3)
        return np.einsum("knd,kid->kni", pos, axes)

    def _fit_camera(self, up: np.ndarray) -> None:
        """Scale and root from the frame's points against the neighbours' weighted mean
        projection (least squares, as ``camera.fit_scale_and_root``), smoothed over frames."""
        mean = np.einsum("k,kni->ni", self.weights, self._project(self.poses, self.cameras))
        ok = np.all(np.isfinite(up), axis=-1)
        if ok.sum() < 2:
            if self.root is not None:
                self.root = self.root + self.velocity
            return
        x, p = up[ok], mean[ok]
        xc, pc = x - x.mean(0), p - p.mean(0)
        s = float(np.sum(xc * pc) / max(np.sum(pc * pc), 1e-12))
        if s <= 0:
            return
        a = _SCALE_SMOOTHING
        self.scale = s if self.scale is None else (1 - a) * self.scale + a * s
        root = np.mean(x - self.scale * p, axis=0)
        if self.root is not None:
            b = _VELOCITY_SMOOTHING
            self.velocity = (1 - b) * self.velocity + b * (root - self.root)
        self.root = root
