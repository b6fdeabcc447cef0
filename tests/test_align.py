"""Time matching (paper §IV-A)."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from demo2robot.align import common_timeline, match
from demo2robot.errors import InputError
from demo2robot.trajectory import Trajectory


def linear_motion(t):
    """Constant velocity along x and constant angular velocity about z."""
    p = np.stack([0.1 * t, np.zeros_like(t), np.zeros_like(t)], axis=1)
    q = Rotation.from_rotvec(np.outer(0.2 * t, [0, 0, 1])).as_quat()
    return p, q


def test_timeline_is_the_union_inside_the_common_span():
    a = Trajectory(
        np.array([0.0, 1.0, 2.0, 3.0]), np.zeros((4, 3)), np.tile([0, 0, 0, 1.0], (4, 1))
    )
    b = Trajectory(
        np.array([0.5, 1.0, 2.5, 4.0]), np.zeros((4, 3)), np.tile([0, 0, 0, 1.0], (4, 1))
    )
    np.testing.assert_array_equal(common_timeline(a, b), [0.5, 1.0, 2.0, 2.5, 3.0])
    h, o = match(a, b)
    np.testing.assert_array_equal(h.timestamps, o.timestamps)
    np.testing.assert_array_equal(h.observed, [False, True, True, False, True])
    np.testing.assert_array_equal(o.observed, [True, True, False, True, False])


@given(st.lists(st.booleans(), min_size=12, max_size=12))
def test_interpolation_is_lerp_slerp_and_ignores_sign_flips(flips):
    th = np.linspace(0.0, 4.0, 12)
    to = np.linspace(0.1, 3.9, 9)
    ph, qh = linear_motion(th)
    qh = qh * np.where(np.array(flips), -1.0, 1.0)[:, None]
    po, qo = linear_motion(to)
    raw = Trajectory(th, ph, qh)
    h, _o = match(raw, Trajectory(to, po, qo))
    p_true, q_true = linear_motion(h.timestamps)
    # constant-velocity motion: lerp and slerp are exact
    np.testing.assert_allclose(h.positions, p_true, atol=1e-12)
    dots = np.abs(np.einsum("ij,ij->i", h.quat_xyzw, q_true))
    np.testing.assert_allclose(dots, 1.0, atol=1e-12)
    # own samples are kept exactly (sign included)
    own = h.observed
    idx = np.searchsorted(th, h.timestamps[own])
    np.testing.assert_array_equal(h.quat_xyzw[own], raw.quat_xyzw[idx])
    np.testing.assert_array_equal(h.positions[own], raw.positions[idx])


def test_no_overlap_is_an_input_error():
    a = Trajectory(
        np.array([0.0, 1.0]), np.zeros((2, 3)), np.tile([0, 0, 0, 1.0], (2, 1)), name="h.tum"
    )
    b = Trajectory(
        np.array([2.0, 3.0]), np.zeros((2, 3)), np.tile([0, 0, 0, 1.0], (2, 1)), name="o.tum"
    )
    with pytest.raises(InputError, match=r"h\.tum: no time overlap with o\.tum"):
        match(a, b)
