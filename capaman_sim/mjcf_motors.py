"""The motors and the joint limits of a compiled CaPaMan MJCF: the torque each motor can apply to
its crank, and the crank and slider ranges the joints' limits leave (rad, m, N m)."""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from .mjcf_refusals import N_LEGS, element_name, require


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


def check_actuators(model: mujoco.MjModel) -> None:
    """Three direct-drive motors, one per crank (the per-crank check is :func:`crank_actuator`):
    joint transmission, gear 1, gain 1, no bias, no activation dynamics. The force on crank k is
    then ctrl_k, clamped by the motor's ctrlrange, forcerange and the crank's actuatorfrcrange
    (:func:`torque_limit`). A gearbox is written as the torque at the crank (gear 1), its reflected
    inertia as the crank joint's armature."""
    require(model.nu == N_LEGS, f"{model.nu} actuators; the analytic model has one motor per crank, 3 in all")
    for i in range(model.nu):
        name = element_name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, i)
        target = int(model.actuator_trnid[i, 0])
        joint = element_name(model, mujoco.mjtObj.mjOBJ_JOINT, target) if target >= 0 else "?"
        require(
            model.actuator_trntype[i] == mujoco.mjtTrn.mjTRN_JOINT and joint.startswith("crank_"),
            f"actuator '{name}' drives '{joint}', not a crank joint",
        )
        require(
            np.array_equal(model.actuator_gear[i], [1, 0, 0, 0, 0, 0]),
            f"actuator '{name}' has gear {model.actuator_gear[i, 0]:g}: the crank torque is the control "
            "only with gear 1 (write a gearbox as the torque at the crank, its inertia as the crank's armature)",
        )
        require(
            model.actuator_gaintype[i] == mujoco.mjtGain.mjGAIN_FIXED and model.actuator_gainprm[i, 0] == 1,
            f"actuator '{name}' has gain {model.actuator_gainprm[i, 0]:g}"
            + ("" if model.actuator_gaintype[i] == mujoco.mjtGain.mjGAIN_FIXED else " of a non-fixed type")
            + ": the analytic model's motor applies its control as the crank torque (a <motor>, gain 1)",
        )
        require(
            model.actuator_biastype[i] == mujoco.mjtBias.mjBIAS_NONE or not np.any(model.actuator_biasprm[i]),
            f"actuator '{name}' has bias terms (biasprm {' '.join(f'{x:g}' for x in model.actuator_biasprm[i, :3])}): "
            "a position, velocity or damping actuator is not the direct-drive motor the analytic model has",
        )
        require(
            model.actuator_dyntype[i] == mujoco.mjtDyn.mjDYN_NONE and model.actuator_delay[i] == 0,
            f"actuator '{name}' has activation dynamics or a delay",
        )
        require(
            model.actuator_armature[i] == 0 and model.actuator_damping[i] == 0,
            f"actuator '{name}' has armature or damping (give the crank joint its armature instead)",
        )


def crank_actuator(model: mujoco.MjModel, crank: int, leg: int) -> int:
    """The id of the one actuator that drives joint ``crank`` (leg ``leg``, 1-3); refused when
    none or several do."""
    actuators = [
        i
        for i in range(model.nu)
        if model.actuator_trntype[i] == mujoco.mjtTrn.mjTRN_JOINT and model.actuator_trnid[i, 0] == crank
    ]
    require(
        len(actuators) == 1,
        f"{'no' if not actuators else len(actuators)} actuators drive crank_{leg} "
        "(the analytic model has one motor per crank)",
    )
    return actuators[0]


def torque_limit(model: mujoco.MjModel, actuator: int, joint: int) -> np.ndarray:
    """[low, high] N m the motor ``actuator`` (gain 1, gear 1: :func:`check_actuators`) can apply to
    crank ``joint``: its ctrlrange (unless control clamping is disabled), its forcerange and the
    joint's actuatorfrcrange, intersected; -inf/+inf where unlimited. Refused unless it contains 0."""
    clamp_ctrl = not model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CLAMPCTRL
    limit = np.array([-np.inf, np.inf])
    for low_high, limited in (
        (model.actuator_ctrlrange[actuator], model.actuator_ctrllimited[actuator] and clamp_ctrl),
        (model.actuator_forcerange[actuator], model.actuator_forcelimited[actuator]),
        (model.jnt_actfrcrange[joint], model.jnt_actfrclimited[joint]),
    ):
        if limited:
            limit = np.array([max(limit[0], low_high[0]), min(limit[1], low_high[1])])
    name = element_name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, actuator)
    require(
        limit[0] <= 0 <= limit[1] and limit[0] < limit[1],
        f"actuator '{name}' can apply only [{limit[0]:g}, {limit[1]:g}] N m (its ctrlrange, forcerange and "
        "the crank's actuatorfrcrange intersected must contain 0)",
    )
    return limit


def joint_limit(model: mujoco.MjModel, joint: int, leg: int, kind: str) -> JointLimit | None:
    """The range of ``joint`` as a :class:`JointLimit`, or None when it is not limited; refused
    when its margin leaves nothing of its range."""
    if not model.jnt_limited[joint]:
        return None
    name = element_name(model, mujoco.mjtObj.mjOBJ_JOINT, joint)
    limit = JointLimit(
        name=name,
        leg=leg,
        kind=kind,
        low=float(model.jnt_range[joint, 0]),
        high=float(model.jnt_range[joint, 1]),
        margin=float(model.jnt_margin[joint]),
    )
    low, high = limit.free
    require(
        low < high,
        f"joint '{name}' has margin {limit.margin:g} that leaves nothing of its range [{limit.low:g}, {limit.high:g}]",
    )
    return limit


def crank_interval(
    limits: list[JointLimit | None], crank_ref: float, coupler_ref: float
) -> tuple[tuple[float, float], tuple[str | None, str | None]]:
    """The alpha range (rad) the limits of one leg's crank, follower and coupler leave, and the
    names of the joints that set its bounds (None where a bound is infinite). The crank and the
    follower turn with alpha (equal refs); the coupler's value is coupler_ref - (alpha - crank_ref)."""
    low, high = -np.inf, np.inf
    names: list[str | None] = [None, None]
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
    return (low, high), (names[0], names[1])
