"""The sim-to-real gaps (``demo2robot.sim.sim_to_real``): what the robot is given differs from
what the world is, by the magnitudes asked, seeded, and not at all without them.

Each figure is measured from what the rooms hand out (the written files, the meshes, the drawn
parameters) against the world's truth, not read back from the code that draws it.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from demo2robot.io.tum import read_trajectory
from demo2robot.se3 import SE3, interpolate
from demo2robot.sim import (
    TASKS,
    CerealGeometry,
    SimToReal,
    TrackerOptions,
    drawn_physics,
    simulate,
    true_physics,
    write_demonstration,
    write_demonstrations,
)
from demo2robot.sim.knowledge import given_mesh
from demo2robot.sim.meshes import Box, object_mesh, object_parts

GAPS = SimToReal()
#: a tracker that reports the truth exactly (but for its clock, gaps and sign flips)
EXACT = TrackerOptions(
    hand_noise_m=0.0, hand_noise_rad=0.0, object_noise_m=0.0, object_noise_rad=0.0
)
EXACT = dataclasses.replace(EXACT, wobble_m=0.0, wobble_rad=0.0)


def _only(**on: float) -> SimToReal:
    return dataclasses.replace(SimToReal.none(), **on)


def _angle_deg(a: SE3, b: SE3) -> np.ndarray:
    """Rotation angle between paired orientations, degrees."""
    return np.rad2deg((a.inv() @ b).rotation_angle())


def _segment(demo, label: str) -> tuple[float, float]:
    (seg,) = [s for s in demo.segments if s[0] == label]
    return seg[1], seg[2]


# -- the magnitudes -----------------------------------------------------------------------------


def test_the_magnitudes_and_their_record():
    record = GAPS.record()
    for name in (
        "marker_mount_deg",
        "marker_mount_jitter_deg",
        "mesh_error_mm",
        "tracker_bias_mm",
        "in_hand_slip_mm",
        "physics_spread_pct",
    ):
        assert record[name] > 0, name
    assert 10 <= record["marker_mount_deg"] <= 60  # tens of degrees
    assert record["marker_mount_jitter_deg"] < record["marker_mount_deg"] / 3
    assert record["physics_spread_pct"] == 30.0
    assert all(isinstance(v, float) for v in record.values())
    assert set(SimToReal.none().record()) == set(record)
    assert all(v == 0.0 for v in SimToReal.none().record().values())
    assert GAPS.active and not SimToReal.none().active
    for bad in ({"mesh_error_mm": -1.0}, {"tracker_bias_mm": float("nan")}):
        with pytest.raises(ValueError):
            dataclasses.replace(GAPS, **bad)
    with pytest.raises(ValueError):
        dataclasses.replace(GAPS, physics_spread_pct=100.0)


# -- the marker's mount -------------------------------------------------------------------------


@pytest.mark.parametrize("task", TASKS)
def test_the_tracked_marker_is_turned_from_the_palm_by_the_mount(tmp_path: Path, task: str):
    gaps = _only(marker_mount_deg=30.0, marker_mount_jitter_deg=3.0, marker_offset_mm=20.0)
    _, folders = write_demonstrations(task, tmp_path, [5, 6], gaps=gaps, tracker=EXACT)
    mounts = []
    for folder in folders:
        hand = read_trajectory(folder / "hand.tum")
        palm_truth = read_trajectory(folder / "truth_palm.tum")
        marker_truth = read_trajectory(folder / "truth_hand.tum")
        palm = interpolate(palm_truth.timestamps, palm_truth.poses, hand.timestamps)
        # what the hand tracker reports is turned from the palm by the mount, at every frame
        angle = _angle_deg(palm, hand.poses)
        assert np.all(angle >= 30.0 - 3.0 - 0.05) and np.all(angle <= 30.0 + 3.0 + 0.05)
        # the same turn all through a demonstration (the mount does not move on the hand)
        mount = palm.inv() @ hand.poses
        assert _angle_deg(mount[0], mount).max() < 0.05
        # the marker's truth is what the tracker tracks; it sits 20 mm off the palm's origin
        offset = palm_truth.poses.inv() @ marker_truth.poses
        np.testing.assert_allclose(np.linalg.norm(offset.translation, axis=1), 0.020, atol=1e-9)
        mounts.append(offset[0])
    # re-mounted between demonstrations by a few degrees, about the session's mount
    between = _angle_deg(mounts[0], mounts[1])[0]
    assert 0.0 < between <= 2 * 3.0 + 1e-6


def test_without_gaps_the_marker_is_the_palm():
    for gaps in (None, SimToReal.none()):
        demo = simulate("door", 5, tracker=EXACT, gaps=gaps)
        assert demo.sim_to_real is None
        palm = interpolate(demo.truth_palm.timestamps, demo.truth_palm.poses, demo.hand.timestamps)
        assert _angle_deg(palm, demo.hand.poses).max() < 0.05
        np.testing.assert_allclose(demo.hand.positions, palm.translation, atol=1e-4)


def test_the_mount_axis_is_drawn_per_task_and_session():
    def mount(task: str, seed: int, session: int | None = None) -> SE3:
        demo = simulate(task, seed, gaps=_only(marker_mount_deg=30.0), session=session)
        return demo.truth_palm.poses[0].inv() @ demo.truth_hand.poses[0]

    a = mount("door", 1)
    np.testing.assert_allclose(_angle_deg(a, mount("door", 1)), 0.0, atol=1e-9)
    # without jitter, every demonstration of a session has the session's mount exactly
    np.testing.assert_allclose(
        _angle_deg(mount("door", 1), mount("door", 2, session=1)), 0.0, atol=1e-6
    )
    assert _angle_deg(a, mount("door", 2))[0] > 1.0  # another session
    assert _angle_deg(a, mount("drawer", 1))[0] > 1.0  # another task


# -- the given mesh -----------------------------------------------------------------------------


def _local_extents(points: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    local = points @ rotation
    return local.max(axis=0) - local.min(axis=0)


@pytest.mark.parametrize("task", TASKS)
def test_the_given_mesh_is_off_by_up_to_the_mesh_error(task: str):
    geometry = simulate(task, 3).geometry
    parts_before = object_parts(geometry).primitives
    true_mesh = object_mesh(geometry)
    given = given_mesh(geometry, GAPS, seed=3)
    error = 1e-3 * GAPS.mesh_error_mm
    # one connected piece per primitive; each matched to the true primitive nearest to it
    pieces = given.split(only_watertight=False)
    assert len(pieces) == len(parts_before)
    centres = np.array(
        [p.centre if isinstance(p, Box) else 0.5 * (p.a + p.b) for p in parts_before]
    )
    differences = []
    for piece in pieces:
        k = int(np.argmin(np.linalg.norm(centres - piece.bounds.mean(axis=0), axis=1)))
        p = parts_before[k]
        if isinstance(p, Box):
            true = 2 * p.half
            measured = _local_extents(piece.vertices, p.rotation)
        else:
            axis = (p.b - p.a) / np.linalg.norm(p.b - p.a)
            along = piece.vertices @ axis
            radial = np.linalg.norm(
                piece.vertices - piece.vertices.mean(axis=0) - np.outer(along - along.mean(), axis),
                axis=1,
            )
            true = np.array([np.linalg.norm(p.b - p.a), 2 * p.radius])
            measured = np.array([np.ptp(along), 2 * radial.max()])
        differences.append(np.abs(measured - true))
    d = np.concatenate(differences)
    assert d.max() <= error + 1e-9
    assert d.max() > 0.2 * error  # really off, not just rounding
    # the whole: its bounding box is off too, but no more than a few mm
    off = np.abs(given.bounds - true_mesh.bounds)
    assert 0 < off.max() < 2 * error
    # the world keeps its true primitives
    after = object_parts(geometry).primitives
    for p, q in zip(parts_before, after, strict=True):
        for field in ("half", "centre", "a", "b"):
            if hasattr(p, field):
                np.testing.assert_array_equal(getattr(p, field), getattr(q, field))
    np.testing.assert_array_equal(object_mesh(geometry).vertices, true_mesh.vertices)


def test_the_given_box_has_bevelled_edges():
    geometry = simulate("cereal", 2).geometry
    assert isinstance(geometry, CerealGeometry)
    given = given_mesh(geometry, GAPS, seed=2)
    assert len(given.faces) > 12  # more than a box's
    hull = ConvexHull(given.vertices)

    def distance_to_surface(points: np.ndarray) -> np.ndarray:
        # for a convex solid: the largest signed plane distance (outside: > 0, inside: < 0),
        # exact where the nearest feature is a face, as it is for a cut corner
        return np.abs((points @ hull.equations[:, :3].T + hull.equations[:, 3]).max(axis=1))

    signs = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T
    # the corners of its own bounding box are cut off, by about a millimetre or two
    lo, hi = given.bounds
    corners = 0.5 * (lo + hi) + signs * 0.5 * (hi - lo)
    cut = distance_to_surface(corners)
    assert np.all(cut > 0.5e-3) and np.all(cut < 3e-3)
    # and no corner of the true box is on the given mesh
    true_corners = signs * 0.5 * np.asarray(geometry.size)
    assert np.all(distance_to_surface(true_corners) > 1e-4)
    # while the true mesh is a sharp box
    sharp = object_mesh(geometry)
    assert len(sharp.faces) == 12


def test_the_given_mesh_is_seeded_and_exact_without_gaps():
    geometry = simulate("door", 4).geometry
    a, b = given_mesh(geometry, GAPS, seed=1), given_mesh(geometry, GAPS, seed=1)
    np.testing.assert_array_equal(a.vertices, b.vertices)
    c = given_mesh(geometry, GAPS, seed=2)
    assert a.vertices.shape != c.vertices.shape or not np.array_equal(a.vertices, c.vertices)
    true = object_mesh(geometry)
    for none in (given_mesh(geometry), given_mesh(geometry, SimToReal.none(), seed=1)):
        np.testing.assert_array_equal(none.vertices, true.vertices)
        np.testing.assert_array_equal(none.faces, true.faces)


# -- the trackers' bias -------------------------------------------------------------------------


def _stream_errors(demo) -> tuple[np.ndarray, np.ndarray]:
    hand, obj = demo.truth_at(demo.hand.timestamps)[0], demo.truth_at(demo.object.timestamps)[1]
    return demo.hand.positions - hand.translation, demo.object.positions - obj.translation


def test_each_stream_carries_a_constant_bias():
    largest = 1e-3 * GAPS.tracker_bias_mm
    # an exact tracker: tracked - truth is one constant vector per stream
    demo = simulate("drawer", 8, tracker=EXACT, gaps=GAPS)
    hand_error, object_error = _stream_errors(demo)
    for error in (hand_error, object_error):
        np.testing.assert_allclose(error, np.tile(error[0], (len(error), 1)), atol=1e-5)
        assert 0.5 * largest - 1e-6 <= np.linalg.norm(error[0]) <= largest + 1e-6
    assert np.linalg.norm(hand_error[0] - object_error[0]) > 1e-4  # two trackers, two biases
    exact_bias = hand_error[0]
    # with the tracker's noise: its mean over the frames is the bias
    noisy = simulate("drawer", 8, gaps=GAPS)
    drawn = noisy.sim_to_real
    assert drawn is not None and drawn.bias is not None
    np.testing.assert_allclose(drawn.bias.hand, hand_error[0], atol=1e-5)  # same draw
    hand_error, object_error = _stream_errors(noisy)
    for error, bias, sigma in (
        (hand_error, drawn.bias.hand, TrackerOptions().hand_noise_m),
        (object_error, drawn.bias.object, TrackerOptions().object_noise_m),
    ):
        # the hand also wobbles on its mount (2 mm, slowly): allow for a part of it
        slack = 5 * sigma / np.sqrt(len(error)) + (1e-3 if error is hand_error else 0.0)
        assert np.all(np.abs(error.mean(axis=0) - bias) < slack)
        half = len(error) // 2
        assert np.all(np.abs(error[:half].mean(axis=0) - error[half:].mean(axis=0)) < 2 * slack)
    # per demonstration
    other = simulate("drawer", 9, tracker=EXACT, gaps=GAPS)
    assert np.linalg.norm(_stream_errors(other)[0][0] - exact_bias) > 1e-4
    # none without gaps
    plain = _stream_errors(simulate("drawer", 8, tracker=EXACT))
    assert max(np.abs(e).max() for e in plain) < 1e-5


# -- the slip -----------------------------------------------------------------------------------


@pytest.mark.parametrize("task", TASKS)
def test_the_hand_slips_over_the_manipulation_only(task: str):
    demo = simulate(task, 12, gaps=GAPS)
    t = demo.truth_palm.timestamps
    grasp = demo.truth_object.poses.inv() @ demo.truth_palm.poses  # T_object_palm
    m0, m1 = _segment(demo, "manipulation")
    during = (t >= m0) & (t <= m1)
    start, end = np.flatnonzero(during)[[0, -1]]
    p = grasp.translation
    slipped = np.linalg.norm(p[end] - p[start])
    assert slipped == pytest.approx(1e-3 * GAPS.in_hand_slip_mm, abs=1e-5)
    # smoothly and steadily away from where the grasp was made
    away = np.linalg.norm(p[start : end + 1] - p[start], axis=1)
    assert np.all(np.diff(away) >= -1e-9)
    # along the grasped surface: no motion along the handle's normal
    normal = demo.geometry.handle_frame().rotation[0][:, 2]
    assert abs(np.dot(p[end] - p[start], normal)) < 1e-9
    # it turns no more than it did: a slip, not a re-grasp
    assert _angle_deg(grasp[start], grasp[start : end + 1]).max() < 1e-6
    # and not outside it: held still before (the last 0.1 s of the reach) and after
    before = (t >= m0 - 0.1) & (t < m0)
    after = (t > m1) & (t <= m1 + 0.1)
    assert np.linalg.norm(p[before] - p[start], axis=1).max() < 1e-9
    assert np.linalg.norm(p[after] - p[end], axis=1).max() < 1e-9
    # the marker, strapped to the palm, slips with it
    marker = demo.truth_object.poses.inv() @ demo.truth_hand.poses
    q = marker.translation
    assert np.linalg.norm(q[end] - q[start]) == pytest.approx(slipped, abs=1e-9)


def test_without_gaps_the_hand_does_not_slip():
    demo = simulate("slide", 12, gaps=SimToReal.none())
    t = demo.truth_palm.timestamps
    m0, m1 = _segment(demo, "manipulation")
    during = (t >= m0) & (t <= m1)
    p = (demo.truth_object.poses.inv() @ demo.truth_palm.poses).translation[during]
    assert np.linalg.norm(p - p[0], axis=1).max() < 1e-9


# -- the physics' spread ------------------------------------------------------------------------


@pytest.mark.parametrize("task", TASKS)
def test_physics_is_drawn_within_the_spread(task: str):
    geometry = simulate(task, 0).geometry
    truth = true_physics(geometry)
    spread = GAPS.physics_spread_pct / 100
    draws = [drawn_physics(geometry, np.random.default_rng([7, k]), 30.0) for k in range(40)]
    scales = np.array([d.friction_scale for d in draws])
    assert np.all(np.abs(scales - 1.0) <= spread) and np.ptp(scales) > spread
    assert all(d.mass == truth.mass for d in draws)
    if truth.articulation is None:
        assert all(d.articulation is None for d in draws)
    else:
        a = truth.articulation
        damping = np.array([d.articulation.damping for d in draws]) / a.damping
        friction = np.array([d.articulation.friction for d in draws]) / a.friction
        for ratio in (damping, friction):
            assert np.all(np.abs(ratio - 1.0) <= spread + 1e-12) and np.ptp(ratio) > spread
        assert not np.allclose(damping, friction)  # drawn independently
        assert all(d.articulation.axis == a.axis and d.articulation.range == a.range for d in draws)
    # seeded: equal seeds, equal draws; other seeds, other draws
    again = drawn_physics(geometry, np.random.default_rng([7, 0]), 30.0)
    assert again == draws[0]
    assert draws[0] != draws[1]
    assert drawn_physics(geometry, np.random.default_rng(1), 0.0) == truth
    with pytest.raises(ValueError):
        drawn_physics(geometry, np.random.default_rng(1), 100.0)


# -- no gaps: the demonstrations of old -----------------------------------------------------------


def _files(folder: Path) -> dict[str, bytes]:
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*.*"))}


@pytest.mark.parametrize("task", TASKS)
def test_no_gaps_writes_the_same_bytes(tmp_path: Path, task: str):
    written = {}
    for name, kwargs in {
        "default": {},
        "none": {"gaps": None},
        "zero": {"gaps": SimToReal.none()},
        # the mesh and the physics are not the demonstrator's: its files stay the same
        "elsewhere": {"gaps": _only(mesh_error_mm=3.0, physics_spread_pct=30.0)},
    }.items():
        write_demonstration(
            simulate(task, 21, hand_gap_in_manipulation=1.0, **kwargs), tmp_path / name
        )
        write_demonstrations(task, tmp_path / f"{name}_set", [3, 4], hand_gap=1.0, **kwargs)
        written[name] = _files(tmp_path / name) | _files(tmp_path / f"{name}_set")
    reference = written.pop("default")
    assert "truth_palm.tum" not in reference
    for name, files in written.items():
        assert files == reference, name
    # and the check can fail: with the gaps, the files differ
    write_demonstration(
        simulate(task, 21, hand_gap_in_manipulation=1.0, gaps=GAPS), tmp_path / "on"
    )
    gapped = _files(tmp_path / "on")
    for name in ("hand.tum", "object.tum", "truth_hand.tum", "truth_grasp.json"):
        assert gapped[name] != reference[name], name
    for name in ("truth_object.tum", "truth_segments.csv", "truth_gaps.csv"):
        assert gapped[name] == reference[name], name
    # the palm's truth and the drawn gaps are written beside them
    assert "truth_palm.tum" in gapped
    record = json.loads(gapped["truth_sim_to_real.json"])
    assert record["sim_to_real"] == GAPS.record()
    grasp = json.loads(gapped["truth_grasp.json"])
    assert grasp["frame"] == "marker" and set(grasp["palm"]) == {"position", "quaternion_xyzw"}
