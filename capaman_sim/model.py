"""The MJCF model and the robot parameters the analytic model reads from it.

``models/capaman.xml`` is the one place where geometry and inertia are written down. This module
compiles it with MuJoCo and extracts, from the compiled model at its reference configuration
(qpos0), every number the closed-form kinematics and the Newton-Euler dynamics need. It also checks
that the model really is a CaPaMan laid out as ``docs/mechanism.md`` describes (parallelograms, leg
angles, joint references), so that a changed robot is either described correctly or refused.

All values are SI: metres, kilograms, kg m^2, radians.
"""

from __future__ import annotations

import importlib.resources
import os
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import mujoco
import numpy as np

from .errors import ModelError, one_line

N_LEGS = 3
LEG_ANGLES = np.radians([0.0, 120.0, 240.0])  # gamma_k: the closed form of eq. (1)-(2) assumes these
GEOMETRY_TOL = 1e-9  # m or rad: how far the MJCF may deviate from the CaPaMan layout
STANDARD_GRAVITY = 9.80665  # m/s^2


def _shipped_model() -> Path:
    """The model this package ships: ``capaman_sim/models/capaman.xml`` inside an installed wheel
    (``pyproject.toml`` maps the package ``capaman_sim.models`` onto the repository's ``models/``),
    else ``models/capaman.xml`` of the checkout the package is imported from (a source tree or an
    editable install, where ``capaman_sim/models/`` does not exist)."""
    packaged = importlib.resources.files(__package__) / "models" / "capaman.xml"
    if packaged.is_file():
        return Path(str(packaged))
    return Path(__file__).resolve().parent.parent / "models" / "capaman.xml"


DEFAULT_MODEL_PATH = _shipped_model()


def default_model_path() -> Path:
    """The model file used when none is given: ``$CAPAMAN_MODEL``, else :data:`DEFAULT_MODEL_PATH`
    (the model the package ships, inside the installed package or in the checkout)."""
    return Path(os.environ.get("CAPAMAN_MODEL", DEFAULT_MODEL_PATH))


def custom_model(path: str | os.PathLike | None) -> str | None:
    """``path`` as a string when it names a model file other than the default one (a setting
    that names results), else None (no path, or the default model by any name)."""
    from .fileio import same_file

    return None if not path or same_file(path, default_model_path()) else str(path)


def model_file(path: str | os.PathLike | None = None) -> Path:
    """The model file ``path`` (default :func:`default_model_path`), refused in one
    :class:`ModelError` when it is missing or not a file."""
    path = Path(path) if path is not None else default_model_path()
    if path.is_dir():
        raise ModelError(f"model {path} is a directory, not an MJCF file")
    if not path.is_file():
        raise ModelError(f"model file not found: {path}")
    return path


def load_model(path: str | os.PathLike | None = None) -> mujoco.MjModel:
    """Compile the MJCF file at ``path`` (default :func:`default_model_path`).

    Raises :class:`ModelError` with MuJoCo's own message, on one line, when the file is missing or
    does not compile.
    """
    path = model_file(path)
    try:
        model = mujoco.MjModel.from_xml_path(str(path))
    except ValueError as exc:
        raise ModelError(f"model {path} does not compile: {one_line(exc)}") from None
    _warn_ignored_inertials(path)
    return model


_WARNED: set = set()  # model files already warned about in this process


def ignored_inertials(path) -> list[str]:
    """The bodies of the MJCF at ``path`` whose ``<inertial>`` MuJoCo ignores: all that have one
    when the compiler says ``inertiafromgeom="true"`` (inertia from the geoms, always)."""
    spec = mujoco.MjSpec.from_file(str(path))
    if spec.compiler.inertiafromgeom != mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_TRUE:
        return []
    return [body.name or "(unnamed)" for body in spec.bodies if body.explicitinertial]


def _warn_ignored_inertials(path) -> None:
    """One warning line on stderr, once per file and process, for :func:`ignored_inertials`: the
    robot is what MuJoCo compiles (the replays simulate that), so an inertial MuJoCo ignores is
    ignored here too, and said."""
    import sys

    key = str(Path(path).resolve())
    if key in _WARNED:
        return
    _WARNED.add(key)
    bodies = ignored_inertials(path)
    if bodies:
        print(
            f"capaman: warning: {path}: the <inertial> of body {', '.join(repr(b) for b in bodies)} is ignored: "
            'the compiler\'s inertiafromgeom="true" makes MuJoCo (and so this package) take every inertia from '
            'the geoms; set inertiafromgeom="auto" for an explicit inertial to count',
            file=sys.stderr,
        )


@dataclass(frozen=True)
class JointLayout:
    """Where each leg's joints sit in MuJoCo's qpos, qvel and ctrl vectors (shape (3,) each)."""

    crank_qpos: np.ndarray
    coupler_qpos: np.ndarray
    follower_qpos: np.ndarray
    slider_qpos: np.ndarray
    crank_dof: np.ndarray
    coupler_dof: np.ndarray
    follower_dof: np.ndarray
    slider_dof: np.ndarray
    coupler_ref: np.ndarray  # coupler joint value when alpha = crank_ref (coupler horizontal)
    crank_ref: np.ndarray
    platform_qpos: int  # first of 7: position (3), quaternion w x y z (4)
    platform_dof: int  # first of 6: linear velocity (world), angular velocity (platform frame)
    actuators: np.ndarray  # actuator ids driving crank k
    nq: int
    nv: int
    # names, not numbers (so not traced by optimize.gradients): see RobotParameters.crank_range_joint
    crank_range_joint: tuple = ((None, None),) * 3
    slider_range_joint: tuple = ((None, None),) * 3
    joint_limits: tuple[JointLimit, ...] = ()  # JointLimit of every limited crank, follower, coupler and slider joint
    motor_names: tuple = ()  # the actuator driving crank k, by name


@dataclass(frozen=True)
class JointLimit:
    """One joint's range as the robot's limit: the joint ``name`` of leg ``leg`` (0-2), ``kind``
    crank, follower, coupler or slider; ``low``/``high`` its MJCF range and ``margin`` its margin
    (rad or m). A limit constraint acts from range - margin, so the joint is free on
    ``[low + margin, high - margin]`` (:attr:`free`)."""

    name: str
    leg: int
    kind: str
    low: float
    high: float
    margin: float

    @property
    def free(self) -> tuple[float, float]:
        return self.low + self.margin, self.high - self.margin


@dataclass(frozen=True)
class Structure:
    """What decides the *form* of the analytic computation for a model, not its numbers: a
    differentiated (traced) computation is built once per structure, with the numbers as inputs
    (``optimize.gradients``)."""

    sin_from_cos: bool  # every crank range inside (0.1, pi - 0.1): sin alpha = sqrt(1 - cos^2 alpha)
    offset_com: bool  # the platform's centre of mass is off P (the moment of its weight about P)


@dataclass(frozen=True, eq=False)
class RobotParameters:
    """Everything the analytic model needs, read from a compiled MJCF (see :meth:`from_model`).

    Per-leg arrays have shape (3,) unless stated. Vectors are in the world frame unless stated.
    Compared and hashed by identity: one object per compiled model, so that results derived from
    it (a case's E0, say) can be cached per model.
    """

    leg_angle: np.ndarray  # gamma_k (rad)
    radial: np.ndarray  # (3, 3) u_k: leg frame X axis, the prismatic axis
    tangential: np.ndarray  # (3, 3) v_k: leg frame Y axis, along the base
    fixed_radius: np.ndarray  # r_f: distance O-O_k (m); it only offsets the slider travel
    base_length: np.ndarray  # a: A_k-D_k (m)
    crank_length: np.ndarray  # b (the paper's m_i): A_k-B_k (m)
    bar_height: np.ndarray  # h: coupler midpoint to ball joint (m)
    platform_radius: float  # r_p: P to each ball joint H_k (m)
    # (3, 2) effective alpha_k range (rad): the crank joint's range intersected with the follower's
    # and the coupler's mapped to alpha, each moved inwards by its joint's margin; -inf/+inf where
    # nothing limits (crank_range_joint names the joint that sets each bound)
    crank_range: np.ndarray
    slider_range: np.ndarray  # (3, 2) limits of the slider travel s_k (m): its joint's range less its margin
    # (3, 2) torque motor k can apply to crank k, [low, high] N m: its forcerange (if forcelimited) and
    # ctrlrange (if ctrllimited: gain 1, gear 1) intersected with the crank joint's actuatorfrcrange
    torque_limit: np.ndarray
    leg_inertia: np.ndarray  # J_k: inertia of leg k's links reduced to its crank axis (kg m^2)
    leg_mass_moment: np.ndarray  # (3, 2): sum m l (cos d, sin d) of the leg links (kg m), see dynamics
    translating_mass: np.ndarray  # coupler + bar + slider, which translate with the coupler (kg)
    slider_mass: np.ndarray  # slider's inertia along u_k: its mass plus the slide joint's armature (kg)
    slider_body_mass: np.ndarray  # slider's mass alone (kg): what gravity pulls along u_k
    platform_mass: float  # M (kg)
    platform_com: np.ndarray  # (3,) centre of mass in the platform frame (m)
    platform_inertia: np.ndarray  # (3, 3) about the centre of mass, platform frame (kg m^2)
    gravity: np.ndarray  # (3,) (m/s^2)
    moving_mass: float  # every body that moves: the legs' links and the platform (kg)
    layout: JointLayout

    @cached_property
    def structure(self) -> Structure:
        """The model's :class:`Structure`."""
        lo, hi = self.crank_range[:, 0], self.crank_range[:, 1]
        return Structure(
            sin_from_cos=bool(np.all(lo > 0.1) and np.all(hi < np.pi - 0.1)), offset_com=bool(np.any(self.platform_com))
        )

    @property
    def crank_range_joint(self) -> tuple:
        """Per leg, (name of the joint that sets the low bound of :attr:`crank_range`, the one that
        sets the high bound); None where the bound is infinite."""
        return self.layout.crank_range_joint

    def crank_range_source(self, leg: int) -> str:
        """' (set by joint coupler_1)' when a joint other than leg ``leg``'s crank (0-2), or a
        margin, sets a bound of its :attr:`crank_range`, else '' (for messages)."""
        names = [name for name in dict.fromkeys(self.crank_range_joint[leg]) if name is not None]
        margins = any(limit.margin for limit in self.joint_limits if limit.leg == leg and limit.kind != "slider")
        if not names or (names == [f"crank_{leg + 1}"] and not margins):
            return ""
        joints = f"joint{'s' if len(names) > 1 else ''} {' and '.join(names)}"
        return f" (set by {joints}{', margins included' if margins else ''})"

    @property
    def slider_range_joint(self) -> tuple:
        """Per leg, (name, name) of the slider joint where :attr:`slider_range` is finite, else None."""
        return self.layout.slider_range_joint

    @property
    def joint_limits(self) -> tuple[JointLimit, ...]:
        """Every limited crank, follower, coupler and slider joint as a :class:`JointLimit`."""
        return self.layout.joint_limits

    @property
    def motor_names(self) -> tuple:
        """The name of the actuator that drives crank k (k = 0, 1, 2)."""
        return self.layout.motor_names

    @property
    def torque_scale(self) -> float:
        """tau_ref = m_moving |g| b (N m): the weight of everything that moves at the crank's
        length, the scale of this robot's torques (standard gravity where the model has none).
        Torque differences are judged against it where the torques themselves vanish."""
        g = float(np.linalg.norm(self.gravity)) or STANDARD_GRAVITY
        return self.moving_mass * g * float(np.max(self.crank_length))

    @classmethod
    def from_model(cls, model: mujoco.MjModel) -> RobotParameters:
        """Read the parameters from a compiled model, checking the CaPaMan layout."""
        return _read_parameters(model)

    @classmethod
    def load(cls, path: str | os.PathLike | None = None) -> RobotParameters:
        """Compile ``path`` (default model) and read its parameters."""
        return cls.from_model(load_model(path))


def _id(model, objtype, name: str) -> int:
    index = mujoco.mj_name2id(model, objtype, name)
    if index < 0:
        kind = {
            mujoco.mjtObj.mjOBJ_BODY: "body",
            mujoco.mjtObj.mjOBJ_JOINT: "joint",
            mujoco.mjtObj.mjOBJ_SITE: "site",
        }.get(objtype, "element")
        raise ModelError(f"model is not a CaPaMan: no {kind} named '{name}'")
    return index


def _require(condition: bool, message: str) -> None:
    if not condition:
        raise ModelError(f"model is not a CaPaMan: {message}")


def _link_inertia(model, data, root: int):
    """Mass (kg), centre of mass (world, m) and inertia about it (world, kg m^2) of body ``root``
    together with every descendant welded to it (bodies without joints)."""
    bodies = [root]
    for body in range(root + 1, model.nbody):
        parent = model.body_parentid[body]
        if parent in bodies and model.body_jntnum[body] == 0:
            bodies.append(body)
    mass = sum(model.body_mass[b] for b in bodies)
    _require(mass > 0, f"body '{mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, root)}' has no mass")
    com = sum(model.body_mass[b] * data.xipos[b] for b in bodies) / mass
    inertia = np.zeros((3, 3))
    for b in bodies:
        frame = data.ximat[b].reshape(3, 3)
        offset = data.xipos[b] - com
        inertia += frame @ np.diag(model.body_inertia[b]) @ frame.T
        inertia += model.body_mass[b] * (offset @ offset * np.eye(3) - np.outer(offset, offset))
    return mass, com, inertia


def _check_home_keyframe(model: mujoco.MjModel, tol: float = 1e-9) -> None:
    """The 'home' keyframe, if any, must close every connect loop to ``tol`` metres."""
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


def _name(model, objtype, index: int) -> str:
    return mujoco.mj_id2name(model, objtype, index) or f"#{index}"


def _joint_label(model, j: int) -> str:
    """Joint ``j`` by its name, or, unnamed, by its index and body ('#12 on body gripper')."""
    name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)
    body = int(model.jnt_bodyid[j])
    where = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, body)
    where = where or (f"#{body}, a child of {_name(model, mujoco.mjtObj.mjOBJ_BODY, int(model.body_parentid[body]))}")
    return name or f"#{j} (unnamed) on body {where}"


def _check_loops(model: mujoco.MjModel) -> None:
    """Exactly the six loop closures of the CaPaMan, active: the parallelograms (coupler_C_k to
    follower_C_k) and the ball joints (slider_H_k to platform_H_k), as site-based connects."""
    site = lambda name: _id(model, mujoco.mjtObj.mjOBJ_SITE, name)  # noqa: E731
    expected = {
        frozenset((site(f"{a}_{k}"), site(f"{b}_{k}"))): f"{a}_{k} - {b}_{k}"
        for k in range(1, N_LEGS + 1)
        for a, b in (("coupler_C", "follower_C"), ("slider_H", "platform_H"))
    }
    found = set()
    for e in range(model.neq):
        name = _name(model, mujoco.mjtObj.mjOBJ_EQUALITY, e)
        pair = frozenset((int(model.eq_obj1id[e]), int(model.eq_obj2id[e])))
        _require(
            model.eq_type[e] == mujoco.mjtEq.mjEQ_CONNECT
            and model.eq_objtype[e] == mujoco.mjtObj.mjOBJ_SITE
            and pair in expected
            and pair not in found,
            f"equality '{name}' is not one of the six loop connects (the analytic model has only "
            "coupler_C_k - follower_C_k and slider_H_k - platform_H_k, site-based)",
        )
        _require(bool(model.eq_active0[e]), f"loop connect '{name}' is inactive")
        found.add(pair)
    missing = [label for pair, label in expected.items() if pair not in found]
    if missing:
        _require(
            False, f"no connect closes the loop {missing[0]} (with a loop removed the mechanism has more than 3 DOF)"
        )


def _check_actuators(model: mujoco.MjModel) -> None:
    """Three direct-drive motors, one per crank (the per-crank check is in :func:`_read_parameters`):
    joint transmission, gear 1, gain 1, no bias, no activation dynamics. The force on crank k is
    then ctrl_k, clamped by the motor's ctrlrange, forcerange and the crank's actuatorfrcrange
    (:func:`_torque_limit`). A gearbox is written as the torque at the crank (gear 1), its reflected
    inertia as the crank joint's armature."""
    _require(model.nu == N_LEGS, f"{model.nu} actuators; the analytic model has one motor per crank, 3 in all")
    for i in range(model.nu):
        name = _name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, i)
        target = int(model.actuator_trnid[i, 0])
        joint = _name(model, mujoco.mjtObj.mjOBJ_JOINT, target) if target >= 0 else "?"
        _require(
            model.actuator_trntype[i] == mujoco.mjtTrn.mjTRN_JOINT and joint.startswith("crank_"),
            f"actuator '{name}' drives '{joint}', not a crank joint",
        )
        _require(
            np.array_equal(model.actuator_gear[i], [1, 0, 0, 0, 0, 0]),
            f"actuator '{name}' has gear {model.actuator_gear[i, 0]:g}: the crank torque is the control "
            "only with gear 1 (write a gearbox as the torque at the crank, its inertia as the crank's armature)",
        )
        _require(
            model.actuator_gaintype[i] == mujoco.mjtGain.mjGAIN_FIXED and model.actuator_gainprm[i, 0] == 1,
            f"actuator '{name}' has gain {model.actuator_gainprm[i, 0]:g}"
            + ("" if model.actuator_gaintype[i] == mujoco.mjtGain.mjGAIN_FIXED else " of a non-fixed type")
            + ": the analytic model's motor applies its control as the crank torque (a <motor>, gain 1)",
        )
        _require(
            model.actuator_biastype[i] == mujoco.mjtBias.mjBIAS_NONE or not np.any(model.actuator_biasprm[i]),
            f"actuator '{name}' has bias terms (biasprm {' '.join(f'{x:g}' for x in model.actuator_biasprm[i, :3])}): "
            "a position, velocity or damping actuator is not the direct-drive motor the analytic model has",
        )
        _require(
            model.actuator_dyntype[i] == mujoco.mjtDyn.mjDYN_NONE and model.actuator_delay[i] == 0,
            f"actuator '{name}' has activation dynamics or a delay",
        )
        _require(
            model.actuator_armature[i] == 0 and model.actuator_damping[i] == 0,
            f"actuator '{name}' has armature or damping (give the crank joint its armature instead)",
        )


def _interval(low, high, limited: bool) -> np.ndarray:
    return np.array([low, high], dtype=float) if limited else np.array([-np.inf, np.inf])


def _torque_limit(model: mujoco.MjModel, actuator: int, joint: int) -> np.ndarray:
    """[low, high] N m the motor ``actuator`` (gain 1, gear 1: :func:`_check_actuators`) can apply to
    crank ``joint``: its ctrlrange (unless control clamping is disabled), its forcerange and the
    joint's actuatorfrcrange, intersected; -inf/+inf where unlimited."""
    clamp_ctrl = not model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CLAMPCTRL
    limit = np.array([-np.inf, np.inf])
    for low_high, limited in (
        (model.actuator_ctrlrange[actuator], model.actuator_ctrllimited[actuator] and clamp_ctrl),
        (model.actuator_forcerange[actuator], model.actuator_forcelimited[actuator]),
        (model.jnt_actfrcrange[joint], model.jnt_actfrclimited[joint]),
    ):
        if limited:
            limit = np.array([max(limit[0], low_high[0]), min(limit[1], low_high[1])])
    name = _name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, actuator)
    _require(
        limit[0] <= 0 <= limit[1] and limit[0] < limit[1],
        f"actuator '{name}' can apply only [{limit[0]:g}, {limit[1]:g}] N m (its ctrlrange, forcerange and "
        "the crank's actuatorfrcrange intersected must contain 0)",
    )
    return limit


def _joint_limit(model: mujoco.MjModel, joint: int, leg: int, kind: str) -> JointLimit | None:
    """The range of ``joint`` as a :class:`JointLimit`, or None when it is not limited."""
    if not model.jnt_limited[joint]:
        return None
    name = _name(model, mujoco.mjtObj.mjOBJ_JOINT, joint)
    limit = JointLimit(
        name=name,
        leg=leg,
        kind=kind,
        low=float(model.jnt_range[joint, 0]),
        high=float(model.jnt_range[joint, 1]),
        margin=float(model.jnt_margin[joint]),
    )
    low, high = limit.free
    _require(
        low < high,
        f"joint '{name}' has margin {limit.margin:g} that leaves nothing of its range [{limit.low:g}, {limit.high:g}]",
    )
    return limit


def _crank_interval(limits, crank_ref: float, coupler_ref: float):
    """The alpha range (rad) the limits of one leg's crank, follower and coupler leave, and the
    names of the joints that set its bounds. The crank and the follower turn with alpha (equal
    refs); the coupler's value is coupler_ref - (alpha - crank_ref)."""
    low, high, names = -np.inf, np.inf, [None, None]
    for limit in limits:
        if limit is None or limit.kind == "slider":
            continue
        a, b = limit.free
        if limit.kind == "coupler":
            a, b = crank_ref + coupler_ref - b, crank_ref + coupler_ref - a
        if a > low:
            low, names[0] = a, limit.name
        if b < high:
            high, names[1] = b, limit.name
    return (low, high), tuple(names)


def _colliding_pair(model: mujoco.MjModel):
    """The first pair of geoms MuJoCo would test for contact, as names, or None: contacts not
    disabled, explicit <pair>s, or two geoms on different bodies (not both fixed, not parent and
    child unless that filter is off, not excluded) whose contype and conaffinity match."""
    if model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT:
        return None
    geom = lambda g: _name(model, mujoco.mjtObj.mjOBJ_GEOM, g)  # noqa: E731
    if model.npair:
        return geom(model.pair_geom1[0]), geom(model.pair_geom2[0])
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
                return geom(g1), geom(g2)
    return None


def _check_no_other_forces(model: mujoco.MjModel) -> None:
    """No force the analytic model leaves out: contacts, tendons, gravity compensation, a fluid
    medium, armature on the free platform, gravity or the loop constraints switched off."""
    pair = _colliding_pair(model)
    if pair is not None:
        _require(
            False,
            f"contacts are enabled between geoms '{pair[0]}' and '{pair[1]}' (the analytic model "
            "has none: set contype and conaffinity to 0, or disable contacts)",
        )
    _require(model.ntendon == 0, "the model has tendons")
    _require(not np.any(model.body_gravcomp), "a body has gravity compensation (gravcomp)")
    _require(
        model.opt.density == 0 and model.opt.viscosity == 0 and not np.any(model.opt.wind),
        "the model has a fluid medium (density, viscosity or wind)",
    )
    for flag, what in (
        (mujoco.mjtDisableBit.mjDSBL_GRAVITY, "gravity"),
        (mujoco.mjtDisableBit.mjDSBL_CONSTRAINT, "constraints"),
        (mujoco.mjtDisableBit.mjDSBL_EQUALITY, "equality constraints"),
        (mujoco.mjtDisableBit.mjDSBL_ACTUATION, "actuation (the motors)"),
    ):
        _require(not model.opt.disableflags & flag, f"{what} disabled in <option><flag>")


def _read_parameters(model: mujoco.MjModel) -> RobotParameters:
    data = mujoco.MjData(model)
    data.qpos[:] = model.qpos0
    mujoco.mj_kinematics(model, data)
    body = lambda name: _id(model, mujoco.mjtObj.mjOBJ_BODY, name)  # noqa: E731
    joint = lambda name: _id(model, mujoco.mjtObj.mjOBJ_JOINT, name)  # noqa: E731
    site = lambda name: data.site_xpos[_id(model, mujoco.mjtObj.mjOBJ_SITE, name)].copy()  # noqa: E731
    ez = np.array([0.0, 0.0, 1.0])
    hinge, slide, free = (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE, mujoco.mjtJoint.mjJNT_FREE)

    for j in range(model.njnt):
        dof = model.jnt_dofadr[j]
        name = _joint_label(model, j)
        _require(
            model.jnt_stiffness[j] == 0 and not np.any(model.jnt_stiffnesspoly[j]),
            f"joint '{name}' has a spring (stiffness)",
        )
        ndof = 6 if model.jnt_type[j] == free else 1
        _require(
            not np.any(model.dof_damping[dof : dof + ndof]) and not np.any(model.dof_dampingpoly[dof : dof + ndof]),
            f"joint '{name}' has damping",
        )
        _require(not np.any(model.dof_frictionloss[dof : dof + ndof]), f"joint '{name}' has friction")

    per_leg: dict[str, list] = {
        key: []
        for key in (
            "radial",
            "tangential",
            "r_f",
            "a",
            "b",
            "h",
            "range",
            "slider_range",
            "J",
            "mass_moment",
            "m_t",
            "m_s",
            "m_sb",
            "crank_qpos",
            "coupler_qpos",
            "follower_qpos",
            "slider_qpos",
            "crank_dof",
            "coupler_dof",
            "follower_dof",
            "slider_dof",
            "coupler_ref",
            "crank_ref",
            "actuator",
            "joint_limits",
            "range_joint",
            "slider_range_joint",
        )
    }
    for k in range(1, N_LEGS + 1):
        base = body(f"base_{k}")
        frame = data.xmat[base].reshape(3, 3)
        u, v = frame[:, 0], frame[:, 1]
        gamma = LEG_ANGLES[k - 1]
        tilt = float(np.degrees(np.arccos(np.clip(frame[2, 2], -1.0, 1.0))))
        _require(
            np.allclose(frame[:, 2], ez, atol=GEOMETRY_TOL),
            f"base_{k} is tilted by {tilt:.3g} deg (its Z axis points along ({frame[0, 2]:.3f}, {frame[1, 2]:.3f}, "
            f"{frame[2, 2]:.3f})): a leg's base must stand upright, rotated only about Z, by "
            f"{np.degrees(gamma):.0f} deg",
        )
        _require(
            np.allclose(u, [np.cos(gamma), np.sin(gamma), 0.0], atol=GEOMETRY_TOL),
            f"base_{k} is rotated by {np.degrees(np.arctan2(u[1], u[0])) % 360:.3f} deg about Z; leg {k} must be "
            f"at {np.degrees(gamma):.0f} deg",
        )
        jc, jo, jf, js = (joint(f"{n}_{k}") for n in ("crank", "coupler", "follower", "slider"))
        for j, kind, label in (
            (jc, hinge, "crank"),
            (jo, hinge, "coupler"),
            (jf, hinge, "follower"),
            (js, slide, "slider"),
        ):
            _require(model.jnt_type[j] == kind, f"joint '{label}_{k}' has the wrong type")
            _require(
                np.allclose(data.xaxis[j], u, atol=GEOMETRY_TOL),
                f"joint '{label}_{k}' axis must be the leg's radial X axis",
            )
        A, B, D = data.xanchor[jc].copy(), data.xanchor[jo].copy(), data.xanchor[jf].copy()
        C, C_follower, H = site(f"coupler_C_{k}"), site(f"follower_C_{k}"), site(f"slider_H_{k}")
        O_k = 0.5 * (A + D)
        _require(
            abs(O_k @ v) < GEOMETRY_TOL and abs(O_k[2]) < GEOMETRY_TOL,
            f"leg {k}'s base A-D must be centred on the radial line in the plane z = 0",
        )
        _require(
            abs((A - O_k) @ u) < GEOMETRY_TOL
            and abs((D - O_k) @ u) < GEOMETRY_TOL
            and abs((D - A) @ ez) < GEOMETRY_TOL,
            f"leg {k}'s base A-D must run along the leg's Y axis",
        )
        _require(
            np.allclose(C, C_follower, atol=GEOMETRY_TOL),
            f"leg {k}'s parallelogram is not closed at qpos0 (coupler_C_{k} != follower_C_{k})",
        )
        _require(
            np.allclose(C - D, B - A, atol=GEOMETRY_TOL) and np.allclose(C - B, D - A, atol=GEOMETRY_TOL),
            f"leg {k}'s A B C D is not a parallelogram",
        )
        crank = B - A
        b = float(np.linalg.norm(crank))
        alpha0 = float(np.arctan2(crank @ ez, crank @ v))
        qc, qo, qf, qs = (model.jnt_qposadr[j] for j in (jc, jo, jf, js))
        _require(
            abs(model.qpos0[qc] - alpha0) < GEOMETRY_TOL,
            f"crank_{k}'s ref ({model.qpos0[qc]:.6f}) must equal its angle alpha at qpos0 ({alpha0:.6f})",
        )
        mid = 0.5 * (B + C)
        h = float((H - mid) @ ez)
        _require(abs((H - mid) @ v) < GEOMETRY_TOL, f"slider_H_{k} must sit above the coupler's midpoint")
        _require(
            abs(model.qpos0[qs] - (H - O_k) @ u) < GEOMETRY_TOL,
            f"slider_{k}'s ref must equal the leg-frame x of slider_H_{k} at qpos0",
        )

        # Inertia of the leg's links reduced to the crank: the crank and follower rotate with alpha
        # about their fixed hinges, coupler, bar and slider translate by b (cos alpha, sin alpha).
        J, moment = 0.0, np.zeros(2)
        for link, pivot in ((body(f"crank_{k}"), A), (body(f"follower_{k}"), D)):
            m, com, inertia = _link_inertia(model, data, link)
            r = com - pivot
            J += u @ inertia @ u + m * (r @ r - (r @ u) ** 2)
            delta = np.arctan2(r @ ez, r @ v) - alpha0
            moment += m * np.hypot(r @ v, r @ ez) * np.array([np.cos(delta), np.sin(delta)])
        m_coupler = _link_inertia(model, data, body(f"coupler_{k}"))[0]
        m_slider = _link_inertia(model, data, body(f"slider_{k}"))[0]
        m_t = m_coupler + m_slider
        J += m_t * b**2 + sum(model.dof_armature[model.jnt_dofadr[j]] for j in (jc, jo, jf))
        moment += m_t * b * np.array([1.0, 0.0])

        actuators = [
            i
            for i in range(model.nu)
            if model.actuator_trntype[i] == mujoco.mjtTrn.mjTRN_JOINT and model.actuator_trnid[i, 0] == jc
        ]
        _require(
            len(actuators) == 1,
            f"{'no' if not actuators else len(actuators)} actuators drive crank_{k} "
            "(the analytic model has one motor per crank)",
        )
        limits = [
            _joint_limit(model, j, k - 1, kind)
            for j, kind in ((jc, "crank"), (jf, "follower"), (jo, "coupler"), (js, "slider"))
        ]
        (lower, upper), range_joint = _crank_interval(limits, alpha0, float(model.qpos0[qo]))
        _require(
            lower < upper,
            f"the ranges of joints {range_joint[0]} and {range_joint[1]} leave crank_{k} no angle to move through",
        )
        slider_limit = limits[3]
        slider_range = slider_limit.free if slider_limit is not None else (-np.inf, np.inf)
        per_leg["joint_limits"].extend(limit for limit in limits if limit is not None)
        per_leg["range_joint"].append(range_joint)
        per_leg["slider_range_joint"].append((slider_limit.name,) * 2 if slider_limit is not None else (None, None))

        for key, value in (
            ("radial", u),
            ("tangential", v),
            ("r_f", O_k @ u),
            ("a", np.linalg.norm(D - A)),
            ("b", b),
            ("h", h),
            ("range", (lower, upper)),
            ("slider_range", tuple(slider_range)),
            ("J", J),
            ("mass_moment", moment),
            ("m_t", m_t),
            ("m_s", m_slider + model.dof_armature[model.jnt_dofadr[js]]),
            ("m_sb", m_slider),
            ("crank_qpos", qc),
            ("coupler_qpos", qo),
            ("follower_qpos", qf),
            ("slider_qpos", qs),
            ("crank_dof", model.jnt_dofadr[jc]),
            ("coupler_dof", model.jnt_dofadr[jo]),
            ("follower_dof", model.jnt_dofadr[jf]),
            ("slider_dof", model.jnt_dofadr[js]),
            ("coupler_ref", model.qpos0[qo]),
            ("crank_ref", alpha0),
            ("actuator", actuators[0]),
        ):
            per_leg[key].append(value)
        _require(abs(model.qpos0[qf] - alpha0) < GEOMETRY_TOL, f"follower_{k}'s ref must equal crank_{k}'s")

    jp = joint("platform")
    _require(model.jnt_type[jp] == free, "joint 'platform' must be a free joint")
    _require(
        not np.any(model.dof_armature[model.jnt_dofadr[jp] : model.jnt_dofadr[jp] + 6]),
        "joint 'platform' has armature (a free body's inertia is its mass and inertia alone)",
    )
    platform = body("platform")
    P0, R0 = data.xpos[platform].copy(), data.xmat[platform].reshape(3, 3).copy()
    mass, com, inertia = _link_inertia(model, data, platform)
    radii = []
    for k in range(1, N_LEGS + 1):
        local = R0.T @ (site(f"platform_H_{k}") - P0)
        gamma = LEG_ANGLES[k - 1]
        radius = float(np.hypot(local[0], local[1]))
        _require(
            abs(local[2]) < GEOMETRY_TOL and abs(np.arctan2(local[1], local[0]) % (2 * np.pi) - gamma) < GEOMETRY_TOL,
            f"platform_H_{k} must lie in the platform's XY plane at {np.degrees(gamma):.0f} deg",
        )
        radii.append(radius)
    _require(np.ptp(radii) < GEOMETRY_TOL, "the platform's ball joints must lie on one circle")
    r_p = float(np.mean(radii))

    for b_ in range(model.nbody):
        if model.body_jntnum[b_] > 1:
            _require(False, f"body '{mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b_)}' has several joints")
    known = {f"{n}_{k}" for n in ("crank", "coupler", "follower", "slider") for k in (1, 2, 3)} | {"platform"}
    for j in range(model.njnt):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)
        _require(
            name in known, f"unexpected joint {_joint_label(model, j)!r} (the analytic model knows only the CaPaMan's)"
        )

    _check_loops(model)
    _check_actuators(model)
    _check_no_other_forces(model)
    _check_home_keyframe(model)
    as_array = lambda key, dtype=float: np.array(per_leg[key], dtype=dtype)  # noqa: E731
    layout = JointLayout(
        crank_qpos=as_array("crank_qpos", int),
        coupler_qpos=as_array("coupler_qpos", int),
        follower_qpos=as_array("follower_qpos", int),
        slider_qpos=as_array("slider_qpos", int),
        crank_dof=as_array("crank_dof", int),
        coupler_dof=as_array("coupler_dof", int),
        follower_dof=as_array("follower_dof", int),
        slider_dof=as_array("slider_dof", int),
        coupler_ref=as_array("coupler_ref"),
        crank_ref=as_array("crank_ref"),
        platform_qpos=int(model.jnt_qposadr[jp]),
        platform_dof=int(model.jnt_dofadr[jp]),
        actuators=as_array("actuator", int),
        nq=model.nq,
        nv=model.nv,
        crank_range_joint=tuple(per_leg["range_joint"]),
        slider_range_joint=tuple(per_leg["slider_range_joint"]),
        joint_limits=tuple(per_leg["joint_limits"]),
        motor_names=tuple(_name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, a) for a in per_leg["actuator"]),
    )
    torque_limit = np.array([_torque_limit(model, a, model.actuator_trnid[a, 0]) for a in per_leg["actuator"]])
    return RobotParameters(
        leg_angle=LEG_ANGLES.copy(),
        radial=as_array("radial"),
        tangential=as_array("tangential"),
        fixed_radius=as_array("r_f"),
        base_length=as_array("a"),
        crank_length=as_array("b"),
        bar_height=as_array("h"),
        platform_radius=r_p,
        crank_range=as_array("range"),
        slider_range=as_array("slider_range"),
        torque_limit=torque_limit,
        leg_inertia=as_array("J"),
        leg_mass_moment=as_array("mass_moment"),
        translating_mass=as_array("m_t"),
        slider_mass=as_array("m_s"),
        slider_body_mass=as_array("m_sb"),
        platform_mass=float(mass),
        platform_com=R0.T @ (com - P0),
        platform_inertia=R0.T @ inertia @ R0,
        gravity=model.opt.gravity.copy(),
        moving_mass=float(sum(model.body_mass[b] for b in range(model.nbody) if model.body_weldid[b] != 0)),
        layout=layout,
    )
