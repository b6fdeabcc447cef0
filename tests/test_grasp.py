"""Grasp adaption on objects with known answers: a box, a handle bar in front of a panel."""

import dataclasses

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from demo2robot.errors import InputError
from demo2robot.grasp import (
    GraspOptions,
    InfeasibleGrasp,
    adapt_grasp,
    collides,
    evaluate,
    load_gripper,
    load_object,
    object_from_mesh,
    presets,
)
from demo2robot.grasp.gripper import parse_gripper
from demo2robot.grasp.quality import sample_cap
from demo2robot.se3 import SE3

PR2 = load_gripper("pr2")
#: TCP +z along the object's +x: approaching a face at -x
APPROACH_X = Rotation.from_euler("y", 90, degrees=True)


def separated(c_a, R_a, h_a, c_b, R_b, h_b, eps=1e-12):
    """Separating-axis test of two oriented boxes (centres, rotations, half extents)."""
    axes = [R_a[:, i] for i in range(3)] + [R_b[:, i] for i in range(3)]
    axes += [np.cross(R_a[:, i], R_b[:, j]) for i in range(3) for j in range(3)]
    d = c_b - c_a
    for ax in axes:
        n = np.linalg.norm(ax)
        if n < 1e-9:
            continue
        ax = ax / n
        ra = np.sum(h_a * np.abs(R_a.T @ ax))
        rb = np.sum(h_b * np.abs(R_b.T @ ax))
        if abs(d @ ax) > ra + rb + eps:
            return True
    return False


def gripper_clear_of_box(pose: SE3, centre, half) -> bool:
    """Whether every box of the open PR2 gripper at ``pose`` misses an axis-aligned box."""
    R, t = pose.rotation[0], pose.translation[0]
    centres, halves = PR2.boxes()
    return all(
        separated(R @ c + t, R, h, np.asarray(centre), np.eye(3), np.asarray(half))
        for c, h in zip(centres, halves, strict=True)
    )


def demonstrations(position, rotation=APPROACH_X, n=60, seed=0, noise=0.003):
    rng = np.random.default_rng(seed)
    p = np.asarray(position) + rng.normal(scale=noise, size=(n, 3))
    r = rotation * Rotation.from_rotvec(rng.normal(scale=0.03, size=(n, 3)))
    return SE3.from_pos_quat(p, r.as_quat())


BOX_SIZE = np.array([0.20, 0.06, 0.25])


@pytest.fixture(scope="module")
def box():
    return object_from_mesh(trimesh.creation.box(BOX_SIZE))


def test_box_grasp_moves_the_palm_out_and_centres_the_box(box):
    # the demonstrated hand is 3 cm inside the box's -x face: a gripper there would collide
    demo = demonstrations([-0.07, 0.012, 0.05])
    assert collides(box, PR2, SE3.from_pos_quat([-0.07, 0.012, 0.05], APPROACH_X.as_quat()))
    res = adapt_grasp(demo, box, PR2)
    assert gripper_clear_of_box(res.grasp, np.zeros(3), BOX_SIZE / 2)  # independent of fcl
    R, t = res.grasp.rotation[0], res.grasp.translation[0]
    # the box's centre lies between the fingers: along the closing axis within 1 cm
    assert abs((np.zeros(3) - t) @ R[:, 1]) < 0.01
    assert abs(t[2] - 0.05) < 0.02  # at the demonstrated height
    # and the fingers do reach over the box: the TCP is within half a finger of its face
    assert -0.10 - PR2.finger_length / 2 < t[0] < -0.10 + PR2.finger_length / 2
    assert res.seconds < 10  # a sanity bound only: benchmarks/bench_grasp.py measures


def handle_with_panel(size=(0.40, 0.60)):
    """A vertical bar (radius 1 cm) 5 cm in front of a panel (``size`` along y and z) whose face
    is the plane x = 0, on two posts."""
    panel = trimesh.creation.box((0.02, *size))
    panel.apply_translation([0.01, 0.0, 0.0])
    bar = trimesh.creation.cylinder(radius=0.01, height=0.20, sections=24)
    bar.apply_translation([-0.05, 0.0, 0.0])
    posts = []
    for z in (-0.09, 0.09):
        post = trimesh.creation.box((0.05, 0.015, 0.015))
        post.apply_translation([-0.025, 0.0, z])
        posts.append(post)
    return trimesh.util.concatenate([panel, bar, *posts])


def test_handle_grasp_closes_around_the_bar_clear_of_the_panel():
    model = object_from_mesh(handle_with_panel())
    # the hand is demonstrated 3 cm past the bar: fingers there would hit the panel
    demo = demonstrations([-0.02, 0.005, 0.02])
    res = adapt_grasp(demo, model, PR2)
    R, t = res.grasp.rotation[0], res.grasp.translation[0]
    bar_axis_point = np.array([-0.05, 0.0, t[2]])
    assert abs((bar_axis_point - t) @ R[:, 1]) < 0.01  # the bar between the fingers
    assert np.linalg.norm((bar_axis_point - t) - ((bar_axis_point - t) @ R[:, 2]) * R[:, 2]) < 0.02
    assert gripper_clear_of_box(res.grasp, [0.01, 0.0, 0.0], [0.01, 0.20, 0.30])  # not the panel
    assert -0.08 < t[2] < 0.08  # between the posts


def test_weight_moves_between_the_demonstration_and_grasp_quality(box):
    # a feasible but off-centre demonstration: the fingers reach over the box's face, 4 mm off
    # to the side (9 cm apart, they leave 1.5 cm of play on either side of the 6 cm box, 5 mm
    # more than the 1 cm clearance), the palm 1.25 cm before the face; the gripper frame is
    # the TCP here, so that w = 0 means "where the hand was"
    demo = demonstrations([-0.09, 0.004, 0.0], noise=0.001)
    tcp_only = dataclasses.replace(PR2, tcp_in_flange=None)
    results = {w: adapt_grasp(demo, box, tcp_only, GraspOptions(w=w)) for w in (0.0, 0.5, 1.0)}
    for r in results.values():  # by the boxes' separating axes, not the result's own flag
        assert gripper_clear_of_box(r.grasp, np.zeros(3), BOX_SIZE / 2)
    d_d = [results[w].d_d for w in (0.0, 0.5, 1.0)]
    d_g = [results[w].d_g for w in (0.0, 0.5, 1.0)]
    assert d_d[0] <= d_d[1] + 1e-4 <= d_d[2] + 2e-4  # closeness to the demonstrations falls
    assert d_g[2] <= d_g[1] + 1e-4 <= d_g[0] + 2e-4  # grasp quality rises
    # w = 0 stays at the demonstration; w = 1 puts the TCP on the centre of the enclosed
    # surface (d_g is its distance), wherever the demonstration was
    assert np.linalg.norm(results[0.0].grasp.translation[0] - [-0.09, 0.004, 0.0]) < 0.005
    assert results[1.0].d_g < min(0.005, results[0.0].d_g)


def test_an_object_wider_than_the_gripper_is_infeasible():
    big = object_from_mesh(trimesh.creation.box((0.2, 0.2, 0.2)))
    with pytest.raises(InfeasibleGrasp, match="does not fit in the gripper"):
        adapt_grasp(demonstrations([-0.12, 0.0, 0.0]), big, PR2)


def test_no_collision_free_pose_is_infeasible():
    # demonstrated deep inside a large block: the whole grid collides
    block = object_from_mesh(trimesh.creation.box((0.6, 0.6, 0.6)))
    with pytest.raises(InfeasibleGrasp, match="no collision-free"):
        adapt_grasp(demonstrations([0.0, 0.0, 0.0]), block, PR2)


def test_in_gripper_does_not_depend_on_the_triangulation(box):
    fine = object_from_mesh(trimesh.creation.box(BOX_SIZE).subdivide().subdivide())
    assert len(fine.mesh.faces) == 16 * len(box.mesh.faces)
    rng = np.random.default_rng(2)
    p = np.array([-0.09, 0.0, 0.0]) + rng.uniform(-0.03, 0.03, size=(40, 3))
    q = (APPROACH_X * Rotation.from_rotvec(rng.normal(scale=0.2, size=(40, 3)))).as_quat()
    demo = demonstrations([-0.08, 0.0, 0.0])
    a = evaluate(p, q, box, PR2, demo, GraspOptions())
    b = evaluate(p, q, fine, PR2, demo, GraspOptions())
    assert (a.in_gripper == b.in_gripper).mean() >= 0.95
    both = a.in_gripper & b.in_gripper
    assert np.abs(a.d_g[both] - b.d_g[both]).max() < 0.005


def _reference_terms(points, position, quat, gripper, tol, outer_margin, inner_margin):
    """The in-gripper test and the clearances written plainly in numpy (one pose): the
    gripper's boxes grown by the margins along their axes, the inner faces of the fingers by
    ``inner_margin``, everything else by ``outer_margin``."""
    R = Rotation.from_quat(quat).as_matrix()
    q = (points - position) @ R
    inside = (np.abs(q[:, 1]) < gripper.max_opening / 2) & (
        np.abs(q[:, 2]) <= gripper.finger_length / 2
    )
    inside &= np.abs(q[:, 0]) <= tol
    centres, halves = gripper.boxes()
    outer, inner, room = [np.inf], [np.inf], [np.inf]
    for b, (c, h) in enumerate(zip(centres, halves, strict=True)):
        e = np.abs(q - c) - h  # beyond each face pair, per axis
        towards_middle = (q[:, 1] - c[1]) * c[1] < 0
        finger_inner = towards_middle if b < 2 else np.zeros(len(q), dtype=bool)
        m_y = np.where(finger_inner, inner_margin, outer_margin)
        slack = np.maximum(np.maximum(e[:, 0], e[:, 2]) - outer_margin, e[:, 1] - m_y)
        outer.extend(slack[~finger_inner])
        inner.extend(slack[finger_inner])
        front = finger_inner & (e[:, 0] < outer_margin) & (e[:, 2] < outer_margin)
        room.extend(e[front, 1])
    o = gripper.max_opening / 2 + gripper.finger_thickness
    footprint = (np.abs(q[:, 0]) <= gripper.finger_width / 2) & (
        np.abs(q[:, 2]) <= gripper.finger_length / 2
    )
    footprint &= np.abs(q[:, 1]) < o
    part = (q[footprint, 1].min(), q[footprint, 1].max()) if footprint.any() else None
    return inside, min(outer), min(inner), min(room), part, footprint


def _reference_grip(normals, quat, q_y, footprint, band):
    """How squarely the surface faces each closing finger: the best outward normal among the
    part's samples within ``band`` of its extreme on either side, the worse side."""
    ny = normals[footprint] @ Rotation.from_quat(quat).as_matrix()[:, 1]
    y = q_y[footprint]
    hi = ny[y >= y.max() - band].max()
    lo = (-ny[y <= y.min() + band]).max()
    return min(hi, lo)


@settings(max_examples=30, deadline=None)
@given(
    st.lists(st.floats(-0.06, 0.06), min_size=3, max_size=3),
    st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(lambda v: np.linalg.norm(v) > 0.1),
)
def test_kernel_matches_a_plain_numpy_reference(box, offset, quat):
    position = np.array([-0.1, 0.0, 0.0]) + offset
    quat = np.asarray(quat) / np.linalg.norm(quat)
    options = GraspOptions()
    ev = evaluate(position[None], quat[None], box, PR2, demonstrations([-0.1, 0, 0]), options)
    inside, outer, inner, room, part, footprint = _reference_terms(
        box.points, position, quat, PR2, PR2.finger_width / 2, 0.01, options.inner_clearance
    )
    assert ev.in_gripper[0] == inside.any()
    R = Rotation.from_quat(quat).as_matrix()
    z = ((box.points[inside] - position) @ R)[:, 2]
    depth = PR2.finger_length / 2 - z.min() if inside.any() else 0.0
    assert ev.depth[0] == pytest.approx(depth, abs=1e-12)
    if inside.any():
        R = Rotation.from_quat(quat).as_matrix()
        proj = ((box.points[inside] - position) @ R)[:, 1:].mean(axis=0)
        assert ev.d_g[0] == pytest.approx(np.linalg.norm(proj), abs=1e-12)
    if part is None:
        assert not np.isfinite(ev.part_y[0]).any() and ev.grip[0] == -1.0
    else:
        assert ev.part_y[0] == pytest.approx(part, abs=1e-12)
        # the kernel keeps the best normal of samples near its running extreme, the extreme
        # always among them: between the extreme's own and the best within two bands
        q_y = (box.points - position) @ R[:, 1]
        grips = [
            _reference_grip(box.normals, quat, q_y, footprint, b * box.spacing) for b in (1e-9, 2)
        ]
        assert grips[0] - 1e-12 <= ev.grip[0] <= grips[1] + 1e-12
    R = Rotation.from_quat(quat).as_matrix()
    cap = sample_cap(PR2, options, box)  # samples farther off the gripper do not count
    if box.inside(PR2.boxes()[0] @ R.T + position).any():  # a box wholly inside the solid
        assert ev.outer[0] < 0
    else:
        assert ev.outer[0] == pytest.approx(min(outer, cap - 0.01), abs=1e-12)
    assert ev.inner[0] == pytest.approx(min(inner, cap - 0.01), abs=1e-12)
    assert ev.room[0] == pytest.approx(min(room, cap), abs=1e-12)


def test_inner_faces_keep_the_small_margin_and_the_rest_the_large_one(box):
    """A box 8 cm across in the 9 cm gripper, centred: 5 mm to each inner face, more than the
    3 mm inner margin and less than the 1 cm outer one; the same box 4 mm off the centre is
    1 mm from a finger; fingertips 5 mm before a face keep too little of the outer margin."""
    wide = object_from_mesh(trimesh.creation.box((0.20, 0.08, 0.25)))
    demo = demonstrations([-0.2, 0.0, 0.0])
    q = APPROACH_X.as_quat()
    at = np.array([[-0.09, 0.0, 0.0], [-0.09, 0.004, 0.0]])
    ev = evaluate(at, np.tile(q, (2, 1)), wide, PR2, demo, GraspOptions())
    assert ev.room[0] == pytest.approx(0.005, abs=wide.spacing)
    assert ev.room[1] == pytest.approx(0.001, abs=wide.spacing)
    assert ev.inner[0] >= 0 > ev.inner[1] and (ev.outer >= 0).all()
    # both fingers meet the 8 cm box's faces square on
    assert ev.grip[0] == pytest.approx(1.0)
    # the fingertips 5 mm before the face of a 20 cm cube: the tips' 1 cm margin is broken
    cube = object_from_mesh(trimesh.creation.box((0.2, 0.2, 0.2)))
    tip = np.array([[-0.10 - 0.005 - PR2.finger_length / 2, 0.0, 0.0]])
    ev = evaluate(tip, q[None], cube, PR2, demo, GraspOptions())
    assert ev.outer[0] == pytest.approx(-0.005, abs=cube.spacing)


def test_presets_load_and_match_the_design():
    assert {"pr2", "panda"} <= set(presets())
    assert (PR2.max_opening, PR2.finger_length, PR2.finger_width, PR2.finger_thickness) == (
        0.09,
        0.045,
        0.02,
        0.012,
    )
    assert PR2.palm_size == (0.05, 0.12, 0.06)
    panda = load_gripper("panda")
    assert panda.max_opening == 0.08 and panda.tcp_in_flange is not None


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("max_opening = 0.09", "missing finger_length"),
        (
            "max_opening = -1\nfinger_length = 1\nfinger_width = 1\nfinger_thickness = 1\n"
            "[palm]\nsize = [1, 5, 1]",
            "max_opening must be a positive length",
        ),
        (
            "max_opening = 0.09\nfinger_length = 0.04\nfinger_width = 0.02\n"
            "finger_thickness = 0.01\n[palm]\nsize = [0.05, 0.05, 0.05]",
            "must span both fingers",
        ),
        ("max_opening = 'wide'", "max_opening must be a number"),
        ("colour = 'red'", "unknown key 'colour'"),
        ("max_opening = [", "not valid TOML"),
    ],
)
def test_bad_gripper_specs_say_what_is_wrong(tmp_path, text, message):
    spec = tmp_path / "g.toml"
    spec.write_text(text)
    with pytest.raises(InputError, match=message):
        load_gripper(spec)


def test_unknown_gripper_name():
    with pytest.raises(InputError, match="no such gripper preset or file"):
        load_gripper("robotiq-9000")


values = st.one_of(
    st.floats(allow_nan=True),
    st.integers(),
    st.text(max_size=5),
    st.booleans(),
    st.lists(st.floats(), max_size=4),
)


@given(
    st.dictionaries(
        st.sampled_from(
            [
                "max_opening",
                "finger_length",
                "finger_width",
                "finger_thickness",
                "palm",
                "tcp_in_flange",
                "x",
            ]
        ),
        st.one_of(
            values,
            st.dictionaries(st.sampled_from(["size", "position", "quaternion_xyzw"]), values),
        ),
        max_size=7,
    )
)
def test_gripper_parser_accepts_or_says_why(data):
    try:
        spec = parse_gripper(data, "spec.toml")
    except InputError as exc:
        assert str(exc).startswith("spec.toml: ")
    else:
        assert spec.max_opening > 0 and spec.palm_size[1] >= spec.max_opening


def test_bad_meshes_say_what_is_wrong(tmp_path):
    with pytest.raises(InputError, match="no such mesh file"):
        load_object(tmp_path / "missing.stl")
    bad = tmp_path / "bad.obj"
    bad.write_text("this is not a mesh\n")
    with pytest.raises(InputError, match=r"bad\.obj"):
        load_object(bad)
    ok = tmp_path / "box.stl"
    trimesh.creation.box((0.1, 0.05, 0.2)).export(ok)
    model = load_object(ok)
    assert len(model.points) > 1000 and model.name == "box"


def test_closeness_to_the_demonstrations_is_measured_at_the_flange(box):
    """Eq. 5 compares the gripper's frame x with the hand, eq. 10 the TCP x · x^t with the
    object: with a flange in the spec, d_d is the distance of the flange pose."""
    from demo2robot.grasp.quality import demonstration_distance

    demo = demonstrations([-0.2, 0.0, 0.0])
    tcp = SE3.from_pos_quat([-0.12, 0.0, 0.0], APPROACH_X.as_quat())
    flange = tcp @ PR2.tcp_in_flange.inv()
    got = evaluate(tcp.translation, tcp.quat_xyzw, box, PR2, demo, GraspOptions()).d_d[0]
    expected = demonstration_distance(flange.translation, flange.quat_xyzw, demo, 10.0)[0]
    assert got == pytest.approx(expected, rel=1e-12)
    # 8.25 cm behind the TCP along the approach: the flange sits nearer the hand at x = -0.2
    assert flange.translation[0, 0] == pytest.approx(-0.12 - 0.0825)


def test_a_finger_meeting_an_edge_at_a_slant_does_not_hold():
    """A box 9.5 cm thick, wider than the PR2 opens: turned 15 degrees over its vertical edge,
    the gripper has part of the box between its fingers by the paper's test, but one finger
    meets the -x face nearly edge-on (75 degrees off its closing direction), outside the pads'
    friction cone; across an 8 cm box, square on, both fingers meet faces that face them."""
    from demo2robot.grasp.search import holds

    thick = object_from_mesh(trimesh.creation.box((0.20, 0.095, 0.25)))
    slant = Rotation.from_euler("y", 90, degrees=True) * Rotation.from_euler("x", -15, degrees=True)
    demo = demonstrations([-0.2, 0.0, 0.0])
    ev = evaluate(
        np.array([[-0.1207, 0.0178, 0.0]]), slant.as_quat()[None], thick, PR2, demo, GraspOptions()
    )
    assert ev.in_gripper[0] and ev.depth[0] >= GraspOptions().min_depth
    assert ev.grip[0] < np.cos(np.arctan(GraspOptions().friction))
    assert not holds(ev, GraspOptions())[0]
    wide = object_from_mesh(trimesh.creation.box((0.20, 0.08, 0.25)))
    square = evaluate(
        np.array([[-0.09, 0.0, 0.0]]), APPROACH_X.as_quat()[None], wide, PR2, demo, GraspOptions()
    )
    assert holds(square, GraspOptions())[0]
