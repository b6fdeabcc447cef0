"""ObjectModel.region: the part of an object's surface inside a box, sampled at the spacing that
was asked for, answering inside() as the whole object does."""

import dataclasses

import fcl
import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation
from test_grasp import handle_with_panel

from demo2robot.grasp import (
    GraspOptions,
    collides,
    evaluate,
    load_gripper,
    object_from_mesh,
)
from demo2robot.grasp.objects import DEFAULT_SPACING, MAX_POINTS
from demo2robot.se3 import SE3

PR2 = load_gripper("pr2")
BOX_SIZE = np.array([0.20, 0.06, 0.25])
HALF = BOX_SIZE / 2
APPROACH_X = Rotation.from_euler("y", 90, degrees=True)  # TCP +z along the object's +x


@pytest.fixture(scope="module")
def box():
    return object_from_mesh(trimesh.creation.box(BOX_SIZE))


@pytest.fixture(scope="module")
def fine_box():
    mesh = trimesh.creation.box(BOX_SIZE)
    for _ in range(4):
        mesh = mesh.subdivide()  # 3 072 triangles, the same surface
    return object_from_mesh(mesh)


def spool():
    """Two discs (radius 5 cm, 3 cm thick) on an axle (radius 2 cm): watertight, not convex."""
    profile = [
        [0.0, -0.05],
        [0.05, -0.05],
        [0.05, -0.02],
        [0.02, -0.02],
        [0.02, 0.02],
        [0.05, 0.02],
        [0.05, 0.05],
        [0.0, 0.05],
    ]
    return trimesh.creation.revolve(np.array(profile), sections=64)


def handle_on_panel(size=1.0):
    """The bench's handle: a bar 5 cm before a ``size`` x ``size`` panel, on two posts."""
    return handle_with_panel((size, size))


def box_area_in(lo, hi):
    """The area of the box mesh's surface inside ``[lo, hi]``, from the six rectangles."""
    total = 0.0
    for axis in range(3):
        others = [b for b in range(3) if b != axis]
        for side in (-1.0, 1.0):
            if lo[axis] <= side * HALF[axis] <= hi[axis]:
                sides = [min(hi[b], HALF[b]) - max(lo[b], -HALF[b]) for b in others]
                total += max(sides[0], 0.0) * max(sides[1], 0.0)
    return total


def surface_distance(model, points):
    """Unsigned distance (n,) of points (n, 3) to the model's triangles (fcl)."""
    dot = fcl.Sphere(1e-9)
    request = fcl.DistanceRequest()
    return np.array(
        [
            fcl.distance(
                fcl.CollisionObject(dot, fcl.Transform(p)),
                model.collision_object,
                request,
                fcl.DistanceResult(),
            )
            for p in points
        ]
    )


def boxes(limit):
    """Boxes ``(lo, hi)`` with corners in ``[-limit, limit]``."""
    return st.tuples(*[st.floats(-limit, limit, allow_nan=False) for _ in range(6)]).map(
        lambda c: (np.minimum(c[:3], c[3:]), np.maximum(c[:3], c[3:]))
    )


@settings(max_examples=60)
@given(boxes(0.16))
def test_a_box_region_of_a_box_holds_samples_of_its_surface_inside_only(box, lo_hi):
    lo, hi = lo_hi
    region = box.region(lo, hi)
    area = box_area_in(lo, hi)
    # clipped pieces under 1 µm² each are dropped (slivers where a face touches the box): a few
    # of them can add up to more than 1 µm², never to 100
    assert float(region.mesh.area) == pytest.approx(area, abs=1e-10)
    if area < 1e-10:  # none of the surface, or only such slivers
        assert len(region.points) <= 1
        return
    p = region.points
    assert np.all(p >= lo - 1e-12) and np.all(p <= hi + 1e-12)
    # on the box's surface, with the outward normal of the face they lie on
    scaled = np.abs(p) / HALF
    assert np.allclose(scaled.max(axis=1), 1.0, atol=1e-9)
    axis = np.argmax(scaled, axis=1)
    expected = np.zeros_like(p)
    expected[np.arange(len(p)), axis] = np.sign(p[np.arange(len(p)), axis])
    assert np.allclose(region.normals, expected)
    # about area / spacing**2 of them, the spacing the parent was asked for
    assert abs(len(p) - area / DEFAULT_SPACING**2) <= 1.0 + 1e-6 * len(p)
    assert region.requested_spacing == DEFAULT_SPACING
    assert region.spacing <= DEFAULT_SPACING + 1e-12
    # the clip keeps each face's winding: outward normals, centroids inside the box
    centres = region.face_centres
    assert np.all(centres >= lo - 1e-12) and np.all(centres <= hi + 1e-12)
    normals = np.asarray(region.mesh.face_normals)
    assert np.all(np.einsum("ij,ij->i", normals, centres) > 0)
    assert len(region.face_centres) == len(region.mesh.faces)


def test_a_region_of_a_huge_panel_is_sampled_at_the_requested_spacing():
    model = object_from_mesh(handle_on_panel(1.0))
    assert len(model.points) == MAX_POINTS and model.spacing > 0.005  # capped: 2 m² of panel
    lo, hi = np.array([-0.12, -0.15, -0.2]), np.array([0.05, 0.15, 0.2])
    region = model.region(lo, hi)
    assert region.spacing == pytest.approx(DEFAULT_SPACING, rel=1e-3)
    assert len(region.points) == pytest.approx(region.mesh.area / DEFAULT_SPACING**2, abs=1)

    def typical_gap(points):
        d, _ = cKDTree(points).query(points, k=2)
        return float(np.median(d[:, 1]))

    in_box = model.points[np.all((model.points >= lo) & (model.points <= hi), axis=1)]
    assert typical_gap(region.points) < 0.7 * typical_gap(in_box)
    # the region's own cap
    small = object_from_mesh(handle_on_panel(1.0), max_points=2_000).region(lo, hi)
    assert len(small.points) == 2_000 and small.spacing > DEFAULT_SPACING
    assert small.requested_spacing == DEFAULT_SPACING


def sides_agree(model, points, k=8):
    """Whether the faces of a point's ``k`` closest samples all put it on one side: where they
    do not (near an edge, two faces' samples almost equally close), which sample is closest
    decides, and so the sampling."""
    if len(model.points) < k:
        return np.zeros(len(points), dtype=bool)
    _, idx = model.sample_tree.query(points, k=k)
    side = np.einsum("ikj,ikj->ik", points[:, None, :] - model.points[idx], model.normals[idx])
    return np.all(side < 0, axis=1) | np.all(side >= 0, axis=1)


@settings(max_examples=20)
@given(boxes(0.07), st.integers(0, 2**32 - 1))
def test_inside_of_a_region_agrees_with_the_whole_object(lo_hi, seed):
    model = object_from_mesh(spool())  # watertight, not convex
    lo, hi = lo_hi
    hi = np.maximum(hi, lo + 0.02)  # room for points away from the surface
    region = model.region(lo, hi)
    points = np.random.default_rng(seed).uniform(lo, hi, size=(300, 3))
    away = surface_distance(model, points) > 2 * model.spacing
    clear = away & sides_agree(model, points) & sides_agree(region, points)
    assert np.array_equal(region.inside(points[clear]), model.inside(points[clear]))
    assert np.mean(region.inside(points[away]) == model.inside(points[away])) >= 0.95


def test_inside_of_a_region_answers_from_its_own_surface_where_it_can(box):
    region = box.region([-0.15, -0.1, -0.1], [0.0, 0.1, 0.1])
    # a parent that would answer "outside" everywhere: the region's own answers show
    blind = dataclasses.replace(region, parent=dataclasses.replace(box, solid=False))
    deep = np.array([[-0.07, 0.0, 0.0], [-0.05, 0.01, 0.02], [-0.13, 0.0, 0.0]])
    assert blind.inside(deep).tolist() == [True, True, False]
    # near the box's faces (and outside it) the parent answers
    assert not blind.inside(np.array([[-0.005, 0.0, 0.0], [0.05, 0.0, 0.0]])).any()
    assert region.inside(np.array([[-0.005, 0.0, 0.0], [0.05, 0.0, 0.0]])).all()


def test_a_region_carries_the_parent_solid_and_an_open_surface_has_no_inside(box):
    region = box.region([-0.05, -0.1, -0.05], [0.05, 0.1, 0.05])
    assert not region.mesh.is_watertight and region.solid
    assert region.inside(np.zeros((1, 3))).all()
    opened = trimesh.creation.box(BOX_SIZE)
    opened.update_faces(np.arange(len(opened.faces)) != 0)
    open_model = object_from_mesh(opened)
    assert not open_model.solid
    assert not open_model.region([-0.2] * 3, [0.2] * 3).inside(np.zeros((1, 3))).any()


def test_a_region_of_a_subdivided_box_matches_the_same_region_of_the_plain_box(box, fine_box):
    lo, hi = np.array([-0.2, -0.2, -0.05]), np.array([0.05, 0.2, 0.2])
    coarse, fine = box.region(lo, hi), fine_box.region(lo, hi)
    assert len(fine.mesh.faces) > 20 * len(coarse.mesh.faces)
    assert float(fine.mesh.area) == pytest.approx(float(coarse.mesh.area), rel=1e-9)
    assert len(fine.points) == pytest.approx(len(coarse.points), rel=0.1)
    # the same share on every face, the same centre
    for axis in range(3):
        for side in (-1.0, 1.0):
            n_coarse = np.sum(coarse.normals[:, axis] == side)
            n_fine = np.sum(fine.normals[:, axis] == side)
            assert n_fine == pytest.approx(n_coarse, rel=0.1, abs=30)
    assert np.allclose(fine.points.mean(axis=0), coarse.points.mean(axis=0), atol=0.003)


def test_an_empty_region_has_no_samples_and_the_parent_face_centres(box):
    outside = box.region([0.3, 0.3, 0.3], [0.5, 0.5, 0.5])
    interior = box.region([-0.02, -0.01, -0.02], [0.02, 0.01, 0.02])  # wholly in the solid
    for empty in (outside, interior):
        assert empty.points.shape == (0, 3) and empty.normals.shape == (0, 3)
        assert len(empty.mesh.faces) == 0 and float(empty.mesh.area) == 0.0
        assert np.array_equal(empty.face_centres, box.face_centres)
        assert np.array_equal(empty.extent, np.zeros(3))
        assert empty.region([-1.0] * 3, [1.0] * 3).points.shape == (0, 3)
    assert not outside.inside(np.array([[0.4, 0.4, 0.4]])).any()
    assert interior.inside(np.zeros((1, 3))).all()  # the parent's answer
    # the objective copes: nothing in the gripper, the closest face centre still known
    P = np.array([[0.4, 0.4, 0.4], [0.0, 0.0, 0.0]])
    Q = np.tile(APPROACH_X.as_quat(), (2, 1))
    demo = SE3.from_pos_quat(P[:1], Q[:1])
    for empty in (outside, interior):
        ev = evaluate(P, Q, empty, PR2, demo, GraspOptions())
        assert not ev.in_gripper.any() and np.all(np.isfinite(ev.psi))
    assert not collides(outside, PR2, SE3.from_pos_quat(P[0], Q[0]))
    assert collides(interior, PR2, SE3.from_pos_quat(P[1], Q[1]))  # buried in the solid


def test_a_region_is_deterministic_and_a_region_of_a_region_is_their_overlap(box):
    lo, hi = np.array([-0.15, -0.02, -0.1]), np.array([0.0, 0.1, 0.1])
    a, b = box.region(lo, hi), box.region(lo, hi)
    assert np.array_equal(a.points, b.points) and np.array_equal(a.normals, b.normals)
    inner_lo, inner_hi = np.array([-0.2, -0.2, 0.0]), np.array([-0.05, 0.2, 0.2])
    nested = a.region(inner_lo, inner_hi)
    direct = box.region(np.maximum(lo, inner_lo), np.minimum(hi, inner_hi))
    assert float(nested.mesh.area) == pytest.approx(float(direct.mesh.area), rel=1e-9)
    # unbounded axes leave the surface uncut: the whole box
    whole = box.region([-np.inf] * 3, [np.inf] * 3)
    assert float(whole.mesh.area) == pytest.approx(float(box.mesh.area), rel=1e-12)
    assert len(whole.points) == len(box.points)


def test_region_refuses_bad_boxes(box):
    with pytest.raises(ValueError, match="lo <= hi"):
        box.region([0.0, 0.0, 0.0], [0.1, -0.1, 0.1])
    with pytest.raises(ValueError, match="NaN"):
        box.region([np.nan, 0.0, 0.0], [0.1, 0.1, 0.1])
    with pytest.raises(ValueError, match="3 numbers"):
        box.region([0.0, 0.0], [0.1, 0.1, 0.1])
