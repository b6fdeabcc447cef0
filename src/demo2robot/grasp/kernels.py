"""Compiled kernels of grasp adaption's objective (:func:`demo2robot.grasp.quality.evaluate`):
the terms of a batch of gripper poses against an object's surface samples, one pose at a time,
in loops over scalars compiled with numba.

Compiled ahead of time (:data:`demo2robot.compiled.GRASP`) or, where that cannot be built, just
in time and cached next to this file (numba's ``cache=True``). :func:`pose_terms` lets go of the
interpreter lock, so that the caller runs parts of a batch on threads side by side.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _ramp(u, width):
    """1 inside (``u > 0``), 0 outside; with ``width > 0`` a linear ramp of that width."""
    if width <= 0.0:
        return 1.0 if u > 0.0 else 0.0
    return min(max(u / width + 0.5, 0.0), 1.0)


@njit(cache=True)
def _one_pose(
    k, out, points, normals, starts, origin, cell, dims, R, t, centres, halves, params, box
):
    """The terms of :func:`demo2robot.grasp.quality._pose_terms` for pose ``k``, into
    ``out[k]``; ``params`` as that takes them, ``box`` the rows of :func:`_gripper_box`."""
    half_open, half_length, half_width, plane_tol = params[0], params[1], params[2], params[3]
    margin_outer, margin_inner, cap, soft = params[4], params[5], params[6], params[7]
    band = params[8]
    box_lo, box_hi, grown_c, grown_h = box[0], box[1], box[2], box[3]
    outer_y = half_open + 2.0 * halves[0, 1]
    sy = 0.0
    sz = 0.0
    sw = 0.0
    outer = cap - margin_outer
    inner = cap - margin_outer
    room = cap
    y_lo = np.inf
    y_hi = -np.inf
    face_lo = -1.0
    face_hi = -1.0
    anchor_lo = np.inf
    anchor_hi = -np.inf
    depth = 0.0
    # the cells that the grown box's bounding box, in the object frame, overlaps
    lo_i = np.empty(3, dtype=np.int64)
    hi_i = np.empty(3, dtype=np.int64)
    for a in range(3):
        c = t[k, a] + R[k, a, 0] * grown_c[0] + R[k, a, 1] * grown_c[1]
        c += R[k, a, 2] * grown_c[2]
        h = abs(R[k, a, 0]) * grown_h[0] + abs(R[k, a, 1]) * grown_h[1]
        h += abs(R[k, a, 2]) * grown_h[2]
        lo_i[a] = max(int((c - h - origin[a]) // cell), 0)
        hi_i[a] = min(int((c + h - origin[a]) // cell) + 1, dims[a])
    for a in range(lo_i[0], hi_i[0]):
        for b in range(lo_i[1], hi_i[1]):
            if lo_i[2] >= hi_i[2]:
                continue
            base = (a * dims[1] + b) * dims[2]
            for i in range(starts[base + lo_i[2]], starts[base + hi_i[2]]):
                d0 = points[i, 0] - t[k, 0]
                d1 = points[i, 1] - t[k, 1]
                d2 = points[i, 2] - t[k, 2]
                # q = R' (p - t)
                x = R[k, 0, 0] * d0 + R[k, 1, 0] * d1 + R[k, 2, 0] * d2
                if x < box_lo[0] or x > box_hi[0]:
                    continue
                y = R[k, 0, 1] * d0 + R[k, 1, 1] * d1 + R[k, 2, 1] * d2
                if y < box_lo[1] or y > box_hi[1]:
                    continue
                z = R[k, 0, 2] * d0 + R[k, 1, 2] * d1 + R[k, 2, 2] * d2
                if z < box_lo[2] or z > box_hi[2]:
                    continue
                if abs(y) < half_open and abs(z) <= half_length and abs(x) <= plane_tol:
                    depth = max(depth, half_length - z)
                wi = _ramp(half_open - abs(y), soft)
                if wi > 0.0:
                    wi *= _ramp(half_length - abs(z), soft) * _ramp(plane_tol - abs(x), soft)
                    sw += wi
                    sy += wi * y
                    sz += wi * z
                if abs(x) <= half_width and abs(z) <= half_length and abs(y) < outer_y:
                    # the surface a closing finger meets first, and how squarely it faces the
                    # finger, in one pass: the best of the samples within ``band`` below an
                    # anchor that moves up to a sample more than ``band`` above it (so within
                    # two bands of the part's extreme, the extreme itself always among them)
                    ny = R[k, 0, 1] * normals[i, 0] + R[k, 1, 1] * normals[i, 1]
                    ny += R[k, 2, 1] * normals[i, 2]
                    if y > anchor_hi + band:
                        anchor_hi, face_hi = y, ny
                    elif y >= anchor_hi - band:
                        face_hi = max(face_hi, ny)
                    if y < anchor_lo - band:
                        anchor_lo, face_lo = y, -ny
                    elif y <= anchor_lo + band:
                        face_lo = max(face_lo, -ny)
                    y_lo = min(y_lo, y)
                    y_hi = max(y_hi, y)
                for g in range(centres.shape[0]):
                    ex = abs(x - centres[g, 0]) - halves[g, 0] - margin_outer
                    dy = y - centres[g, 1]
                    ey = abs(dy) - halves[g, 1]
                    ez = abs(z - centres[g, 2]) - halves[g, 2] - margin_outer
                    if g < 2 and dy * centres[g, 1] < 0.0:  # a finger, from its inner side
                        inner = min(inner, max(max(ex, ez), ey - margin_inner))
                        if ex < 0.0 and ez < 0.0:
                            room = min(room, ey)
                    else:
                        outer = min(outer, max(max(ex, ez), ey - margin_outer))
    out[k, 0] = sw
    out[k, 1] = sy / sw if sw > 0.0 else 0.0
    out[k, 2] = sz / sw if sw > 0.0 else 0.0
    out[k, 3] = outer
    out[k, 4] = inner
    out[k, 5] = room
    out[k, 6] = y_lo
    out[k, 7] = y_hi
    out[k, 8] = depth
    out[k, 9] = min(face_lo, face_hi)


@njit(cache=True)
def _gripper_box(centres, halves, cap):
    """The open gripper's bounding box in the TCP frame grown by ``cap``, as rows: its lower
    and upper corner, its centre and its half extents (4, 3)."""
    box = np.empty((4, 3))
    for a in range(3):
        box[0, a] = np.min(centres[:, a] - halves[:, a]) - cap
        box[1, a] = np.max(centres[:, a] + halves[:, a]) + cap
        box[2, a] = 0.5 * (box[0, a] + box[1, a])
        box[3, a] = 0.5 * (box[1, a] - box[0, a])
    return box


@njit(cache=True, nogil=True)
def pose_terms(
    points, normals, starts, origin, cell, dims, R, t, centres, halves, params, out, lo, hi
) -> None:
    """The terms of :func:`demo2robot.grasp.quality._pose_terms` of poses ``lo .. hi - 1`` into
    those rows of ``out`` (m, 10)."""
    box = _gripper_box(centres, halves, params[6])
    for k in range(lo, hi):
        _one_pose(
            k, out, points, normals, starts, origin, cell, dims, R, t, centres, halves, params, box
        )
