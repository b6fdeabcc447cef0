"""Tests of the simulated demonstrator (``demo2robot.sim.demonstrator``)."""

from __future__ import annotations

import json
from dataclasses import replace
from itertools import pairwise
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from demo2robot.io.tum import read_trajectory
from demo2robot.se3 import SE3
from demo2robot.sim import (
    TASKS,
    BowlGeometry,
    CerealGeometry,
    Demonstration,
    DoorGeometry,
    DrawerGeometry,
    SlideGeometry,
    TrackerOptions,
    simulate,
    write_demonstration,
)
from demo2robot.sim.human import grasp_style

FAST = settings(max_examples=25, deadline=None)
seeds = st.integers(min_value=0, max_value=2**32 - 1)
tasks = st.sampled_from(TASKS)


def _segment(demo: Demonstration, label: str) -> tuple[float, float]:
    (seg,) = [s for s in demo.segments if s[0] == label]
    return seg[1], seg[2]


def _arrays(demo: Demonstration) -> list[np.ndarray]:
    out = []
    for traj in (demo.hand, demo.object, demo.truth_hand, demo.truth_object):
        out += [traj.timestamps, traj.positions, traj.quat_xyzw]
    return [*out, demo.grasp.as_matrix()]


def _pose_distance(a: SE3, b: SE3) -> np.ndarray:
    """Translation distance plus rotation angle (m + rad) between paired poses."""
    rel = a.inv() @ b
    angle = Rotation.from_matrix(rel.rotation).magnitude()  # precise near 0, unlike arccos
    return np.asarray(np.linalg.norm(rel.translation, axis=1) + angle)


# -- determinism --------------------------------------------------------------------------------


@pytest.mark.parametrize("task", TASKS)
def test_same_seed_gives_identical_arrays(task: str) -> None:
    a = simulate(task, 7, hand_gap_in_manipulation=0.8)
    b = simulate(task, 7, hand_gap_in_manipulation=0.8)
    for x, y in zip(_arrays(a), _arrays(b), strict=True):
        np.testing.assert_array_equal(x, y)
    assert a.segments == b.segments
    assert a.gaps == b.gaps
    assert a.geometry == b.geometry


@pytest.mark.parametrize("task", TASKS)
def test_different_seeds_differ(task: str) -> None:
    a, b = simulate(task, 1), simulate(task, 2)
    assert a.geometry != b.geometry
    assert not np.array_equal(a.grasp.as_matrix(), b.grasp.as_matrix())
    assert a.segments != b.segments
    assert len(a.hand) != len(b.hand) or not np.array_equal(a.hand.positions, b.hand.positions)


def test_tracker_options_do_not_change_the_truth() -> None:
    a = simulate("door", 5)
    b = simulate(
        "door",
        5,
        tracker=TrackerOptions(hand_noise_m=0.0, random_gaps=3, flip_probability=0.0),
        hand_gap_in_manipulation=1.0,
    )
    np.testing.assert_array_equal(a.truth_hand.positions, b.truth_hand.positions)
    np.testing.assert_array_equal(a.truth_object.quat_xyzw, b.truth_object.quat_xyzw)
    assert a.segments == b.segments


# -- the raw streams ----------------------------------------------------------------------------


@FAST
@given(task=tasks, seed=seeds)
def test_streams_are_valid_and_about_30_hz(task: str, seed: int) -> None:
    demo = simulate(task, seed)
    for traj in (demo.hand, demo.object):
        t = traj.timestamps
        assert np.all(np.diff(t) > 0)
        # the rate over the intervals that are not occlusion gaps: their mean, in which the
        # jitter telescopes away (a median of ~100 jittered intervals strays by a few per cent)
        d = np.diff(t)
        assert 29.5 < 1.0 / d[d < 1.5 / 30.0].mean() < 30.5  # 30 Hz * (1 +- rate_spread 0.01)
        assert np.all(traj.observed)
        np.testing.assert_allclose(np.linalg.norm(traj.quat_xyzw, axis=1), 1.0, atol=1e-12)
        # Both streams start and end observed, close to the demonstration's ends, inside the truth.
        assert demo.start < t[0] < demo.start + 0.1
        assert demo.end - 0.1 < t[-1] < demo.end
    # The two clocks are separate.
    assert demo.hand.timestamps[0] != demo.object.timestamps[0]
    assert demo.start == pytest.approx(TrackerOptions().time_origin)


@FAST
@given(task=tasks, seed=seeds)
def test_truth_covers_the_demonstration_at_200_hz(task: str, seed: int) -> None:
    demo = simulate(task, seed)
    t = demo.truth_hand.timestamps
    np.testing.assert_array_equal(t, demo.truth_object.timestamps)
    np.testing.assert_allclose(np.diff(t), 1 / 200, atol=1e-6)
    assert demo.segments[0][1] == t[0] and demo.segments[-1][2] == t[-1]
    duration = t[-1] - t[0]
    assert 4.8 < duration < 9.5


def test_noise_level_matches_the_options() -> None:
    opts = TrackerOptions(wobble_m=0.0, wobble_rad=0.0, random_gaps=0)
    for task in TASKS:
        demo = simulate(task, 11, tracker=opts)
        for traj, sigma_m, sigma_rad in (
            (demo.hand, opts.hand_noise_m, opts.hand_noise_rad),
            (demo.object, opts.object_noise_m, opts.object_noise_rad),
        ):
            hand, obj = demo.truth_at(traj.timestamps)
            truth = hand if traj is demo.hand else obj
            dp = traj.positions - truth.translation
            assert np.std(dp) == pytest.approx(sigma_m, rel=0.2)
            assert abs(np.mean(dp)) < 0.3 * sigma_m
            # Right-multiplied rotation noise N(0, s² I): the angle's mean square is 3 s².
            angle = (truth.inv() @ traj.poses).rotation_angle()
            assert np.sqrt(np.mean(angle**2) / 3) == pytest.approx(sigma_rad, rel=0.2)


def test_hand_marker_wobbles_slowly() -> None:
    opts = TrackerOptions(hand_noise_m=0.0, hand_noise_rad=0.0, random_gaps=0)
    demo = simulate("drawer", 3, tracker=opts)
    hand, _ = demo.truth_at(demo.hand.timestamps)
    wobble = hand.inv() @ demo.hand.poses  # T_hand_marker
    offset = np.abs(wobble.translation)
    assert offset.max() <= opts.wobble_m * (1 + 1e-3)
    assert offset.max() > 0.5 * opts.wobble_m
    angle = wobble.rotation_angle()
    assert angle.max() <= np.sqrt(3) * opts.wobble_rad * (1 + 1e-3)
    assert angle.max() > 0.5 * opts.wobble_rad
    # Slow: consecutive offsets hardly change.
    step = np.linalg.norm(np.diff(wobble.translation, axis=0), axis=1)
    assert step.max() < 2 * np.pi * 1.2 * opts.wobble_hz * opts.wobble_m * np.sqrt(3) * 0.04


def test_sign_flips_occur_and_can_be_switched_off() -> None:
    demo = simulate("cereal", 4)
    for traj in (demo.hand, demo.object):
        flipped = np.mean(traj.quat_xyzw[:, 3] < 0)
        assert 0.08 < flipped < 0.35
    calm = simulate("cereal", 4, tracker=TrackerOptions(flip_probability=0.0))
    assert np.all(calm.hand.quat_xyzw[:, 3] >= 0) and np.all(calm.object.quat_xyzw[:, 3] >= 0)
    # Flips change the sign only: the rotations are the same.
    np.testing.assert_allclose(np.abs(demo.hand.quat_xyzw), np.abs(calm.hand.quat_xyzw))


# -- the true motion ----------------------------------------------------------------------------


@FAST
@given(task=tasks, seed=seeds)
def test_grasp_is_constant_during_manipulation(task: str, seed: int) -> None:
    demo = simulate(task, seed)
    t = demo.truth_hand.timestamps
    m = demo.labels_at(t) == "manipulation"
    T_object_hand = demo.truth_object.poses.inv() @ demo.truth_hand.poses
    assert len(demo.grasp) == 1
    err = _pose_distance(demo.grasp, T_object_hand[np.flatnonzero(m)])
    assert err.max() < 1e-9
    # The marker sits a few centimetres from the grasp point, not on it: far for a fingertip
    # grasp of a handle, close for a wide grasp with the palm on the object.
    handle = demo.geometry.handle_frame()
    offset = np.linalg.norm(demo.grasp.translation - handle.translation)
    lo, hi = grasp_style(demo.geometry).offset
    assert lo - 1e-9 <= offset <= hi + 1e-9
    assert (handle.inv() @ demo.grasp).rotation_angle()[0] > np.deg2rad(10)


@FAST
@given(task=tasks, seed=seeds)
def test_object_moves_only_during_manipulation(task: str, seed: int) -> None:
    demo = simulate(task, seed)
    t = demo.truth_object.timestamps
    labels = demo.labels_at(t)
    poses = demo.truth_object.poses
    first, last = poses[0], poses[-1]
    reach = np.flatnonzero(labels == "reach")
    retreat = np.flatnonzero(labels == "retreat")
    manip = np.flatnonzero(labels == "manipulation")
    assert _pose_distance(first, poses[reach]).max() < 1e-12
    assert _pose_distance(last, poses[retreat]).max() < 1e-12
    assert _pose_distance(first, last)[0] > 0.2
    # The object's origin itself travels (segmentation looks at position velocities).
    assert np.linalg.norm(last.translation - first.translation) > 0.15
    # Moving all through the manipulation segment (away from its very ends).
    step = _pose_distance(poses[manip[:-1]], poses[manip[1:]])
    assert np.all(step[10:-10] > 0)
    # The hand moves during reach and retreat, from and to a rest 0.3-0.5 m from the grasp.
    hand = demo.truth_hand.poses
    for rest, grasp_index in ((0, manip[0]), (-1, manip[-1])):
        d = np.linalg.norm(hand.translation[rest] - hand.translation[grasp_index])
        assert 0.3 - 1e-9 <= d <= 0.5 + 1e-9


@FAST
@given(task=tasks, seed=seeds)
def test_segments_are_in_order_and_within_the_specified_durations(task: str, seed: int) -> None:
    demo = simulate(task, seed)
    assert [s[0] for s in demo.segments] == ["reach", "manipulation", "retreat"]
    for (_, _, end), (_, start, _) in pairwise(demo.segments):
        assert end == start
    r0, r1 = _segment(demo, "reach")
    m0, m1 = _segment(demo, "manipulation")
    t0, t1 = _segment(demo, "retreat")
    assert 0.2 + 1.2 + 0.1 <= r1 - r0 <= 0.5 + 2.0 + 0.3
    assert 2.0 <= m1 - m0 <= 3.5
    assert 0.1 + 1.0 + 0.2 <= t1 - t0 <= 0.3 + 1.8 + 0.5 + 0.005


def test_labels_at_and_truth_at() -> None:
    demo = simulate("door", 0)
    m0, m1 = _segment(demo, "manipulation")
    labels = demo.labels_at([demo.start, m0 - 1e-3, m0, 0.5 * (m0 + m1), m1 + 1e-3, demo.end])
    assert labels.tolist() == ["reach", "reach", "manipulation", "manipulation"] + ["retreat"] * 2
    assert demo.labels_at(m0 + 0.1).shape == (1,)
    with pytest.raises(ValueError):
        demo.labels_at(demo.end + 1.0)
    hand, _ = demo.truth_at(demo.truth_hand.timestamps[::50])
    np.testing.assert_allclose(hand.translation, demo.truth_hand.positions[::50], atol=1e-9)
    mid = 0.5 * (demo.truth_hand.timestamps[100] + demo.truth_hand.timestamps[101])
    h, o = demo.truth_at(mid)
    assert len(h) == len(o) == 1


def test_task_geometry_is_in_the_specified_ranges() -> None:
    for seed in range(10):
        door = simulate("door", seed).geometry
        assert isinstance(door, DoorGeometry)
        assert np.deg2rad(45) <= door.opening_angle <= np.deg2rad(75)
        assert 0.55 <= door.handle_radius <= 0.7
        assert door.width > door.handle_radius
        assert 0.6 <= door.hinge_position[0] <= 0.9
        # The panel turns about the hinge: the hinge's foot stays put in the panel's frame.
        panel = simulate("door", seed).truth_object.poses
        foot = panel.inv().act(np.array(door.hinge_position))
        np.testing.assert_allclose(foot, np.tile(foot[0], (len(foot), 1)), atol=1e-12)
        np.testing.assert_allclose(foot[0], [-door.width / 2, 0, -door.height / 2], atol=1e-12)
        drawer = simulate("drawer", seed).geometry
        assert isinstance(drawer, DrawerGeometry)
        assert 0.22 <= drawer.pull_length <= 0.32
        assert drawer.pull_direction[0] < -0.9  # pulled towards the robot
        slide = simulate("slide", seed).geometry
        assert isinstance(slide, SlideGeometry)
        assert 0.2 <= slide.slide_length <= 0.28
        assert abs(slide.handle_x) < 0.5 * slide.width  # the handle is on the panel
        # the panel moves in its own plane, to the robot's left
        track = simulate("slide", seed).truth_object.poses
        along = np.array(slide.pose_at([0.0]).rotation[0][:, 0])
        moved = track.translation - track.translation[0]
        np.testing.assert_allclose(np.cross(moved, along), 0.0, atol=1e-12)
        assert along[1] > 0.9
        bowl = simulate("bowl", seed).geometry
        assert isinstance(bowl, BowlGeometry)
        assert bowl.bottom_radius < bowl.radius and bowl.rim_height < bowl.height
        # the bowl ends on the drawer's floor, its bottom on it
        floor = np.array(bowl.drawer_position)
        np.testing.assert_allclose(
            np.array(bowl.end_position) - [0, 0, 0.5 * bowl.height], floor, atol=1e-12
        )
        box_demo = simulate("cereal", seed)
        box = box_demo.geometry
        assert isinstance(box, CerealGeometry)
        # too wide across its length for a hand or a gripper, narrow across its width
        assert box.size[0] > 0.15 and box.size[1] < 0.07
        p0, p1 = np.array(box.start_position), np.array(box.end_position)
        assert 0.35 <= np.linalg.norm((p1 - p0)[:2]) <= 0.45
        assert 0.2 <= p1[2] - p0[2] <= 0.3
        assert np.deg2rad(10) <= abs(box.end_yaw - box.start_yaw) <= np.deg2rad(30)
        # The carry goes over the shelf: the path rises about `clearance` above the end pose
        # (the Bezier curve's inner control points are twice that high).
        z = box_demo.truth_object.positions[:, 2]
        assert p1[2] + 0.5 * box.clearance < z.max() < p1[2] + 2.0 * box.clearance
        np.testing.assert_allclose(box_demo.truth_object.positions[-1], p1, atol=1e-12)


# -- gaps ---------------------------------------------------------------------------------------


@FAST
@given(
    task=tasks,
    seed=seeds,
    gap=st.floats(min_value=0.1, max_value=1.6),
    random_gaps=st.integers(min_value=0, max_value=3),
)
def test_forced_gap_lies_in_manipulation_and_empties_the_hand_stream(
    task: str, seed: int, gap: float, random_gaps: int
) -> None:
    opts = TrackerOptions(random_gaps=random_gaps)
    demo = simulate(task, seed, tracker=opts, hand_gap_in_manipulation=gap)
    m0, m1 = _segment(demo, "manipulation")
    forced = [
        g for g in demo.gaps if g.stream == "hand" and g.duration == pytest.approx(gap, abs=1e-6)
    ]
    assert forced
    g = min(forced, key=lambda g: abs(0.5 * (g.start + g.end) - 0.5 * (m0 + m1)))
    assert 0.5 * (g.start + g.end) == pytest.approx(0.5 * (m0 + m1), abs=1e-6)
    assert m0 + 0.2 - 1e-9 <= g.start < g.end <= m1 - 0.2 + 1e-9
    t = demo.hand.timestamps
    assert not np.any((t > g.start) & (t < g.end))
    assert np.any(t < g.start) and np.any(t > g.end)
    # Every gap empties its stream; no two gaps overlap, so never both streams are occluded.
    assert len([x for x in demo.gaps if x.stream == "object"]) <= random_gaps
    for x in demo.gaps:
        stamps = demo.hand.timestamps if x.stream == "hand" else demo.object.timestamps
        assert not np.any((stamps > x.start) & (stamps < x.end))
        assert demo.start + 0.1 < x.start and x.end < demo.end - 0.1
    spans = sorted((x.start, x.end) for x in demo.gaps)
    for (_, a1), (b0, _) in pairwise(spans):
        assert a1 < b0


def test_random_gaps_per_stream() -> None:
    demo = simulate("drawer", 9, tracker=TrackerOptions(random_gaps=2))
    for stream, traj in (("hand", demo.hand), ("object", demo.object)):
        gaps = [g for g in demo.gaps if g.stream == stream]
        assert len(gaps) == 2
        assert all(0.3 <= g.duration <= 1.5 for g in gaps)
        # A gap is a run of missing samples: the largest step of the stream spans it.
        assert np.diff(traj.timestamps).max() > 0.3
    none = simulate("drawer", 9, tracker=TrackerOptions(random_gaps=0))
    assert none.gaps == ()
    assert np.diff(none.hand.timestamps).max() < 2 / 30


# -- errors -------------------------------------------------------------------------------------


def test_unknown_task_names_the_allowed_ones() -> None:
    with pytest.raises(ValueError, match="cereal, bowl, door, drawer, slide"):
        simulate("window")


@pytest.mark.parametrize("gap", [0.0, -0.5, 3.2, 10.0, float("nan")])
def test_impossible_forced_gap(gap: float) -> None:
    demo = simulate("cereal", 0)
    m0, m1 = _segment(demo, "manipulation")
    if gap == 3.2 and gap <= m1 - m0 - 0.4:
        pytest.skip("manipulation long enough for this gap")
    with pytest.raises(ValueError, match="hand_gap_in_manipulation"):
        simulate("cereal", 0, hand_gap_in_manipulation=gap)


def test_gap_just_too_long_for_this_seed() -> None:
    demo = simulate("door", 2)
    m0, m1 = _segment(demo, "manipulation")
    longest = m1 - m0 - 0.4
    simulate("door", 2, hand_gap_in_manipulation=longest - 1e-6)
    with pytest.raises(ValueError, match="manipulation lasts"):
        simulate("door", 2, hand_gap_in_manipulation=longest + 0.01)


@pytest.mark.parametrize(
    "change",
    [
        {"rate_hz": 0.0},
        {"jitter_s": -1.0},
        {"flip_probability": 1.5},
        {"random_gaps": -1},
        {"min_gap_s": 2.0, "max_gap_s": 1.0},
        {"hand_noise_m": float("nan")},
    ],
)
def test_bad_tracker_options(change: dict[str, Any]) -> None:
    with pytest.raises(ValueError):
        replace(TrackerOptions(), **change)


# -- files --------------------------------------------------------------------------------------


def test_write_demonstration_round_trips(tmp_path: Path) -> None:
    demo = simulate("drawer", 1, hand_gap_in_manipulation=1.0)
    write_demonstration(demo, tmp_path / "demo")
    folder = tmp_path / "demo"
    for name, traj in (
        ("hand", demo.hand),
        ("object", demo.object),
        ("truth_hand", demo.truth_hand),
        ("truth_object", demo.truth_object),
    ):
        back = read_trajectory(folder / f"{name}.tum")
        np.testing.assert_allclose(back.timestamps, traj.timestamps, rtol=0, atol=1e-6)
        np.testing.assert_allclose(back.positions, traj.positions, atol=1e-8)
        np.testing.assert_allclose(back.quat_xyzw, traj.quat_xyzw, atol=1e-8)
    rows = (folder / "truth_segments.csv").read_text().splitlines()
    assert rows[0] == "label,start,end"
    assert [r.split(",")[0] for r in rows[1:]] == ["reach", "manipulation", "retreat"]
    assert float(rows[2].split(",")[1]) == pytest.approx(demo.segments[1][1], abs=1e-6)
    gaps = (folder / "truth_gaps.csv").read_text().splitlines()
    assert gaps[0] == "stream,start,end" and len(gaps) == len(demo.gaps) + 1
    grasp = json.loads((folder / "truth_grasp.json").read_text())
    np.testing.assert_allclose(grasp["position"], demo.grasp.translation[0])
    assert grasp["task"] == "drawer" and grasp["seed"] == 1
