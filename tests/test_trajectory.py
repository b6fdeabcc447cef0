"""The Trajectory value validates on construction."""

import numpy as np
import pytest

from demo2robot.se3 import SE3
from demo2robot.trajectory import Trajectory

Q = np.array([[0.0, 0.0, 0.0, 2.0], [0.0, 0.0, 1.0, 0.0]])


def test_valid_trajectory_normalises_and_is_read_only():
    t = Trajectory([0.0, 1.0], np.zeros((2, 3)), Q)
    np.testing.assert_allclose(np.linalg.norm(t.quat_xyzw, axis=1), 1.0)
    assert t.observed.all() and t.duration == 1.0
    with pytest.raises(ValueError):
        t.positions[0, 0] = 1.0
    same = Trajectory.from_poses(t.timestamps, t.poses, [True, False])
    np.testing.assert_allclose(same.positions, t.positions)
    assert same.observed.tolist() == [True, False]
    np.testing.assert_array_equal(t.select([1]).timestamps, [1.0])
    assert isinstance(t.poses, SE3) and len(t) == 2


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"timestamps": [[0.0, 1.0]]}, "timestamps must have shape"),
        ({"positions": np.zeros((3, 3))}, "positions must have shape"),
        ({"quat_xyzw": np.zeros((2, 3))}, "quat_xyzw must have shape"),
        ({"observed": [True]}, "observed must have shape"),
        ({"positions": [[0, 0, np.nan], [0, 0, 0]]}, "non-finite value at index 0"),
        ({"timestamps": [1.0, 1.0]}, "duplicate timestamp at index 1"),
        ({"timestamps": [1.0, 0.5]}, "decreasing timestamp at index 1"),
        ({"quat_xyzw": [[0, 0, 0, 1.0], [0, 0, 0, 0]]}, "zero quaternion at index 1"),
    ],
)
def test_invalid_trajectories(kwargs, message):
    args = {"timestamps": [0.0, 1.0], "positions": np.zeros((2, 3)), "quat_xyzw": Q, **kwargs}
    with pytest.raises(ValueError, match=message):
        Trajectory(**args)
