"""Cramér–Rao bounds of a calibration design: what the table noise allows.

With independent table noise σ on each component of w, the Fisher information of a
model at its true parameters is JᵀJ / σ² (J = d model / d theta at the design points).
Its inverse bounds every unbiased estimate; pushed through the map it bounds the
prediction error over the field.
"""

from __future__ import annotations

import numpy as np

from .fit import _jacobian, _readable_stderr
from .models import Model


def fisher_covariance(model: Model, theta, uv_design, sigma_um: float) -> np.ndarray:
    J = _jacobian(model, np.asarray(theta, float), np.asarray(uv_design, float))
    return sigma_um ** 2 * np.linalg.inv(J.T @ J)


def parameter_bounds(model: Model, theta, uv_design, sigma_um: float) -> dict:
    """Cramér–Rao standard deviations of the readable parameters (alpha_deg, ...)."""
    cov = fisher_covariance(model, theta, uv_design, sigma_um)
    return _readable_stderr(model, np.asarray(theta, float), cov)


def prediction_floor_um(model: Model, theta, uv_design, uv_field, sigma_um: float) -> float:
    """RMS over the field points of |predicted - true| for an efficient unbiased fit."""
    theta = np.asarray(theta, float)
    cov = fisher_covariance(model, theta, uv_design, sigma_um)
    G = _jacobian(model, theta, np.asarray(uv_field, float))
    var = np.einsum("ij,jk,ik->i", G, cov, G)          # per component, per field point
    return float(np.sqrt(np.sum(var) / len(uv_field)))


def alpha_bound_rigid_deg(uv_design, scale_um_per_px: float, sigma_um: float) -> float:
    """Closed form for alpha with s and t unknown: σ / sqrt(Σ|p_i - p̄|²), p = s·(u, v)."""
    p = scale_um_per_px * np.asarray(uv_design, float)
    return float(np.degrees(sigma_um / np.sqrt(np.sum((p - p.mean(0)) ** 2))))
