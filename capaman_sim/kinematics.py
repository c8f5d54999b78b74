"""Closed-form kinematics of the CaPaMan (paper eq. 1-5) and its velocity and acceleration maps.

Conventions (``docs/mechanism.md``): leg k's coupler top is at (y_k, z_k) = (b cos alpha_k,
b sin alpha_k + h) in leg frame k (eq. 3); the ball joint H_k = P + r_p R u_k must lie there, with
the slider travel s_k its leg-frame x. R is eq. (5), Euler angles theta (Z), phi (tilt, Y'),
psi (Z_P); the level pose is phi = 90 deg.

The velocity and acceleration maps solve the six loop equations, linear in the platform's twist,
in closed form (:class:`~capaman_sim.loop_blocks.LoopBlocks`).

Every function is vectorised: angles have shape (..., 3) (any leading batch and time axes) and
results carry the same leading axes. Internally arrays are leg- or component-first, (3, ...), so
that every operation runs on whole contiguous blocks. Units: m, rad, s.

One implementation for numpy and JAX (:mod:`capaman_sim.arrays`): the internal leg-first
functions (:func:`closed_form`, :func:`motion_leg_first`) take their array namespace from their
inputs and are differentiable wherever the mechanism is (the level
platform included: the closed form below has no sqrt(num^2 + den^2) and no division by it).
They never raise on data; the public functions check on numpy arrays after computing, and keep
every error message.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .arrays import Array, namespace, safe_sqrt
from .errors import WorkspaceError
from .loop_blocks import LoopBlocks
from .model import RobotParameters

SQRT3 = float(np.sqrt(3.0))
RANGE_SLACK = 1e-9  # rad: round-off allowed at a joint limit


def _floats(xp, x):
    """``x`` as a float64 array of namespace ``xp`` (lists and scalars included)."""
    return xp.asarray(x, dtype=xp.float64)


def leg_coordinates(params: RobotParameters, alpha):
    """Coupler-top coordinates (y_k, z_k) of eq. (3), each of shape (..., 3) (m)."""
    xp = namespace(alpha)
    alpha = _floats(xp, alpha)
    return (params.crank_length * xp.cos(alpha), params.crank_length * xp.sin(alpha) + params.bar_height)


def euler_rotation(theta, phi, psi):
    """Rotation matrix of eq. (5), shape (..., 3, 3), from Euler angles of shape (...) (rad)."""
    xp = namespace(theta, phi, psi)
    theta, phi, psi = (_floats(xp, a) for a in (theta, phi, psi))
    ct, st, cf, sf, cp, sp = (xp.cos(theta), xp.sin(theta), xp.cos(phi), xp.sin(phi), xp.cos(psi), xp.sin(psi))
    return xp.stack(
        [
            xp.stack([ct * sf * cp - st * sp, -ct * sf * sp - st * cp, ct * cf], axis=-1),
            xp.stack([st * sf * cp + ct * sp, -st * sf * sp + ct * cp, st * cf], axis=-1),
            xp.stack([-cf * cp, cf * sp, sf], axis=-1),
        ],
        axis=-2,
    )


def per_leg(values, ndim: int, xp=np):
    """A per-leg parameter (3,) shaped to broadcast against leg-first arrays (3, ...)."""
    return xp.reshape(xp.asarray(values), (3,) + (1,) * (ndim - 1))


def leg_first(x) -> np.ndarray:
    """Public (..., 3) arrays to the internal leg-first layout (3, ...), contiguous: every later
    operation then works on whole contiguous blocks."""
    return np.ascontiguousarray(np.moveaxis(np.asarray(x, dtype=float), -1, 0))


def masked(x: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """NaN where not ``valid`` (..., broadcast over the leading component axes)."""
    return x if np.all(valid) else np.where(valid, x, np.nan)


def component_last(x: np.ndarray, axes: int = 1) -> np.ndarray:
    """Component-first internal arrays (k, ..., ) to the public component-last layout (a view)."""
    return np.moveaxis(x, tuple(range(axes)), tuple(range(-axes, 0)))


@dataclass
class PlatformPose:
    """Platform pose for crank angles of shape (..., 3)."""

    position: np.ndarray  # (..., 3) P in the world frame (m)
    rotation: np.ndarray  # (..., 3, 3) R of eq. (5): platform frame to world
    valid: np.ndarray  # (...) bool: the angles can be assembled (and lie in the crank range)

    @property
    def euler(self) -> np.ndarray:
        """(..., 3) theta, phi, psi (rad) of eq. (5), recovered from R; at the level pose
        (phi = 90 deg, where only theta + psi is defined) psi = 0. Near it theta and psi are
        ill-conditioned by nature: use ``rotation``."""
        R = self.rotation
        cos_phi = np.hypot(R[..., 0, 2], R[..., 1, 2])
        level = cos_phi < 1e-12
        theta = np.where(level, np.arctan2(R[..., 1, 0], R[..., 0, 0]), np.arctan2(R[..., 1, 2], R[..., 0, 2]))
        psi = np.where(level, 0.0, np.arctan2(R[..., 2, 1], -R[..., 2, 0]))
        return np.stack([theta, np.arctan2(R[..., 2, 2], cos_phi), psi], axis=-1)


def _describe(alpha_row) -> str:
    return "(" + ", ".join(f"{np.degrees(a):.3f}" for a in alpha_row) + ") deg"


def _raise_first_invalid(alpha, valid, reason_of):
    """alpha is leg-first (3, ...), valid (...)."""
    index = tuple(np.argwhere(~valid)[0])
    row = alpha[(slice(None),) + index]
    raise WorkspaceError(f"crank angles {_describe(row)} are outside the workspace: {reason_of(index)}")


@dataclass
class ClosedForm:
    """The closed form of eq. (1)-(3), (5) at leg-first angles (3, ...), with what its checks
    need: position (3, ...), R (3, 3, ...), valid (...), and the terms that say why a sample is
    not (``outside`` (legs, ...) per leg, ``cos2_phi`` and ``sin_sum`` (...))."""

    position: Array
    rotation: Array
    valid: Array
    in_range: Array
    outside: Array
    cos2_phi: Array
    sin_sum: Array

    def check(self, params: RobotParameters, alpha) -> None:
        """Raise :class:`WorkspaceError` naming the first sample that is not valid (numpy)."""
        if np.all(self.valid):
            return

        def reason(index):
            row = alpha[(slice(None),) + index]
            if not np.all(np.isfinite(row)):
                return "not a finite number"
            if not self.in_range[index]:
                leg = int(np.argmax(self.outside[(slice(None),) + index]))
                return (
                    f"alpha_{leg + 1} leaves the crank range [{np.degrees(params.crank_range[leg, 0]):.1f}, "
                    f"{np.degrees(params.crank_range[leg, 1]):.1f}] deg of the model"
                    f"{params.crank_range_source(leg)}"
                )
            if self.cos2_phi[index] > 1.0:
                return (
                    f"the legs' heights differ too much to tilt the platform "
                    f"(cos phi = {np.sqrt(self.cos2_phi[index]):.4f} > 1)"
                )
            return f"the legs cannot turn the platform that far (sin(theta + psi) = {self.sin_sum[index]:.4f})"

        _raise_first_invalid(alpha, self.valid, reason)


def closed_form(params: RobotParameters, alpha, cos_a=None, sin_a=None) -> ClosedForm:
    """Closed-form pose for leg-first angles (3, ...) (numpy or JAX; never raises).

    Eq. (2) gives cos phi (cos psi, sin psi) directly: with N = cos phi sin psi =
    sqrt(3)(z2 - z3) / (3 r_p) and D = cos phi cos psi = (z2 + z3 - 2 z1) / (3 r_p) (psi in its
    true quadrant, not the principal value of the printed tg^-1), cos^2 phi = N^2 + D^2, and
    sin sigma of sigma = theta + psi from its second line, sin sigma = 2 (y1 + y2 + y3) q / (3 r_p)
    with q = 1 / (1 + sin phi). Every entry of R and P is then a polynomial in
    (N, D, sin phi, q, cos sigma, sin sigma), using 1 - sin phi = cos^2 phi q: cos psi and sin psi
    are never needed on their own, so the level platform (N = D = 0, where psi alone is
    undefined) is a regular point of the formula and of its derivative. ``cos_a``, ``sin_a``: cos
    and sin of ``alpha`` when the caller has them already.
    """
    xp = namespace(alpha)
    n = alpha.ndim
    cos_a = xp.cos(alpha) if cos_a is None else cos_a
    sin_a = xp.sin(alpha) if sin_a is None else sin_a
    y = per_leg(params.crank_length, n, xp) * cos_a
    z = per_leg(params.crank_length, n, xp) * sin_a + per_leg(params.bar_height, n, xp)
    y1, y2, y3, z1, z2, z3 = y[0, ...], y[1, ...], y[2, ...], z[0, ...], z[1, ...], z[2, ...]
    r_p = params.platform_radius
    N = SQRT3 * (z2 - z3) / (3.0 * r_p)
    D = (z2 + z3 - 2.0 * z1) / (3.0 * r_p)
    cos2_phi = N * N + D * D
    sin_phi = safe_sqrt(xp, 1.0 - cos2_phi)
    q = 1.0 / (1.0 + sin_phi)
    sin_sum = 2.0 * (y1 + y2 + y3) * q / (3.0 * r_p)
    cos_sum = safe_sqrt(xp, 1.0 - sin_sum * sin_sum)
    DDq, NNq, NDq = D * D * q, N * N * q, N * D * q
    r10 = sin_sum * (1.0 - DDq) + cos_sum * NDq
    rotation = xp.stack(
        [
            xp.stack(
                [
                    cos_sum * (1.0 - DDq) - sin_sum * NDq,
                    cos_sum * NDq - sin_sum * (1.0 - NNq),
                    cos_sum * D + sin_sum * N,
                ]
            ),
            xp.stack([r10, cos_sum * (1.0 - NNq) + sin_sum * NDq, sin_sum * D - cos_sum * N]),
            xp.stack([-D, N, sin_phi]),
        ]
    )
    x = (y3 - y2) / SQRT3 - 0.5 * r_p * (cos_sum * (DDq - NNq) + 2.0 * sin_sum * NDq)
    position = xp.stack([x, y1 - r_p * r10, (z1 + z2 + z3) / 3.0])

    lower, upper = per_leg(params.crank_range[:, 0], n, xp), per_leg(params.crank_range[:, 1], n, xp)
    outside = (alpha < lower - RANGE_SLACK) | (alpha > upper + RANGE_SLACK) | ~xp.isfinite(alpha)
    in_range = ~xp.any(outside, axis=0)
    valid = in_range & (cos2_phi <= 1.0) & (xp.abs(sin_sum) <= 1.0)
    return ClosedForm(position, rotation, valid, in_range, outside, cos2_phi, sin_sum)


def _forward(params: RobotParameters, alpha: np.ndarray, check: bool, cos_a=None, sin_a=None):
    """:func:`closed_form` as position, R and valid; ``check`` raises on the first invalid sample."""
    form = closed_form(params, alpha, cos_a, sin_a)
    if check:
        form.check(params, alpha)
    return form.position, form.rotation, form.valid


def forward_kinematics(params: RobotParameters, alpha, check: bool = True) -> PlatformPose:
    """Platform pose from crank angles by the closed form of eq. (1)-(3), (5).

    ``alpha`` (rad) has shape (..., 3). The working assembly mode is taken: phi <= 90 deg (the
    '+' of eq. 2), theta + psi in [-90, 90] deg, and psi in its true quadrant rather than the
    principal value of the printed ``tg^-1`` (``docs/mechanism.md``).

    With ``check`` a :class:`WorkspaceError` names the first set of angles that cannot be
    assembled or leaves the crank range of the model; otherwise those entries are NaN and
    ``valid`` is False there.
    """
    alpha = np.asarray(alpha, dtype=float)
    if alpha.shape[-1:] != (3,):
        raise WorkspaceError(f"crank angles must have 3 components per sample, got shape {alpha.shape}")
    position, rotation, valid = _forward(params, leg_first(alpha), check)
    return PlatformPose(
        position=component_last(masked(position, valid)),
        rotation=component_last(masked(rotation, valid), 2),
        valid=valid,
    )


def ball_joint_offsets(params: RobotParameters, rotation):
    """rho_k = r_p R u_k, the ball joints relative to P in the world frame, shape (..., 3, 3)
    (leg, xyz), from rotations of shape (..., 3, 3)."""
    xp = namespace(rotation)
    # u_k in the platform frame equals the world u_k (H_1 on X_P, 120 deg apart): rho[k, i] = r_p R[i, j] u_k[j]
    return params.platform_radius * (xp.asarray(params.radial) @ xp.matrix_transpose(_floats(xp, rotation)))


def _ball_joints(params: RobotParameters, position, rotation):
    """H_k in the world frame, (..., 3, 3) (leg, xyz), and the namespace."""
    xp = namespace(position, rotation)
    return _floats(xp, position)[..., None, :] + ball_joint_offsets(params, rotation), xp


def loop_residual(params: RobotParameters, alpha, position, rotation):
    """Loop-closure residual (m), shape (..., 3, 2): for each leg, the ball joint H_k's leg-frame
    (y, z) minus the coupler top (y_k, z_k). Zero for a consistent pose."""
    y, z = leg_coordinates(params, alpha)
    h, xp = _ball_joints(params, position, rotation)
    return xp.stack([xp.sum(h * xp.asarray(params.tangential), axis=-1) - y, h[..., 2] - z], axis=-1)


def slider_travel(params: RobotParameters, position, rotation):
    """s_k, the leg-frame x of each ball joint H_k (m), shape (..., 3)."""
    h, xp = _ball_joints(params, position, rotation)
    return xp.sum(h * xp.asarray(params.radial), axis=-1) - params.fixed_radius


def inverse_kinematics(params: RobotParameters, position, rotation, tol: float = 1e-9) -> np.ndarray:
    """Crank angles (rad, shape (..., 3)) that put the platform at ``position`` (..., 3) with
    ``rotation`` (..., 3, 3).

    The CaPaMan has 3 degrees of freedom, so only poses on its 3-dimensional manifold can be
    reached: each ball joint must be at distance b from its crank pivot line in its leg plane.
    A pose off the manifold by more than ``tol`` (m) raises :class:`WorkspaceError` (numpy: it
    checks the data).
    """
    h, _ = _ball_joints(params, np.asarray(position, dtype=float), np.asarray(rotation, dtype=float))
    y = np.sum(h * params.tangential, axis=-1)
    dz = h[..., 2] - params.bar_height
    error = np.abs(np.hypot(y, dz) - params.crank_length)
    if not np.all(error <= tol):
        index = tuple(np.argwhere(~(error <= tol))[0])
        raise WorkspaceError(
            f"pose is not reachable: ball joint H_{index[-1] + 1} is "
            f"{error[index]:.3e} m off its leg's circle of radius b"
        )
    return np.arctan2(dz, y)


@dataclass
class PlatformMotion:
    """Platform pose, twist and its derivative for crank motion of shape (..., 3).

    Linear quantities refer to the point P, angular ones are in the world frame.
    """

    pose: PlatformPose
    velocity: np.ndarray  # (..., 3) dP/dt (m/s)
    angular_velocity: np.ndarray  # (..., 3) omega (rad/s)
    acceleration: np.ndarray  # (..., 3) d^2P/dt^2 (m/s^2)
    angular_acceleration: np.ndarray  # (..., 3) d omega/dt (rad/s^2)
    slider: np.ndarray  # (..., 3) s_k (m)
    slider_velocity: np.ndarray  # (..., 3) (m/s)
    slider_acceleration: np.ndarray  # (..., 3) (m/s^2)

    @property
    def twist(self) -> np.ndarray:
        """(..., 6): dP/dt then omega."""
        return np.concatenate([self.velocity, self.angular_velocity], axis=-1)


@dataclass
class LegFirstMotion:
    """Component-first results of :func:`motion_leg_first` (leading axis: component or leg), the
    layout the vectorised dynamics works in."""

    position: Array  # (3, ...)
    rotation: Array  # (3, 3, ...)
    valid: Array  # (...)
    velocity: Array
    omega: Array
    acceleration: Array
    omega_dot: Array
    slider: Array  # (legs, ...)
    slider_velocity: Array
    slider_acceleration: Array
    blocks: LoopBlocks
    cos_alpha: Array  # (legs, ...)
    sin_alpha: Array

    def public(self) -> PlatformMotion:
        """The public, component-last view (NaN where the pose is not valid)."""
        out = lambda x, axes=1: component_last(masked(x, self.valid), axes)  # noqa: E731
        return PlatformMotion(
            pose=PlatformPose(out(self.position), out(self.rotation, 2), self.valid),
            velocity=out(self.velocity),
            angular_velocity=out(self.omega),
            acceleration=out(self.acceleration),
            angular_acceleration=out(self.omega_dot),
            slider=out(self.slider),
            slider_velocity=out(self.slider_velocity),
            slider_acceleration=out(self.slider_acceleration),
        )


def _cos_sin(params: RobotParameters, alpha):
    """cos and sin of crank angles. Where the model's crank range lies inside (0, pi), as the
    CaPaMan's does (the crank stays above its base), sin = sqrt(1 - cos^2) is exact to round-off
    and costs half of a second transcendental call; angles outside the range are invalid anyway."""
    xp = namespace(alpha)
    cos_a = xp.cos(alpha)
    if params.structure.sin_from_cos:
        return cos_a, safe_sqrt(xp, 1.0 - cos_a * cos_a)
    return cos_a, xp.sin(alpha)


def motion_leg_first(params: RobotParameters, alpha, alpha_dot, alpha_ddot, check: bool) -> LegFirstMotion:
    """Platform motion for leg-first crank arrays (3, ...); see :func:`platform_motion`.

    Written once for numpy and JAX; ``check`` (numpy only) raises after the computation, on the
    first sample outside the workspace, singular or beyond a slider's range, in that order."""
    xp = namespace(alpha, alpha_dot, alpha_ddot)
    n = alpha.ndim
    cos_a, sin_a = _cos_sin(params, alpha)
    form = closed_form(params, alpha, cos_a, sin_a)
    position, rotation = form.position, form.rotation
    b = per_leg(params.crank_length, n, xp)
    y_dot, z_dot = -b * sin_a * alpha_dot, b * cos_a * alpha_dot
    y_ddot = -b * (cos_a * alpha_dot**2 + sin_a * alpha_ddot)
    z_ddot = b * (cos_a * alpha_ddot - sin_a * alpha_dot**2)

    cg, sg = per_leg(params.radial[:, 0], n + 1, xp), per_leg(params.radial[:, 1], n + 1, xp)  # cos, sin gamma_k
    cg1, sg1 = cg[:, 0, ...], sg[:, 0, ...]
    rho = params.platform_radius * (rotation[None, :, 0, ...] * cg + rotation[None, :, 1, ...] * sg)  # (legs, xyz, ...)
    blocks = LoopBlocks(R=rotation, rho=rho, r_p=params.platform_radius, cos_g=cg1, sin_g=sg1, xp=xp)

    def along_u(w, base):
        """(base + w x rho_k) . u_k for every leg (u_k has no z component)."""
        return (base[0, ...] + w[1, ...] * rho[:, 2, ...] - w[2, ...] * rho[:, 1, ...]) * cg1 + (
            base[1, ...] + w[2, ...] * rho[:, 0, ...] - w[0, ...] * rho[:, 2, ...]
        ) * sg1

    velocity, omega = blocks.solve(y_dot, z_dot)
    # w x (w x rho_k) = w (w . rho_k) - rho_k |w|^2
    centripetal = omega[None, ...] * xp.sum(omega[None, ...] * rho, axis=1)[:, None, ...] - rho * xp.sum(
        omega**2, axis=0
    )
    acceleration, omega_dot = blocks.solve(
        y_ddot - (centripetal[:, 1, ...] * cg1 - centripetal[:, 0, ...] * sg1), z_ddot - centripetal[:, 2, ...]
    )
    rho_u = rho[:, 0, ...] * cg1 + rho[:, 1, ...] * sg1
    slider = position[0, ...] * cg1 + position[1, ...] * sg1 + rho_u - per_leg(params.fixed_radius, n, xp)
    beyond = (slider < per_leg(params.slider_range[:, 0], n, xp) - RANGE_SLACK) | (
        slider > per_leg(params.slider_range[:, 1], n, xp) + RANGE_SLACK
    )
    if check:
        form.check(params, alpha)
        if not np.all(blocks.regular):
            _raise_first_invalid(
                alpha, blocks.regular, lambda i: "singular pose: the cranks do not determine the platform's motion"
            )
        if np.any(beyond):

            def reason(index):
                leg = int(np.argmax(beyond[(slice(None),) + index]))
                lo, hi = params.slider_range[leg]
                return (
                    f"slider {leg + 1} would travel to s = {slider[(leg,) + index]:.4f} m, beyond its range "
                    f"[{lo:.3f}, {hi:.3f}] m"
                )

            _raise_first_invalid(alpha, ~np.any(beyond, axis=0), reason)
    valid = form.valid & blocks.regular & ~xp.any(beyond, axis=0)
    slider_acceleration = along_u(omega_dot, acceleration) + centripetal[:, 0, ...] * cg1 + centripetal[:, 1, ...] * sg1
    return LegFirstMotion(
        position=position,
        rotation=rotation,
        valid=valid,
        velocity=velocity,
        omega=omega,
        acceleration=acceleration,
        omega_dot=omega_dot,
        slider=slider,
        slider_velocity=along_u(omega, velocity),
        slider_acceleration=slider_acceleration,
        blocks=blocks,
        cos_alpha=cos_a,
        sin_alpha=sin_a,
    )


def platform_motion(params: RobotParameters, alpha, alpha_dot, alpha_ddot, check: bool = True) -> PlatformMotion:
    """Pose, twist and twist derivative of the platform from crank angles, rates and accelerations
    (rad, rad/s, rad/s^2; each of shape (..., 3)), by differentiating the loop equations.

    With ``check``, angles outside the workspace and singular poses (where the cranks do not
    determine the platform's twist) raise :class:`WorkspaceError`; otherwise the affected entries
    are NaN and ``pose.valid`` is False there.
    """
    alpha, alpha_dot, alpha_ddot = np.broadcast_arrays(
        *(np.asarray(x, dtype=float) for x in (alpha, alpha_dot, alpha_ddot))
    )
    return motion_leg_first(params, leg_first(alpha), leg_first(alpha_dot), leg_first(alpha_ddot), check).public()


def rotation_to_quaternion(rotation: np.ndarray) -> np.ndarray:
    """Unit quaternions (w, x, y, z) with w >= 0, shape (..., 4), of rotations (..., 3, 3)."""
    from scipy.spatial.transform import Rotation

    r = np.asarray(rotation, dtype=float)
    flat = Rotation.from_matrix(r.reshape(-1, 3, 3)).as_quat(canonical=True, scalar_first=True)
    return flat.reshape(r.shape[:-2] + (4,))
