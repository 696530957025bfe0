"""Small geometric helpers shared by the calibration models (angles in radians here)."""

from __future__ import annotations

import math

import numpy as np

MIRROR = np.diag([1.0, -1.0])


def rot2(a: float) -> np.ndarray:
    """R(alpha) of DESIGN.md section 2: [[cos, -sin], [sin, cos]]."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s], [s, c]])


def camera_rotation(alpha: float, beta: float, gamma: float) -> np.ndarray:
    """R = Rz(alpha) · Ry(beta) · Rx(gamma): the camera relative to the table (3 × 3)."""
    ca, sa = np.cos(alpha), np.sin(alpha)
    cb, sb = np.cos(beta), np.sin(beta)
    cg, sg = np.cos(gamma), np.sin(gamma)
    Rz = np.array([[ca, -sa, 0], [sa, ca, 0], [0, 0, 1]])
    Ry = np.array([[cb, 0, sb], [0, 1, 0], [-sb, 0, cb]])
    Rx = np.array([[1, 0, 0], [0, cg, -sg], [0, sg, cg]])
    return Rz @ Ry @ Rx


def camera_axes(alpha: float, beta: float, gamma: float) -> tuple[np.ndarray, np.ndarray]:
    """The parts of Rᵀ that a wafer-plane point (x, y, 0) meets: A (2 × 2) to the camera's
    x, y and m3 to its z. Written out: this sits in every least-squares step."""
    ca, sa, cb, sb = math.cos(alpha), math.sin(alpha), math.cos(beta), math.sin(beta)
    cg, sg = math.cos(gamma), math.sin(gamma)
    r00, r01, r02 = ca * cb, ca * sb * sg - sa * cg, ca * sb * cg + sa * sg
    r10, r11, r12 = sa * cb, sa * sb * sg + ca * cg, sa * sb * cg - ca * sg
    return np.array([[r00, r10], [r01, r11]]), np.array([r02, r12])


def table_matrix(psi: float, ky: float) -> np.ndarray:
    """N: commanded table move -> physical move. The x axis is the reference; the y axis
    leans by psi towards +x (non-orthogonality) and has the scale ky relative to x."""
    return np.array([[1.0, ky * np.sin(psi)], [0.0, ky * np.cos(psi)]])


def table_matrix_inv(psi: float, ky: float) -> np.ndarray:
    return np.array([[1.0, -np.tan(psi)], [0.0, 1.0 / (ky * np.cos(psi))]])


def decompose_linear(B: np.ndarray) -> tuple[float, float, float, float]:
    """B = N⁻¹(psi, ky) · s · R(alpha) for det B > 0; returns (alpha, s, psi, ky).

    An RQ decomposition: the second row of B only sees the rotation, so it fixes alpha."""
    b1, b2 = B[0], B[1]
    u22 = float(np.hypot(*b2))
    q2 = b2 / u22
    u12 = float(b1 @ q2)
    rest = b1 - u12 * q2
    q1 = np.array([q2[1], -q2[0]])          # R(alpha)'s first row, orthogonal to q2
    u11 = float(rest @ q1)
    alpha = float(np.arctan2(q2[0], q2[1]))
    s = u11
    psi = float(np.arctan(-u12 / u11))
    ky = u11 / (u22 * np.cos(psi))
    return alpha, s, psi, float(ky)


def wrap_angle(a: float) -> float:
    """Angle into (-pi, pi]."""
    return float(-((-a + np.pi) % (2 * np.pi) - np.pi))


def distort(uv: np.ndarray, k1: float, rnorm2: float) -> np.ndarray:
    """Radial distortion about the localization point, r normalised to the half-diagonal."""
    if not k1:
        return uv
    r2 = np.einsum("ij,ij->i", uv, uv) / rnorm2
    return uv * (1 + k1 * r2)[:, None]


def undistort(uv: np.ndarray, k1: float, rnorm2: float) -> np.ndarray:
    """Inverse of distort: Newton on the radius (monotonic over any sane field)."""
    if not k1:
        return uv
    rd = np.sqrt(np.einsum("ij,ij->i", uv, uv))
    k = k1 / rnorm2
    r = rd.copy()
    for _ in range(30):
        step = (r + k * r ** 3 - rd) / (1 + 3 * k * r ** 2)
        r -= step
        if np.max(np.abs(step), initial=0.0) < 1e-13 * (1 + np.max(rd, initial=0.0)):
            break
    with np.errstate(invalid="ignore", divide="ignore"):
        f = np.where(rd > 0, r / np.where(rd > 0, rd, 1.0), 1.0)
    return uv * f[:, None]
