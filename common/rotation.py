"""Attitude conventions shared by the simulator and the autopilot.

Quaternions are scalar-first ``[w, x, y, z]`` and rotate body-frame (FRD) vectors into the
local NED frame: ``v_ned = R(q) @ v_body``. Euler angles are the aerospace Z-Y-X sequence
(yaw ``psi``, then pitch ``theta``, then roll ``phi``), in radians. Every function accepts a
leading batch dimension (``q`` of shape ``(..., 4)``).
"""

from __future__ import annotations

import numpy as np

from common.compiled import kernel


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a ⊗ b`` of quaternions of shape ``(..., 4)``."""
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        (
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ),
        axis=-1,
    )


def quat_normalize(q: np.ndarray) -> np.ndarray:
    """Unit quaternion with a non-negative scalar part (one of the two equal rotations)."""
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0.0, -q, q)


def quat_to_rotation(q: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` taking body (FRD) vectors to NED."""
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack(
        (
            np.stack((1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)), -1),
            np.stack((2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)), -1),
            np.stack((2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)), -1),
        ),
        axis=-2,
    )


def quat_from_euler(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Quaternion of Z-Y-X Euler angles (rad); inputs broadcast, output ``(..., 4)``."""
    cr, sr = np.cos(np.asarray(roll) / 2), np.sin(np.asarray(roll) / 2)
    cp, sp = np.cos(np.asarray(pitch) / 2), np.sin(np.asarray(pitch) / 2)
    cy, sy = np.cos(np.asarray(yaw) / 2), np.sin(np.asarray(yaw) / 2)
    return np.stack(
        (
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ),
        axis=-1,
    )


def euler_from_quat(q: np.ndarray) -> np.ndarray:
    """Z-Y-X Euler angles ``(..., 3)`` = ``[roll, pitch, yaw]`` in radians.

    Pitch is clipped to [-pi/2, pi/2]; near that singularity roll and yaw share the rotation,
    which is why the simulator integrates quaternions and only reports angles.
    """
    w, x, y, z = np.moveaxis(q, -1, 0)
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.stack((roll, pitch, yaw), axis=-1)


def rotate_to_body(q: np.ndarray, v_ned: np.ndarray) -> np.ndarray:
    """Express NED vectors ``(..., 3)`` in the body frame: ``R(q)^T @ v``."""
    return np.einsum("...ji,...j->...i", quat_to_rotation(q), v_ned)


def rotate_to_ned(q: np.ndarray, v_body: np.ndarray) -> np.ndarray:
    """Express body-frame vectors ``(..., 3)`` in NED: ``R(q) @ v``."""
    return np.einsum("...ij,...j->...i", quat_to_rotation(q), v_body)


def wrap_pi(angle: np.ndarray) -> np.ndarray:
    """Angle(s) wrapped to [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


# Single-vehicle versions for compiled loops (the same formulas as the array functions).


@kernel
def wrap_pi_scalar(angle):  # pragma: no cover - compiled
    """One angle wrapped to [-pi, pi), as ``wrap_pi``."""
    return (angle + np.pi) % (2 * np.pi) - np.pi


@kernel
def euler_from_quat_into(q, out):  # pragma: no cover - compiled
    """``euler_from_quat`` of one quaternion ``q`` (4,) into ``out`` (3,)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    out[0] = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    out[1] = np.arcsin(min(max(2 * (w * y - z * x), -1.0), 1.0))
    out[2] = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


@kernel
def rotation_from_quat_into(q, r):  # pragma: no cover - compiled
    """Body-to-NED rotation of one unit quaternion ``q`` (4,) into ``r`` (9,), row-major.

    Written as the quadratic form ``w^2 + x^2 - y^2 - z^2`` etc. (not ``1 - 2(y^2 + z^2)``)
    to match the sensors' and the estimator's array versions term by term.
    """
    w, x, y, z = q[0], q[1], q[2], q[3]
    r[0] = w * w + x * x - y * y - z * z
    r[1] = -2 * (w * z) + 2 * (x * y)
    r[2] = 2 * (w * y) + 2 * (x * z)
    r[3] = 2 * (w * z) + 2 * (x * y)
    r[4] = w * w - x * x + y * y - z * z
    r[5] = -2 * (w * x) + 2 * (y * z)
    r[6] = -2 * (w * y) + 2 * (x * z)
    r[7] = 2 * (w * x) + 2 * (y * z)
    r[8] = w * w - x * x - y * y + z * z


@kernel
def quat_from_euler_into(roll, pitch, yaw, out):  # pragma: no cover - compiled
    """``quat_from_euler`` of one set of Z-Y-X angles (rad) into ``out`` (4,)."""
    cr, sr = np.cos(roll / 2), np.sin(roll / 2)
    cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    out[0] = cr * cp * cy + sr * sp * sy
    out[1] = sr * cp * cy - cr * sp * sy
    out[2] = cr * sp * cy + sr * cp * sy
    out[3] = cr * cp * sy - sr * sp * cy
