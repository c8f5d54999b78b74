"""MuJoCo states of the closed-chain model: built from the analytic motion, or closed by MuJoCo.

Two independent ways to put the MJCF model in a configuration with its loops closed:

* :func:`mjcf_state` writes qpos and qvel of every joint (passive ones included) from the
  analytic kinematics: crank alpha, coupler -alpha (it stays horizontal), follower alpha, slider
  s, platform pose and twist (and :func:`mjcf_acceleration` their qacc);
* :func:`close_loops` holds the cranks at alpha and solves the model's own equality constraints
  by Gauss-Newton on MuJoCo's site positions and Jacobians, by continuation from the home
  keyframe (a parallelogram has a crossed branch: never jump there from far away).

Comparing the two is the test that the MJCF and the closed form describe the same machine.
"""

from __future__ import annotations

import mujoco
import numpy as np

from ..errors import ModelError, WorkspaceError
from ..kinematics import PlatformMotion, rotation_to_quaternion
from ..model import RobotParameters

HOME_KEY = "home"


def mjcf_state(params: RobotParameters, alpha, alpha_dot, motion: PlatformMotion):
    """qpos (..., nq) and qvel (..., nv) of the MJCF for crank angles and rates (..., 3) whose
    platform motion is ``motion`` (from :func:`~capaman_sim.kinematics.platform_motion`)."""
    layout = params.layout
    alpha = np.asarray(alpha, dtype=float)
    qpos = np.zeros(alpha.shape[:-1] + (layout.nq,))
    qpos[..., layout.crank_qpos] = alpha
    qpos[..., layout.coupler_qpos] = layout.coupler_ref - (alpha - layout.crank_ref)
    qpos[..., layout.follower_qpos] = alpha
    qpos[..., layout.slider_qpos] = motion.slider
    p = layout.platform_qpos
    qpos[..., p : p + 3] = motion.pose.position
    qpos[..., p + 3 : p + 7] = rotation_to_quaternion(motion.pose.rotation)
    return qpos, mjcf_velocity(params, np.broadcast_to(np.asarray(alpha_dot, dtype=float), alpha.shape), motion)


def mjcf_velocity(params: RobotParameters, alpha_dot, motion: PlatformMotion) -> np.ndarray:
    """qvel (..., nv) of the MJCF for crank rates (..., 3) along ``motion`` (the qvel of
    :func:`mjcf_state`)."""
    layout = params.layout
    alpha_dot = np.asarray(alpha_dot, dtype=float)
    qvel = np.zeros(alpha_dot.shape[:-1] + (layout.nv,))
    qvel[..., layout.crank_dof] = alpha_dot
    qvel[..., layout.coupler_dof] = -alpha_dot
    qvel[..., layout.follower_dof] = alpha_dot
    qvel[..., layout.slider_dof] = motion.slider_velocity
    d = layout.platform_dof
    qvel[..., d : d + 3] = motion.velocity
    # a free joint's angular velocity is expressed in the body frame
    qvel[..., d + 3 : d + 6] = np.einsum("...ji,...j->...i", motion.pose.rotation, motion.angular_velocity)
    return qvel


def mjcf_acceleration(params: RobotParameters, alpha, alpha_ddot, motion: PlatformMotion) -> np.ndarray:
    """qacc (..., nv) of the MJCF for crank accelerations (..., 3) along ``motion``."""
    layout = params.layout
    alpha_ddot = np.asarray(alpha_ddot, dtype=float)
    qacc = np.zeros(alpha_ddot.shape[:-1] + (layout.nv,))
    qacc[..., layout.crank_dof] = alpha_ddot
    qacc[..., layout.coupler_dof] = -alpha_ddot
    qacc[..., layout.follower_dof] = alpha_ddot
    qacc[..., layout.slider_dof] = motion.slider_acceleration
    d = layout.platform_dof
    R = motion.pose.rotation
    qacc[..., d : d + 3] = motion.acceleration
    # d/dt (R^T w) = R^T w_dot: the R_dot^T w term vanishes (R_dot^T w = -R^T (w x w))
    qacc[..., d + 3 : d + 6] = np.einsum("...ji,...j->...i", R, motion.angular_acceleration)
    return qacc


def connect_sites(model: mujoco.MjModel) -> list[tuple[int, int]]:
    """(site1, site2) of each connect equality of ``model``, in order; raises
    :class:`~capaman_sim.errors.ModelError` for a connect between bodies."""
    pairs = []
    for e in range(model.neq):
        if model.eq_type[e] != mujoco.mjtEq.mjEQ_CONNECT:
            continue
        if model.eq_objtype[e] != mujoco.mjtObj.mjOBJ_SITE:
            name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_EQUALITY, e)
            raise ModelError(
                f"connect '{name}' must be site-based (site1/site2): body connects hide a mis-assembled pose"
            )
        pairs.append((model.eq_obj1id[e], model.eq_obj2id[e]))
    return pairs


def loop_constraints(model: mujoco.MjModel, data: mujoco.MjData, jacobian: bool = True):
    """Residual (3 n,) m of the model's ``n`` connect constraints (site1 - site2) at ``data``'s
    kinematics (call ``mj_kinematics`` and ``mj_comPos`` first) and its Jacobian (3 n, nv), or
    None for it when ``jacobian`` is False."""
    pairs = connect_sites(model)
    residual = np.concatenate([data.site_xpos[a] - data.site_xpos[b] for a, b in pairs])
    if not jacobian:
        return residual, None
    rows = []
    jac_a, jac_b = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    for a, b in pairs:
        mujoco.mj_jacSite(model, data, jac_a, None, a)
        mujoco.mj_jacSite(model, data, jac_b, None, b)
        rows.append(jac_a - jac_b)
    return residual, np.vstack(rows)


def loop_violation(model: mujoco.MjModel, qpos) -> np.ndarray:
    """Largest connect-constraint error (m) of each configuration in ``qpos`` (..., nq)."""
    qpos = np.asarray(qpos, dtype=float)
    data = mujoco.MjData(model)
    flat = qpos.reshape(-1, model.nq)
    out = np.empty(len(flat))
    for i, q in enumerate(flat):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        residual, _ = loop_constraints(model, data, jacobian=False)
        out[i] = np.max(np.linalg.norm(residual.reshape(-1, 3), axis=1))
    return out.reshape(qpos.shape[:-1])


def home_qpos(model: mujoco.MjModel) -> np.ndarray:
    """The home keyframe's qpos (qpos0 where the model has no such keyframe)."""
    key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, HOME_KEY)
    return model.key_qpos[key].copy() if key >= 0 else model.qpos0.copy()


def close_loops(
    model: mujoco.MjModel,
    params: RobotParameters,
    alpha,
    tol: float = 1e-13,
    max_step: float = np.radians(2.0),
    start_qpos=None,
) -> np.ndarray:
    """qpos with the cranks at ``alpha`` (rad, (3,)) and every loop closed by MuJoCo itself.

    Starts from ``start_qpos`` (default: the home keyframe), moves the cranks towards ``alpha`` in
    steps of at most ``max_step`` and after each step solves the connect constraints for the
    passive joints by Gauss-Newton until the residual is below ``tol`` (m).
    """
    data = mujoco.MjData(model)
    data.qpos[:] = home_qpos(model) if start_qpos is None else start_qpos
    cranks = params.layout.crank_qpos
    passive = np.setdiff1d(np.arange(model.nv), params.layout.crank_dof)
    alpha = np.asarray(alpha, dtype=float)
    start = data.qpos[cranks].copy()
    steps = max(1, int(np.ceil(np.max(np.abs(alpha - start)) / max_step)))
    for step in range(1, steps + 1):
        data.qpos[cranks] = start + (alpha - start) * step / steps
        for _ in range(50):
            mujoco.mj_kinematics(model, data)
            mujoco.mj_comPos(model, data)
            residual, jac = loop_constraints(model, data)
            if np.max(np.abs(residual)) < tol:
                break
            dq = np.zeros(model.nv)
            dq[passive] = -np.linalg.lstsq(jac[:, passive], residual, rcond=None)[0]
            mujoco.mj_integratePos(model, data.qpos, dq, 1.0)
        else:
            raise WorkspaceError(
                f"MuJoCo could not close the loops at alpha = "
                f"{np.degrees(data.qpos[cranks])} deg (residual {np.max(np.abs(residual)):.2e} m)"
            )
    return data.qpos.copy()


def mechanical_energy(model: mujoco.MjModel, qpos, qvel):
    """MuJoCo's potential and kinetic energy (J) of each state, each of shape (...): computed by
    ``mj_forward`` with the energy flag on (``mj_energyPos``, ``mj_energyVel``)."""
    qpos, qvel = np.asarray(qpos, dtype=float), np.asarray(qvel, dtype=float)
    flags = model.opt.enableflags
    model.opt.enableflags = flags | mujoco.mjtEnableBit.mjENBL_ENERGY
    try:
        data = mujoco.MjData(model)
        flat_q, flat_v = qpos.reshape(-1, model.nq), qvel.reshape(-1, model.nv)
        energy = np.empty((len(flat_q), 2))
        for i in range(len(flat_q)):
            data.qpos[:], data.qvel[:] = flat_q[i], flat_v[i]
            mujoco.mj_forward(model, data)
            energy[i] = data.energy
    finally:
        model.opt.enableflags = flags
    return energy[:, 0].reshape(qpos.shape[:-1]), energy[:, 1].reshape(qpos.shape[:-1])
