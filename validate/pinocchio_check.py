"""A third opinion on the crank torques: Pinocchio's dynamics of the same MJCF.

Pinocchio (``pin`` on PyPI) builds its own model from ``models/capaman.xml`` and computes, with
its own recursive Newton-Euler, the generalised forces f = M(q) a + b(q, v) that the open tree
needs for the planned motion. The loop forces do no work on a motion that keeps the loops closed,
so the crank torques follow by virtual power alone: tau = N^T f, where the columns of N are the
joint velocities of the closed chain per unit crank rate (from the closed-form kinematics). No
MuJoCo dynamics and no Newton-Euler code of ours enter.

Three adaptations of the file, none touching the dynamics. Pinocchio does not derive inertia from
geoms and densities, nor apply MuJoCo's compiler options (``inertiafromgeom``, ``settotalmass``), so
each body gets MuJoCo's compiled mass, centre of mass and principal inertia (``body_mass``,
``body_ipos``, ``body_iquat``, ``body_inertia`` of the compiled file) as an explicit ``<inertial>``
under ``inertiafromgeom="false"`` (the recursion that turns them into torques is Pinocchio's); it
refuses keyframes whose size it computes differently, so the keyframe is deleted; both through
``mujoco.MjSpec``, written with ``compiler.savecompiled = False`` (full precision: the file compiles
to the very same arrays). And its MJCF reader parses only the first tree under the world, so the
top-level bodies are wrapped in a massless root body: an edit of the written XML tree
(``xml.etree``), because MuJoCo itself refuses a free joint below the top level and no spec can hold
it. Pinocchio also ignores ``<option gravity>``: the model's gravity is set on Pinocchio's model.
Its free flyer uses body-frame linear velocity and (x, y, z, w) quaternions; the conversion is
below.
"""

from __future__ import annotations

import tempfile
import xml.etree.ElementTree as ElementTree
from pathlib import Path

import numpy as np

from capaman_sim.kinematics import platform_motion
from capaman_sim.model import RobotParameters
from capaman_sim.simulation.assembly import mjcf_velocity
from capaman_sim.simulation.plan import PlannedMotion


def available() -> bool:
    try:
        import pinocchio  # noqa: F401
    except ImportError:
        return False
    return True


def pinocchio_mjcf(model_path) -> str:
    """The MJCF at ``model_path`` as Pinocchio reads it: every body's inertia as MuJoCo compiled it
    (mass, centre of mass, principal inertia and its frame, written explicitly to full precision),
    no keyframe, one tree under a massless root body.

    The compiled numbers are taken from MuJoCo's own compilation of the file, whatever produced
    them (geoms and densities, an explicit ``<inertial>``, ``settotalmass``, ``boundmass``...), and
    the compiler is then told to use exactly those (``inertiafromgeom`` auto, which takes an
    explicit inertial where there is one, and every body has one; no total-mass rescaling, no
    bounds): Pinocchio reads the very inertias MuJoCo simulates."""
    import mujoco

    spec = mujoco.MjSpec.from_file(str(model_path))
    compiled = spec.compile()
    for body in spec.bodies:
        if body.name == "world":
            continue
        index = mujoco.mj_name2id(compiled, mujoco.mjtObj.mjOBJ_BODY, body.name) if body.name else -1
        if index < 0:
            raise ValueError(f"body '{body.name}' is not in the compiled model")  # every CaPaMan body is named
        body.explicitinertial = True
        body.mass = float(compiled.body_mass[index])
        body.ipos = compiled.body_ipos[index].copy()
        body.iquat = compiled.body_iquat[index].copy()
        body.inertia = compiled.body_inertia[index].copy()
        body.fullinertia = np.full(6, np.nan)  # the principal form above, not a full tensor
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_AUTO  # explicit where given: everywhere
    spec.compiler.settotalmass = -1.0
    spec.compiler.boundmass = 0.0
    spec.compiler.boundinertia = 0.0
    spec.compiler.balanceinertia = False
    spec.compiler.savecompiled = False  # numbers as compiled, to full precision
    for key in list(spec.keys):
        spec.delete(key)
    root = ElementTree.fromstring(spec.to_xml())
    world = root.find("worldbody")
    if world is None:
        raise ValueError("MuJoCo wrote an MJCF without a worldbody")  # every compiled model has one
    wrapper = ElementTree.Element("body", {"name": "pinocchio_root"})
    for body in world.findall("body"):
        world.remove(body)
        wrapper.append(body)
    world.append(wrapper)
    return ElementTree.tostring(root, encoding="unicode")


def pinocchio_model(model_path, gravity=None):
    """Pinocchio's model of the MJCF at ``model_path`` (one tree, explicit inertials, no keyframe),
    under ``gravity`` (m/s^2, (3,); default the file's own: a calibrated run passes its own)."""
    import pinocchio as pin

    from capaman_sim.model import load_model

    if gravity is None:
        gravity = load_model(model_path).opt.gravity
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "capaman_for_pinocchio.xml"
        path.write_text(pinocchio_mjcf(model_path))
        model = pin.buildModelFromMJCF(str(path))
    model.gravity.linear = np.array(gravity, dtype=float)  # Pinocchio's own default is (0, 0, -9.81)
    return model


def pinocchio_torques(model_path, params: RobotParameters, plan: PlannedMotion) -> np.ndarray:
    """Crank torques (S, 3) by Pinocchio's RNEA and virtual power at the S states of ``plan``
    (its MJCF states from the closed-form kinematics; its own torques are not read), on the
    MJCF at ``model_path`` under ``params``' gravity (a calibration changes only that)."""
    import pinocchio as pin

    model = pinocchio_model(model_path, params.gravity)
    data = model.createData()
    q, v, a, null = _pinocchio_states(params, plan)
    f = np.empty_like(v)
    rnea = pin.rnea
    for i, (qi, vi, ai) in enumerate(zip(q, v, a, strict=True)):  # Pinocchio's call only, per sample
        f[i] = rnea(model, data, qi, vi, ai)
    return np.einsum("sjk,sj->sk", null, f)


def _pinocchio_states(params: RobotParameters, plan: PlannedMotion):
    """The plan's states in Pinocchio's convention, batched: q (S, nq) with (x, y, z, w)
    quaternions, v and a (S, nv) with the free flyer's linear velocity in the body frame, and N
    (S, nv, 3), the joint velocities per unit crank rate (one column per crank), likewise."""
    layout = params.layout
    alpha, motion = plan.alpha, plan.motion
    p, d = layout.platform_qpos, layout.platform_dof
    zero = np.zeros_like(alpha)
    columns = []
    for k in range(3):  # N: MuJoCo joint velocities per unit crank rate
        unit = np.broadcast_to(np.eye(3)[k], alpha.shape)
        columns.append(mjcf_velocity(params, unit, platform_motion(params, alpha, unit, zero)))
    null = np.stack(columns, axis=-1)  # (S, nv, 3)
    q = plan.qpos.copy()
    q[:, p + 3 : p + 6], q[:, p + 6] = plan.qpos[:, p + 4 : p + 7], plan.qpos[:, p + 3]
    R = motion.pose.rotation  # (S, 3, 3)

    def to_body(x):  # R^T x: world to the body frame
        return np.einsum("sji,sj...->si...", R, x)

    v, a, null_pin = plan.qvel.copy(), plan.qacc.copy(), null.copy()
    v[:, d : d + 3], a[:, d : d + 3], null_pin[:, d : d + 3] = (
        to_body(plan.qvel[:, d : d + 3]),
        to_body(plan.qacc[:, d : d + 3]),
        to_body(null[:, d : d + 3]),
    )
    a[:, d : d + 3] -= np.cross(v[:, d + 3 : d + 6], v[:, d : d + 3])  # d/dt (R^T p_dot) = R^T p_ddot - w_b x v_b
    return q, v, a, null_pin
