"""The result of a video solve (:class:`SolveResult`) and its files: a BVH (Y up, metres, as
MoCap libraries expect) and an ``.npz`` of every array.
"""

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..body.projection import camera_axes
from ..body.skeleton import Motion, Skeleton
from ..ingest.bvh import bvh_from_motion, write_bvh
from ..ingest.mocap import motion_yup_from_zup


@dataclass(frozen=True, eq=False)
class SolveResult:
    """A reconstructed motion.

    positions: (F, J, 3) world joint positions, metres, Z up, root trajectory included.
    rotations: (F, J, 4) local w-x-y-z quaternions; the root's includes the world heading.
    root_relative: (F, J, 3) positions minus the root, heading kept.
    normalised: (F, J, 3) positions as knowledge-base poses (root at origin, heading removed).
    root_trajectory: (F, 3). residual_px: (F,) mean reprojection error of the tracked points
    (NaN where nothing was tracked). camera: (F, 5) azimuth, elevation, scale, root x, root y.
    """

    positions: np.ndarray
    rotations: np.ndarray
    root_relative: np.ndarray
    normalised: np.ndarray
    root_trajectory: np.ndarray
    joint_names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    fps: float
    residual_px: np.ndarray
    camera: np.ndarray
    seconds: dict

    def motion(self) -> Motion:
        """The result as a Motion on its skeleton (Z up, metres), root path included."""
        skel = Skeleton(self.joint_names, self.parents, self.offsets)
        tra = np.broadcast_to(self.offsets, self.rotations.shape[:2] + (3,)).copy()
        tra[:, 0] = self.root_trajectory
        return Motion(skel, self.rotations, tra, self.fps, "pose_from_video")

    def projected_px(self, image_size: tuple[int, int]) -> np.ndarray:
        """The joints (F, J, 2) in the clip's pixels (x right, y down), through the per-frame
        camera.

        The solver's camera looks from azimuth 0 once the heading is in the root
        (``root_relative``): image (right, up) = scale * axes(0, elevation) @ p + root px.
        Agrees with ``residual_px`` to a few hundredths of a pixel (the solver measures it before
        its last camera refinement).
        """
        _, elevation, scale, root_x, root_y = np.asarray(self.camera, dtype=np.float64).T
        axes = camera_axes(np.zeros_like(elevation), elevation)  # (F, 2, 3)
        right_up = np.einsum("fjk,fck->fjc", self.root_relative, axes) * scale[:, None, None]
        right_up += np.stack([root_x, root_y], axis=-1)[:, None, :]
        return np.stack([right_up[..., 0], image_size[1] - right_up[..., 1]], axis=-1)

    def save_bvh(self, path: Path) -> None:
        """Write a BVH file (Y up, metres) atomically."""
        path = Path(path)
        tmp = path.with_name(path.name + ".part")
        try:
            write_bvh(tmp, bvh_from_motion(motion_yup_from_zup(self.motion())))
            tmp.replace(path)
        finally:
            tmp.unlink(missing_ok=True)

    def save_npz(self, path: Path) -> None:
        """Write the result atomically (temp file renamed into place)."""
        path = Path(path)
        tmp = path.with_name(path.name + ".part.npz")
        try:
            np.savez(
                tmp,
                positions=self.positions,
                rotations=self.rotations,
                root_relative=self.root_relative,
                normalised=self.normalised,
                root_trajectory=self.root_trajectory,
                joint_names=np.array(self.joint_names),
                parents=self.parents,
                offsets=self.offsets,
                fps=self.fps,
                residual_px=self.residual_px,
                camera=self.camera,
            )
            tmp.replace(path)
        finally:
            tmp.unlink(missing_ok=True)
