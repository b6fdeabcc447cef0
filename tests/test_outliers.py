"""Gross tracker outliers: screening the raw streams, the robust kernel, and the figures of
issue #6 on the simulated demonstrator (5 % of object and 3 % of hand poses replaced)."""

import json
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation
from typer.testing import CliRunner

from demo2robot.cli import app
from demo2robot.correct import CorrectOptions, RobustOptions, solve
from demo2robot.correct.robust import residual_norms, solve_robust, weights
from demo2robot.evaluation import GroundTruth, gap_and_object_errors
from demo2robot.outliers import find_outliers, screen
from demo2robot.pipeline import PipelineOptions, correct_trajectories
from demo2robot.se3 import SE3
from demo2robot.sim import TrackerOptions, simulate, write_demonstration
from demo2robot.trajectory import Trajectory

RATE = 30.0


def smooth_track(n=90, seed=0, speed=1.0):
    """A smooth hand-like motion at 30 Hz: positions and orientations along sine waves."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / RATE
    w = rng.uniform(0.5, 2.0, size=6)
    p = speed * 0.2 * np.sin(np.outer(t, w[:3]) + rng.uniform(0, 6, 3))
    r = 0.6 * np.sin(np.outer(t, w[3:]) + rng.uniform(0, 6, 3))
    return Trajectory(t, p, Rotation.from_rotvec(r).as_quat())


def corrupt(traj, flips=(), jumps=()):
    R = traj.poses.rotation.copy()
    p = traj.positions.copy()
    for i in flips:
        R[i] = R[i] @ Rotation.from_rotvec([0.0, np.pi, 0.0]).as_matrix()
    for i in jumps:
        p[i] += [0.3, 0.0, 0.0]
    return Trajectory.from_poses(traj.timestamps, SE3(R, p))


def test_a_flip_and_a_jump_are_found_and_nothing_else():
    traj = corrupt(smooth_track(), flips=[20], jumps=[50])
    assert np.flatnonzero(find_outliers(traj)).tolist() == [20, 50]


def test_two_outliers_side_by_side_do_not_make_their_neighbours_look_bad():
    traj = corrupt(smooth_track(), flips=[40], jumps=[41])
    assert np.flatnonzero(find_outliers(traj)).tolist() == [40, 41]


def test_a_sign_flipped_quaternion_is_not_an_outlier():
    traj = smooth_track()
    q = traj.quat_xyzw.copy()
    q[30] *= -1.0  # the same rotation
    assert not find_outliers(Trajectory(traj.timestamps, traj.positions, q)).any()


def test_screened_outliers_are_not_observed_and_filled_from_their_neighbours():
    clean = smooth_track()
    screened, mask = screen(corrupt(clean, jumps=[33]))
    assert mask.tolist() == [i == 33 for i in range(len(clean))]
    assert not screened.observed[33] and screened.observed.sum() == len(clean) - 1
    assert np.linalg.norm(screened.positions[33] - clean.positions[33]) < 0.005
    assert np.array_equal(screened.timestamps, clean.timestamps)  # the stamp stays


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), speed=st.floats(0.2, 2.0), n=st.integers(3, 120))
def test_smooth_motion_has_no_outliers(seed, speed, n):
    """A hand moving up to ~1 m/s with its orientation swinging up to ~1 rad/s."""
    assert not find_outliers(smooth_track(n, seed, speed)).any()


def test_kernel_weights():
    r = np.array([0.0, 3.5, 7.0, 13.0])
    huber = weights(r, RobustOptions(kernel="huber", width=3.5, gross=12.0))
    np.testing.assert_allclose(huber, [1.0, 1.0, 0.5, 0.0])
    cauchy = weights(r, RobustOptions(kernel="cauchy", width=3.5, gross=12.0))
    np.testing.assert_allclose(cauchy, [1.0, 0.5, 0.2, 0.0])
    np.testing.assert_array_equal(weights(r, RobustOptions(kernel="none")), np.ones(4))
    with pytest.raises(ValueError):
        RobustOptions(kernel="tukey")


def test_the_kernel_keeps_one_bad_observation_from_pulling_the_result():
    """A still object observed 30 times, one observation 10 cm off (not a gross outlier for
    the screening, 50 sigma for the kernel)."""
    d = simulate("door", 0)
    result = correct_trajectories(d.hand, d.object)
    problem = result.result.problem
    edges = problem.object_prior
    bad = len(edges.index) // 2
    moved = edges.measurement.translation.copy()
    moved[bad] += [0.0, 0.0, 0.1]
    corrupted = SE3(edges.measurement.rotation, moved)
    problem = replace(problem, object_prior=replace(edges, measurement=corrupted))
    plain = solve_robust(problem, RobustOptions(kernel="none"))
    robust = solve_robust(problem, RobustOptions(kernel="huber"))
    frame = edges.index[bad]
    truth = d.truth_at(result.hand.timestamps[frame])[1].translation[0]
    pulled = np.linalg.norm(plain.state.obj.translation[frame] - truth)
    kept = np.linalg.norm(robust.state.obj.translation[frame] - truth)
    assert pulled > 0.02 and kept < 0.005, (pulled, kept)
    assert robust.object_outliers[bad] and robust.object_outliers.sum() == 1
    assert residual_norms(edges, robust.state.obj).max() < 12.0  # the others fit


def _errors(demo, kernel):
    """Hand error in the forced occlusion and object error overall, metres."""
    options = PipelineOptions(correct=CorrectOptions(robust=RobustOptions(kernel=kernel)))
    result = correct_trajectories(demo.hand, demo.object, options)
    truth = GroundTruth(demo.truth_hand, demo.truth_object, list(demo.segments))
    gap = next(g for g in demo.gaps if g.stream == "hand" and g.duration >= 0.99)
    return (*gap_and_object_errors(result, truth, (gap.start, gap.end)), result)


@pytest.mark.parametrize("task", ["door", "drawer", "cereal"])
@pytest.mark.parametrize("seed", range(4))
def test_outliers_do_not_pull_the_default_correction(task, seed):
    """Issue #6: with 5 % of the object's and 3 % of the hand's poses gross outliers, the
    default correction stays within 1.5x of the outlier-free run; plain least squares does
    not."""
    bad = TrackerOptions(hand_outliers=0.03, object_outliers=0.05)
    clean = simulate(task, seed, hand_gap_in_manipulation=1.0)
    dirty = simulate(task, seed, hand_gap_in_manipulation=1.0, tracker=bad)
    gap0, obj0, _ = _errors(clean, "huber")
    gap1, obj1, result = _errors(dirty, "huber")
    assert gap1 <= 1.5 * gap0 and obj1 <= 1.5 * obj0, (gap0, gap1, obj0, obj1)
    gap2, obj2, _ = _errors(dirty, "none")
    assert gap2 > 1.5 * gap0 or obj2 > 1.5 * obj0, (gap0, gap2, obj0, obj2)
    # every injected outlier is reported, and marked not observed
    found = result.outliers()
    assert found["hand"] >= len(dirty.hand_outliers)
    assert found["object"] >= len(dirty.object_outliers)
    t = result.result.hand.timestamps
    assert not result.result.obj.observed[np.isin(t, dirty.object_outliers)].any()
    assert not result.result.hand.observed[np.isin(t, dirty.hand_outliers)].any()


def test_the_robust_solve_ends_at_a_fixed_point_of_its_weights():
    bad = TrackerOptions(hand_outliers=0.03, object_outliers=0.05)
    d = simulate("drawer", 1, tracker=bad)
    options = PipelineOptions(correct=CorrectOptions(robust=RobustOptions(kernel="cauchy")))
    problem = correct_trajectories(d.hand, d.object, options).result.problem
    opt = RobustOptions(kernel="cauchy")
    fit = solve_robust(problem, opt)
    assert fit.summary.converged and fit.rounds >= 1
    again = weights(residual_norms(problem.object_prior, fit.state.obj), opt)
    assert np.abs(again - fit.object_weights).max() <= opt.tolerance
    # with those weights fixed, the state is the weighted least-squares optimum
    fixed = replace(
        problem,
        hand=fit.state.hand,
        obj=fit.state.obj,
        grasp=fit.state.grasp,
        object_prior=replace(
            problem.object_prior,
            sqrt_info=problem.object_prior.sqrt_info * np.sqrt(fit.object_weights)[:, None, None],
        ),
        hand_prior=replace(
            problem.hand_prior,
            sqrt_info=problem.hand_prior.sqrt_info * np.sqrt(fit.hand_weights)[:, None, None],
        ),
    )
    _, summary = solve(fixed)
    assert summary.final_cost >= summary.initial_cost * (1 - 1e-6)


def test_correct_on_the_command_line_reports_and_unmarks_the_outliers(tmp_path):
    d = simulate("door", 2, tracker=TrackerOptions(hand_outliers=0.03, object_outliers=0.05))
    write_demonstration(d, tmp_path / "demo")
    runner = CliRunner()
    out = tmp_path / "out"
    r = runner.invoke(
        app,
        [
            "correct",
            str(tmp_path / "demo/hand.tum"),
            str(tmp_path / "demo/object.tum"),
            "-o",
            str(out),
        ],
    )
    assert r.exit_code == 0, r.output
    assert f"{len(d.hand_outliers)} hand and" in r.output and "(huber)" in r.output
    rows = [line.split(",") for line in (out / "segments.csv").read_text().splitlines()[1:]]
    t = np.array([float(row[0]) for row in rows])
    object_observed = np.array([row[-1].strip() in ("1", "true", "True") for row in rows])
    assert not object_observed[np.isin(np.round(t, 6), np.round(d.object_outliers, 6))].any()
    grasp = json.loads((out / "grasp.json").read_text())
    assert grasp["solver"]["kernel"] == "huber"
    assert grasp["solver"]["outliers"]["object"] >= len(d.object_outliers)
    plain = runner.invoke(
        app,
        [
            "correct",
            str(tmp_path / "demo/hand.tum"),
            str(tmp_path / "demo/object.tum"),
            "-o",
            str(tmp_path / "plain"),
            "--kernel",
            "none",
        ],
    )
    assert plain.exit_code == 0 and "(none)" in plain.output
    bogus = runner.invoke(
        app,
        [
            "correct",
            str(tmp_path / "demo/hand.tum"),
            str(tmp_path / "demo/object.tum"),
            "-o",
            str(tmp_path / "bogus"),
            "--kernel",
            "tukey",
        ],
    )
    assert bogus.exit_code == 2 and "--kernel must be one of" in bogus.output
    assert not (tmp_path / "bogus").exists()
