"""Small linear algebra whose bits do not depend on the CPU, for everything that decides an episode.

numpy hands ``@``, ``dot``, ``einsum`` and ``linalg`` (``norm`` of a vector included: it is a ``dot``)
to OpenBLAS/LAPACK, which picks its kernels by CPU at run time (FMA or not, vector width, summation
order), and numpy dispatches ``sin``/``cos``/``exp``/``arctan2`` to SIMD variants by CPU features. Either
makes the same seed give other bits on another machine. The simulation loop, the controller, the tasks,
the experts and the conditions therefore use only:

- elementwise arithmetic, ``sqrt``, comparisons, ``min``/``max``/``abs`` (IEEE-exact on every CPU);
- the fixed-order helpers below (explicit sums of products, written out term by term);
- ``math`` functions on Python floats and MuJoCo's own functions (``mju_*``, ``mj_*``).

``tests/test_numerics_guard.py`` checks the source of those modules for the forbidden calls, and
``tests/test_cross_cpu.py`` replays episodes of every task under several ``OPENBLAS_CORETYPE`` values
and with ``NPY_DISABLE_CPU_FEATURES`` and demands identical digests.
"""
from __future__ import annotations

import math

import mujoco
import numpy as np


def norm(vec) -> float:
    """Euclidean length of a short vector, summed left to right."""
    total = 0.0
    for x in np.asarray(vec, float).ravel().tolist():
        total += x * x
    return math.sqrt(total)


def row_norms(mat) -> np.ndarray:
    """Euclidean length of each row of an (N, K) array, K small (columns summed left to right)."""
    mat = np.asarray(mat, float)
    total = mat[..., 0] * mat[..., 0]
    for k in range(1, mat.shape[-1]):
        total = total + mat[..., k] * mat[..., k]
    return np.sqrt(total)


def dot(a, b) -> float:
    """Inner product of two short vectors, summed left to right."""
    total = 0.0
    for x, y in zip(np.asarray(a, float).ravel().tolist(), np.asarray(b, float).ravel().tolist()):
        total += x * y
    return total


def row_dots(a, b) -> np.ndarray:
    """Row-wise inner products of two (N, K) arrays (or an (N, K) array and a (K,) vector)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    total = a[..., 0] * b[..., 0]
    for k in range(1, a.shape[-1]):
        total = total + a[..., k] * b[..., k]
    return total


def transform_points(points, rot, offset=None) -> np.ndarray:
    """``points @ rot.T + offset`` for (N, 3) points and a (3, 3) rotation, term by term."""
    p = np.asarray(points, float)
    r = np.asarray(rot, float).reshape(3, 3)
    out = np.empty(p.shape)
    for i in range(3):
        out[..., i] = p[..., 0] * r[i, 0] + p[..., 1] * r[i, 1] + p[..., 2] * r[i, 2]
    if offset is not None:
        out = out + np.asarray(offset, float)
    return out


def inverse_transform_points(points, rot) -> np.ndarray:
    """``points @ rot`` (each point expressed in the frame whose axes are rot's columns), term by term."""
    p = np.asarray(points, float)
    r = np.asarray(rot, float).reshape(3, 3)
    out = np.empty(p.shape)
    for i in range(3):
        out[..., i] = p[..., 0] * r[0, i] + p[..., 1] * r[1, i] + p[..., 2] * r[2, i]
    return out


def rotate2(vec, angle: float) -> np.ndarray:
    """A 2-D vector rotated by ``angle`` (rad)."""
    c, s = math.cos(angle), math.sin(angle)
    x, y = float(vec[0]), float(vec[1])
    return np.array([c * x - s * y, s * x + c * y])


# ---------------------------------------------------------------- rotations (quaternions w, x, y, z)
def yaw_quat(yaw: float) -> np.ndarray:
    return np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


def quat_from_axis_angle(vec: np.ndarray) -> np.ndarray:
    quat = np.empty(4)
    angle = norm(vec)
    if angle < 1e-12:
        return np.array([1.0, 0.0, 0.0, 0.0])
    mujoco.mju_axisAngle2Quat(quat, np.asarray(vec, float) / angle, angle)
    return quat


def rotation_error(target_quat: np.ndarray, current_quat: np.ndarray) -> np.ndarray:
    """World-frame axis-angle vector rotating ``current`` onto ``target``."""
    diff = np.empty(4)
    neg = np.empty(4)
    mujoco.mju_negQuat(neg, np.asarray(current_quat, float))
    mujoco.mju_mulQuat(diff, np.asarray(target_quat, float), neg)
    if diff[0] < 0:   # the short way round
        diff = -diff
    vel = np.empty(3)
    mujoco.mju_quat2Vel(vel, diff, 1.0)
    return vel


def quat_axis(quat: np.ndarray, axis: int) -> np.ndarray:
    mat = np.empty(9)
    mujoco.mju_quat2Mat(mat, np.asarray(quat, float))
    return mat.reshape(3, 3)[:, axis]
