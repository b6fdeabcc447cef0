"""Grasp adaption holds every part that fits, and its orientation term is exercised (§V-A).

Each object is built from primitives (boxes, cylinders, a revolved profile) whose geometry this
file knows analytically; the mesh handed to ``adapt_grasp`` is made from the same primitives.
Every adapted grasp is judged by an independent check: points sampled at most 1.5 mm apart
through the open gripper's three boxes (``GripperSpec.boxes()``), moved by the grasp and tested
against the primitives' own equations (not ``collides()``, not the result's flags). The
demonstrations are hand poses ``T_object_hand`` derived from a known feasible grasp ``x_ref``
(``T_object_tcp``): ``hand = x_ref · inv(tcp_in_flange)``, for the orientation tests then
turned about the hand's own axes and shifted by up to 8 cm.

Run with ``pytest -s`` to see each grasp's clearance and the smallest one seen.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from demo2robot.grasp import (
    GraspOptions,
    GripperSpec,
    adapt_grasp,
    collides,
    load_gripper,
    object_from_mesh,
    score_grasp,
)
from demo2robot.se3 import SE3

PR2 = load_gripper("pr2")
PANDA = load_gripper("panda")
GRIPPERS = {"pr2": PR2, "panda": PANDA}

#: TCP +z (approach) along the object's +x, closing (±y) along the object's y, x = -object z
APPROACH_X = Rotation.from_euler("y", 90, degrees=True)
#: TCP +z straight down (the object's -z), closing along the object's x (radially at angle 0)
FROM_ABOVE = Rotation.from_matrix([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])

#: distance between the gripper samples of the independent check, metres (at most 1.5 mm)
SAMPLE_STEP = 0.0015
#: how far a palm is placed before the part in every x_ref: 2 mm more than the project's
#: default clearance margin (1 cm), so that x_ref is feasible by the project's own constraint
PALM_GAP = 0.012
#: the part must reach at least this far into the closing region along the approach (about a
#: ninth of the fingers' length): held between the pads, not a fingertip brushing a corner
MIN_DEPTH = 0.005
#: agreement of ``clearance_m`` with the sampled estimate, metres
CLEARANCE_TOL = 0.002

#: every clearance reported, for the summary printed at the end of the module
CLEARANCES: list[tuple[str, float, float]] = []


# -- primitives: the objects' geometry, analytically -------------------------------------------


def _box_sdf(q: np.ndarray, half: np.ndarray) -> np.ndarray:
    e = np.abs(q) - half
    outside = np.linalg.norm(np.maximum(e, 0.0), axis=1)
    return outside + np.minimum(e.max(axis=1), 0.0)


@dataclass(frozen=True)
class Box:
    """An axis-aligned box: ``|p - centre|_i <= half_i``."""

    centre: tuple[float, float, float]
    half: tuple[float, float, float]

    def mesh(self) -> trimesh.Trimesh:
        m = trimesh.creation.box(2 * np.asarray(self.half))
        m.apply_translation(self.centre)
        return m

    def sdf(self, p: np.ndarray) -> np.ndarray:
        """Signed distance of points (n, 3): negative inside."""
        return _box_sdf(p - np.asarray(self.centre), np.asarray(self.half))


@dataclass(frozen=True)
class Cylinder:
    """A solid cylinder: radial distance from its axis <= radius, |axial| <= half_height."""

    centre: tuple[float, float, float]
    axis: int  # 0, 1, 2: along the object's x, y or z
    radius: float
    half_height: float

    def mesh(self) -> trimesh.Trimesh:
        # 64 sections: the facets lie within 0.05 mm of the true surface at r = 4.3 cm
        m = trimesh.creation.cylinder(self.radius, 2 * self.half_height, sections=64)
        if self.axis != 2:
            about = [0.0, 0.0, 0.0]
            about[1 - self.axis] = 1.0  # z onto x: about y; z onto y: about x
            m.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, about))
        m.apply_translation(self.centre)
        return m

    def sdf(self, p: np.ndarray) -> np.ndarray:
        d = p - np.asarray(self.centre)
        a = d[:, self.axis]
        r = np.linalg.norm(np.delete(d, self.axis, axis=1), axis=1)
        e = np.stack([r - self.radius, np.abs(a) - self.half_height], axis=1)
        outside = np.linalg.norm(np.maximum(e, 0.0), axis=1)
        return outside + np.minimum(e.max(axis=1), 0.0)


@dataclass(frozen=True)
class Revolved:
    """A solid of revolution about the object's z axis: the closed profile polygon, in
    ``(r, z)``, turned once around. The distance of a point to it is the distance of its
    ``(r, z)`` to the polygon, in the point's own meridian half-plane."""

    profile: tuple[tuple[float, float], ...]

    def mesh(self) -> trimesh.Trimesh:
        # 128 sections: the facets lie within 0.03 mm of the true surface at r = 8 cm
        return trimesh.creation.revolve(np.asarray(self.profile), sections=128)

    def sdf(self, p: np.ndarray) -> np.ndarray:
        r, z = np.hypot(p[:, 0], p[:, 1]), p[:, 2]
        a = np.asarray(self.profile)
        dist = np.full(len(p), np.inf)
        inside = np.zeros(len(p), dtype=bool)
        for (ra, za), (rb, zb) in zip(a, np.roll(a, -1, axis=0), strict=True):
            # the distance to this edge of the polygon
            dr, dz = rb - ra, zb - za
            t = np.clip(((r - ra) * dr + (z - za) * dz) / (dr * dr + dz * dz), 0.0, 1.0)
            dist = np.minimum(dist, np.hypot(r - ra - t * dr, z - za - t * dz))
            # inside by the even-odd rule: crossings of a ray from (r, z) towards +r
            if za != zb:
                crosses = ((za > z) != (zb > z)) & (r < ra + (z - za) * dr / dz)
                inside ^= crosses
        return np.where(inside, -dist, dist)


Primitive = Box | Cylinder | Revolved


@dataclass(frozen=True)
class Scene:
    """An object: its primitives, which of them is the part to be held, and ``x_ref``."""

    name: str
    primitives: tuple[Primitive, ...]
    part: tuple[int, ...]  # indices into primitives
    x_ref: SE3

    def mesh(self) -> trimesh.Trimesh:
        return trimesh.util.concatenate([p.mesh() for p in self.primitives])

    def sdf(self, points: np.ndarray, only: tuple[int, ...] | None = None) -> np.ndarray:
        """The smallest signed distance over the primitives (all, or those in ``only``)."""
        chosen = range(len(self.primitives)) if only is None else only
        return np.min([self.primitives[i].sdf(points) for i in chosen], axis=0)


# -- the independent check -------------------------------------------------------------------


def _grid(half: np.ndarray, step: float) -> np.ndarray:
    """Points through a box centred at 0 (its surface included), at most ``step`` apart."""
    axes = [np.linspace(-h, h, int(np.ceil(2 * h / step)) + 1) for h in half]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


_GRIPPER_SAMPLES: dict[str, np.ndarray] = {}


def gripper_samples(gripper: GripperSpec) -> np.ndarray:
    """Points through the open gripper's three boxes, TCP frame, at most 1.5 mm apart."""
    if gripper.name not in _GRIPPER_SAMPLES:
        centres, halves = gripper.boxes()
        _GRIPPER_SAMPLES[gripper.name] = np.concatenate(
            [c + _grid(h, SAMPLE_STEP) for c, h in zip(centres, halves, strict=True)]
        )
    return _GRIPPER_SAMPLES[gripper.name]


def closing_region_samples(gripper: GripperSpec) -> np.ndarray:
    """Points of the fingers' slab (``|x| <= finger_width/2``, ``|z| <= finger_length/2``),
    across both fingers and 1 cm beyond them along y, TCP frame, 1 mm apart."""
    reach = gripper.max_opening / 2 + gripper.finger_thickness + 0.01
    half = np.array([gripper.finger_width / 2, reach, gripper.finger_length / 2])
    return _grid(half, 0.001)


def to_object(grasp: SE3, points: np.ndarray) -> np.ndarray:
    return points @ grasp.rotation[0].T + grasp.translation[0]


@dataclass(frozen=True)
class Check:
    """What the independent check found at one grasp.

    ``clearance``: the smallest signed distance of a gripper sample to the object (negative:
    the gripper is that deep inside it). ``inner`` / ``outer``: the part's extent along the
    TCP's y within the fingers' slab; ``depth``: its extent along the approach there.
    """

    clearance: float
    enclosed: bool
    inner: float
    outer: float
    depth: float

    @property
    def collision_free(self) -> bool:
        return self.clearance > 0.0

    def __str__(self) -> str:
        return (
            f"clearance {self.clearance * 1000:.2f} mm, part in y [{self.inner * 1000:.1f}, "
            f"{self.outer * 1000:.1f}] mm, depth {self.depth * 1000:.1f} mm"
        )


def check(scene: Scene, gripper: GripperSpec, grasp: SE3) -> Check:
    """The independent check of a grasp: collision by the gripper's samples against the
    primitives, and whether the part lies between the fingers.

    "Encloses": within the fingers' slab (the closing region extended along y across both
    fingers and beyond), some points of the part exist, all of them lie strictly between the
    fingers (``|y| < max_opening / 2``), and they reach at least ``MIN_DEPTH`` along the
    approach. With the fingers collision free, the two fingers are then on opposite sides of
    the part's cross-section.
    """
    clearance = float(scene.sdf(to_object(grasp, gripper_samples(gripper))).min())
    local = closing_region_samples(gripper)
    inside = scene.sdf(to_object(grasp, local), only=scene.part) <= 0.0
    half_open = gripper.max_opening / 2
    if not inside.any():
        return Check(clearance, False, np.nan, np.nan, 0.0)
    y, z = local[inside, 1], local[inside, 2]
    depth = float(z.max() - z.min())
    enclosed = bool(np.all(np.abs(y) < half_open) and depth >= MIN_DEPTH)
    return Check(clearance, enclosed, float(y.min()), float(y.max()), depth)


# -- objects -------------------------------------------------------------------------------------


def tcp(position, rotation: Rotation) -> SE3:
    return SE3.from_pos_quat(position, rotation.as_quat())


def box_scene(gripper: GripperSpec, width: float) -> Scene:
    """A box like a cereal box held across its thickness: ``width`` along the closing axis
    (object y), 15 cm deep along the approach (deeper than the fingers and the palm's gap, so
    that the palm, not the far side, limits how far the gripper goes in) and 20 cm tall
    (taller than the fingers are wide; x_ref holds it at mid-height). x_ref: centred, the
    palm ``PALM_GAP`` before the near face."""
    depth, height = 0.15, 0.20
    face = -depth / 2
    x = face + gripper.finger_length / 2 - PALM_GAP
    return Scene(
        f"box{width * 100:g}cm",
        (Box((0.0, 0.0, 0.0), (depth / 2, width / 2, height / 2)),),
        (0,),
        tcp([x, 0.0, 0.0], APPROACH_X),
    )


def cylinder_scene(gripper: GripperSpec, diameter: float) -> Scene:
    """A can standing upright (axis along the object's z), 12 cm tall, grasped from the side
    across its diameter: approach along the object's x, perpendicular to the axis, closing along
    y. x_ref: centred on the axis, at mid-height, the palm ``PALM_GAP`` before the can's near
    side (for a thin rod the TCP on the axis, whichever is less deep)."""
    r = diameter / 2
    x = min(0.0, -r + gripper.finger_length / 2 - PALM_GAP)
    return Scene(
        f"cylinder{diameter * 100:g}cm",
        (Cylinder((0.0, 0.0, 0.0), 2, r, 0.06),),
        (0,),
        tcp([x, 0.0, 0.0], APPROACH_X),
    )


#: the cereal box of tests/test_grasp.py: 20 cm deep, 6 cm thick, 25 cm tall
CEREAL = Scene(
    "box",
    (Box((0.0, 0.0, 0.0), (0.10, 0.03, 0.125)),),
    (0,),
    # centred, at mid-height, the palm 1.2 cm before the face at x = -0.10
    tcp([-0.10 + PR2.finger_length / 2 - PALM_GAP, 0.0, 0.0], APPROACH_X),
)

#: a vertical bar (radius 1 cm, 20 cm long) 5 cm before a door panel whose face is x = 0, on
#: two posts (as tests/test_grasp.py's handle_with_panel)
HANDLE = Scene(
    "handle",
    (
        Box((0.01, 0.0, 0.0), (0.01, 0.20, 0.30)),  # the panel
        Cylinder((-0.05, 0.0, 0.0), 2, 0.01, 0.10),  # the bar
        Box((-0.025, 0.0, -0.09), (0.025, 0.0075, 0.0075)),  # the posts
        Box((-0.025, 0.0, 0.09), (0.025, 0.0075, 0.0075)),
    ),
    (1,),
    # the TCP on the bar's axis at mid-height: the palm 1.25 cm before the bar, the fingertips
    # 2.75 cm before the panel, the posts about 8 cm above and below
    tcp([-0.05, 0.0, 0.0], APPROACH_X),
)


def bowl_profile(
    radius: float = 0.08, wall: float = 0.005, bottom_r: float = 0.06, rim: float = 0.03
) -> tuple[tuple[float, float], ...]:
    """The bowl's profile in (r, z): a bottom (z from -4 cm, ``wall`` thick) out to
    ``bottom_r``, a wall sloping out to ``radius`` at z = 0, an upright rim up to z = ``rim``,
    everywhere ``wall`` thick (measured normal to the wall)."""
    z0 = -0.04
    outer = [(0.0, z0), (bottom_r, z0), (radius, 0.0), (radius, rim)]
    # the inner side of the sloping wall: its outer line moved ``wall`` along its inward normal
    d = np.array([radius - bottom_r, -z0])
    n = np.array([-d[1], d[0]]) / np.linalg.norm(d)
    a = np.array([bottom_r, z0]) + wall * n
    slope = d[1] / d[0]
    inner_rim_z = a[1] + slope * (radius - wall - a[0])
    inner_bottom_r = a[0] + (z0 + wall - a[1]) / slope
    inner = [
        (radius - wall, rim),
        (radius - wall, float(inner_rim_z)),
        (float(inner_bottom_r), z0 + wall),
        (0.0, z0 + wall),
    ]
    return tuple((float(r), float(z)) for r, z in outer + inner)


#: a bowl 16 cm across, 5 mm wall, an upright rim 3 cm tall from z = 0 to 0.03
BOWL = Scene(
    "bowl",
    (Revolved(bowl_profile()),),
    (0,),
    # straddling the rim from above at angle 0, closing radially across the wall (r 7.5-8 cm),
    # the palm 1.25 cm above the rim's top, the fingertips 2.5 mm below z = 0
    tcp([0.0775, 0.0, 0.03 + PALM_GAP + 0.0005 - PR2.finger_length / 2], FROM_ABOVE),
)


_MODELS: dict[str, object] = {}


def model_of(scene: Scene):
    if scene.name not in _MODELS:
        _MODELS[scene.name] = object_from_mesh(scene.mesh())
    return _MODELS[scene.name]


# -- demonstrations --------------------------------------------------------------------------------


def hand_poses(
    x_ref: SE3,
    gripper: GripperSpec,
    turn: Rotation | None = None,
    offset=(0.0, 0.0, 0.0),
    n: int = 40,
    seed: int = 0,
    noise_m: float = 0.003,
    noise_deg: float = 2.0,
) -> SE3:
    """``T_object_hand`` of ``n`` demonstrated frames: ``x_ref · inv(tcp_in_flange) · turn``
    (``turn`` about the hand's own axes), shifted by ``offset`` (object frame), with noise."""
    assert gripper.tcp_in_flange is not None
    hand = x_ref @ gripper.tcp_in_flange.inv()
    if turn is not None:
        hand = hand @ SE3(turn.as_matrix(), np.zeros(3))
    rng = np.random.default_rng(seed)
    p = hand.translation[0] + np.asarray(offset) + rng.normal(scale=noise_m, size=(n, 3))
    jitter = Rotation.from_rotvec(rng.normal(scale=np.deg2rad(noise_deg), size=(n, 3)))
    r = Rotation.from_matrix(hand.rotation[0]) * jitter
    return SE3.from_pos_quat(p, r.as_quat())


def angle_between(a: SE3, b: SE3) -> float:
    return float(np.rad2deg((a.inv() @ b).rotation_angle()[0]))


def record_clearance(label: str, result, found: Check) -> None:
    """Keep the reported clearance for the summary at the end of the module."""
    CLEARANCES.append((label, float(result.clearance_m), found.clearance))


@pytest.fixture(scope="module", autouse=True)
def smallest_clearance():
    yield
    if CLEARANCES:
        label, reported, independent = min(CLEARANCES, key=lambda c: c[1])
        print(
            f"\nsmallest clearance_m seen: {reported * 1000:.2f} mm ({label}; independent "
            f"estimate {independent * 1000:.2f} mm) over {len(CLEARANCES)} adapted grasps"
        )


def report(label: str, result, found: Check, extra: str = "") -> None:
    reported = getattr(result, "clearance_m", None)
    told = "missing" if reported is None else f"{reported * 1000:.2f} mm"
    print(f"\n{label}: clearance_m {told}; independent: {found}{extra}")


def assert_holds(found: Check, label: str) -> None:
    """The independent check: collision free, the part between the fingers."""
    assert found.collision_free, f"{label}: the gripper collides ({found})"
    assert found.enclosed, f"{label}: the part is not between the fingers ({found})"


def assert_clearance_reported(result, found: Check, label: str) -> None:
    """``clearance_m`` is reported, not negative, and agrees with the sampled estimate."""
    assert result.clearance_m >= 0.0
    assert result.record()["clearance_m"] == result.clearance_m
    assert abs(result.clearance_m - found.clearance) <= CLEARANCE_TOL, (
        f"{label}: clearance_m {result.clearance_m * 1000:.2f} mm, independently "
        f"{found.clearance * 1000:.2f} mm"
    )
    record_clearance(label, result, found)


# -- 1. an object that fits is graspable ---------------------------------------------------------


def fit_cases():
    """(gripper, shape, width, fits): widths from 2 cm up to max_opening - 2 x 5 mm (held where
    the demonstrations hold it), and one wider than max_opening - 1 cm but narrower than
    max_opening (taken, as a centred collision-free pose exists)."""
    widths = {"pr2": (0.02, 0.04, 0.06, 0.08, 0.086), "panda": (0.02, 0.04, 0.06, 0.07, 0.076)}
    for name, ws in widths.items():
        limit = GRIPPERS[name].max_opening - 2 * 0.005
        for shape in ("box", "cylinder"):
            for w in ws:
                fits = w <= limit + 1e-9
                yield pytest.param(
                    name,
                    shape,
                    w,
                    fits,
                    id=f"{name}-{shape}-{w * 100:g}cm{'' if fits else '-wide'}",
                )


def test_the_sizes_span_the_issue_s_ranges():
    for name, gripper in GRIPPERS.items():
        ws = sorted(c.values[2] for c in fit_cases() if c.values[0] == name)
        assert ws[0] == 0.02
        assert max(w for w in ws if w <= gripper.max_opening - 0.01 + 1e-9) == pytest.approx(
            gripper.max_opening - 0.01
        )
        assert gripper.max_opening - 0.01 < ws[-1] < gripper.max_opening


@pytest.mark.parametrize(("gripper_name", "shape", "width", "fits"), list(fit_cases()))
def test_a_part_that_fits_is_grasped_where_the_demonstrations_hold_it(
    gripper_name, shape, width, fits
):
    gripper = GRIPPERS[gripper_name]
    scene = (box_scene if shape == "box" else cylinder_scene)(gripper, width)
    label = f"{gripper_name} {scene.name}"
    assert check(scene, gripper, scene.x_ref).enclosed  # x_ref itself is a good grasp
    assert check(scene, gripper, scene.x_ref).collision_free
    demo = hand_poses(scene.x_ref, gripper, seed=int(width * 1000))
    result = adapt_grasp(demo, object_from_mesh(scene.mesh()), gripper, GraspOptions())
    found = check(scene, gripper, result.grasp)
    moved = np.linalg.norm(result.grasp.translation[0] - scene.x_ref.translation[0])
    turned = angle_between(result.grasp, scene.x_ref)
    report(label, result, found, f"; {moved * 1000:.1f} mm and {turned:.1f} deg from x_ref")
    assert_holds(found, label)
    assert result.collision_free and result.object_in_gripper
    if fits:  # held where the demonstrations hold it: near x_ref, not elsewhere on the part
        assert moved < 0.02, f"{label}: {moved * 100:.1f} cm from x_ref"
        assert turned < 15.0, f"{label}: turned {turned:.1f} deg from x_ref"
    assert_clearance_reported(result, found, label)


# -- 2. the orientation part of psi is exercised ---------------------------------------------------


def test_the_defaults_are_the_paper_s():
    opt = GraspOptions()
    assert (opt.w, opt.beta, opt.R) == (0.5, 10.0, 15.0)
    assert (opt.grid_step, opt.starts) == (0.02, 4)
    assert (opt.position_bound, opt.quaternion_bound) == (0.03, 0.5)


#: (hand axis, angle in degrees, offset in metres): 0, 20 and 45 degrees about each of the
#: hand's axes (0 degrees is one rotation for all three), 90 about the approach (z); each
#: shifted by up to 8 cm, in a seeded direction that differs per case and object
TURNS = [
    ("x", 0, 0.08),
    ("x", 20, 0.03),
    ("x", 45, 0.06),
    ("y", 20, 0.07),
    ("y", 45, 0.02),
    ("z", 20, 0.05),
    ("z", 45, 0.08),
    ("z", 90, 0.04),
]
SCENES = {"box": CEREAL, "handle": HANDLE, "bowl": BOWL}


def offset_of(scene_name: str, case: int, magnitude: float) -> np.ndarray:
    rng = np.random.default_rng(1000 * list(SCENES).index(scene_name) + case)
    d = rng.normal(size=3)
    return magnitude * d / np.linalg.norm(d)


def turn_cases():
    for name in SCENES:
        for i, (axis, deg, off) in enumerate(TURNS):
            turn = "rot0" if deg == 0 else f"rot{axis}{deg}"
            yield pytest.param(name, i, id=f"{name}-{turn}-off{off * 100:g}cm")


@pytest.mark.parametrize(("scene_name", "case"), list(turn_cases()))
def test_turned_and_shifted_demonstrations_give_a_grasp_no_worse_than_x_ref(scene_name, case):
    scene = SCENES[scene_name]
    axis, deg, magnitude = TURNS[case]
    turn = Rotation.from_euler(axis, deg, degrees=True)
    offset = offset_of(scene_name, case, magnitude)
    demo = hand_poses(scene.x_ref, PR2, turn, offset, seed=case)
    model = model_of(scene)
    opt = GraspOptions()
    psi_ref = score_grasp(scene.x_ref, demo, model, PR2, opt).psi
    label = f"{scene_name} rot{axis}{deg} off{magnitude * 100:g}cm"
    result = adapt_grasp(demo, model, PR2, opt)
    found = check(scene, PR2, result.grasp)
    psi = score_grasp(result.grasp, demo, model, PR2, opt).psi
    report(label, result, found, f"; psi {psi:.4f}, psi(x_ref) {psi_ref:.4f}, x{psi / psi_ref:.3f}")
    assert_holds(found, label)
    assert psi <= psi_ref * 1.01, f"{label}: psi {psi:.4f} > 1.01 psi(x_ref) = {psi_ref:.4f}"
    assert_clearance_reported(result, found, label)


# -- 3. the independent check can fail ----------------------------------------------------------


def shifted(grasp: SE3, along_tcp) -> SE3:
    """``grasp`` moved by ``along_tcp`` (metres, in its own TCP frame)."""
    return grasp @ SE3(np.eye(3), np.asarray(along_tcp, dtype=np.float64))


GOOD = {
    "box": (CEREAL, PR2),
    "handle": (HANDLE, PR2),
    "bowl": (BOWL, PR2),
    "pr2-box8cm": (box_scene(PR2, 0.08), PR2),
    "pr2-cylinder8cm": (cylinder_scene(PR2, 0.08), PR2),
    "pr2-box8.6cm": (box_scene(PR2, 0.086), PR2),
    "panda-box7cm": (box_scene(PANDA, 0.07), PANDA),
    "panda-cylinder7.6cm": (cylinder_scene(PANDA, 0.076), PANDA),
}


@pytest.mark.parametrize("name", list(GOOD))
def test_the_mesh_is_the_primitives_the_check_knows(name):
    scene, _ = GOOD[name]
    mesh = scene.mesh()
    assert mesh.is_watertight or len(scene.primitives) > 1
    each = np.array([p.sdf(np.asarray(mesh.vertices)) for p in scene.primitives])
    assert np.abs(each).min(axis=0).max() < 1e-9  # every vertex on a primitive's surface
    samples = object_from_mesh(mesh).points  # the facets stay within 0.1 mm of it
    each = np.array([p.sdf(samples) for p in scene.primitives])
    assert np.abs(each).min(axis=0).max() < 1e-4


@pytest.mark.parametrize("name", list(GOOD))
def test_x_ref_passes_the_independent_check_and_collides_agrees(name):
    scene, gripper = GOOD[name]
    found = check(scene, gripper, scene.x_ref)
    print(f"\n{name} x_ref: {found}")
    assert found.collision_free and found.enclosed
    model = object_from_mesh(scene.mesh())
    assert not collides(model, gripper, scene.x_ref)
    # and by the project's objective, x_ref holds the part: psi(x_ref) is a grasp's psi
    demo = hand_poses(scene.x_ref, gripper)
    assert score_grasp(scene.x_ref, demo, model, gripper).object_in_gripper


#: grasps known to collide: (object, TCP-frame shift of x_ref, what then collides)
BAD = {
    # the snug 8 cm box (5 mm play each side): 2 cm along the closing axis puts a finger in it
    "pr2-box8cm-closing2cm": ("pr2-box8cm", (0.0, 0.02, 0.0)),
    # 2 mm play each side: 3 mm along the closing axis is 1 mm into the box
    "pr2-box8.6cm-closing3mm": ("pr2-box8.6cm", (0.0, 0.003, 0.0)),
    "panda-cylinder7.6cm-closing3mm": ("panda-cylinder7.6cm", (0.0, -0.003, 0.0)),
    # pushed 3 cm into the box along the approach: the palm (1.2 cm before it) goes in
    "box-pushed3cm": ("box", (0.0, 0.0, 0.03)),
    # pushed in by the flange offset (8.25 cm, from the hand to the TCP): the palm is inside
    "box-pushed8.25cm": ("box", (0.0, 0.0, 0.0825)),
    # 4 cm towards the panel: the fingertips (2.75 cm before it) go in
    "handle-pushed4cm": ("handle", (0.0, 0.0, 0.04)),
    # 2 cm lower: the palm (1.25 cm above the rim) sits on it
    "bowl-lowered2cm": ("bowl", (0.0, 0.0, 0.02)),
    # 4.75 cm outwards: the 5 mm wall runs through the inner finger (12 mm thick)
    "bowl-wall-in-finger": ("bowl", (0.0, 0.0475, 0.0)),
}


@pytest.mark.parametrize("name", list(BAD))
def test_the_independent_check_finds_a_known_collision(name):
    good, along = BAD[name]
    scene, gripper = GOOD[good]
    grasp = shifted(scene.x_ref, along)
    found = check(scene, gripper, grasp)
    print(f"\n{name}: {found}")
    assert not found.collision_free, found
    assert collides(object_from_mesh(scene.mesh()), gripper, grasp)  # and fcl agrees
