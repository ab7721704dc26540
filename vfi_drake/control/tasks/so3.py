"""Rotation math of the orientation tasks: the log map of SO(3), the inverse of its left
Jacobian and that inverse's rate, and roll-pitch-yaw rates turned into angular velocity and
acceleration.

For an orientation error ``R_e = R_dᵀ R`` (``R`` the frame's rotation, ``R_d`` the target's, both
in the frame the task is measured in) the task error is the rotation vector ``e = log(R_e)``,
whose rate is ``ė = J_l⁻¹(e) R_dᵀ (ω − ω_d)`` with ``J_l`` the left Jacobian of SO(3)
(``ω``, ``ω_d``: the frame's and the target's angular velocities in the measuring frame).
``J_l⁻¹(e) = I − ½[e]× + c(θ)[e]×²``, ``c(θ) = 1/θ² − cot(θ/2)/(2θ)``, ``θ = ‖e‖`` — singular at
θ = 2π only; the log map itself picks θ ∈ [0, π].

Roll-pitch-yaw follows Drake's :class:`~pydrake.math.RollPitchYaw`: ``R = R_z(y) R_y(p) R_x(r)``.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.math import RollPitchYaw

#: Below this angle ``c(θ)`` and ``c'(θ)/θ`` use their Taylor series (the closed forms lose
#: digits to cancellation there).
SERIES_ANGLE = 1e-2


def skew(w: np.ndarray) -> np.ndarray:
    """``[w]×``, the matrix of ``x ↦ w × x``."""
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def log_so3(R: np.ndarray) -> np.ndarray:
    """The rotation vector ``e`` with ``exp([e]×) = R``, ``‖e‖ ∈ [0, π]`` (through the unit
    quaternion, which stays accurate near 0 and near π where the trace formula does not)."""
    # The largest of |w|, |x|, |y|, |z| is found from the diagonal (Shepperd's method).
    diag = np.array([R[0, 0], R[1, 1], R[2, 2]])
    trace = diag.sum()
    if trace >= diag.max():
        w = 0.5 * math.sqrt(max(0.0, 1.0 + trace))
        v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / (4.0 * w)
    else:
        i = int(np.argmax(diag))
        j, k = (i + 1) % 3, (i + 2) % 3
        vi = 0.5 * math.sqrt(max(0.0, 1.0 + R[i, i] - R[j, j] - R[k, k]))
        v = np.zeros(3)
        v[i] = vi
        v[j] = (R[j, i] + R[i, j]) / (4.0 * vi)
        v[k] = (R[k, i] + R[i, k]) / (4.0 * vi)
        w = (R[k, j] - R[j, k]) / (4.0 * vi)
    if w < 0.0:
        w, v = -w, -v
    s = float(np.linalg.norm(v))
    if s < 1e-300:
        return np.zeros(3)
    theta = 2.0 * math.atan2(s, w)
    return (theta / s) * v


def _c(theta: float) -> float:
    if theta < SERIES_ANGLE:
        t2 = theta * theta
        return 1.0 / 12.0 + t2 / 720.0 + t2 * t2 / 30240.0
    return 1.0 / theta**2 - 1.0 / (2.0 * theta * math.tan(0.5 * theta))


def _dc_over_theta(theta: float) -> float:
    """``c'(θ)/θ``: the rate of ``c`` along ``ė`` is ``(c'(θ)/θ)·eᵀė``."""
    if theta < SERIES_ANGLE:
        t2 = theta * theta
        return 1.0 / 360.0 + t2 / 7560.0
    half = 0.5 * theta
    dc = -2.0 / theta**3 + 1.0 / (2.0 * theta**2 * math.tan(half)) + 1.0 / (4.0 * theta * math.sin(half) ** 2)
    return dc / theta


def left_jacobian_inverse(e: np.ndarray) -> np.ndarray:
    """``J_l⁻¹(e)``: ``ė = J_l⁻¹(e) ω_s`` for ``R_e = exp([e]×)`` turning at ``ω_s`` (spatial)."""
    E = skew(e)
    return np.eye(3) - 0.5 * E + _c(float(np.linalg.norm(e))) * (E @ E)


def left_jacobian_inverse_rate(e: np.ndarray, e_dot: np.ndarray) -> np.ndarray:
    """``d/dt J_l⁻¹(e)`` when ``e`` changes at ``ė``."""
    E, Ed = skew(e), skew(e_dot)
    theta = float(np.linalg.norm(e))
    return -0.5 * Ed + _dc_over_theta(theta) * float(e @ e_dot) * (E @ E) + _c(theta) * (Ed @ E + E @ Ed)


def rpy_matrix(rpy: np.ndarray) -> np.ndarray:
    """``R_z(y) R_y(p) R_x(r)`` of ``rpy = (r, p, y)``."""
    return RollPitchYaw(np.asarray(rpy, float)).ToRotationMatrix().matrix()


def rpy_angular_motion(rpy: np.ndarray, rpy_dot: np.ndarray, rpy_ddot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Angular velocity and acceleration (in the parent frame) of a frame at ``rpy`` whose
    angles change at ``rpy_dot``, ``rpy_ddot``.

    ``ω = ẏ e_z + R_z(y)(ṗ e_y) + R_z(y)R_y(p)(ṙ e_x)``: each angle turns about its axis, carried
    by the rotations before it; ``α`` is its derivative, the carried axes turning with the
    angular velocity of the rotations before them."""
    r, p, y = (float(a) for a in rpy)
    rd, pd, yd = (float(a) for a in rpy_dot)
    rdd, pdd, ydd = (float(a) for a in rpy_ddot)
    cy, sy, cp, sp = math.cos(y), math.sin(y), math.cos(p), math.sin(p)
    ez = np.array([0.0, 0.0, 1.0])
    ay = np.array([-sy, cy, 0.0])  # R_z(y) e_y
    ax = np.array([cy * cp, sy * cp, -sp])  # R_z(y) R_y(p) e_x
    w_z = yd * ez
    w_zy = w_z + pd * ay
    omega = w_zy + rd * ax
    alpha = ydd * ez + pdd * ay + np.cross(w_z, pd * ay) + rdd * ax + np.cross(w_zy, rd * ax)
    return omega, alpha


__all__ = [
    "SERIES_ANGLE",
    "left_jacobian_inverse",
    "left_jacobian_inverse_rate",
    "log_so3",
    "rpy_angular_motion",
    "rpy_matrix",
    "skew",
]
