"""The pose-prior tracker's anchor: each frame the projected prior is moved so that the head's
mean lies on the head's optical flow (``TrackerConfig.anchor``), so a jump of the whole figure in
the image (a camera knock) moves the prior with it at once."""

import cv2
import numpy as np
import pytest

from core.solve.config import load_solver_config
from core.tracking.tracker import TrackerConfig, track_frames

F5 = ("head", "left_wrist", "right_wrist", "left_ankle", "right_ankle")
SIZE = (320, 240)
RADIUS = {"head": 9, "left_wrist": 4, "right_wrist": 4, "left_ankle": 5, "right_ankle": 5}
SKIN, SHOE = (120, 150, 200), (40, 40, 40)  # BGR
JUMP, AT = np.array([14.0, -9.0]), 10


def _frames(points: np.ndarray) -> list[np.ndarray]:
    """A disc per joint (skin head and hands, dark shoes) on a grey wall, per frame."""
    out = []
    for pts in points:
        image = np.full((SIZE[1], SIZE[0], 3), 150, np.uint8)
        for name, p in zip(F5, pts, strict=True):
            colour = SHOE if "ankle" in name else SKIN
            centre = (int(round(p[0])), int(round(p[1])))
            cv2.circle(image, centre, RADIUS[name], colour, -1, cv2.LINE_AA)
        out.append(image)
    return out


@pytest.fixture(scope="module")
def knocked(held_out):
    """20 frames of the held-out walk seen from its side, every frame from AT on moved by JUMP."""
    tracks = held_out.tracks(90.0, 5.0, image_size=SIZE, model="orthographic")
    points = tracks.points[:20].copy()
    points[AT:] += JUMP
    return points


def _track(points, kb, anchor: str):
    config = load_solver_config("ch4").with_k(64)
    return track_frames(_frames(points), points[0], F5, kb, config, TrackerConfig(anchor=anchor))


def test_the_prior_follows_the_head_through_a_jump_of_the_figure(knocked, solver_kb):
    head = F5.index("head")
    anchored = _track(knocked, solver_kb, "head")
    free = _track(knocked, solver_kb, "")
    err = np.linalg.norm(anchored.prior[1:, head] - knocked[1:, head], axis=-1)
    err_free = np.linalg.norm(free.prior[1:, head] - knocked[1:, head], axis=-1)
    # on the frame of the jump: the anchored prior is on the head, the free one where the
    # root's velocity put it
    assert err[AT - 1] < 3.0, err
    assert err_free[AT - 1] > 8.0, err_free
    track_err = np.linalg.norm(anchored.points[1:, head] - knocked[1:, head], axis=-1)
    assert np.all(track_err < 3.0), track_err
