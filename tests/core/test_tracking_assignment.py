"""The pose-prior tracker's exclusive assignment: one image blob carries one joint (the second
ankle cannot take the shoe the first holds), on candidates laid out by hand."""

import numpy as np

from core.tracking.assignment import assign, same_blob
from core.tracking.detectors import Candidate


def _disc(cx: float, cy: float, r: float) -> np.ndarray:
    """(m, 2) integer pixels x, y of a disc."""
    yy, xx = np.mgrid[int(cy - r) : int(cy + r) + 1, int(cx - r) : int(cx + r) + 1]
    inside = (xx - cx) ** 2 + (yy - cy) ** 2 <= r**2
    return np.stack([xx[inside], yy[inside]], axis=1)


def _region(cx, cy, r, appearance=0.9):
    return Candidate(np.array([cx, cy], float), appearance, "colour_mser", _disc(cx, cy, r))


def _point(x, y, source="flow"):
    return Candidate(np.array([x, y], float), 0.5, source)


def test_nested_regions_a_point_on_a_region_and_near_points_are_one_blob():
    shoe, inner, other = _region(50, 50, 8), _region(51, 50, 4), _region(80, 50, 8)
    assert same_blob(shoe, inner, radius=2.0)  # the inner one lies wholly inside
    assert not same_blob(shoe, other, radius=2.0)
    assert same_blob(shoe, _point(56, 53), radius=2.0)  # on the shoe, 6.7 px from its centre
    assert not same_blob(shoe, _point(62, 50), radius=2.0)  # 4 px beyond its rim
    assert same_blob(_point(10, 10), _point(11.5, 10), radius=2.0)
    assert not same_blob(_point(10, 10), _point(12.5, 10), radius=2.0)


def test_the_best_scoring_joint_keeps_the_shared_shoe_and_the_other_takes_its_next_blob():
    near, far = _region(50, 50, 8), _region(80, 50, 8)
    # joint 0 prefers the near shoe a little, joint 1 a lot: joint 1 keeps it, joint 0 falls
    # back to the far shoe (picking joint by joint, both would sit on the near one)
    candidates = [[near, far], [_region(51, 51, 7), _region(20, 50, 5)]]
    scores = [np.array([-1.0, -1.5]), np.array([-0.2, -4.0])]
    assert assign(candidates, scores, radius=3.0) == [1, 0]
    # with no other blob, joint 0 is lost on this frame
    assert assign([[near], candidates[1]], [scores[0][:1], scores[1]], radius=3.0) == [None, 0]
    # joints without candidates are lost; distinct blobs are kept as they are
    assert assign([[], [far], [near]], [np.zeros(0), np.array([-2.0]), np.array([-3.0])], 3.0) == [
        None,
        0,
        0,
    ]


def test_a_flow_point_on_a_held_region_cannot_be_taken():
    shoe = _region(50, 50, 8)
    candidates = [[shoe], [_point(53, 52), _point(90, 90)]]
    scores = [np.array([-0.5]), np.array([-0.1, -3.0])]
    # joint 1's flow point on the shoe scores best: it takes the shoe, joint 0 is lost
    assert assign(candidates, scores, radius=3.0) == [None, 0]
    # joint 0's shoe scores best: joint 1 cannot have its flow point there, takes its other
    scores = [np.array([-0.05]), np.array([-0.1, -3.0])]
    assert assign(candidates, scores, radius=3.0) == [0, 1]
