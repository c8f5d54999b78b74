"""The dynamic replay: a forward simulation of the closed chain following a plan.

From a consistent rest state the cranks follow the plan under MuJoCo's actuators while the
simulation steps, recording per step the crank torques, the simulated crank angles and rates,
the loop violation and MuJoCo's mechanical energy. Modes:

* ``feedback``: a stiff PD servo on the planned angle *and rate*, no analytic input at all, so the
  torques come from the simulation only. The crank motor is turned into a position servo with
  an affine bias, force = kp (ctrl - q) - kv q_dot, and fed ctrl = alpha_ref + (kv/kp) alpha_dot_ref,
  which makes it kp (alpha_ref - q) + kv (alpha_dot_ref - q_dot) exactly: a velocity reference
  (``docs/mujoco-model.md``: damping the absolute velocity alone lags by degrees). This is MuJoCo 4's
  ``pid`` actuator with position and velocity setpoints and no integral term.
* ``feedforward``: the analytic torque plus a soft PD correction, kp = 500 N m/rad (20 times
  softer than the feedback servo's) and kv = 3.5 N m s/rad: natural frequencies 240-346 rad/s,
  damping ratios 0.84-1.21 over the reduced crank inertia (near critical), slowest decay rate
  183 1/s. With the exact torques fed forward the correction answers only the integration error:
  the feed-forward torque figure shows how little the analytic model leaves to feedback.
* ``open_loop``: the analytic torques alone; reports how far the mechanism drifts.

Before the motion the servo holds the start pose for ``settle`` seconds (default 0.05 s, 27 time
constants of the feedback servo's slowest mode) so that the loops and the servo reach
equilibrium; that settling is not recorded.

**Integration: RK4, with the plan looked up at every stage.** A control written before
``mj_step`` would be held over the whole step while the plan moves on (under RK4 the held
position reference lags by h/2). Instead the controls are set at each stage by a control
callback (:mod:`capaman_sim.simulation.control`) from a table computed once on the stage grid
j h/2, j = 0 .. 2 n: RK4's stages at t_n, t_n + h/2, t_n + h/2, t_n + h read rows 2n, 2n + 1,
2n + 1, 2n + 2 (the row from the stage's offset in half steps from the step's start, so round-off
in the simulation time never moves a row). Everything recorded for step n belongs to the state
at t_n: qpos and qvel before the step, the energy and the loop residuals copied by the callback
at the step's first stage (``mj_step`` starts with a forward pass at that state; after an RK4
step these fields hold stage-4 values), and the torque is the actuator's law at that state and
control, gain ctrl + b0 + b1 q + b2 q_dot, exactly what MuJoCo applied at that stage. Under Euler
the callback runs once per step, at t_n: a zero-order hold.

Gains. The reduced crank inertia of this model lies between 0.0042 and 0.0087 kg m^2 (the
eigenvalues of MuJoCo's mass matrix projected on the crank coordinates, along the optima). The
feedback-alone servo, kp = 10000 N m/rad and kv = 9.5 N m s/rad, has natural frequencies of
1070-1550 rad/s, damping ratios 0.51-0.74 and a slowest decay rate of 545 1/s; its fastest pole
must stay inside the range where RK4 keeps a stiff servo accurate
(:mod:`capaman_sim.simulation.servo`, which refuses a timestep outside it). A step in the
planned acceleration at the start (a rest-to-rest spline starts with alpha_ddot != 0) cannot be
followed by feedback alone: the servo's answer decays as exp(-sigma_min t), and the verdict
leaves that start window out of the feedback-alone figures
(:func:`capaman_sim.simulation.servo.start_window`). Feed-forward needs no window. The choice
of these gains and of the settling time, measured, is in ``docs/mujoco-model.md``.
"""

from __future__ import annotations

import contextlib
import copy
from dataclasses import dataclass, field

import mujoco
import numpy as np

from ..dynamics import gravity_torques
from ..errors import CapamanError
from ..kinematics import platform_motion
from ..limits import check_steps
from ..model import RobotParameters
from ..trajectory import CubicBSplineTrajectory
from .assembly import mjcf_state
from .control import stage_control
from .plan import PlannedMotion, plan_simulation, servo_controls, simulation_times
from .servo import check_timestep
from .settings import MODES, ReplaySettings, ServoGains, check_integrator

CHECK_EVERY = 50  # steps between vectorised divergence checks (warnings are checked every step)


@dataclass
class DynamicReplay:
    """One forward simulation, per recorded step n (t_n = n h from the start of the motion)."""

    mode: str
    timestep: float
    gains: ServoGains
    t: np.ndarray  # (n,) s
    alpha_plan: np.ndarray  # (n, 3) rad
    alpha: np.ndarray  # (n, 3) simulated crank angles at t_n, rad
    alpha_dot: np.ndarray  # (n, 3) rad/s
    tau: np.ndarray  # (n, 3) crank torque the actuators applied at the state of t_n, N m
    loop_violation: np.ndarray  # (n,) largest connect error at t_n, m
    energy: np.ndarray  # (n,) MuJoCo's kinetic + potential energy at t_n, J
    qpos: np.ndarray  # (n, nq)
    qvel: np.ndarray  # (n, nv)
    settings: dict = field(default_factory=dict)
    complete: bool = True
    saturated: np.ndarray | None = None  # (n, 3) the actuator's law at t_n lay beyond the motor's torque limit
    limit_joint: np.ndarray | None = None  # (n,) a joint whose limit constraint was engaged at t_n, -1 for none
    limit_names: tuple = ()  # joint names by id of the model (to name limit_joint)

    def limits_acted(self, params: RobotParameters) -> str | None:
        """What limit of the model acted during the run, in words (None if none did): the motors
        that saturated (first time, count of steps) and the joints whose limit constraint engaged."""
        parts, steps = [], len(self.t)
        if self.saturated is not None and np.any(self.saturated):
            motors = np.flatnonzero(np.any(self.saturated, axis=0))
            first = int(np.argmax(np.any(self.saturated, axis=1)))
            limits = "; ".join(
                dict.fromkeys(f"[{params.torque_limit[k, 0]:g}, {params.torque_limit[k, 1]:g}]" for k in motors)
            )
            parts.append(
                f"{', '.join(params.motor_names[k] for k in motors)} saturated at the torque limit {limits} "
                f"N m (first at t = {self.t[first]:.4f} s, in {int(np.sum(np.any(self.saturated, axis=1)))} "
                f"of {steps} steps)"
            )
        if self.limit_joint is not None and np.any(self.limit_joint >= 0):
            joints = list(dict.fromkeys(int(j) for j in self.limit_joint if j >= 0))
            first = int(np.argmax(self.limit_joint >= 0))
            parts.append(
                f"the range limit of joint {', '.join(repr(self.limit_names[j]) for j in joints)} engaged "
                f"(first at t = {self.t[first]:.4f} s, in {int(np.sum(self.limit_joint >= 0))} of {steps} steps)"
            )
        return "; ".join(parts) or None


class SimulationDiverged(CapamanError):
    """The simulation produced NaN or opened a loop; ``replay`` holds what was recorded before."""

    def __init__(self, message: str, replay: DynamicReplay):
        super().__init__(message)
        self.replay = replay


def servo_model(
    model: mujoco.MjModel,
    params: RobotParameters,
    mode: str,
    gains: ServoGains,
    timestep: float,
    loop_timeconst: float | None,
) -> mujoco.MjModel:
    """A copy of ``model`` set up for a ``mode`` run: timestep, energy computation on, loop time
    constant overridden if given, and the crank motors turned into the mode's servos. The robot
    stays as written otherwise: each servo is the same physical motor, so its force is limited to
    the motor's torque limit (:attr:`~capaman_sim.model.RobotParameters.torque_limit`, its
    ctrlrange, forcerange and the crank's actuatorfrcrange folded into the forcerange: the servo's
    control is a position reference, not a torque, so the ctrlrange is not applied to it), and
    every joint range and actuatorfrcrange stays active."""
    check_integrator(model)
    sim = copy.deepcopy(model)
    sim.opt.timestep = timestep
    sim.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_ENERGY
    if loop_timeconst is not None:
        sim.eq_solref[:, 0] = loop_timeconst
    for k, actuator in enumerate(params.layout.actuators):
        sim.actuator_gaintype[actuator] = mujoco.mjtGain.mjGAIN_FIXED
        sim.actuator_gainprm[actuator, :] = 0.0
        sim.actuator_biasprm[actuator, :] = 0.0
        if mode == "open_loop":
            sim.actuator_gainprm[actuator, 0] = 1.0
            sim.actuator_biastype[actuator] = mujoco.mjtBias.mjBIAS_NONE
        else:
            sim.actuator_gainprm[actuator, 0] = gains.kp
            sim.actuator_biastype[actuator] = mujoco.mjtBias.mjBIAS_AFFINE
            sim.actuator_biasprm[actuator, 1] = -gains.kp
            sim.actuator_biasprm[actuator, 2] = -gains.kv
        sim.actuator_gear[actuator, 0] = 1.0
        sim.actuator_ctrllimited[actuator] = 0
        limit = params.torque_limit[k]
        sim.actuator_forcelimited[actuator] = int(np.any(np.isfinite(limit)))
        sim.actuator_forcerange[actuator] = np.clip(limit, -1e300, 1e300)  # MuJoCo takes finite numbers
    return sim


@contextlib.contextmanager
def _captured_mujoco_warnings():
    """Collect MuJoCo's warnings instead of printing them and writing MUJOCO_LOG.TXT."""
    messages: list[str] = []
    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(lambda text: messages.append(" ".join(str(text).split())))
    try:
        yield messages
    finally:
        mujoco.set_mju_user_warning(previous)


def _loop_rows(model: mujoco.MjModel) -> list[int]:
    """The connect equalities (3 constraint rows each, first in efc_pos)."""
    return [e for e in range(model.neq) if model.eq_type[e] == mujoco.mjtEq.mjEQ_CONNECT]


def _violation(residual: np.ndarray) -> np.ndarray:
    """Largest connect error (m) per state from equality residuals (..., 3 n)."""
    residual = np.asarray(residual)
    if residual.shape[-1] == 0:
        return np.zeros(residual.shape[:-1])
    pairs = residual.reshape(residual.shape[:-1] + (residual.shape[-1] // 3, 3))
    return np.max(np.linalg.norm(pairs, axis=-1), axis=-1)


def _failure_text(warnings: list, violation: float, limit: float, where: str) -> str:
    """The one line that says how and where a simulation diverged."""
    if warnings or not np.isfinite(violation):
        said = f" (MuJoCo: {warnings[0]})" if warnings else ""
        return f"simulation diverged {where}: NaN or huge acceleration{said}"
    return f"simulation diverged {where}: a loop opened by {violation:.2e} m > {limit:.0e} m"


def checked_settings(
    model: mujoco.MjModel,
    params: RobotParameters,
    trajectory: CubicBSplineTrajectory,
    mode: str,
    settings: ReplaySettings,
    servo_check: bool = True,
) -> ReplaySettings:
    """``settings`` resolved against ``model`` (:meth:`ReplaySettings.resolved`) once everything a
    ``mode`` run of ``trajectory`` needs is checked: the mode, a single trajectory, the step
    count, and (unless ``servo_check`` is False) the timestep against the mode's servo
    (:func:`~capaman_sim.simulation.servo.check_timestep`). Raises :class:`CapamanError`."""
    if mode not in MODES:
        raise CapamanError(f"unknown replay mode '{mode}' (choose from {', '.join(MODES)})")
    if trajectory.batch_shape:
        raise CapamanError("dynamic_replay takes a single trajectory, not a batch")
    resolved = settings.resolved(model)
    label = mode.replace("_", " ")
    check_steps(float(trajectory.duration), resolved.dt, resolved.settle, f"a {label} replay")
    if servo_check:
        check_timestep(params, trajectory, resolved.gains[mode], resolved.dt, f"{label} servo")
    return resolved


def dynamic_replay(
    model: mujoco.MjModel,
    params: RobotParameters,
    trajectory: CubicBSplineTrajectory,
    mode: str = "feedback",
    settings: ReplaySettings | None = None,
    *,
    plan: PlannedMotion | None = None,
    progress=None,
    on_block=None,
    servo_check: bool = True,
) -> DynamicReplay:
    """Simulate the closed chain following ``trajectory`` in ``mode`` (see module docstring) with
    ``settings`` (default :class:`ReplaySettings`: the model's timestep, the default gains).

    The settings and the run are checked first (:func:`checked_settings`; a timestep too
    large for the mode's servo is refused unless ``servo_check`` is False, to re-run a recorded
    simulation as it was). ``plan``, if given, is the trajectory already sampled for this run
    (:func:`~capaman_sim.simulation.plan.plan_simulation` at the settings' timestep), so that it
    is not sampled again. ``progress``, if given, is called with the fraction done; ``on_block``,
    if given, with ``(t, qpos, qvel, tau, energy, loop_violation)`` of each block of steps as soon
    as it is checked (every 50 steps), so that a log can be written while the run goes on. Raises
    :class:`SimulationDiverged` (holding the steps recorded so far) on NaN or a loop opened by
    more than ``settings.divergence`` metres.
    """
    resolved = checked_settings(model, params, trajectory, mode, settings or ReplaySettings(), servo_check)
    if plan is None:
        plan = plan_simulation(params, trajectory, resolved.dt)
    elif plan.trajectory is not trajectory or plan.timestep != resolved.dt:
        raise CapamanError("the planned motion handed to dynamic_replay is not sampled for this run's timestep")
    return simulate(model, params, plan, mode, resolved, progress=progress, on_block=on_block)


def simulate(
    model: mujoco.MjModel,
    params: RobotParameters,
    plan: PlannedMotion,
    mode: str,
    settings: ReplaySettings,
    *,
    progress=None,
    on_block=None,
) -> DynamicReplay:
    """The ``mode`` simulation of ``plan`` under ``settings`` that :func:`checked_settings`
    has resolved and checked and ``plan`` is sampled for (:func:`dynamic_replay` says the rest)."""
    steps = len(simulation_times(float(plan.trajectory.duration), settings.dt))
    if plan.timestep != settings.dt or len(plan.t) != steps:
        raise CapamanError("the planned motion handed to dynamic_replay is not sampled for this run's timestep")
    run = _Simulation(model, params, plan, mode, settings)
    with _captured_mujoco_warnings() as warnings:
        failure = run.settle(warnings)
        if failure is None:
            failure = run.follow_plan(warnings, progress, on_block)
    replay = run.replay(complete=failure is None)
    if failure is not None:
        acted = replay.limits_acted(params)
        raise SimulationDiverged(failure + (f"; a limit of the model acted: {acted}" if acted else ""), replay)
    if progress is not None:
        progress(1.0)
    return replay


class _Simulation:
    """The state of one :func:`simulate` run: the servo model and its data, the stage-control
    table, and the per-step logs filled as the run goes (NaN until recorded)."""

    def __init__(
        self, model: mujoco.MjModel, params: RobotParameters, plan: PlannedMotion, mode: str, settings: ReplaySettings
    ):
        self.params, self.plan, self.mode, self.settings = params, plan, mode, settings
        self.gains = settings.gains[mode]
        self.sim = servo_model(model, params, mode, self.gains, settings.dt, settings.loop_timeconst)
        self.data = mujoco.MjData(self.sim)
        self.rows = plan.stage_controls(mode, self.gains)  # rows 2n, 2n + 1, 2n + 2 serve step n
        steps, sim = len(plan.t), self.sim
        self.ne = 3 * len(_loop_rows(sim))
        self.qpos_log, self.qvel_log = np.full((steps, sim.nq), np.nan), np.full((steps, sim.nv), np.nan)
        self.tau_log, self.energy_log = np.full((steps, 3), np.nan), np.full((steps, 2), np.nan)
        self.loop_log = np.full((steps, self.ne), np.nan)
        self.saturated_log = np.zeros((steps, 3), dtype=bool)
        self.limit_log = np.full(steps, -1)
        self.recorded = 0  # steps recorded and checked
        self.step: list = [0, 0.0]  # index and start time of the step being taken

    def settle(self, warnings: list) -> str | None:
        """Hold the start pose for ``settle`` seconds from the assembled rest state (constant
        control: no callback needed); the failure text if it diverged, else None."""
        params, data, divergence = self.params, self.data, self.settings.divergence
        zero = np.zeros(3)
        start = self.plan.alpha[0]
        data.qpos[:], _ = mjcf_state(params, start, zero, platform_motion(params, start, zero, zero))
        hold_ff = zero if self.mode == "feedback" else gravity_torques(params, start)
        hold = servo_controls(self.mode, self.gains, start, zero, hold_ff)
        failure = None
        for _ in range(int(round(self.settings.settle / self.settings.dt))):
            data.ctrl[:] = hold
            mujoco.mj_step(self.sim, data)
            if warnings or _violation(data.efc_pos[: self.ne]) > divergence:
                violation = float(_violation(data.efc_pos[: self.ne]))
                failure = _failure_text(warnings, violation, divergence, "while settling before the motion")
                break
        data.time = 0.0
        return failure

    def stage_handler(self):
        """The control callback: the stage's row of the control table, and at a step's first
        stage (the state at t_n) the energy, the loop residuals and an engaged joint limit."""
        ctrl, energy, rows, step, ne = self.data.ctrl, self.data.energy, self.rows, self.step, self.ne
        energy_log, loop_log, limit_log = self.energy_log, self.loop_log, self.limit_log
        two_over_h, last_row = 2.0 / self.settings.dt, len(rows) - 1
        limit_type = mujoco.mjtConstraint.mjCNSTR_LIMIT_JOINT

        def set_stage_control(d):
            n, start_time = step
            stage = int((d.time - start_time) * two_over_h + 0.5)  # 0, 1 or 2 half steps into the step
            ctrl[:] = rows[min(2 * n + stage, last_row)]
            if stage == 0:  # the step's first forward pass: the state at t_n
                energy_log[n] = energy
                loop_log[n] = d.efc_pos[:ne]  # efc_pos is laid out anew at every forward pass
                if d.nefc > ne:  # more rows than the loops': a joint within its margin of a limit
                    limits = np.flatnonzero(d.efc_type == limit_type)
                    if len(limits):
                        limit_log[n] = d.efc_id[limits[0]]

        return set_stage_control

    def follow_plan(self, warnings: list, progress, on_block) -> str | None:
        """Step through the plan, checking every :data:`CHECK_EVERY` steps (and at once after a
        MuJoCo warning); the failure text if it diverged, else None."""
        sim, data, steps = self.sim, self.data, len(self.plan.t)
        qpos, qvel, qpos_log, qvel_log, step = data.qpos, data.qvel, self.qpos_log, self.qvel_log, self.step
        with stage_control(data, self.stage_handler()):
            for n in range(steps):
                qpos_log[n], qvel_log[n] = qpos, qvel
                step[0], step[1] = n, data.time
                mujoco.mj_step(sim, data)
                if warnings or n % CHECK_EVERY == CHECK_EVERY - 1 or n == steps - 1:
                    failure = self._check_block(n + 1, warnings, on_block)
                    if failure:
                        return failure
                    if progress is not None:
                        progress(n / steps)
        return None

    def _check_block(self, stop: int, warnings: list, on_block) -> str | None:
        """Record the torques of steps ``recorded`` .. ``stop`` - 1 (the actuator law at the
        recorded states and controls: what MuJoCo applied), check their loops, hand the block to
        ``on_block``; the failure text if the block diverged (recording stops before it)."""
        written, layout, divergence = self.recorded, self.params.layout, self.settings.divergence
        block = slice(written, stop)
        gain, bias = self.sim.actuator_gainprm[layout.actuators, 0], self.sim.actuator_biasprm[layout.actuators, :3]
        force_low, force_high = self.params.torque_limit[:, 0], self.params.torque_limit[:, 1]
        law = (
            gain * self.rows[2 * written : 2 * stop : 2]
            + bias[:, 0]
            + bias[:, 1] * self.qpos_log[block][:, layout.crank_qpos]
            + bias[:, 2] * self.qvel_log[block][:, layout.crank_dof]
        )
        self.tau_log[block] = np.clip(law, force_low, force_high)  # the motor's limit, as MuJoCo clamps
        self.saturated_log[block] = (law < force_low) | (law > force_high)
        violation = _violation(self.loop_log[block])
        bad = ~np.isfinite(violation) | (violation > divergence)
        failure = None
        if warnings or np.any(bad):
            first = written + (int(np.argmax(bad)) if np.any(bad) else len(violation) - 1)
            where = f"at step {first} (t = {self.plan.t[first]:.4f} s)"
            failure = _failure_text(warnings, float(violation[first - written]), divergence, where)
            stop = first
            block = slice(written, stop)
            violation = violation[: stop - written]
        if on_block is not None and stop > written:
            t = self.plan.t
            energy = self.energy_log[block].sum(axis=1)
            on_block(t[block], self.qpos_log[block], self.qvel_log[block], self.tau_log[block], energy, violation)
        self.recorded = stop
        return failure

    def replay(self, complete: bool) -> DynamicReplay:
        """What was recorded, as a :class:`DynamicReplay`."""
        keep, layout, sim = slice(0, self.recorded), self.params.layout, self.sim
        return DynamicReplay(
            mode=self.mode,
            timestep=self.settings.dt,
            gains=self.gains,
            t=self.plan.t[keep],
            alpha_plan=self.plan.alpha[keep],
            alpha=self.qpos_log[keep][:, layout.crank_qpos],
            alpha_dot=self.qvel_log[keep][:, layout.crank_dof],
            tau=self.tau_log[keep],
            loop_violation=_violation(self.loop_log[keep]),
            energy=self.energy_log[keep].sum(axis=1),
            qpos=self.qpos_log[keep],
            qvel=self.qvel_log[keep],
            complete=complete,
            saturated=self.saturated_log[keep],
            limit_joint=self.limit_log[keep],
            limit_names=tuple(mujoco.mj_id2name(sim, mujoco.mjtObj.mjOBJ_JOINT, j) or f"#{j}" for j in range(sim.njnt)),
            settings=self.settings.run_record(sim, self.mode),
        )
