"""The MJCF model and the robot parameters the analytic model reads from it.

``models/capaman.xml`` is the one place where geometry and inertia are written down. This module
compiles it with MuJoCo and extracts, from the compiled model at its reference configuration
(qpos0), every number the closed-form kinematics and the Newton-Euler dynamics need. It also checks
that the model really is a CaPaMan laid out as ``docs/mechanism.md`` describes (parallelograms, leg
angles, joint references), so that a changed robot is either described correctly or refused.
The reading is done by :mod:`capaman_sim.mjcf_bodies` (legs and platform),
:mod:`capaman_sim.mjcf_motors` (motors and joint limits) and :mod:`capaman_sim.mjcf_refusals`
(the layout and what else refuses a model); this module puts their results together.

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
from .mjcf_bodies import LegData, PlatformData, read_leg, read_platform
from .mjcf_motors import JointLimit, check_actuators, torque_limit
from .mjcf_refusals import (
    LEG_ANGLES,
    N_LEGS,
    check_home_keyframe,
    check_joint_set,
    check_loops,
    check_no_other_forces,
    check_passive_joints,
    element_name,
)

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
        """Read the parameters from a compiled model, checking the CaPaMan layout: raises
        :class:`ModelError` (one line) when the model is not a CaPaMan the analytic model
        describes (``docs/mujoco-model.md``)."""
        data = mujoco.MjData(model)
        data.qpos[:] = model.qpos0
        mujoco.mj_kinematics(model, data)
        check_passive_joints(model)
        legs = [read_leg(model, data, k) for k in range(1, N_LEGS + 1)]
        platform = read_platform(model, data)
        check_joint_set(model)
        check_loops(model)
        check_actuators(model)
        check_no_other_forces(model)
        check_home_keyframe(model)
        return _parameters(model, legs, platform)

    @classmethod
    def load(cls, path: str | os.PathLike | None = None) -> RobotParameters:
        """Compile ``path`` (default model) and read its parameters."""
        return cls.from_model(load_model(path))


def _layout(model: mujoco.MjModel, legs: list[LegData], platform: PlatformData) -> JointLayout:
    """The :class:`JointLayout` of the legs and the platform read from ``model``."""
    return JointLayout(
        crank_qpos=np.array([leg.crank_qpos for leg in legs], dtype=int),
        coupler_qpos=np.array([leg.coupler_qpos for leg in legs], dtype=int),
        follower_qpos=np.array([leg.follower_qpos for leg in legs], dtype=int),
        slider_qpos=np.array([leg.slider_qpos for leg in legs], dtype=int),
        crank_dof=np.array([leg.crank_dof for leg in legs], dtype=int),
        coupler_dof=np.array([leg.coupler_dof for leg in legs], dtype=int),
        follower_dof=np.array([leg.follower_dof for leg in legs], dtype=int),
        slider_dof=np.array([leg.slider_dof for leg in legs], dtype=int),
        coupler_ref=np.array([leg.coupler_ref for leg in legs], dtype=float),
        crank_ref=np.array([leg.crank_ref for leg in legs], dtype=float),
        platform_qpos=platform.qpos,
        platform_dof=platform.dof,
        actuators=np.array([leg.actuator for leg in legs], dtype=int),
        nq=model.nq,
        nv=model.nv,
        crank_range_joint=tuple(leg.crank_range_joint for leg in legs),
        slider_range_joint=tuple(leg.slider_range_joint for leg in legs),
        joint_limits=tuple(limit for leg in legs for limit in leg.joint_limits),
        motor_names=tuple(element_name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, leg.actuator) for leg in legs),
    )


def _parameters(model: mujoco.MjModel, legs: list[LegData], platform: PlatformData) -> RobotParameters:
    """The :class:`RobotParameters` of the checked legs and platform of ``model``, the motors'
    torque limits included."""
    return RobotParameters(
        leg_angle=LEG_ANGLES.copy(),
        radial=np.array([leg.radial for leg in legs], dtype=float),
        tangential=np.array([leg.tangential for leg in legs], dtype=float),
        fixed_radius=np.array([leg.fixed_radius for leg in legs], dtype=float),
        base_length=np.array([leg.base_length for leg in legs], dtype=float),
        crank_length=np.array([leg.crank_length for leg in legs], dtype=float),
        bar_height=np.array([leg.bar_height for leg in legs], dtype=float),
        platform_radius=platform.radius,
        crank_range=np.array([leg.crank_range for leg in legs], dtype=float),
        slider_range=np.array([leg.slider_range for leg in legs], dtype=float),
        torque_limit=np.array(
            [torque_limit(model, leg.actuator, model.actuator_trnid[leg.actuator, 0]) for leg in legs]
        ),
        leg_inertia=np.array([leg.leg_inertia for leg in legs], dtype=float),
        leg_mass_moment=np.array([leg.leg_mass_moment for leg in legs], dtype=float),
        translating_mass=np.array([leg.translating_mass for leg in legs], dtype=float),
        slider_mass=np.array([leg.slider_mass for leg in legs], dtype=float),
        slider_body_mass=np.array([leg.slider_body_mass for leg in legs], dtype=float),
        platform_mass=platform.mass,
        platform_com=platform.com,
        platform_inertia=platform.inertia,
        gravity=model.opt.gravity.copy(),
        moving_mass=float(sum(model.body_mass[b] for b in range(model.nbody) if model.body_weldid[b] != 0)),
        layout=_layout(model, legs, platform),
    )
