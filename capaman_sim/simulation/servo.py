"""The crank servos' bandwidth on this mechanism: their poles, the timestep they allow, and how
long the servo takes to answer the step in planned acceleration at the start of a motion.

Linearised about a pose alpha (rad, (3,)), the cranks see the **reduced inertia**
M_red(alpha) = d tau / d alpha_ddot (kg m^2, 3 x 3, symmetric): the Newton-Euler torque's
dependence on the crank accelerations, which is MuJoCo's mass matrix projected on the crank
coordinates (N^T M N, N the joint velocities per unit crank rate); the two agree to round-off on
every model the reader accepts. In the modal coordinates of M_red a PD servo with gains kp
(N m/rad) and kv (N m s/rad) gives, per modal inertia mu (an eigenvalue of M_red),

    mu s^2 + kv s + kp = 0,   omega_n = sqrt(kp / mu),   zeta = kv / (2 sqrt(kp mu)),

poles lambda = -zeta omega_n +- omega_n sqrt(zeta^2 - 1). Two numbers follow (:func:`servo_poles`):

* the **fastest pole** max |lambda| (omega_n when zeta <= 1, omega_n (zeta + sqrt(zeta^2 - 1))
  when overdamped), which bounds the timestep h (:func:`check_timestep`). RK4 is stable up to
  |lambda| h = 2.785 but loses accuracy long before: its one-step factor for a mode
  exp(lambda h), 1 + z + z^2/2 + z^3/6 + z^4/24 at z = lambda h, is 0.37 % off at |z| = 0.77 (the
  default servo's fastest pole, zeta 0.51, at 0.5 ms), 1.6 % at 1.01 and 3.6 % at 1.16 (0.65 and
  0.75 ms; on the negative real axis 0.43 %, 1.9 % and 4.7 %). The feedback-alone torque figure
  of the five optima of ``capaman reproduce`` follows: its worst case is 6.1e-3 at |lambda| h = 0.77,
  7.7e-3 at 1.0 and 1.05e-2, beyond its 1 % tolerance, at 1.16 (kp 10000, kv 9.5 at 0.5, 0.65
  and 0.75 ms; measured). A replay refuses max |lambda| h > :data:`MAX_LAMBDA_H` = 1;
* the **slowest decay rate** sigma_min = min over the modes of zeta omega_n (zeta <= 1) or
  omega_n (zeta - sqrt(zeta^2 - 1)) (zeta > 1), which sets how long the servo's answer to a
  disturbance lasts.

The start window (:func:`start_window`). A spline with zero end rates but not zero end
accelerations starts with a jump of the planned torque, d tau_0 = tau(0+) - tau_gravity(alpha_0) =
M_red alpha_ddot(0+): the servo, holding the start pose with the gravity torque, cannot follow it
at once, and its torque error decays from |d tau_0| as exp(-sigma_min t). It is below ``level``
(N m) after

    t_w = max(0, ln(|d tau_0| / level)) / sigma_min,

which is zero for a trajectory that also starts with zero acceleration (``--rest accel``).
"""

from __future__ import annotations

import numpy as np

from ..dynamics import gravity_torques, rnea

MAX_LAMBDA_H = 1.0  # largest max|lambda| h at which RK4 keeps a servo accurate (module docstring)
POSES = 41  # poses along a trajectory at which the reduced inertia is evaluated


def reduced_inertia(params, alpha) -> np.ndarray:
    """M_red (kg m^2, (..., 3, 3)) at crank angles ``alpha`` (rad, (..., 3)): the Newton-Euler
    torque per unit crank acceleration at rest, symmetrised (it is symmetric to round-off)."""
    alpha = np.asarray(alpha, dtype=float)
    unit = np.concatenate([np.zeros((1, 3)), np.eye(3)])  # at rest, then one unit acceleration per crank
    tau = rnea(params, alpha[..., None, :], np.zeros(3), unit).tau  # (..., 4, 3)
    columns = tau[..., 1:, :] - tau[..., :1, :]  # [..., k, j] = M_red[j, k]
    return 0.5 * (columns + np.swapaxes(columns, -1, -2))


def servo_poles(params, alpha, gains) -> tuple[float, float]:
    """(max |lambda|, sigma_min) in 1/s of a PD servo with ``gains`` (``kp``, ``kv``) over the poses
    ``alpha`` (rad, (..., 3)): the fastest pole and the slowest decay rate (module docstring)."""
    mu = np.linalg.eigvalsh(reduced_inertia(params, alpha)).ravel()
    kp, kv = float(gains.kp), float(gains.kv)
    if kp <= 0 and kv <= 0:  # open loop: no servo
        return 0.0, 0.0
    disc = kv**2 - 4.0 * kp * mu  # of mu s^2 + kv s + kp
    root = np.sqrt(np.abs(disc))
    fastest = np.where(disc > 0, (kv + root) / (2 * mu), np.sqrt(kp / mu))
    slowest = np.where(disc > 0, (kv - root) / (2 * mu), kv / (2 * mu))
    return float(np.max(fastest)), float(np.min(slowest))


def trajectory_poses(trajectory, samples: int = POSES) -> np.ndarray:
    """Crank angles (samples, 3) along ``trajectory`` (rad), ends included."""
    return trajectory(np.linspace(0.0, float(trajectory.duration), samples))


def timestep_limit(params, trajectory, gains) -> float:
    """The largest timestep (s) at which ``gains`` keep max |lambda| h <= :data:`MAX_LAMBDA_H`
    along ``trajectory`` (inf without a servo)."""
    fastest, _ = servo_poles(params, trajectory_poses(trajectory), gains)
    return MAX_LAMBDA_H / fastest if fastest > 0 else np.inf


def check_timestep(params, trajectory, gains, timestep: float, label: str = "servo"):
    """Raise :class:`~capaman_sim.errors.CapamanError`, in one line naming the allowed range, if
    ``timestep`` (s) is too large for a PD servo with ``gains`` along ``trajectory``."""
    from ..errors import CapamanError

    limit = timestep_limit(params, trajectory, gains)
    if timestep > limit:
        raise CapamanError(
            f"timestep {1e3 * timestep:g} ms is too large for the {label} (kp {gains.kp:g} N m/rad, kv {gains.kv:g} "
            f"N m s/rad): its fastest pole on this trajectory gives |lambda| h = {MAX_LAMBDA_H * timestep / limit:.2f} "
            f"> {MAX_LAMBDA_H:g}, beyond which the integrator no longer follows it accurately; "
            "use a timestep of at most "
            f"{1e3 * limit:.3f} ms"
        )


def start_jump(params, trajectory) -> float:
    """max_k |d tau_0,k| (N m): the jump of the planned torque at the start, tau(0+) minus the
    gravity torque that holds the start pose."""
    start = np.zeros(1)
    alpha, rate, accel = (trajectory(start, d)[0] for d in range(3))
    return float(np.max(np.abs(rnea(params, alpha, rate, accel).tau - gravity_torques(params, alpha))))


def start_window(params, trajectory, gains, level: float) -> float:
    """t_w (s): how long a PD servo with ``gains`` needs before its answer to the start jump has
    decayed below ``level`` (N m), t_w = max(0, ln(|d tau_0| / level)) / sigma_min (module
    docstring); 0 when the trajectory starts with zero acceleration."""
    jump = start_jump(params, trajectory)
    if jump <= level:
        return 0.0
    _, slowest = servo_poles(params, trajectory_poses(trajectory), gains)
    return float(np.log(jump / level) / slowest)
