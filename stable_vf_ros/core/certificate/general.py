"""Cell bound and ball closure for a general (non-quadratic) Lyapunov candidate.

For ``L_P`` the interior function ``dL/dt = (x - x*)^T P v(x)`` is a sum over neurons with
affine weights (:class:`~.bounds.AffineCoefficients`); for any other candidate it is
``grad L(x) . v(x)`` with grad L enclosed by the candidate itself
(:class:`~stable_vf_ros.core.lyapunov.CertifiableCandidate`). Both the cover and the
statement of the certificate are the same; only the two pieces here differ.
"""

from __future__ import annotations

import functools

import numpy as np
from numpy.typing import NDArray
from scipy.special import expit

from stable_vf_ros.core.certificate.bounds import (
    ROUNDOFF_RELATIVE_SLACK,
    Network,
    in_chunks,
    interval_product,
    slope_interval,
)
from stable_vf_ros.core.lyapunov.candidates import CertifiableCandidate

GENERAL_ROUNDOFF_FACTOR = 1e3
"""The general bound sums more terms (candidate enclosures, products): a wider slack."""


def general_box_bounds(net: Network, candidate: CertifiableCandidate,
                       centres: NDArray[np.float64], half_widths: NDArray[np.float64]
                       ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Sound upper bound of ``dL/dt = grad L(x) . v(x)`` over boxes, and its centre value.

    Enclosures over each box ``c +- h``: sigma and sigma' of the field's neurons give [v] and
    the Jacobian [J] (``J_ik = sum_j C_ij sigma'_j A_jk``); the candidate gives [grad L] and
    [Hess L]. [v] is the intersection of its interval form with ``v(c) +- sup|[J]| h``, [grad
    L] of the candidate's with ``grad L(c) +- sup|[Hess L]| h`` (mean-value theorem). Then the
    smaller of

    - interval:   ``sum_i sup([g_i] [v_i])``;
    - mean value: ``Ldot(c) + sum_k sup|[d_k Ldot]| h_k``, ``d_k Ldot = sum_i [H_ik] [v_i] +
      [g_i] [J_ik]``,

    plus a round-off slack of ``GENERAL_ROUNDOFF_FACTOR * ROUNDOFF_RELATIVE_SLACK`` times the
    magnitudes involved.

    Returns
    -------
    upper, centre_value : ndarray, shape (n_boxes,) each
    """
    a, abs_a, c_mat, abs_c = net.A, np.abs(net.A), net.C, np.abs(net.C)
    z_centre = centres @ a.T + net.b
    z_radius = half_widths @ abs_a.T
    z_lo, z_hi = z_centre - z_radius, z_centre + z_radius
    s_c, s_lo, s_hi = expit(z_centre), expit(z_lo), expit(z_hi)
    d_lo, d_hi = slope_interval(z_lo, z_hi, s_lo, s_hi)
    v_c = s_c @ c_mat.T
    v_mid = 0.5 * (s_lo + s_hi) @ c_mat.T
    v_rad = 0.5 * (s_hi - s_lo) @ abs_c.T
    j_mid = np.einsum('ij,nj,jk->nik', c_mat, 0.5 * (d_lo + d_hi), a)
    j_rad = np.einsum('ij,nj,jk->nik', abs_c, 0.5 * (d_hi - d_lo), abs_a)
    j_spread = np.einsum('nik,nk->ni', np.abs(j_mid) + j_rad, half_widths)
    v_lo = np.maximum(v_mid - v_rad, v_c - j_spread)
    v_hi = np.minimum(v_mid + v_rad, v_c + j_spread)

    g_mid, g_rad = candidate.gradient_enclosure(centres, half_widths)
    h_mid, h_rad = candidate.hessian_enclosure(centres, half_widths)
    g_c = candidate.gradient(centres)
    g_spread = np.einsum('nik,nk->ni', np.abs(h_mid) + h_rad, half_widths)
    g_lo = np.maximum(g_mid - g_rad, g_c - g_spread)
    g_hi = np.minimum(g_mid + g_rad, g_c + g_spread)

    centre_value = np.sum(g_c * v_c, axis=1)
    interval = np.sum(interval_product(g_lo, g_hi, v_lo, v_hi)[1], axis=1)
    hv_lo, hv_hi = interval_product(h_mid - h_rad, h_mid + h_rad, v_lo[:, :, None],
                                    v_hi[:, :, None])
    gj_lo, gj_hi = interval_product(g_lo[:, :, None], g_hi[:, :, None], j_mid - j_rad,
                                    j_mid + j_rad)
    dk_lo = hv_lo.sum(axis=1) + gj_lo.sum(axis=1)
    dk_hi = hv_hi.sum(axis=1) + gj_hi.sum(axis=1)
    spread = np.sum(np.maximum(np.abs(dk_lo), np.abs(dk_hi)) * half_widths, axis=1)
    mean_value = centre_value + spread
    magnitude = (np.sum(np.maximum(np.abs(g_lo), np.abs(g_hi))
                        * np.maximum(np.abs(v_lo), np.abs(v_hi)), axis=1)
                 + spread + np.sum(np.abs(g_c) * (s_c @ abs_c.T), axis=1))
    slack = GENERAL_ROUNDOFF_FACTOR * ROUNDOFF_RELATIVE_SLACK * magnitude
    return np.minimum(interval, mean_value) + slack, centre_value


def chunked_general_bounds(net: Network, candidate: CertifiableCandidate,
                           centres: NDArray[np.float64], half_widths: NDArray[np.float64],
                           deadline: float
                           ) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """:func:`general_box_bounds` in chunks; None once the deadline passed."""
    return in_chunks(functools.partial(general_box_bounds, net, candidate), centres,
                     half_widths, deadline)
