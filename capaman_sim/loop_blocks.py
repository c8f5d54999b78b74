"""The loop equations of the CaPaMan, linear in the platform's twist, solved in closed form.

The six loop equations are linear in the platform's twist (p_dot, w) and split into two 3x3 blocks:

* vertical, e_z . (p_dot + w x rho_k) = z_dot_k, in (p_dot_z, w_x, w_y) only;
* tangential, v_k . (p_dot + w x rho_k) = y_dot_k, then in (p_dot_x, p_dot_y, w_z).

With the legs 120 deg apart (rho_1 + rho_2 + rho_3 = 0, sum cos^2 gamma_k = 3/2, ...) projecting
each block on (1, cos gamma_k, sin gamma_k) over the legs makes it triangular: the symmetry the
paper uses for eq. (1)-(2). Both blocks and their transposes (which give the ball-joint forces in
the dynamics) are solved in closed form; they are singular only where sin phi = 0 (platform
vertical) or cos(theta + psi) = 0, the edges of the closed form itself.

Written once for numpy and JAX (:mod:`capaman_sim.arrays`): the array namespace is the one given,
and nothing raises on data. Units: m, rad, s.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import ModuleType

import numpy as np

from .arrays import Array, safe_reciprocal

# Below this the pivots sin(phi) and cos(theta + psi)(1 + sin phi) of the loop-equation blocks
# count as zero: the twist would amplify crank-rate errors a million-fold.
SINGULAR_PIVOT = 1e-6


@dataclass
class LoopBlocks:
    """The loop equations' two blocks at a set of poses, solved in closed form (module docstring).

    Arrays are component-first: R (3, 3, ...), the per-leg rho_k (3 legs, 3, ...). The pivots'
    reciprocals are 0 where a pose is singular (``regular`` False there): its results are
    finite and meaningless, and its sample is not valid.
    """

    R: Array
    rho: Array
    r_p: float
    cos_g: Array  # cos gamma_k, shaped (3, 1, ...) to broadcast against (legs, ...)
    sin_g: Array
    xp: ModuleType = np  # the array namespace

    def __post_init__(self):
        pivot_v, pivot_t = self.pivots
        self.regular = (self.xp.abs(pivot_v) > SINGULAR_PIVOT) & (self.xp.abs(pivot_t) > SINGULAR_PIVOT)
        self.inv_v = safe_reciprocal(self.xp, self.r_p * pivot_v, self.regular)  # 1 / (r_p sin phi)
        self.inv_t = safe_reciprocal(self.xp, self.r_p * pivot_t, self.regular)  # 1 / (r_p (R_00 + R_11))

    @property
    def pivots(self):
        """sin phi = R_22 (vertical block) and R_00 + R_11 (tangential block)."""
        return self.R[2, 2, ...], self.R[0, 0, ...] + self.R[1, 1, ...]

    def _vertical(self, rhs):
        """(p_z, w_x, w_y) from the vertical equations' right-hand sides (legs, ...)."""
        R, c, s, xp = self.R, self.cos_g, self.sin_g, self.xp
        z0 = xp.mean(rhs, axis=0)
        zc, zs = (2.0 / 3.0) * xp.sum(c * rhs, axis=0), (2.0 / 3.0) * xp.sum(s * rhs, axis=0)
        w_x = (R[0, 0, ...] * zs - R[0, 1, ...] * zc) * self.inv_v
        return z0, w_x, (R[1, 0, ...] * zs - R[1, 1, ...] * zc) * self.inv_v

    def _tangential(self, rhs):
        """(p_x, p_y, w_z) from the tangential equations' right-hand sides (legs, ...)."""
        R, c, s, xp = self.R, self.cos_g, self.sin_g, self.xp
        w_z = (2.0 / 3.0) * xp.sum(rhs, axis=0) * self.inv_t
        p_y = (2.0 / 3.0) * xp.sum(c * rhs, axis=0) - 0.5 * self.r_p * (R[0, 0, ...] - R[1, 1, ...]) * w_z
        p_x = -(2.0 / 3.0) * xp.sum(s * rhs, axis=0) - 0.5 * self.r_p * (R[0, 1, ...] + R[1, 0, ...]) * w_z
        return p_x, p_y, w_z

    def solve(self, y_rhs, z_rhs):
        """Linear and angular parts (3, ...) each of the solution of
        v_k . (p + w x rho_k) = y_rhs_k and e_z . (p + w x rho_k) = z_rhs_k."""
        p_z, w_x, w_y = self._vertical(z_rhs)
        # move the tangential rows' (w_x, w_y) terms, v_k . (w x rho_k) = -rho_kz (c w_x + s w_y) + ..., right
        p_x, p_y, w_z = self._tangential(y_rhs + self.rho[:, 2, ...] * (self.cos_g * w_x + self.sin_g * w_y))
        return self.xp.stack([p_x, p_y, p_z]), self.xp.stack([w_x, w_y, w_z])

    def solve_transposed(self, force, moment):
        """Per-leg force components (f_y along v_k, f_z along Z), each (legs, ...), whose wrench
        about P, sum_k [f_k; rho_k x f_k], equals ``force`` and ``moment`` (3, ...)."""
        R, c, s, xp = self.R, self.cos_g, self.sin_g, self.xp
        # tangential block transposed: (F_x, F_y, N_z) -> f_y
        F_x, F_y = force[0, ...], force[1, ...]
        q0 = (
            (2.0 / 3.0) * moment[2, ...]
            - self.r_p * ((R[0, 1, ...] + R[1, 0, ...]) * F_x + (R[0, 0, ...] - R[1, 1, ...]) * F_y) / 3.0
        ) * self.inv_t
        f_y = q0 + (2.0 / 3.0) * (c * F_y - s * F_x)
        # vertical block transposed, after removing the tangential forces' moments about X and Y
        m_x = moment[0, ...] + xp.sum(self.rho[:, 2, ...] * c * f_y, axis=0)
        m_y = moment[1, ...] + xp.sum(self.rho[:, 2, ...] * s * f_y, axis=0)
        q1 = (-R[0, 1, ...] * m_x - R[1, 1, ...] * m_y) * self.inv_v
        q2 = (R[0, 0, ...] * m_x + R[1, 0, ...] * m_y) * self.inv_v
        f_z = force[2, ...] / 3.0 + (2.0 / 3.0) * (c * q1 + s * q2)
        return f_y, f_z
