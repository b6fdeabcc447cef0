"""Where an arm stands (demo2robot.arm.stand): a stand in reach beats one out of it, a path
half out of reach scores half, and the chosen stand is checked by the full IK and Franka's DH
table, not by its own score."""

import numpy as np
import pytest
from test_arm import arc, dh_tcp_errors, panda  # noqa: F401  (panda is a fixture)

from demo2robot.arm import Robot, solve_trajectory
from demo2robot.arm.stand import choose_stand, score_stand
from demo2robot.se3 import SE3

#: the panda's TCP is never farther than this from its base (0.333 m shoulder, 0.316 + 0.384
#: m of upper arm and forearm with their 0.0825 m offsets, 0.107 m flange, the gripper's TCP)
FARTHEST = 0.333 + 0.316 + 0.384 + 2 * 0.0825 + 0.107 + 0.2


def test_the_stand_within_reach_wins_and_the_full_ik_agrees(panda: Robot) -> None:  # noqa: F811
    t, path = arc(2.0, 40)
    near = SE3.identity()
    far = SE3.from_pos_quat([3.0, 0.0, 0.0], [0, 0, 0, 1])
    assert np.linalg.norm(path.translation - far.translation, axis=1).min() > FARTHEST
    best, scores = choose_stand(panda, [(t, path)], SE3.concatenate([far, near]), every=2)
    np.testing.assert_allclose(best.as_matrix(), near.as_matrix())
    assert [s.reached for s in scores] == [0.0, 1.0]
    assert scores[0].margin == 0.0 and 0.0 < scores[1].margin <= 0.5
    # every pose, not only the scored ones, is reached from the chosen stand: by the DH table
    ik = solve_trajectory(panda, t, best.inv() @ path)
    dp, da = dh_tcp_errors(panda, ik.joints, best.inv() @ path)
    assert dp.max() < 2e-3 and da.max() < 1.0


def test_a_path_half_out_of_reach_scores_half(panda: Robot) -> None:  # noqa: F811
    t, path = arc(2.0, 40)
    # the second half of the path moved 3 m away
    shifted = path.translation.copy()
    shifted[20:, 0] += 3.0
    half = SE3(path.rotation, shifted)
    score = score_stand(panda, [(t, half)], SE3.identity(), every=1)
    assert score.reached == pytest.approx(0.5)


def test_bad_stand_requests_are_refused(panda: Robot) -> None:  # noqa: F811
    t, path = arc(1.0, 5)
    with pytest.raises(ValueError, match="no candidate"):
        choose_stand(panda, [(t, path)], SE3.identity(0))
    with pytest.raises(ValueError, match="no trajectories"):
        score_stand(panda, [], SE3.identity())
    with pytest.raises(ValueError, match="every"):
        score_stand(panda, [(t, path)], SE3.identity(), every=0)
