"""The chain on simulated demonstrations, against their ground truth (issue #2's figures).

Each test runs a handful of seeds: the figures must hold for every one, not on average.
"""

import numpy as np
import pytest

from demo2robot.evaluation import GroundTruth, compare_to_truth, occluded_frames, rmse
from demo2robot.pipeline import correct_trajectories
from demo2robot.segment import MANIPULATION
from demo2robot.sim import TASKS, simulate

SEEDS = range(12)


def run(task, seed, **kwargs):
    demo = simulate(task, seed, **kwargs)
    result = correct_trajectories(demo.hand, demo.object)
    truth = GroundTruth(demo.truth_hand, demo.truth_object, list(demo.segments))
    return demo, result, truth


@pytest.mark.parametrize("seed", SEEDS)
def test_door_hand_occluded_in_manipulation_is_recovered(seed):
    _demo, result, truth = run("door", seed, hand_gap_in_manipulation=1.2)
    t = result.hand.timestamps
    gap = occluded_frames(result.hand.observed, t, 1.0) & (truth.labels_at(t) == MANIPULATION)
    assert gap.sum() >= 30  # >= 1 s at 30 Hz
    th, _ = truth.poses_at(t[gap])
    interpolated = rmse(result.hand.positions[gap], th.translation)
    corrected = rmse(result.result.hand.positions[gap], th.translation)
    assert corrected < 0.01
    assert corrected * 3 <= interpolated, (corrected, interpolated)


@pytest.mark.parametrize("task", TASKS)
@pytest.mark.parametrize("seed", SEEDS)
def test_segments_and_fixed_grasp(task, seed):
    _demo, result, truth = run(task, seed)
    c = compare_to_truth(result, truth)
    assert c.label_agreement >= 0.85
    assert abs(c.start_error) <= 0.4 and abs(c.end_error) <= 0.4, (c.start_error, c.end_error)
    assert c.relative_variation_corrected <= 0.002
    # the correction is also closer to the truth than its input
    assert c.object_rmse_corrected < c.object_rmse_matched
    assert c.hand_rmse_corrected < c.hand_rmse_matched


def test_grasp_estimate_is_the_true_grasp():
    demo, result, _ = run("drawer", 3)
    G = result.result.grasps
    err = G.inv() @ demo.grasp
    # the hand marker wobbles by a few millimetres and about a degree
    assert np.linalg.norm(err.translation) < 0.005
    assert np.rad2deg(err.rotation_angle()[0]) < 2.0
