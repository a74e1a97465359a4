"""Whole-frame part blobs (``core.tracking.blobs``): the skin-coloured blobs of a frame, sized,
with the head's disc left out so that a hand touching the face is still a blob of its own."""

import cv2
import numpy as np

from core.tracking.blobs import disc_centre, frame_colours, part_blobs
from core.tracking.detectors import FrameImages

SKIN, WALL, SHOE = (120, 150, 200), (150, 150, 150), (40, 40, 40)  # BGR


def _frame(discs: list[tuple[tuple[int, int], int, tuple[int, int, int]]]) -> FrameImages:
    image = np.full((240, 320, 3), WALL, np.uint8)
    for centre, radius, colour in discs:
        cv2.circle(image, centre, radius, colour, -1, cv2.LINE_AA)
    return FrameImages(image)


def _skin_lab(images: FrameImages) -> np.ndarray:
    return images.lab[60, 100].astype(np.float64)  # the head's centre below


def test_the_skin_blobs_are_listed_largest_first_and_a_sliver_is_not():
    images = _frame(
        [((100, 60), 14, SKIN), ((60, 150), 7, SKIN), ((250, 160), 6, SKIN), ((200, 40), 1, SKIN)]
    )
    found = part_blobs(images, _skin_lab(images), 8.0, (30.0, 2000.0))
    assert found.shape == (3, 3)
    np.testing.assert_allclose(found[0, :2], [100.5, 60.5], atol=0.6)
    np.testing.assert_allclose(found[1:, :2], [[60.5, 150.5], [250.5, 160.5]], atol=0.6)
    assert found[0, 2] > found[1, 2] > found[2, 2] > 100


def test_a_hand_touching_the_head_is_found_once_the_heads_disc_is_left_out():
    head, hand = (100, 60), (116, 70)  # the hand's disc overlaps the head's: one skin blob
    images = _frame([(head, 14, SKIN), (hand, 7, SKIN)])
    lab = _skin_lab(images)
    together = part_blobs(images, lab, 8.0, (30.0, 2000.0))
    assert len(together) == 1  # one blob: the head and the hand
    centre = disc_centre(images, lab, 8.0, np.array([104.0, 63.0]), 14.0, 14.0)
    np.testing.assert_allclose(centre, [100.5, 60.5], atol=1.5)  # on the head, not between
    apart = part_blobs(images, lab, 8.0, (30.0, 2000.0), centre[None], 1.15 * 14.0)
    assert len(apart) == 1
    assert np.linalg.norm(apart[0, :2] - np.add(hand, 0.5)) < 4.0


def test_a_pixel_nearer_a_background_colour_is_not_the_parts():
    """A shoe-coloured blob is kept; with the shoe's colour moved towards the wall's, the wall's
    own pixels would join it unless the frame's other colours are read."""
    images = _frame([((100, 100), 10, SHOE)])
    shoe = images.lab[100, 100].astype(np.float64)
    wall = images.lab[5, 5].astype(np.float64)
    between = shoe + 0.6 * (wall - shoe)
    tolerance = 0.7 * float(np.linalg.norm(wall - shoe))
    loose = part_blobs(images, between, tolerance, (30.0, 1e6))
    assert loose.shape[0] == 1 and loose[0, 2] > 10_000  # the whole wall
    others = frame_colours(images, (80, 80, 120, 120), k=2)
    kept = part_blobs(images, between, tolerance, (30.0, 1e6), others=others)
    assert kept.shape[0] == 1 and kept[0, 2] < 400
    np.testing.assert_allclose(kept[0, :2], [100.5, 100.5], atol=1.0)


def test_an_empty_frame_has_no_blobs():
    images = _frame([])
    found = part_blobs(images, np.array([60.0, 20.0, 30.0]), 8.0, (30.0, 2000.0))
    assert found.shape == (0, 3)


def test_a_frames_colour_distances_are_the_lab_distances_computed_once_per_colour():
    images = _frame([((100, 60), 14, SKIN)])
    skin = _skin_lab(images)
    d = images.distance(skin)
    np.testing.assert_array_equal(d, np.linalg.norm(images.lab - skin, axis=-1))
    assert d.shape == (240, 320) and d[60, 100] == 0.0
    assert images.distance(skin.copy()) is d  # the same colour again: the cached array
    assert images.distance(skin + 1.0) is not d


def test_a_discs_pixels_are_those_whose_centres_lie_within_its_radius():
    images = _frame([((100, 60), 14, SKIN)])
    lab = images.disc_lab(np.array([100.5, 60.5]), 2.0)
    assert lab.shape == (13, 3)  # the 13 pixel centres within 2 px of a pixel's centre
    np.testing.assert_allclose(lab, np.tile(images.lab[60, 100], (13, 1)))
