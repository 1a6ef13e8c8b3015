"""SE(3) helpers on arrays. Quaternions are (x, y, z, w); poses are (position, quaternion).

All functions are vectorised over leading axes where that is natural.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def normalize(v: np.ndarray, axis: int = -1) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    n = np.linalg.norm(v, axis=axis, keepdims=True)
    return v / np.where(n > 0, n, 1.0)


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    return Rotation.from_quat(np.asarray(q, dtype=float)).as_matrix()


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    return canonical_quat(Rotation.from_matrix(np.asarray(R, dtype=float)).as_quat())


def canonical_quat(q: np.ndarray) -> np.ndarray:
    """Unit quaternion with w >= 0 (q and -q are the same rotation)."""
    q = normalize(q)
    return np.where(q[..., 3:4] < 0, -q, q)


def rotvec_to_quat(r: np.ndarray) -> np.ndarray:
    return Rotation.from_rotvec(np.asarray(r, dtype=float)).as_quat()


def quat_to_rotvec(q: np.ndarray) -> np.ndarray:
    return Rotation.from_quat(np.asarray(q, dtype=float)).as_rotvec()


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b for (x, y, z, w) quaternions (rotation b first, then a)."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    ax, ay, az, aw = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bx, by, bz, bw = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = aw * bx + ax * bw + ay * bz - az * by
    out[..., 1] = aw * by - ax * bz + ay * bw + az * bx
    out[..., 2] = aw * bz + ax * by - ay * bx + az * bw
    out[..., 3] = aw * bw - ax * bx - ay * by - az * bz
    return out


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    q = np.array(q, dtype=float)
    q[..., :3] *= -1.0
    return q


def quat_angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Geodesic angle (radians, in [0, pi]) between rotations a and b."""
    d = np.abs(np.sum(normalize(a) * normalize(b), axis=-1))
    return 2.0 * np.arccos(np.clip(d, -1.0, 1.0))


def dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Dot product over the last axis, broadcasting (3- or 4-vectors); faster than np.sum(a*b, -1)."""
    out = a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]
    if a.shape[-1] == 4:
        out = out + a[..., 3] * b[..., 3]
    return out


def angle_between_quats(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation angle (radians, [0, pi]) of a⁻¹b for unit quaternions, from their 4-dot alone."""
    d = np.minimum(np.abs(dot(a, b)), 1.0)
    return 2.0 * np.arctan2(np.sqrt(np.maximum(0.0, 1.0 - d * d)), d)


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product over the last axis (…,3), broadcasting; faster than np.cross on small arrays."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors v (..., 3) by unit quaternions q (..., 4)."""
    q = np.asarray(q, dtype=float)
    v = np.asarray(v, dtype=float)
    u = q[..., :3]
    w = q[..., 3:4]
    t = 2.0 * cross(u, v)
    return v + w * t + cross(u, t)


def compose(pa, qa, pb, qb):
    """Pose A * B: apply B in A's frame."""
    return np.asarray(pa, float) + rotate(qa, pb), quat_multiply(qa, qb)


def invert(p, q):
    qi = quat_conjugate(q)
    return -rotate(qi, p), qi


def relative(pa, qa, pb, qb):
    """Pose of B expressed in frame A: inv(A) * B."""
    pi, qi = invert(pa, qa)
    return compose(pi, qi, pb, qb)


def to_matrix(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """(…,3),(…,4) -> (…,4,4) homogeneous transforms."""
    p = np.asarray(p, dtype=float)
    T = np.zeros(p.shape[:-1] + (4, 4))
    T[..., :3, :3] = quat_to_matrix(q)
    T[..., :3, 3] = p
    T[..., 3, 3] = 1.0
    return T


def from_matrix(T: np.ndarray):
    T = np.asarray(T, dtype=float)
    return T[..., :3, 3].copy(), matrix_to_quat(T[..., :3, :3])


def kabsch(P: np.ndarray, Q: np.ndarray, weights: np.ndarray | None = None,
           prior: np.ndarray | None = None, prior_radius: float = 0.0):
    """Least-squares rigid transform with Q ≈ R @ P + t for point sets P, Q of shape (m, 3).

    ``prior`` (3, 3) with ``prior_radius`` r > 0: as if an isotropic cloud of points with spread r
    (per axis, metres), as heavy as the data, also moved by the rotation ``prior`` — a rotation
    about an axis the data cannot observe (collinear points) stays at the prior's, while the
    rotation of a cloud spread much wider than r is unaffected (bias ∝ (r / spread)²).
    Returns (R, t). Reflections are excluded (det R = +1).
    """
    P = np.asarray(P, dtype=float)
    Q = np.asarray(Q, dtype=float)
    w = np.ones(len(P)) if weights is None else np.asarray(weights, dtype=float)
    w = w / w.sum()
    cp = w @ P
    cq = w @ Q
    H = (P - cp).T @ ((Q - cq) * w[:, None])
    if prior is not None and prior_radius > 0:
        H = H + prior_radius**2 * np.asarray(prior, dtype=float).T
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.T @ U.T))
    D = np.diag([1.0, 1.0, d if d != 0 else 1.0])
    R = Vt.T @ D @ U.T
    return R, cq - R @ cp


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A uniformly random rotation matrix."""
    return Rotation.random(random_state=rng).as_matrix()


def quat_log(q: np.ndarray) -> np.ndarray:
    """Rotation vector (axis * angle, angle in [0, pi]) of unit quaternions; sign-insensitive."""
    q = np.asarray(q, dtype=float)
    v = q[..., :3]
    w = q[..., 3]
    s = np.where(w < 0, -1.0, 1.0)
    v = v * s[..., None]
    w = w * s
    nv = np.linalg.norm(v, axis=-1)
    angle = 2.0 * np.arctan2(nv, w)
    # angle / sin(angle/2) -> 2 as nv -> 0
    scale = np.where(nv > 1e-12, angle / np.where(nv > 1e-12, nv, 1.0), 2.0)
    return v * scale[..., None]


def axis_angle_quat(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Quaternions of rotations by ``angle`` (…,) about unit ``axis`` (…,3)."""
    axis = np.asarray(axis, dtype=float)
    half = 0.5 * np.asarray(angle, dtype=float)
    return np.concatenate([axis * np.sin(half)[..., None], np.cos(half)[..., None]], axis=-1)


def mean_quat(q: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Weighted chordal L2 mean of unit quaternions (Markley's eigenvector method)."""
    q = np.asarray(q, dtype=float)
    w = np.ones(len(q)) if weights is None else np.asarray(weights, dtype=float)
    M = (q * w[:, None]).T @ q
    vals, vecs = np.linalg.eigh(M)
    return canonical_quat(vecs[:, -1])


def perpendicular_basis(a: np.ndarray):
    """Two unit vectors e1, e2 with (e1, e2, a) a right-handed orthonormal basis (a unit, shape (3,))."""
    a = normalize(a)
    ref = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = normalize(np.cross(a, ref))
    e2 = np.cross(a, e1)
    return e1, e2
