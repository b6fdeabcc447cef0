"""Gross tracker outliers: screening the raw streams, the robust kernel, and the figures of
issue #6 on the simulated demonstrator (5 % of object and 3 % of hand poses replaced)."""

import itertools
import json
from dataclasses import replace

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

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


def smooth_track(n=90, seed=0, speed=1.0, turn=0.6):
    """A smooth hand-like motion at 30 Hz: positions and orientations along sine waves (the
    rotation vector's components of amplitude ``turn``, radians)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / RATE
    w = rng.uniform(0.5, 2.0, size=6)
    p = speed * 0.2 * np.sin(np.outer(t, w[:3]) + rng.uniform(0, 6, 3))
    r = turn * np.sin(np.outer(t, w[3:]) + rng.uniform(0, 6, 3))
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


@pytest.mark.parametrize("kernel", ["cauchy", "none"])
def test_every_normal_matrix_the_solve_builds_is_factored(kernel, monkeypatch):
    """A normal matrix costs most of an iteration: none is built that new weights make stale
    before it is factored (a trial under a robust kernel brings its cost only)."""
    from demo2robot.correct import arrays, solver

    d = simulate("drawer", 1, tracker=TrackerOptions(hand_outliers=0.03, object_outliers=0.05))
    options = PipelineOptions(correct=CorrectOptions(robust=RobustOptions(kernel=kernel)))
    problem = correct_trajectories(d.hand, d.object, options).result.problem
    built, factored = [], []
    accumulate, factorize = solver._accumulate, solver._factorize

    def counted_accumulate(edges, V, mode, *rest):
        built.append(mode == arrays.NORMAL)
        return accumulate(edges, V, mode, *rest)

    def counted_factorize(*args, **kwargs):
        factored.append(True)
        return factorize(*args, **kwargs)

    monkeypatch.setattr(solver, "_accumulate", counted_accumulate)
    monkeypatch.setattr(solver, "_factorize", counted_factorize)
    fit = solve_robust(problem, RobustOptions(kernel=kernel))
    assert fit.summary.converged and (fit.rounds >= 1 or kernel == "none")
    assert sum(built) == len(factored) >= 2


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


# -- the screening against its definition, computed the slow way ------------------------------


def reference_scores(traj, keep, opt, one_sided):
    """Each kept sample's score from the definition in :mod:`demo2robot.outliers`, one
    sample and one pair at a time: the median distance and angle to the predictions of the
    neighbour pairs (one of the ``neighbours`` kept samples before it and one of those after
    it, or with ``one_sided`` two on the same side) spanning at most ``max_span`` with it;
    and whether it is judged (by interpolation: two distinct neighbours on each side among
    the pairs used; by extrapolation: any pair)."""
    t, P, k = traj.timestamps, traj.positions, opt.neighbours
    R = Rotation.from_quat(traj.quat_xyzw)
    triples = []  # (position in keep, lo, hi), lo and hi sample indices
    for j, i in enumerate(keep):
        before, after = keep[max(0, j - k) : j], keep[j + 1 : j + 1 + k]
        if one_sided:
            pairs = [*itertools.combinations(before, 2), *itertools.combinations(after, 2)]
        else:
            pairs = [(lo, hi) for lo in before for hi in after]
        for lo, hi in pairs:
            if max(t[hi], t[i]) - min(t[lo], t[i]) <= opt.max_span:
                triples.append((j, lo, hi))
    score, judged = np.zeros(len(keep)), np.zeros(len(keep), dtype=bool)
    if not triples:
        return score, judged
    J, lo, hi = (np.array(column) for column in zip(*triples, strict=True))
    i = np.asarray(keep)[J]
    s = (t[i] - t[lo]) / (t[hi] - t[lo])
    distance = np.linalg.norm(P[lo] + s[:, None] * (P[hi] - P[lo]) - P[i], axis=1)
    # the geodesic from R[lo] through R[hi], at the sample's time
    predicted = R[lo] * Rotation.from_rotvec(s[:, None] * (R[lo].inv() * R[hi]).as_rotvec())
    angle = (predicted.inv() * R[i]).magnitude()
    for j in range(len(keep)):
        mine = J == j
        if one_sided:
            judged[j] = mine.any()
        else:
            judged[j] = len(set(lo[mine])) >= 2 and len(set(hi[mine])) >= 2
        if judged[j]:
            score[j] = max(
                np.median(distance[mine]) / opt.max_position,
                np.median(angle[mine]) / opt.max_rotation,
            )
    return score, judged


def reference_outliers(traj, opt):
    """:func:`find_outliers` from its docstring: passes that flag the samples above the
    thresholds that are the worst among their ``neighbours`` kept samples on either side,
    each judging the rest without those flagged before; interpolation first, then
    extrapolation for the samples interpolation cannot judge. None where rounding decides."""
    flagged = np.zeros(len(traj), dtype=bool)
    keep = [int(i) for i in np.flatnonzero(traj.observed)]
    k = opt.neighbours
    for one_sided in (False, True):
        while True:
            score, judged = reference_scores(traj, keep, opt, False)
            if one_sided:
                extrapolated, _ = reference_scores(traj, keep, opt, True)
                score = np.where(judged, 0.0, extrapolated)
            window = [score[max(0, j - k) : j + k + 1] for j in range(len(keep))]
            worst = [score[j] > 1.0 and score[j] >= window[j].max() for j in range(len(keep))]
            # a score at a threshold, or tied with a neighbour's (the two ends of three
            # samples between occlusions, extrapolated from each other, mirror each other):
            # rounding decides
            close = [
                np.isclose(window[j], score[j], rtol=1e-9, atol=0.0).sum() > 1
                for j in range(len(keep))
            ]
            if any(np.isclose(score, 1.0, rtol=1e-9)) or any(
                w and c for w, c in zip(worst, close, strict=True)
            ):
                return None
            if not any(worst):
                break
            flagged[[i for i, w in zip(keep, worst, strict=True) if w]] = True
            keep = [i for i, w in zip(keep, worst, strict=True) if not w]
    return flagged


@st.composite
def dirty_streams(draw):
    """A smooth track (some turning fast) with half-turn flips about random axes and 30 cm
    jumps in random directions (some side by side), quaternion signs flipped at random,
    jittered stamps or not, stretches left out (occlusions, some longer than ``max_span``)
    and samples marked not observed; and screening options around the defaults."""
    n = draw(st.integers(3, 70))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    speed, turn = draw(st.floats(0.2, 2.0)), draw(st.sampled_from([0.6, 0.6, 2.0]))
    clean = smooth_track(n, int(rng.integers(1 << 16)), speed, turn)
    index = st.integers(0, n - 1)
    flips = draw(st.lists(index, max_size=8))
    jumps = draw(st.lists(index, max_size=8))
    R = clean.poses.rotation.copy()
    p = clean.positions.copy()
    for i in flips:
        axis = rng.normal(size=3)
        R[i] = R[i] @ Rotation.from_rotvec(np.pi * axis / np.linalg.norm(axis)).as_matrix()
    for i in jumps:
        direction = rng.normal(size=3)
        p[i] += 0.3 * direction / np.linalg.norm(direction)
    q = Rotation.from_matrix(R).as_quat()
    q[rng.random(n) < 0.3] *= -1.0
    seen = np.ones(n, dtype=bool)
    for start, length in draw(st.lists(st.tuples(index, st.integers(1, 12)), max_size=3)):
        seen[start : start + length] = False
    seen[: draw(st.integers(0, 2))] = True  # sometimes keep the first samples
    observed = rng.random(n) > draw(st.sampled_from([0.0, 0.0, 0.1]))
    options = ScreenOptions(
        neighbours=draw(st.integers(1, 4)),
        max_span=draw(st.sampled_from([0.25, 0.25, 0.12, 0.4, 10.0])),
        max_rotation=draw(st.sampled_from([np.deg2rad(40.0), np.deg2rad(40.0), 0.3])),
        max_position=draw(st.sampled_from([0.08, 0.08, 0.03])),
    )
    t = clean.timestamps + rng.uniform(-0.3, 0.3, n) / RATE * draw(st.sampled_from([0.0, 1.0]))
    return Trajectory(t[seen], p[seen], q[seen], observed[seen]), options


@settings(max_examples=150, deadline=None)
@given(case=dirty_streams())
def test_the_outliers_found_are_those_of_the_definition(case):
    traj, options = case
    expected = reference_outliers(traj, options)
    assume(expected is not None)
    assert np.array_equal(find_outliers(traj, options), expected), np.flatnonzero(expected)


@settings(max_examples=40, deadline=None)
@given(case=dirty_streams())
def test_screened_poses_are_slerped_between_the_kept_samples(case):
    """Outliers get the pose interpolated between the observed samples around them, the
    line in position and the geodesic in rotation (held beyond the first and the last); the
    other samples keep theirs."""
    traj, options = case
    screened, mask = screen(traj, options)
    keep = traj.observed & ~mask
    assert np.array_equal(screened.observed, keep)
    assert np.array_equal(screened.timestamps, traj.timestamps)
    same = ~mask if keep.any() else np.ones(len(traj), dtype=bool)
    assert np.array_equal(screened.positions[same], traj.positions[same])
    np.testing.assert_allclose(screened.quat_xyzw[same], traj.quat_xyzw[same], atol=1e-15)
    if not keep.any() or not mask.any():
        return
    t, known = traj.timestamps[keep], Rotation.from_quat(traj.quat_xyzw[keep])
    for i in np.flatnonzero(mask):
        after = min(max(int(np.searchsorted(t, traj.timestamps[i])), 1), len(t) - 1)
        before = after - 1
        if len(t) == 1:
            s, before, after = 0.0, 0, 0
        else:
            s = np.clip((traj.timestamps[i] - t[before]) / (t[after] - t[before]), 0.0, 1.0)
        position = (1 - s) * traj.positions[keep][before] + s * traj.positions[keep][after]
        step = (known[before].inv() * known[after]).as_rotvec()
        rotation = known[before] * Rotation.from_rotvec(s * step)
        np.testing.assert_allclose(screened.positions[i], position, rtol=0, atol=1e-12)
        off = (rotation.inv() * Rotation.from_quat(screened.quat_xyzw[i])).magnitude()
        assert off < 1e-9, off
