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
from capaman_sim.simulation.assembly import mjcf_acceleration, mjcf_state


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


def pinocchio_torques(model_path, params, trajectory, t) -> np.ndarray:
    """Crank torques (S, 3) at times ``t`` by Pinocchio's RNEA and virtual power."""
    import pinocchio as pin

    model = pinocchio_model(model_path, params.gravity)  # the run's gravity: a calibration changes only that
    data = model.createData()
    layout = params.layout
    t = np.asarray(t, dtype=float)
    alpha, rate, accel = (trajectory(t, d) for d in range(3))
    motion = platform_motion(params, alpha, rate, accel)
    qpos, qvel = mjcf_state(params, alpha, rate, motion)
    qacc = mjcf_acceleration(params, alpha, accel, motion)
    p, d = layout.platform_qpos, layout.platform_dof
    zero = np.zeros_like(alpha)
    # N: MuJoCo joint velocities per unit crank rate, one column per crank
    columns = [
        mjcf_state(
            params,
            alpha,
            np.broadcast_to(np.eye(3)[k], alpha.shape),
            platform_motion(params, alpha, np.broadcast_to(np.eye(3)[k], alpha.shape), zero),
        )[1]
        for k in range(3)
    ]
    null = np.stack(columns, axis=-1)  # (S, nv, 3)
    # to Pinocchio's free flyer, batched: (x, y, z, w) quaternion, body-frame linear velocity
    q = qpos.copy()
    q[:, p + 3 : p + 6], q[:, p + 6] = qpos[:, p + 4 : p + 7], qpos[:, p + 3]
    R = motion.pose.rotation  # (S, 3, 3)
    to_body = lambda x: np.einsum("sji,sj...->si...", R, x)  # noqa: E731  R^T x: world to the body frame
    v, a, null_pin = qvel.copy(), qacc.copy(), null.copy()
    v[:, d : d + 3], a[:, d : d + 3], null_pin[:, d : d + 3] = (
        to_body(qvel[:, d : d + 3]),
        to_body(qacc[:, d : d + 3]),
        to_body(null[:, d : d + 3]),
    )
    a[:, d : d + 3] -= np.cross(v[:, d + 3 : d + 6], v[:, d : d + 3])  # d/dt (R^T p_dot) = R^T p_ddot - w_b x v_b
    f = np.empty_like(v)
    for i in range(len(t)):  # Pinocchio's call only, per sample
        f[i] = pin.rnea(model, data, q[i], v[i], a[i])
    return np.einsum("sjk,sj->sk", null_pin, f)
