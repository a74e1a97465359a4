"""The first frame's parts of a pair (``core.tracking.parts.one_region``): the feet together at
the start find one region of both shoes, which the tracker then reads as half a part each;
shoes apart find a region each."""

import cv2
import numpy as np
import pytest

from core.tracking.detectors import FrameImages, JointDictionary
from core.tracking.parts import one_region, part_area

SCALE = 100.0  # pixels per metre: a shoe of radius 6 px is the 0.06 m part
WALL, SHOE = (150, 150, 150), (40, 40, 40)  # BGR


def _shoes(centres: list[tuple[int, int]], radius: int = 6) -> FrameImages:
    image = np.full((240, 320, 3), WALL, np.uint8)
    for centre in centres:
        cv2.circle(image, centre, radius, SHOE, -1, cv2.LINE_AA)
    return FrameImages(image)


def _parts(images: FrameImages, points: np.ndarray) -> list[JointDictionary]:
    return [JointDictionary.learn(images, p, SCALE, None, 0.06) for p in points]


def test_feet_together_find_one_region_of_both_shoes():
    ankles = np.array([[165.0, 200.0], [155.0, 200.0]])  # left, right: the shoes overlap
    parts = _parts(_shoes([(165, 200), (155, 200)]), ankles)
    assert one_region(parts, ankles, SCALE)
    shoe = np.pi * 6.0**2
    assert all(p.area_m2 * SCALE**2 > 1.5 * shoe for p in parts)  # each holds both shoes


def test_feet_apart_find_a_shoe_each():
    ankles = np.array([[190.0, 200.0], [130.0, 200.0]])
    parts = _parts(_shoes([(190, 200), (130, 200)]), ankles)
    assert all(p.contrast > 0 for p in parts)  # each found its own region
    assert not one_region(parts, ankles, SCALE)
    shoe = np.pi * 6.0**2
    assert all(0.6 * shoe < p.area_m2 * SCALE**2 < 1.5 * shoe for p in parts)


def test_a_part_not_found_is_not_one_region_with_its_mirror():
    """A joint whose part is a disc (no region passed, contrast 0) shares nothing, even at the
    same place as its mirror's region."""
    ankles = np.array([[160.0, 200.0], [160.0, 200.0]])
    images = _shoes([(160, 200)])
    found = JointDictionary.learn(images, ankles[0], SCALE, None, 0.06)
    blank = JointDictionary(found.colour, found.area_m2, found.offset_m.copy(), contrast=0.0)
    assert one_region([found, found], ankles, SCALE)
    assert not one_region([found, blank], ankles, SCALE)


def test_a_shared_region_is_half_a_part_each_and_a_partial_one_takes_the_disc():
    """Clasped hands are one region smaller than a hand's disc: each part is half of it (else
    the blob of both would be less than one part, and no two joints could share it). A region
    of one joint alone keeps the disc's floor (it may be a shoe's heel)."""
    hands = JointDictionary(np.zeros(3), 0.0044, np.zeros(2), contrast=10.0)  # both hands
    disc = np.pi * 0.05**2
    assert part_area(hands, "left_wrist", shared=True) == pytest.approx(0.0022)
    assert part_area(hands, "left_wrist") == pytest.approx(disc)  # alone: the disc's floor
    large = JointDictionary(np.zeros(3), 0.02, np.zeros(2), contrast=10.0)
    assert part_area(large, "left_ankle") == pytest.approx(0.02)
