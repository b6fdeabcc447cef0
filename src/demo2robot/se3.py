"""Vectorised SE(3) algebra on batches of rigid transforms.

Conventions (see ``DESIGN.md``):

* quaternions are ``(qx, qy, qz, qw)``; ``(n, 7)`` pose arrays are ``x y z qx qy qz qw``;
* ``a @ b`` composes transforms (``b`` expressed in ``a``'s frame), so that
  ``T_world_tcp = T_world_object @ T_object_tcp``;
* tangent vectors are ordered **(rho, phi)**: translation part first, rotation part second,
  ``xi = (rho_x, rho_y, rho_z, phi_x, phi_y, phi_z)``; ``Exp(xi) = (V(phi) rho, Exp_SO3(phi))``;
* perturbations are applied on the right, ``X @ SE3.exp(delta)``; :func:`right_jacobian_inv`
  is the matching inverse right Jacobian, ``Log(Exp(xi) Exp(d)) ~= xi + Jr^-1(xi) d``.

Everything is written out in numpy, the conversions between quaternions and rotation matrices
too (no scipy: importing ``scipy.spatial`` would cost a command a quarter of a second before it
starts; the tests hold these to :class:`scipy.spatial.transform.Rotation`). The correction
solver's hot loop runs compiled per-edge versions of the same formulas
(:mod:`demo2robot.correct.kernels`), which the tests hold to this module.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

#: Below this rotation angle (rad) the closed forms are replaced by their Taylor series, and
#: the inverse Jacobian by its Bernoulli series.
SERIES_ANGLE = 0.3


def hat(v: ArrayLike) -> FloatArray:
    """Skew-symmetric matrices of 3-vectors.

    Parameters
    ----------
    v : array-like, shape (..., 3)

    Returns
    -------
    ndarray, shape (..., 3, 3)
        ``hat(a) @ b == cross(a, b)``.
    """
    v = np.asarray(v, dtype=np.float64)
    out = np.zeros((*v.shape[:-1], 3, 3))
    out[..., 0, 1] = -v[..., 2]
    out[..., 0, 2] = v[..., 1]
    out[..., 1, 0] = v[..., 2]
    out[..., 1, 2] = -v[..., 0]
    out[..., 2, 0] = -v[..., 1]
    out[..., 2, 1] = v[..., 0]
    return out


def _angle_coefficients(phi: FloatArray) -> tuple[FloatArray, ...]:
    """Coefficients of the SO(3)/SE(3) series, accurate at every angle.

    Returns ``theta, a, b, c, d, e`` of shape ``(...)`` with

    * ``a = (1 - cos t) / t**2``
    * ``b = (t - sin t) / t**3``
    * ``c = 1/t**2 - (1 + cos t) / (2 t sin t)``   (inverse Jacobian coefficient)
    * ``d = (t**2 + 2 cos t - 2) / (2 t**4)``
    * ``e = (2 t - 3 sin t + t cos t) / (2 t**5)``

    Below ``SERIES_ANGLE`` they are summed as their Taylor series up to the 8th power
    (truncation below 1e-14 relative); above it the closed forms, whose cancellation grows as
    the angle shrinks, keep at least 12 digits.
    """
    theta = np.linalg.norm(phi, axis=-1)
    small = theta < SERIES_ANGLE
    z = theta * theta
    if small.all():  # the common case of small errors and steps: the series alone
        return tuple(
            [
                theta,
                *(_series(z, k) for k in (A_SERIES, B_SERIES, C_SERIES, D_SERIES, E_SERIES)),
            ]
        )
    t = np.where(small, 1.0, theta)
    t2 = t * t
    s, co = np.sin(t), np.cos(t)
    a = (1.0 - co) / t2
    b = (t - s) / (t2 * t)
    c = _log_coefficient(theta)
    d = (t2 + 2.0 * co - 2.0) / (2.0 * t2 * t2)
    e = (2.0 * t - 3.0 * s + t * co) / (2.0 * t2 * t2 * t)
    if small.any():
        a = np.where(small, _series(z, A_SERIES), a)
        b = np.where(small, _series(z, B_SERIES), b)
        d = np.where(small, _series(z, D_SERIES), d)
        e = np.where(small, _series(z, E_SERIES), e)
    return theta, a, b, c, d, e


#: Taylor coefficients in z = t^2 of the functions ``a .. e`` of :func:`_angle_coefficients`
#: (also summed by the compiled kernels, :func:`demo2robot.correct.kernels.coefficients`)
A_SERIES = (1.0 / 2.0, -1.0 / 24.0, 1.0 / 720.0, -1.0 / 40320.0, 1.0 / 3628800.0)
B_SERIES = (1.0 / 6.0, -1.0 / 120.0, 1.0 / 5040.0, -1.0 / 362880.0, 1.0 / 39916800.0)
C_SERIES = (1.0 / 12.0, 1.0 / 720.0, 1.0 / 30240.0, 1.0 / 1209600.0, 1.0 / 47900160.0)
D_SERIES = (1.0 / 24.0, -1.0 / 720.0, 1.0 / 40320.0, -1.0 / 3628800.0, 1.0 / 479001600.0)
E_SERIES = (1.0 / 120.0, -1.0 / 2520.0, 1.0 / 120960.0, -1.0 / 9979200.0, 1.0 / 1245404160.0)


def _series(z: FloatArray, coefficients: tuple[float, ...]) -> FloatArray:
    """``sum_k coefficients[k] z^k`` by Horner's rule."""
    out = np.full_like(z, coefficients[-1])
    for k in coefficients[-2::-1]:
        out = k + z * out
    return out


def _log_coefficient(theta: FloatArray) -> FloatArray:
    """``1/t^2 - (1 + cos t) / (2 t sin t)``, the coefficient of ``hat^2`` in ``V^-1``."""
    small = theta < SERIES_ANGLE
    if small.all():
        return _series(theta * theta, C_SERIES)
    t = np.where(small, 1.0, theta)
    c = 1.0 / (t * t) - (1.0 + np.cos(t)) / (2.0 * t * np.sin(t))
    return np.where(small, _series(theta * theta, C_SERIES), c)


def cross3(p: FloatArray, q: FloatArray) -> FloatArray:
    """Cross products of vectors stored as component rows, (3, m) each.

    Contiguous component rows make this several times faster than ``np.cross`` on (m, 3)
    arrays.
    """
    return np.stack(
        [p[1] * q[2] - p[2] * q[1], p[2] * q[0] - p[0] * q[2], p[0] * q[1] - p[1] * q[0]]
    )


def so3_right_jacobian(phi: ArrayLike) -> FloatArray:
    """Right Jacobian of SO(3), shape ``(..., 3, 3)`` for ``phi`` of shape ``(..., 3)``."""
    phi = np.asarray(phi, dtype=np.float64)
    _, a, b, *_ = _angle_coefficients(phi)
    W = hat(phi)
    return np.eye(3) - a[..., None, None] * W + b[..., None, None] * (W @ W)


def so3_right_jacobian_inv(phi: ArrayLike) -> FloatArray:
    """Inverse right Jacobian of SO(3), shape ``(..., 3, 3)``."""
    phi = np.asarray(phi, dtype=np.float64)
    _, _, _, c, *_ = _angle_coefficients(phi)
    W = hat(phi)
    return np.eye(3) + 0.5 * W + c[..., None, None] * (W @ W)


def _q_matrix(rho: FloatArray, phi: FloatArray) -> FloatArray:
    """The coupling block ``Q(rho, phi)`` of the *left* SE(3) Jacobian, shape (..., 3, 3)."""
    _, _, b, _, d, e = _angle_coefficients(phi)
    P = hat(phi)
    Rh = hat(rho)
    PR = P @ Rh
    RP = Rh @ P
    PRP = PR @ P
    PPR = P @ PR
    RPP = RP @ P
    b_ = b[..., None, None]
    d_ = d[..., None, None]
    e_ = e[..., None, None]
    return 0.5 * Rh + b_ * (PR + RP + PRP) + d_ * (PPR + RPP - 3.0 * PRP) + e_ * (PRP @ P + P @ PRP)


def ad(xi: ArrayLike) -> FloatArray:
    """The small adjoint ``ad(xi) = [[hat(phi), hat(rho)], [0, hat(phi)]]``, shape (..., 6, 6)."""
    xi = np.asarray(xi, dtype=np.float64)
    out = np.zeros((*xi.shape[:-1], 6, 6))
    P = hat(xi[..., 3:])
    out[..., :3, :3] = P
    out[..., 3:, 3:] = P
    out[..., :3, 3:] = hat(xi[..., :3])
    return out


# Jr^-1(xi) = sum_k B_k / k! (-ad xi)^k with the Bernoulli numbers B_k (B_1 = -1/2)
_B2, _B4, _B6, _B8 = 1.0 / 12.0, -1.0 / 720.0, 1.0 / 30240.0, -1.0 / 1209600.0


def right_jacobian(xi: ArrayLike) -> FloatArray:
    """Right Jacobian of SE(3) in (rho, phi) order, shape (..., 6, 6).

    ``Exp(xi + d) = Exp(xi) Exp(right_jacobian(xi) @ d + O(|d|^2))``; it is
    ``[[Jr3, Q(-rho, -phi)], [0, Jr3]]`` with ``Jr3`` the right Jacobian of SO(3).
    """
    x = np.asarray(xi, dtype=np.float64)
    J3 = so3_right_jacobian(x[..., 3:])
    out = np.zeros((*x.shape[:-1], 6, 6))
    out[..., :3, :3] = J3
    out[..., 3:, 3:] = J3
    out[..., :3, 3:] = _q_matrix(-x[..., :3], -x[..., 3:])
    return out


def _right_jacobian_inv_closed(xi: FloatArray) -> FloatArray:
    # Jr(xi) = Jl(-xi), and Jl(x)^-1 = [[Jl3^-1, -Jl3^-1 Q Jl3^-1], [0, Jl3^-1]] with
    # Jl3 = Jl_SO3(-phi) = Jr_SO3(phi) and Q = Q(-rho, -phi).
    Jinv = so3_right_jacobian_inv(xi[..., 3:])
    Q = _q_matrix(-xi[..., :3], -xi[..., 3:])
    out = np.zeros((*xi.shape[:-1], 6, 6))
    out[..., :3, :3] = Jinv
    out[..., 3:, 3:] = Jinv
    out[..., :3, 3:] = -Jinv @ Q @ Jinv
    return out


def _right_jacobian_inv_series(xi: FloatArray) -> FloatArray:
    A = ad(xi)
    A2 = A @ A
    S = A2 @ (_B6 * np.eye(6) + _B8 * A2)
    S = A2 @ (_B4 * np.eye(6) + S)
    S = A2 @ (_B2 * np.eye(6) + S)
    return np.eye(6) + 0.5 * A + S


def right_jacobian_inv(xi: ArrayLike) -> FloatArray:
    """Inverse right Jacobian of SE(3) in (rho, phi) order.

    Parameters
    ----------
    xi : array-like, shape (m, 6) or (6,)

    Returns
    -------
    ndarray, shape (m, 6, 6) (or (6, 6))
        ``Log(Exp(xi) @ Exp(d)) = xi + right_jacobian_inv(xi) @ d + O(|d|^2)``.

    Notes
    -----
    Rotation angles below 0.3 rad use the Bernoulli series of ``Jr^-1`` in ``ad(xi)`` up to
    the 8th power (relative truncation error below 1e-12, and four 6x6 products instead of the
    closed form's dozen 3x3 ones); larger angles the closed form.
    """
    x = np.asarray(xi, dtype=np.float64)
    if x.ndim == 1:
        return right_jacobian_inv(x[None])[0]
    theta = np.linalg.norm(x[:, 3:], axis=1)
    # the series also converges in the translation part for any rho: ad's eigenvalues are
    # 0 and +-i theta, so only the angle bounds the truncation error
    large = theta >= SERIES_ANGLE
    if not large.any():
        return _right_jacobian_inv_series(x)
    out = np.empty((len(x), 6, 6))
    out[~large] = _right_jacobian_inv_series(x[~large])
    out[large] = _right_jacobian_inv_closed(x[large])
    return out


def quat_to_matrix(quat_xyzw: ArrayLike) -> FloatArray:
    """Rotation matrices (n, 3, 3) of quaternions (n, 4), xyzw, of any sign and norm > 0.

    Raises
    ------
    ValueError
        If a quaternion has zero norm or is not finite.
    """
    q = np.asarray(quat_xyzw, dtype=np.float64).reshape(-1, 4)
    norm = np.linalg.norm(q, axis=1)
    if not np.all(np.isfinite(norm) & (norm > 0.0)):
        raise ValueError("quaternions must be finite with a norm > 0")
    x, y, z, w = (q / norm[:, None]).T
    xx, yy, zz, ww = x * x, y * y, z * z, w * w
    xy, xz, yz, wx, wy, wz = x * y, x * z, y * z, w * x, w * y, w * z
    R = np.empty((len(q), 3, 3))
    # the diagonal as differences of squares (scipy's form: the same matrices to the bit)
    R[:, 0, 0] = xx - yy - zz + ww
    R[:, 1, 1] = -xx + yy - zz + ww
    R[:, 2, 2] = -xx - yy + zz + ww
    R[:, 0, 1], R[:, 1, 0] = 2.0 * (xy - wz), 2.0 * (xy + wz)
    R[:, 0, 2], R[:, 2, 0] = 2.0 * (xz + wy), 2.0 * (xz - wy)
    R[:, 1, 2], R[:, 2, 1] = 2.0 * (yz - wx), 2.0 * (yz + wx)
    return R


def matrix_to_quat(R: ArrayLike) -> FloatArray:
    """Unit quaternions (n, 4), xyzw, of rotation matrices (n, 3, 3), with ``qw >= 0``
    (where ``qw == 0``, the first non-zero component positive).

    Each is computed from the largest of ``4 qw^2 - 1 = tr R`` and ``4 qi^2 - 1 = 2 R_ii - tr R``
    (Shepperd's choice), so that it never divides by a small number.
    """
    R = np.asarray(R, dtype=np.float64).reshape(-1, 3, 3)
    d = np.stack([R[:, 0, 0], R[:, 1, 1], R[:, 2, 2]], axis=1)
    tr = d.sum(axis=1)
    choice = np.argmax(np.concatenate([d, tr[:, None]], axis=1), axis=1)
    q = np.empty((len(R), 4))
    w = choice == 3
    q[w, 0] = R[w, 2, 1] - R[w, 1, 2]
    q[w, 1] = R[w, 0, 2] - R[w, 2, 0]
    q[w, 2] = R[w, 1, 0] - R[w, 0, 1]
    q[w, 3] = 1.0 + tr[w]
    for i in range(3):
        sel = choice == i
        j, k = (i + 1) % 3, (i + 2) % 3
        q[sel, i] = 1.0 - tr[sel] + 2.0 * R[sel, i, i]
        q[sel, j] = R[sel, j, i] + R[sel, i, j]
        q[sel, k] = R[sel, k, i] + R[sel, i, k]
        q[sel, 3] = R[sel, k, j] - R[sel, j, k]
    q /= np.linalg.norm(q, axis=1)[:, None]
    # canonical sign: the last component non-negative, then the first non-zero one positive
    lead = np.where(q[:, 3] != 0.0, q[:, 3], q[np.arange(len(q)), np.argmax(q[:, :3] != 0, axis=1)])
    q[lead < 0.0] *= -1.0
    return q


def so3_exp(phi: ArrayLike) -> FloatArray:
    """Rotation matrices (n, 3, 3) of rotation vectors (n, 3)."""
    p = _as_batch(phi, 3, "phi")
    theta, a, b, *_ = _angle_coefficients(p)
    return _rodrigues(p, theta, a, b)


def _rodrigues(phi: FloatArray, theta: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    """``R = cos(t) I + sin(t)/t hat(phi) + a phi phi'`` with ``sin(t)/t = 1 - t^2 b``, written
    out per element on component arrays; ``theta, a, b`` from :func:`_angle_coefficients`."""
    s = 1.0 - theta * theta * b
    co = 1.0 - a * theta * theta
    px, py, pz = phi.T
    R = np.empty((len(phi), 3, 3))
    R[:, 0, 0] = co + a * px * px
    R[:, 1, 1] = co + a * py * py
    R[:, 2, 2] = co + a * pz * pz
    axy, axz, ayz = a * px * py, a * px * pz, a * py * pz
    R[:, 0, 1], R[:, 1, 0] = axy - s * pz, axy + s * pz
    R[:, 0, 2], R[:, 2, 0] = axz + s * py, axz - s * py
    R[:, 1, 2], R[:, 2, 1] = ayz - s * px, ayz + s * px
    return R


#: Above this rotation angle the axis is taken from the quaternion instead of the skew part.
_LOG_FALLBACK_ANGLE = 2.5


def so3_log(R: ArrayLike) -> FloatArray:
    """Rotation vectors of rotation matrices, shape (n, 3) from (n, 3, 3); angles in [0, pi].

    The skew part gives the axis accurately up to ``_LOG_FALLBACK_ANGLE``; closer to pi, where
    it vanishes, the rotation goes through its quaternion (:func:`matrix_to_quat`).
    """
    R = np.asarray(R, dtype=np.float64)
    v = 0.5 * np.stack(
        [R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], axis=1
    )
    cos = 0.5 * (R[:, 0, 0] + R[:, 1, 1] + R[:, 2, 2] - 1.0)
    sin = np.linalg.norm(v, axis=1)
    theta = np.arctan2(sin, cos)
    small = sin < 1e-6
    scale = np.where(small, 1.0 + theta * theta / 6.0, theta / np.where(small, 1.0, sin))
    phi = scale[:, None] * v
    far = theta > _LOG_FALLBACK_ANGLE
    if far.any():
        q = matrix_to_quat(R[far])
        s = np.linalg.norm(q[:, :3], axis=1)
        phi[far] = (2.0 * np.arctan2(s, q[:, 3]) / s)[:, None] * q[:, :3]
    return phi


def mean_rotation(R: ArrayLike) -> FloatArray:
    """The chordal L2 mean (3, 3) of rotation matrices (n, 3, 3), n >= 1.

    The rotation nearest to them in the Frobenius norm: its quaternion is the eigenvector of
    the largest eigenvalue of ``sum q q'`` (Markley et al. 2007), whatever the signs of the
    ``q``.
    """
    q = matrix_to_quat(R)
    _, vectors = np.linalg.eigh(q.T @ q)
    return quat_to_matrix(vectors[:, -1])[0]


def _as_batch(a: ArrayLike, width: int, name: str) -> FloatArray:
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != width:
        raise ValueError(f"{name} must have shape (n, {width}) or ({width},), got {arr.shape}")
    return arr


@dataclass(frozen=True, eq=False)
class SE3:
    """A batch of ``n`` rigid transforms ``(R, t)``.

    Attributes
    ----------
    rotation : ndarray, shape (n, 3, 3)
        Rotation matrices.
    translation : ndarray, shape (n, 3)
        Translations.

    A single transform is a batch of one; indexing with an int keeps the batch dimension.
    """

    rotation: FloatArray
    translation: FloatArray

    def __post_init__(self) -> None:
        R = np.asarray(self.rotation, dtype=np.float64)
        t = np.asarray(self.translation, dtype=np.float64)
        if R.ndim == 2:
            R = R[None]
        if t.ndim == 1:
            t = t[None]
        if R.shape[1:] != (3, 3) or t.shape[1:] != (3,) or R.shape[0] != t.shape[0]:
            raise ValueError(
                f"SE3 needs rotation (n, 3, 3) and translation (n, 3), got {R.shape} and {t.shape}"
            )
        object.__setattr__(self, "rotation", R)
        object.__setattr__(self, "translation", t)

    # -- construction -------------------------------------------------------------------------
    @classmethod
    def identity(cls, n: int = 1) -> SE3:
        """``n`` identity transforms."""
        return cls(np.broadcast_to(np.eye(3), (n, 3, 3)).copy(), np.zeros((n, 3)))

    @classmethod
    def from_pos_quat(cls, position: ArrayLike, quat_xyzw: ArrayLike) -> SE3:
        """From positions ``(n, 3)`` and quaternions ``(n, 4)`` (xyzw, any sign, any norm > 0)."""
        p = _as_batch(position, 3, "position")
        q = _as_batch(quat_xyzw, 4, "quat_xyzw")
        if p.shape[0] != q.shape[0]:
            raise ValueError(f"{p.shape[0]} positions but {q.shape[0]} quaternions")
        return cls(quat_to_matrix(q), p)

    @classmethod
    def from_array(cls, poses: ArrayLike) -> SE3:
        """From a pose array, shape (n, 7) or (7,), ``x y z qx qy qz qw``."""
        a = _as_batch(poses, 7, "poses")
        return cls.from_pos_quat(a[:, :3], a[:, 3:])

    @classmethod
    def from_matrix(cls, T: ArrayLike) -> SE3:
        """From homogeneous matrices, shape (n, 4, 4) or (4, 4)."""
        M = np.asarray(T, dtype=np.float64)
        if M.ndim == 2:
            M = M[None]
        if M.shape[1:] != (4, 4):
            raise ValueError(f"homogeneous matrices must be (n, 4, 4), got {M.shape}")
        return cls(M[:, :3, :3].copy(), M[:, :3, 3].copy())

    @classmethod
    def concatenate(cls, batches: list[SE3]) -> SE3:
        """One batch from several (an empty list gives an empty batch)."""
        if not batches:
            return cls(np.zeros((0, 3, 3)), np.zeros((0, 3)))
        return cls(
            np.concatenate([b.rotation for b in batches]),
            np.concatenate([b.translation for b in batches]),
        )

    @classmethod
    def exp(cls, xi: ArrayLike) -> SE3:
        """Exponential map of tangent vectors, shape (n, 6) or (6,), (rho, phi) order."""
        x = _as_batch(xi, 6, "xi")
        theta, a, b, *_ = _angle_coefficients(x[:, 3:])
        R = _rodrigues(x[:, 3:], theta, a, b)
        rho, phi = np.ascontiguousarray(x[:, :3].T), np.ascontiguousarray(x[:, 3:].T)
        # V rho = rho + a phi x rho + b phi x (phi x rho)
        pr = cross3(phi, rho)
        t = (rho + a * pr + b * cross3(phi, pr)).T
        return cls(R, t)

    # -- views -----------------------------------------------------------------------------------
    def __len__(self) -> int:
        return int(self.rotation.shape[0])

    def __getitem__(self, idx: int | slice | NDArray[np.intp] | NDArray[np.bool_]) -> SE3:
        if isinstance(idx, int | np.integer):
            i = int(idx)
            idx = slice(i, i + 1 if i != -1 else None)
        return SE3(self.rotation[idx], self.translation[idx])

    def __repr__(self) -> str:
        return f"SE3(n={len(self)})"

    @property
    def quat_xyzw(self) -> FloatArray:
        """Unit quaternions ``(n, 4)``, xyzw, with ``qw >= 0``."""
        return matrix_to_quat(self.rotation)

    def as_array(self) -> FloatArray:
        """Pose array, shape (n, 7), ``x y z qx qy qz qw``."""
        return np.concatenate([self.translation, self.quat_xyzw], axis=1)

    def as_matrix(self) -> FloatArray:
        """Homogeneous matrices, shape (n, 4, 4)."""
        out = np.zeros((len(self), 4, 4))
        out[:, :3, :3] = self.rotation
        out[:, :3, 3] = self.translation
        out[:, 3, 3] = 1.0
        return out

    # -- group operations ------------------------------------------------------------------------
    def __matmul__(self, other: SE3) -> SE3:
        """Composition ``self . other``; batches of equal length or of length one broadcast."""
        R = self.rotation @ other.rotation
        t = np.einsum("nij,nj->ni", self.rotation, other.translation) + self.translation
        return SE3(R, t)

    def inv(self) -> SE3:
        """Inverse transforms."""
        Rt = np.swapaxes(self.rotation, -1, -2)
        return SE3(Rt, -np.einsum("nij,nj->ni", Rt, self.translation))

    def act(self, points: ArrayLike) -> FloatArray:
        """Transform points, shape (n, 3) or (3,), by each transform (broadcast as in ``@``)."""
        p = _as_batch(points, 3, "points")
        return np.einsum("nij,nj->ni", self.rotation, p) + self.translation

    def log(self) -> FloatArray:
        """Logarithm map, shape (n, 6), (rho, phi) order; the rotation angle lies in [0, pi]."""
        phi = so3_log(self.rotation)
        theta = np.linalg.norm(phi, axis=1)
        c = _log_coefficient(theta)
        # V^-1 t = t - 1/2 phi x t + c phi x (phi x t), on component arrays
        p, t = np.ascontiguousarray(phi.T), np.ascontiguousarray(self.translation.T)
        pt = cross3(p, t)
        rho = (t - 0.5 * pt + c * cross3(p, pt)).T
        return np.concatenate([rho, phi], axis=1)

    def adjoint(self) -> FloatArray:
        """Adjoint matrices, shape (n, 6, 6): ``Ad(T) = [[R, hat(t) R], [0, R]]`` in (rho, phi)."""
        R = self.rotation
        out = np.zeros((len(self), 6, 6))
        out[:, :3, :3] = R
        out[:, 3:, 3:] = R
        out[:, :3, 3:] = hat(self.translation) @ R
        return out

    def rotation_angle(self) -> FloatArray:
        """Rotation angles in [0, pi], shape (n,)."""
        cos = np.clip((np.trace(self.rotation, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
        return np.arccos(cos)


def between(a: SE3, b: SE3) -> SE3:
    """Relative transforms ``a^-1 . b``."""
    return a.inv() @ b


def interpolate(times: ArrayLike, poses: SE3, query: ArrayLike) -> SE3:
    """Interpolate a pose sequence: linear in position, slerp in rotation.

    Parameters
    ----------
    times : array-like, shape (n,)
        Strictly increasing sample times, ``n >= 1``.
    poses : SE3, length n
        Samples. Quaternion signs play no role: rotations are interpolated as rotations.
    query : array-like, shape (m,)
        Query times inside ``[times[0], times[-1]]``.

    Returns
    -------
    SE3, length m
    """
    t = np.asarray(times, dtype=np.float64)
    q = np.asarray(query, dtype=np.float64)
    if t.ndim != 1 or len(t) != len(poses):
        raise ValueError(f"{len(poses)} poses need times of shape ({len(poses)},), got {t.shape}")
    if len(t) and (q.min(initial=t[0]) < t[0] or q.max(initial=t[-1]) > t[-1]):
        raise ValueError(f"query times must lie in [{t[0]}, {t[-1]}]")
    if len(t) == 1:
        m = len(q)
        return SE3(np.repeat(poses.rotation, m, axis=0), np.repeat(poses.translation, m, axis=0))
    pos = np.stack([np.interp(q, t, poses.translation[:, k]) for k in range(3)], axis=1)
    # slerp between the samples on either side: R_i Exp(alpha Log(R_i' R_i+1))
    i = np.clip(np.searchsorted(t, q) - 1, 0, len(t) - 2)
    alpha = (q - t[i]) / (t[i + 1] - t[i])
    R = poses.rotation
    step = so3_log(np.swapaxes(R[:-1], 1, 2) @ R[1:])
    return SE3(R[i] @ so3_exp(alpha[:, None] * step[i]), pos)
