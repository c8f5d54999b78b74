"""The CaPaMan layout the analytic model assumes, and the refusals of a compiled MJCF that is not it.

A model is refused with one :class:`~capaman_sim.errors.ModelError` line, "model is not a
CaPaMan: ...", when it has a joint, a loop, a force or a keyframe the analytic model does not
describe (``docs/mujoco-model.md``). The geometry of each leg and the motors are checked where
they are read (:mod:`capaman_sim.mjcf_bodies`, :mod:`capaman_sim.mjcf_motors`).
"""

from __future__ import annotations

import mujoco
import numpy as np

from .errors import ModelError

N_LEGS = 3
LEG_ANGLES = np.radians([0.0, 120.0, 240.0])  # gamma_k: the closed form of eq. (1)-(2) assumes these
GEOMETRY_TOL = 1e-9  # m or rad: how far the MJCF may deviate from the CaPaMan layout
KNOWN_JOINTS = frozenset(
    {f"{n}_{k}" for n in ("crank", "coupler", "follower", "slider") for k in range(1, N_LEGS + 1)} | {"platform"}
)


def require(condition: bool, message: str) -> None:
    """Raise ``ModelError("model is not a CaPaMan: <message>")`` unless ``condition``."""
    if not condition:
        raise ModelError(f"model is not a CaPaMan: {message}")


def element_id(model: mujoco.MjModel, objtype: mujoco.mjtObj, name: str) -> int:
    """The id of the body, joint or site ``name`` of ``model``; a :class:`ModelError` naming it
    when the model has none."""
    index = mujoco.mj_name2id(model, objtype, name)
    if index < 0:
        kind = {
            mujoco.mjtObj.mjOBJ_BODY: "body",
            mujoco.mjtObj.mjOBJ_JOINT: "joint",
            mujoco.mjtObj.mjOBJ_SITE: "site",
        }.get(objtype, "element")
        raise ModelError(f"model is not a CaPaMan: no {kind} named '{name}'")
    return index


def element_name(model: mujoco.MjModel, objtype: mujoco.mjtObj, index: int) -> str:
    """The name of element ``index`` of type ``objtype``, or '#index' when it has none."""
    return mujoco.mj_id2name(model, objtype, index) or f"#{index}"


def joint_label(model: mujoco.MjModel, j: int) -> str:
    """Joint ``j`` by its name, or, unnamed, by its index and body ('#12 on body gripper')."""
    name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)
    body = int(model.jnt_bodyid[j])
    where = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, body)
    parent = element_name(model, mujoco.mjtObj.mjOBJ_BODY, int(model.body_parentid[body]))
    where = where or f"#{body}, a child of {parent}"
    return name or f"#{j} (unnamed) on body {where}"


def check_passive_joints(model: mujoco.MjModel) -> None:
    """No joint has a spring (stiffness), damping or friction loss: the paper's joints have none."""
    for j in range(model.njnt):
        dof = model.jnt_dofadr[j]
        name = joint_label(model, j)
        require(
            model.jnt_stiffness[j] == 0 and not np.any(model.jnt_stiffnesspoly[j]),
            f"joint '{name}' has a spring (stiffness)",
        )
        ndof = 6 if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE else 1
        require(
            not np.any(model.dof_damping[dof : dof + ndof]) and not np.any(model.dof_dampingpoly[dof : dof + ndof]),
            f"joint '{name}' has damping",
        )
        require(not np.any(model.dof_frictionloss[dof : dof + ndof]), f"joint '{name}' has friction")


def check_joint_set(model: mujoco.MjModel) -> None:
    """No body has several joints, and every joint is one of the CaPaMan's (:data:`KNOWN_JOINTS`)."""
    for body in range(model.nbody):
        if model.body_jntnum[body] > 1:
            require(False, f"body '{mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, body)}' has several joints")
    for j in range(model.njnt):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)
        require(
            name in KNOWN_JOINTS,
            f"unexpected joint {joint_label(model, j)!r} (the analytic model knows only the CaPaMan's)",
        )


def check_loops(model: mujoco.MjModel) -> None:
    """Exactly the six loop closures of the CaPaMan, active: the parallelograms (coupler_C_k to
    follower_C_k) and the ball joints (slider_H_k to platform_H_k), as site-based connects."""
    expected = {
        frozenset(
            (
                element_id(model, mujoco.mjtObj.mjOBJ_SITE, f"{a}_{k}"),
                element_id(model, mujoco.mjtObj.mjOBJ_SITE, f"{b}_{k}"),
            )
        ): f"{a}_{k} - {b}_{k}"
        for k in range(1, N_LEGS + 1)
        for a, b in (("coupler_C", "follower_C"), ("slider_H", "platform_H"))
    }
    found: set[frozenset[int]] = set()
    for e in range(model.neq):
        name = element_name(model, mujoco.mjtObj.mjOBJ_EQUALITY, e)
        pair = frozenset((int(model.eq_obj1id[e]), int(model.eq_obj2id[e])))
        require(
            model.eq_type[e] == mujoco.mjtEq.mjEQ_CONNECT
            and model.eq_objtype[e] == mujoco.mjtObj.mjOBJ_SITE
            and pair in expected
            and pair not in found,
            f"equality '{name}' is not one of the six loop connects (the analytic model has only "
            "coupler_C_k - follower_C_k and slider_H_k - platform_H_k, site-based)",
        )
        require(bool(model.eq_active0[e]), f"loop connect '{name}' is inactive")
        found.add(pair)
    missing = [label for pair, label in expected.items() if pair not in found]
    if missing:
        require(
            False, f"no connect closes the loop {missing[0]} (with a loop removed the mechanism has more than 3 DOF)"
        )


def colliding_pair(model: mujoco.MjModel) -> tuple[str, str] | None:
    """The first pair of geoms MuJoCo would test for contact, as names, or None: contacts not
    disabled, explicit <pair>s, or two geoms on different bodies (not both fixed, not parent and
    child unless that filter is off, not excluded) whose contype and conaffinity match."""
    if model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT:
        return None
    geom = mujoco.mjtObj.mjOBJ_GEOM
    if model.npair:
        return element_name(model, geom, model.pair_geom1[0]), element_name(model, geom, model.pair_geom2[0])
    filter_parent = not model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_FILTERPARENT
    excluded = set(model.exclude_signature.tolist())
    weld, parent = model.body_weldid, model.body_parentid
    candidates = np.flatnonzero((model.geom_contype != 0) | (model.geom_conaffinity != 0))
    for i, g1 in enumerate(candidates):
        for g2 in candidates[i + 1 :]:
            b1, b2 = weld[model.geom_bodyid[g1]], weld[model.geom_bodyid[g2]]
            if b1 == b2 or (b1 == 0 and b2 == 0):
                continue
            if filter_parent and (weld[parent[b1]] == b2 or weld[parent[b2]] == b1):
                continue
            if ((min(b1, b2) << 16) + max(b1, b2)) in excluded:
                continue
            if (model.geom_contype[g1] & model.geom_conaffinity[g2]) or (
                model.geom_contype[g2] & model.geom_conaffinity[g1]
            ):
                return element_name(model, geom, int(g1)), element_name(model, geom, int(g2))
    return None


def check_no_other_forces(model: mujoco.MjModel) -> None:
    """No force the analytic model leaves out: contacts, tendons, gravity compensation, a fluid
    medium, armature on the free platform, gravity or the loop constraints switched off."""
    pair = colliding_pair(model)
    if pair is not None:
        require(
            False,
            f"contacts are enabled between geoms '{pair[0]}' and '{pair[1]}' (the analytic model "
            "has none: set contype and conaffinity to 0, or disable contacts)",
        )
    require(model.ntendon == 0, "the model has tendons")
    require(not np.any(model.body_gravcomp), "a body has gravity compensation (gravcomp)")
    require(
        model.opt.density == 0 and model.opt.viscosity == 0 and not np.any(model.opt.wind),
        "the model has a fluid medium (density, viscosity or wind)",
    )
    for flag, what in (
        (mujoco.mjtDisableBit.mjDSBL_GRAVITY, "gravity"),
        (mujoco.mjtDisableBit.mjDSBL_CONSTRAINT, "constraints"),
        (mujoco.mjtDisableBit.mjDSBL_EQUALITY, "equality constraints"),
        (mujoco.mjtDisableBit.mjDSBL_ACTUATION, "actuation (the motors)"),
    ):
        require(not model.opt.disableflags & flag, f"{what} disabled in <option><flag>")


def check_home_keyframe(model: mujoco.MjModel, tol: float = 1e-9) -> None:
    """The 'home' keyframe, if any, must close every connect loop to ``tol`` metres; else a
    :class:`ModelError` saying by how much it is open."""
    key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "home")
    if key < 0:
        return
    data = mujoco.MjData(model)
    data.qpos[:] = model.key_qpos[key]
    mujoco.mj_kinematics(model, data)
    worst = 0.0
    for e in range(model.neq):
        if model.eq_type[e] == mujoco.mjtEq.mjEQ_CONNECT and model.eq_objtype[e] == mujoco.mjtObj.mjOBJ_SITE:
            gap = data.site_xpos[model.eq_obj1id[e]] - data.site_xpos[model.eq_obj2id[e]]
            worst = max(worst, float(np.linalg.norm(gap)))
    if worst > tol:
        raise ModelError(f"keyframe 'home' does not close its loops: a connect is open by {worst:.3e} m")
