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
from demo2robot.correct import CorrectOptions, RobustOptions, correct, solve
from demo2robot.correct.robust import residual_norms, solve_robust, weights
from demo2robot.evaluation import GroundTruth, gap_and_object_errors
from demo2robot.outliers import ScreenOptions, find_outliers, screen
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
    """One object observation 6 cm off, below the screening's limit, in the matched input:
    plain least squares follows it, the kernel drops it and the result is that of the input
    without it (its smoothness edges rebuilt too)."""
    d = simulate("door", 0)
    clean = correct_trajectories(d.hand, d.object)
    hand, obj, seg = clean.hand, clean.obj, clean.segmentation
    frame = int(np.flatnonzero(obj.observed)[len(obj) // 4])
    moved = obj.positions.copy()
    moved[frame] += [0.0, 0.0, 0.06]
    bad = Trajectory(obj.timestamps, moved, obj.quat_xyzw, obj.observed, obj.name)
    plain = correct(hand, bad, seg, CorrectOptions(robust=RobustOptions(kernel="none")))
    robust = correct(hand, bad, seg, CorrectOptions(robust=RobustOptions(kernel="huber")))
    unobserved = obj.observed.copy()
    unobserved[frame] = False
    without = correct(
        hand, Trajectory(obj.timestamps, obj.positions, obj.quat_xyzw, unobserved), seg
    )

    def off(result):  # largest distance from the run without the bad observation, metres
        return np.linalg.norm(result.obj.positions - without.obj.positions, axis=1).max()

    assert off(plain) > 0.01, off(plain)
    assert off(robust) < 0.001, off(robust)
    assert robust.object_outliers.tolist() == [i == frame for i in range(len(obj))]
    assert not robust.obj.observed[frame]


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
    for stamps, observed in (
        (dirty.object_outliers, result.result.obj.observed),
        (dirty.hand_outliers, result.result.hand.observed),
    ):
        on_timeline = np.isin(t, stamps)
        # those inside the streams' common span are on the timeline, none of them observed
        assert on_timeline.sum() >= len(stamps) - 2 and len(stamps) > 0
        assert not observed[on_timeline].any()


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
    object_observed = np.array([row[-1].strip() == "1" for row in rows])
    at_outliers = np.isin(np.round(t, 6), np.round(d.object_outliers, 6))
    assert at_outliers.sum() >= len(d.object_outliers) - 2 > 0
    assert not object_observed[at_outliers].any() and object_observed.sum() > len(t) // 3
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
    assert bogus.exit_code == 2 and "--kernel: kernel must be one of" in bogus.output
    assert not (tmp_path / "bogus").exists()


def test_good_samples_inside_an_occlusion_are_kept():
    """A hand moving on an arc, seen once or twice in the middle of a 1 s occlusion: the
    straight line across the gap is far from those samples, and they are still good."""
    t = np.arange(0.0, 3.0, 1 / RATE)
    angle = 3.0 * t  # 3 rad/s on a 0.15 m arc: 45 cm/s, the chord 14 cm inside the arc
    p = np.column_stack([0.15 * np.cos(angle), 0.15 * np.sin(angle), np.zeros_like(t)])
    q = Rotation.from_rotvec(np.outer(angle, [0, 0, 1.0])).as_quat()
    gap = (t > 1.0) & (t < 2.0)
    for seen in ([45], [40, 50]):
        keep = ~gap
        keep[seen] = True
        traj = Trajectory(t[keep], p[keep], q[keep])
        assert not find_outliers(traj).any(), seen
        # judged across the gap, as without max_span, they would look like outliers
        assert find_outliers(traj, ScreenOptions(max_span=10.0)).any()
