"""The legs and the platform of a compiled CaPaMan MJCF: their geometry, their inertia and where
their joints sit, read at the reference configuration (qpos0) and checked against the layout of
``docs/mechanism.md`` as they are read (one :class:`~capaman_sim.errors.ModelError` line when the
model is not laid out so). SI units: m, kg, kg m^2, rad."""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from .mjcf_motors import JointLimit, crank_actuator, crank_interval, joint_limit
from .mjcf_refusals import GEOMETRY_TOL, LEG_ANGLES, N_LEGS, element_id, require

EZ = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class LegData:
    """What the analytic model needs of leg k, in the meaning of the fields of the same names of
    :class:`~capaman_sim.model.RobotParameters` and :class:`~capaman_sim.model.JointLayout`
    (one leg's entry of each)."""

    radial: np.ndarray  # (3,) u_k
    tangential: np.ndarray  # (3,) v_k
    fixed_radius: float  # r_f (m)
    base_length: float  # a (m)
    crank_length: float  # b (m)
    bar_height: float  # h (m)
    crank_range: tuple[float, float]  # effective alpha_k range (rad)
    crank_range_joint: tuple[str | None, str | None]  # the joints that set its bounds
    slider_range: tuple[float, float]  # s_k range (m)
    slider_range_joint: tuple[str | None, str | None]
    joint_limits: tuple[JointLimit, ...]  # the leg's limited joints: crank, follower, coupler, slider
    leg_inertia: float  # J_k (kg m^2)
    leg_mass_moment: np.ndarray  # (2,) (kg m)
    translating_mass: float  # coupler + bar + slider (kg)
    slider_mass: float  # slider's mass plus the slide joint's armature (kg)
    slider_body_mass: float  # slider's mass alone (kg)
    crank_qpos: int
    coupler_qpos: int
    follower_qpos: int
    slider_qpos: int
    crank_dof: int
    coupler_dof: int
    follower_dof: int
    slider_dof: int
    coupler_ref: float  # coupler joint value when alpha = crank_ref (rad)
    crank_ref: float  # alpha at qpos0 (rad)
    actuator: int  # the actuator driving the crank


@dataclass(frozen=True)
class PlatformData:
    """The platform: ``mass`` (kg), ``com`` (3,) its centre of mass and ``inertia`` (3, 3) about
    it, both in the platform frame (m, kg m^2); ``radius`` r_p from P to each ball joint (m);
    ``qpos`` and ``dof`` the first of its free joint's 7 qpos and 6 dof entries."""

    mass: float
    com: np.ndarray
    inertia: np.ndarray
    radius: float
    qpos: int
    dof: int


@dataclass(frozen=True)
class _LegGeometry:
    """Leg k's points and lengths at qpos0 (m, rad): crank hinge A, follower hinge D."""

    A: np.ndarray
    D: np.ndarray
    fixed_radius: float
    crank_length: float
    bar_height: float
    crank_ref: float


def link_inertia(model: mujoco.MjModel, data: mujoco.MjData, root: int) -> tuple[float, np.ndarray, np.ndarray]:
    """Mass (kg), centre of mass (world, m) and inertia about it (world, kg m^2) of body ``root``
    together with every descendant welded to it (bodies without joints); refused when massless."""
    bodies = [root]
    for body in range(root + 1, model.nbody):
        parent = model.body_parentid[body]
        if parent in bodies and model.body_jntnum[body] == 0:
            bodies.append(body)
    mass = float(sum(model.body_mass[b] for b in bodies))
    require(mass > 0, f"body '{mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, root)}' has no mass")
    com = np.asarray(sum(model.body_mass[b] * data.xipos[b] for b in bodies)) / mass
    inertia = np.zeros((3, 3))
    for b in bodies:
        frame = data.ximat[b].reshape(3, 3)
        offset = data.xipos[b] - com
        inertia += frame @ np.diag(model.body_inertia[b]) @ frame.T
        inertia += model.body_mass[b] * (offset @ offset * np.eye(3) - np.outer(offset, offset))
    return mass, com, inertia


def _body(model: mujoco.MjModel, name: str) -> int:
    return element_id(model, mujoco.mjtObj.mjOBJ_BODY, name)


def _site(model: mujoco.MjModel, data: mujoco.MjData, name: str) -> np.ndarray:
    return data.site_xpos[element_id(model, mujoco.mjtObj.mjOBJ_SITE, name)].copy()


def _leg_frame(model: mujoco.MjModel, data: mujoco.MjData, k: int) -> tuple[np.ndarray, np.ndarray]:
    """(u_k, v_k) of leg ``k`` (1-3): its base body's X and Y axes, the base upright and turned by
    gamma_k about Z."""
    frame = data.xmat[_body(model, f"base_{k}")].reshape(3, 3)
    u, v = frame[:, 0], frame[:, 1]
    gamma = LEG_ANGLES[k - 1]
    tilt = float(np.degrees(np.arccos(np.clip(frame[2, 2], -1.0, 1.0))))
    require(
        np.allclose(frame[:, 2], EZ, atol=GEOMETRY_TOL),
        f"base_{k} is tilted by {tilt:.3g} deg (its Z axis points along ({frame[0, 2]:.3f}, {frame[1, 2]:.3f}, "
        f"{frame[2, 2]:.3f})): a leg's base must stand upright, rotated only about Z, by "
        f"{np.degrees(gamma):.0f} deg",
    )
    require(
        np.allclose(u, [np.cos(gamma), np.sin(gamma), 0.0], atol=GEOMETRY_TOL),
        f"base_{k} is rotated by {np.degrees(np.arctan2(u[1], u[0])) % 360:.3f} deg about Z; leg {k} must be "
        f"at {np.degrees(gamma):.0f} deg",
    )
    return u, v


def _leg_joints(model: mujoco.MjModel, data: mujoco.MjData, k: int, u: np.ndarray) -> tuple[int, int, int, int]:
    """The ids of leg ``k``'s crank, coupler, follower and slider joints, each of its type with
    its axis along u_k."""
    hinge, slide = mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE
    ids = tuple(
        element_id(model, mujoco.mjtObj.mjOBJ_JOINT, f"{n}_{k}") for n in ("crank", "coupler", "follower", "slider")
    )
    for j, kind, label in zip(
        ids, (hinge, hinge, hinge, slide), ("crank", "coupler", "follower", "slider"), strict=True
    ):
        require(model.jnt_type[j] == kind, f"joint '{label}_{k}' has the wrong type")
        require(
            np.allclose(data.xaxis[j], u, atol=GEOMETRY_TOL),
            f"joint '{label}_{k}' axis must be the leg's radial X axis",
        )
    return ids[0], ids[1], ids[2], ids[3]


def _leg_geometry(model, data, k: int, u: np.ndarray, v: np.ndarray, joints) -> _LegGeometry:
    """Leg ``k``'s parallelogram A B C D on its base line, its crank ref alpha at qpos0, and the
    ball joint H above the coupler's midpoint at the slider's ref."""
    jc, jo, jf, js = joints
    A, B, D = data.xanchor[jc].copy(), data.xanchor[jo].copy(), data.xanchor[jf].copy()
    C, C_follower, H = (_site(model, data, f"{n}_{k}") for n in ("coupler_C", "follower_C", "slider_H"))
    O_k = 0.5 * (A + D)
    require(
        abs(O_k @ v) < GEOMETRY_TOL and abs(O_k[2]) < GEOMETRY_TOL,
        f"leg {k}'s base A-D must be centred on the radial line in the plane z = 0",
    )
    require(
        abs((A - O_k) @ u) < GEOMETRY_TOL and abs((D - O_k) @ u) < GEOMETRY_TOL and abs((D - A) @ EZ) < GEOMETRY_TOL,
        f"leg {k}'s base A-D must run along the leg's Y axis",
    )
    require(
        np.allclose(C, C_follower, atol=GEOMETRY_TOL),
        f"leg {k}'s parallelogram is not closed at qpos0 (coupler_C_{k} != follower_C_{k})",
    )
    require(
        np.allclose(C - D, B - A, atol=GEOMETRY_TOL) and np.allclose(C - B, D - A, atol=GEOMETRY_TOL),
        f"leg {k}'s A B C D is not a parallelogram",
    )
    crank = B - A
    alpha0 = float(np.arctan2(crank @ EZ, crank @ v))
    qc, qs = model.jnt_qposadr[jc], model.jnt_qposadr[js]
    require(
        abs(model.qpos0[qc] - alpha0) < GEOMETRY_TOL,
        f"crank_{k}'s ref ({model.qpos0[qc]:.6f}) must equal its angle alpha at qpos0 ({alpha0:.6f})",
    )
    mid = 0.5 * (B + C)
    require(abs((H - mid) @ v) < GEOMETRY_TOL, f"slider_H_{k} must sit above the coupler's midpoint")
    require(
        abs(model.qpos0[qs] - (H - O_k) @ u) < GEOMETRY_TOL,
        f"slider_{k}'s ref must equal the leg-frame x of slider_H_{k} at qpos0",
    )
    return _LegGeometry(
        A=A,
        D=D,
        fixed_radius=O_k @ u,
        crank_length=float(np.linalg.norm(crank)),
        bar_height=float((H - mid) @ EZ),
        crank_ref=alpha0,
    )


def _leg_inertia(model, data, k: int, u: np.ndarray, v: np.ndarray, geometry: _LegGeometry, joints):
    """(J_k, mass moment (2,), translating mass, slider mass) of leg ``k``: the inertia of its
    links reduced to the crank. The crank and follower rotate with alpha about their fixed hinges;
    coupler, bar and slider translate by b (cos alpha, sin alpha)."""
    J, moment = 0.0, np.zeros(2)
    for link, pivot in ((_body(model, f"crank_{k}"), geometry.A), (_body(model, f"follower_{k}"), geometry.D)):
        m, com, inertia = link_inertia(model, data, link)
        r = com - pivot
        J += u @ inertia @ u + m * (r @ r - (r @ u) ** 2)
        delta = np.arctan2(r @ EZ, r @ v) - geometry.crank_ref
        moment += m * np.hypot(r @ v, r @ EZ) * np.array([np.cos(delta), np.sin(delta)])
    m_coupler = link_inertia(model, data, _body(model, f"coupler_{k}"))[0]
    m_slider = link_inertia(model, data, _body(model, f"slider_{k}"))[0]
    m_t = m_coupler + m_slider
    J += m_t * geometry.crank_length**2 + sum(model.dof_armature[model.jnt_dofadr[j]] for j in joints[:3])
    moment += m_t * geometry.crank_length * np.array([1.0, 0.0])
    return J, moment, m_t, m_slider


def read_leg(model: mujoco.MjModel, data: mujoco.MjData, k: int) -> LegData:
    """Leg ``k`` (1-3) of ``model``, whose ``data`` holds the kinematics at qpos0, checked as it
    is read; raises :class:`~capaman_sim.errors.ModelError` where it is not a CaPaMan leg."""
    u, v = _leg_frame(model, data, k)
    joints = _leg_joints(model, data, k, u)
    jc, jo, jf, js = joints
    geometry = _leg_geometry(model, data, k, u, v, joints)
    J, moment, m_t, m_slider = _leg_inertia(model, data, k, u, v, geometry, joints)
    actuator = crank_actuator(model, jc, k)
    kinds = ((jc, "crank"), (jf, "follower"), (jo, "coupler"), (js, "slider"))
    limits = [joint_limit(model, j, k - 1, kind) for j, kind in kinds]
    (lower, upper), range_joint = crank_interval(limits, geometry.crank_ref, float(model.qpos0[model.jnt_qposadr[jo]]))
    require(
        lower < upper,
        f"the ranges of joints {range_joint[0]} and {range_joint[1]} leave crank_{k} no angle to move through",
    )
    slider = limits[3]
    qc, qo, qf, qs = (model.jnt_qposadr[j] for j in joints)
    require(abs(model.qpos0[qf] - geometry.crank_ref) < GEOMETRY_TOL, f"follower_{k}'s ref must equal crank_{k}'s")
    return LegData(
        radial=u,
        tangential=v,
        fixed_radius=geometry.fixed_radius,
        base_length=float(np.linalg.norm(geometry.D - geometry.A)),
        crank_length=geometry.crank_length,
        bar_height=geometry.bar_height,
        crank_range=(lower, upper),
        crank_range_joint=range_joint,
        slider_range=slider.free if slider is not None else (-np.inf, np.inf),
        slider_range_joint=(slider.name, slider.name) if slider is not None else (None, None),
        joint_limits=tuple(limit for limit in limits if limit is not None),
        leg_inertia=J,
        leg_mass_moment=moment,
        translating_mass=m_t,
        slider_mass=m_slider + model.dof_armature[model.jnt_dofadr[js]],
        slider_body_mass=m_slider,
        crank_qpos=qc,
        coupler_qpos=qo,
        follower_qpos=qf,
        slider_qpos=qs,
        crank_dof=model.jnt_dofadr[jc],
        coupler_dof=model.jnt_dofadr[jo],
        follower_dof=model.jnt_dofadr[jf],
        slider_dof=model.jnt_dofadr[js],
        coupler_ref=model.qpos0[qo],
        crank_ref=geometry.crank_ref,
        actuator=actuator,
    )


def read_platform(model: mujoco.MjModel, data: mujoco.MjData) -> PlatformData:
    """The platform of ``model`` (``data`` at qpos0): a free joint without armature, its ball
    joints in its XY plane on one circle at the leg angles; else a
    :class:`~capaman_sim.errors.ModelError`."""
    jp = element_id(model, mujoco.mjtObj.mjOBJ_JOINT, "platform")
    require(model.jnt_type[jp] == mujoco.mjtJoint.mjJNT_FREE, "joint 'platform' must be a free joint")
    require(
        not np.any(model.dof_armature[model.jnt_dofadr[jp] : model.jnt_dofadr[jp] + 6]),
        "joint 'platform' has armature (a free body's inertia is its mass and inertia alone)",
    )
    platform = _body(model, "platform")
    P0, R0 = data.xpos[platform].copy(), data.xmat[platform].reshape(3, 3).copy()
    mass, com, inertia = link_inertia(model, data, platform)
    radii = []
    for k in range(1, N_LEGS + 1):
        local = R0.T @ (_site(model, data, f"platform_H_{k}") - P0)
        gamma = LEG_ANGLES[k - 1]
        require(
            abs(local[2]) < GEOMETRY_TOL and abs(np.arctan2(local[1], local[0]) % (2 * np.pi) - gamma) < GEOMETRY_TOL,
            f"platform_H_{k} must lie in the platform's XY plane at {np.degrees(gamma):.0f} deg",
        )
        radii.append(float(np.hypot(local[0], local[1])))
    require(np.ptp(radii) < GEOMETRY_TOL, "the platform's ball joints must lie on one circle")
    return PlatformData(
        mass=float(mass),
        com=R0.T @ (com - P0),
        inertia=R0.T @ inertia @ R0,
        radius=float(np.mean(radii)),
        qpos=int(model.jnt_qposadr[jp]),
        dof=int(model.jnt_dofadr[jp]),
    )
