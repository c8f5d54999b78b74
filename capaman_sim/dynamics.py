"""Newton-Euler inverse dynamics of the CaPaMan (paper eq. 9-11).

The moving platform (MP) is one rigid body (eq. 9-10); the leg forces at the ball joints follow
from its Newton-Euler equations, and each crank torque is tau_k = tau_P,k + tau_M,k (eq. 11):

* tau_P,k carries the platform's load through the parallelogram: the leg force F_k at H_k does
  work b alpha_dot_k (-sin alpha_k f_y,k + cos alpha_k f_z,k) on the coupler's translation;
* tau_M,k moves leg k's own links: crank and follower rotate with alpha_k about fixed hinges, the
  coupler with its connecting bar and the slider translate by b (cos alpha_k, sin alpha_k).

The prismatic joint is frictionless, so along the slider's axis u_k nothing reaches the coupler:
the ball joint's u_k component only accelerates the slider against its weight,
f_x,k = m_s,body (g . u_k) - (m_s,body + armature) s_ddot_k, and is known from the kinematics
(gravity pulls on the slider's mass alone; a slide joint's armature adds inertia, not weight; the
weight term vanishes only where g is perpendicular to every u_k, a level base). The remaining six
components (f_y, f_z per leg, along v_k and Z) are the unknowns of the platform's six equations,
which share the loop equations' block structure (kinematics module docstring). Nothing here is
specific to the nominal dimensions or inertias: everything comes from
:class:`~capaman_sim.model.RobotParameters`.

Shapes: crank arrays (..., 3); every result keeps the leading axes. Units: N, N m, SI.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .arrays import namespace
from .kinematics import PlatformMotion, component_last, leg_first, masked, motion_leg_first, per_leg
from .model import RobotParameters


@dataclass
class InverseDynamics:
    """Crank torques and ball-joint forces along a motion."""

    tau: np.ndarray  # (..., 3) input torque per crank (N m): tau_platform + tau_legs
    tau_platform: np.ndarray  # (..., 3) tau_P: share carrying the platform (N m)
    tau_legs: np.ndarray  # (..., 3) tau_M: share moving the leg's own links (N m)
    leg_forces: np.ndarray  # (..., 3, 3) force of leg k on the platform at H_k, world frame (N)
    motion: PlatformMotion
    alpha_dot: np.ndarray  # (..., 3) crank rates the torques belong to (rad/s)

    @property
    def power(self) -> np.ndarray:
        """Actuator power per crank, tau_k alpha_dot_k (W), shape (..., 3)."""
        return self.tau * self.alpha_dot


def _cross(xp, a, b):
    """a x b for component-first arrays (3, ...)."""
    (a0, a1, a2), (b0, b1, b2) = (a[0, ...], a[1, ...], a[2, ...]), (b[0, ...], b[1, ...], b[2, ...])
    return xp.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def _rotate(xp, R, v, transpose=False):
    """R v (or R^T v) for R (3, 3, ...) and v (3, ...) or a constant (3,)."""
    v = xp.reshape(xp.asarray(v), (3,) + (1,) * (R.ndim - 2)) if v.ndim == 1 else v
    return xp.sum(R * v[:, None, ...], axis=0) if transpose else xp.sum(R * v[None, ...], axis=1)


def _body_matvec(xp, matrix, v):
    """Constant 3x3 ``matrix`` times component-first v (3, ...)."""
    return xp.tensordot(xp.asarray(matrix), v, axes=1)


def rnea_leg_first(params: RobotParameters, a, a_dot, a_ddot, wrench=None, check: bool = True):
    """:func:`rnea` on leg-first arrays (3, ...), the layout of
    :meth:`~capaman_sim.trajectory.CubicBSplineTrajectory.sample_leg_first`: returns tau_platform,
    tau_legs (legs, ...), leg forces (legs, xyz, ...) and the
    :class:`~capaman_sim.kinematics.LegFirstMotion`. ``wrench`` is (6, ...) or None.

    Written once for numpy and JAX (:mod:`capaman_sim.arrays`); ``check`` (numpy only) as in
    :func:`~capaman_sim.kinematics.motion_leg_first`."""
    xp = namespace(a, a_dot, a_ddot)
    m = motion_leg_first(params, a, a_dot, a_ddot, check)
    n = a.ndim
    g = xp.reshape(xp.asarray(params.gravity), (3,) + (1,) * (n - 1))
    cg, sg = per_leg(params.radial[:, 0], n, xp), per_leg(params.radial[:, 1], n, xp)  # cos, sin gamma_k
    R, w, w_dot = m.rotation, m.omega, m.omega_dot

    # Platform (eq. 9-10): the wrench about P that the in-plane leg forces must supply.
    a_com = m.acceleration
    com = None
    if params.structure.offset_com:
        com = _rotate(xp, R, params.platform_com)
        a_com = a_com + _cross(xp, w_dot, com) + _cross(xp, w, _cross(xp, w, com))
    momentum_rate = params.platform_mass * (a_com - g)
    w_body, w_dot_body = _rotate(xp, R, w, transpose=True), _rotate(xp, R, w_dot, transpose=True)
    spin = _body_matvec(xp, params.platform_inertia, w_body)
    moment = _rotate(xp, R, _body_matvec(xp, params.platform_inertia, w_dot_body) + _cross(xp, w_body, spin))
    if com is not None:
        moment = moment + _cross(xp, com, momentum_rate)
    g_u = per_leg(params.radial @ params.gravity, n, xp)  # g . u_k
    f_x = per_leg(params.slider_body_mass, n, xp) * g_u - per_leg(params.slider_mass, n, xp) * m.slider_acceleration
    rho = m.blocks.rho
    force = momentum_rate - xp.stack([xp.sum(f_x * cg, axis=0), xp.sum(f_x * sg, axis=0), xp.zeros_like(f_x[0, ...])])
    # minus sum_k rho_k x (f_x,k u_k), with u_k = (cos, sin, 0)
    moment = moment - xp.stack(
        [
            xp.sum(-rho[:, 2, ...] * sg * f_x, axis=0),
            xp.sum(rho[:, 2, ...] * cg * f_x, axis=0),
            xp.sum((rho[:, 0, ...] * sg - rho[:, 1, ...] * cg) * f_x, axis=0),
        ]
    )
    if wrench is not None:
        force, moment = force - wrench[:3, ...], moment - wrench[3:, ...]
    f_y, f_z = m.blocks.solve_transposed(force, moment)
    leg_forces = xp.stack([f_x * cg - f_y * sg, f_x * sg + f_y * cg, f_z], axis=1)  # (legs, xyz, ...)

    b = per_leg(params.crank_length, n, xp)
    cos_a, sin_a = m.cos_alpha, m.sin_alpha
    tau_platform = b * (cos_a * f_z - sin_a * f_y)

    # Legs: J alpha_ddot minus the gravity torque of crank, follower and translating links.
    k_cos, k_sin = per_leg(params.leg_mass_moment[:, 0], n, xp), per_leg(params.leg_mass_moment[:, 1], n, xp)
    g_v, g_z = per_leg(params.tangential @ params.gravity, n, xp), xp.asarray(params.gravity)[2, ...]
    gravity_torque = -g_v * (k_cos * sin_a + k_sin * cos_a) + g_z * (k_cos * cos_a - k_sin * sin_a)
    tau_legs = per_leg(params.leg_inertia, n, xp) * a_ddot - gravity_torque
    return tau_platform, tau_legs, leg_forces, m


def rnea(
    params: RobotParameters, alpha, alpha_dot, alpha_ddot, external_wrench=None, check: bool = True
) -> InverseDynamics:
    """Crank torques for crank angles, rates and accelerations (rad, rad/s, rad/s^2; (..., 3)).

    ``external_wrench`` (..., 6), optional: force (N) and moment about P (N m), world frame,
    applied to the platform besides gravity (F_ext, N_ext of eq. 9). ``check`` as in
    :func:`~capaman_sim.kinematics.platform_motion`; with ``check=False`` entries outside the
    workspace are NaN and ``motion.pose.valid`` says where.
    """
    alpha, alpha_dot, alpha_ddot = np.broadcast_arrays(
        *(np.asarray(x, dtype=float) for x in (alpha, alpha_dot, alpha_ddot))
    )
    wrench = None
    if external_wrench is not None:
        wrench = leg_first(np.broadcast_to(np.asarray(external_wrench, dtype=float), alpha.shape[:-1] + (6,)))
    tau_platform, tau_legs, leg_forces, m = rnea_leg_first(
        params, leg_first(alpha), leg_first(alpha_dot), leg_first(alpha_ddot), wrench, check
    )
    out = lambda x, axes=1: component_last(masked(x, m.valid), axes)  # noqa: E731
    return InverseDynamics(
        tau=out(tau_platform + tau_legs),
        tau_platform=out(tau_platform),
        tau_legs=out(tau_legs),
        leg_forces=out(leg_forces, 2),
        motion=m.public(),
        alpha_dot=alpha_dot,
    )


def gravity_torques(params: RobotParameters, alpha) -> np.ndarray:
    """Crank torques (N m, (..., 3)) that hold the mechanism still at ``alpha`` (rad)."""
    zero = np.zeros_like(np.asarray(alpha, dtype=float))
    return rnea(params, alpha, zero, zero).tau
