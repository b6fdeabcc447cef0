"""Segmentation on synthetic motions with known segments, including two manipulations."""

import numpy as np
import pytest

from demo2robot.align import match
from demo2robot.correct import correct
from demo2robot.errors import InputError
from demo2robot.segment import MANIPULATION, REACH, RETREAT, SegmentOptions, segment
from demo2robot.trajectory import Trajectory


def min_jerk(t, t0, t1):
    s = np.clip((t - t0) / (t1 - t0), 0.0, 1.0)
    return 10 * s**3 - 15 * s**4 + 6 * s**5


def two_pulls(noise=0.002, seed=0):
    """An object pulled twice along x (2-4 s and 7-9 s), the hand holding it 5 cm above.

    The hand reaches from above (0.5-1.8 s), lets go and moves up between the pulls
    (4.5-5.5 s up, 5.7-6.7 s down) and retreats at the end (9.5-11 s).
    """
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 12.0, 1 / 30) + rng.normal(0, 0.002, 360)
    x = 0.2 * min_jerk(t, 2.0, 4.0) + 0.2 * min_jerk(t, 7.0, 9.0)
    obj = np.stack([0.6 + x, np.zeros_like(t), np.full_like(t, 0.8)], axis=1)
    lift = (
        0.3 * (1 - min_jerk(t, 0.5, 1.8))
        + 0.15 * (min_jerk(t, 4.5, 5.5) - min_jerk(t, 5.7, 6.7))
        + 0.3 * min_jerk(t, 9.5, 11.0)
    )
    hand = obj + np.stack([np.zeros_like(t), np.zeros_like(t), 0.05 + lift], axis=1)
    q = np.tile([0.0, 0.0, 0.0, 1.0], (len(t), 1))

    def noisy(p, offset):
        tt = t + offset
        return Trajectory(tt, p + rng.normal(0, noise, p.shape), q)

    return noisy(hand, 0.0), noisy(obj, 0.013)


def test_two_manipulations_are_found_in_order():
    h, o = match(*two_pulls())
    seg = segment(h, o)
    labels = [lab for lab, _, _ in seg.intervals()]
    assert labels == [REACH, MANIPULATION, RETREAT, REACH, MANIPULATION, RETREAT]
    t = h.timestamps
    (a, b) = seg.manipulation_slices
    for s, (t0, t1) in zip((a, b), ((2.0, 4.0), (7.0, 9.0)), strict=True):
        assert abs(t[s.start] - t0) < 0.2 and abs(t[s.stop - 1] - t1) < 0.2
    result = correct(h, o, seg)
    assert len(result.grasps) == 2
    # the true grasp is 5 cm above the object, the same in both manipulations
    np.testing.assert_allclose(result.grasps.translation, [[0, 0, 0.05]] * 2, atol=0.003)


def test_threshold_is_the_papers_and_overridable():
    assert SegmentOptions().delta_p == 0.002
    h, o = match(*two_pulls())
    # peak speed of a 0.2 m, 2 s minimum-jerk pull is 0.1875 m/s: v.v ~ 0.035 m^2/s^2
    with pytest.raises(InputError, match="no manipulation found"):
        segment(h, o, SegmentOptions(delta_p=0.05))


def test_no_manipulation_when_the_object_never_moves():
    hand, obj = two_pulls()
    still = Trajectory(obj.timestamps, np.tile(obj.positions[0], (len(obj), 1)), obj.quat_xyzw)
    h, o = match(hand, still)
    with pytest.raises(InputError, match="no manipulation found"):
        segment(h, o)


def test_bad_options():
    with pytest.raises(ValueError):
        SegmentOptions(delta_p=0)
    with pytest.raises(ValueError):
        SegmentOptions(hysteresis=1.5)
