"""The realistic renderer's options for generated training images (real bpy, Workbench): joints
given directly instead of a clip's frames, a transparent film without the floor, a palette, and
the framing of the perspective lens."""

from dataclasses import replace

import cv2
import numpy as np
import pytest

from core.body.canonical import CANONICAL_JOINTS
from core.ingest.mocap import load_clip
from tests.blender.helpers_render import DEFAULT_BVH, RenderSettings, render_figure_video

FRAME = 40
SHOT = RenderSettings(
    n_frames=1, size=(160, 160), style="realistic", azimuth_deg=90.0, first_frame=FRAME,
    motion_blur=False,
)  # fmt: skip
RED = (0.8, 0.0, 0.0)


@pytest.fixture(scope="module")
def from_clip(tmp_path_factory):
    return render_figure_video(tmp_path_factory.mktemp("clip"), SHOT)


@pytest.fixture(scope="module")
def positions():
    return load_clip(DEFAULT_BVH, fps=30.0).positions[FRAME : FRAME + 1]


def _extent(video) -> float:
    return float(np.ptp(video.skeleton_points[0], axis=0).max())


def test_given_positions_render_as_the_clips_frame(from_clip, positions, tmp_path):
    given = render_figure_video(tmp_path, replace(SHOT, positions=positions))
    np.testing.assert_allclose(given.skeleton_points, from_clip.skeleton_points, atol=1e-6)
    a = cv2.imread(str(given.first_frame)).astype(int)
    b = cv2.imread(str(from_clip.first_frame)).astype(int)
    assert np.abs(a - b).max() <= 2


def test_transparent_film_without_floor_in_a_palette(from_clip, positions, tmp_path):
    settings = replace(
        SHOT, positions=positions, transparent=True, floor=False, palette={"clothes": RED}
    )
    video = render_figure_video(tmp_path, settings)
    rgba = cv2.imread(str(video.first_frame), cv2.IMREAD_UNCHANGED)
    assert rgba.shape == (160, 160, 4)
    assert (rgba[..., 3] == 0).mean() > 0.7  # no backdrop, no floor: mostly see-through
    assert (rgba[:4, :, 3] == 0).all() and (rgba[-4:, :, 3] == 0).all()
    x, y = np.rint(video.skeleton_points[0, CANONICAL_JOINTS.index("chest")]).astype(int)
    b, g, r, a = rgba[y, x].astype(int)
    assert a >= 250 and r > g + 40 and r > b + 40  # opaque (254 on Blender 4.5); red clothes
    opaque = cv2.imread(str(from_clip.first_frame))
    assert opaque[y, x, 0] > opaque[y, x, 2]  # the default clothes: blue over red


def test_framing_sets_the_figures_share_of_the_image(from_clip, positions, tmp_path):
    wide = render_figure_video(tmp_path, replace(SHOT, positions=positions, framing=2.5))
    assert _extent(wide) == pytest.approx(_extent(from_clip) / 2.0, rel=0.05)


def test_bad_palette_and_positions_are_refused(positions, tmp_path):
    with pytest.raises(ValueError, match=r"expected palette colours of \[.*\], got \['cape'\]"):
        render_figure_video(tmp_path, replace(SHOT, palette={"cape": RED}))
    with pytest.raises(ValueError, match=r"expected finite positions of shape \(1, 19, 3\), got"):
        render_figure_video(tmp_path, replace(SHOT, positions=positions[0]))
