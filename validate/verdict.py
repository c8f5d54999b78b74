"""The verdict on a trajectory's MuJoCo replays: which metrics (``validate.metrics``) are held to
what tolerance, after which start window, in one immutable :class:`Verdict`.

:func:`judge` reduces a :class:`~capaman_sim.simulation.replay.ReplaySet` to its metrics, each held
to the tolerance it is given (the others are reported, not held), in one :class:`Verdict` whose
``passed`` and ``all_passed`` are derived from them. ``capaman replay``, ``capaman validate`` and
``capaman reproduce`` all call it: one implementation, one verdict, and every metric is taken at
the replay's own timestep (a convergence study may show at which timestep a metric would pass, in
its own table, but never changes a verdict).

Start window. The feedback-alone torque and tracking metrics leave out the start window in which
the servo answers the step in planned acceleration at t = 0,

    t_w = max(0, ln(|d tau_0| / (0.1 x 1 % x RMS tau))) / sigma_min

(:func:`feedback_start_window`, from :func:`capaman_sim.simulation.servo.start_window`: until its
answer has decayed to a tenth of what the metric tolerates; zero for a trajectory with zero end
accelerations), and report the whole motion beside them; the energy metric keeps the whole
motion. A motion that ends before its window is refused (:func:`after_window`).

Tolerances. :data:`TOLERANCES` and :data:`PINOCCHIO_TOLERANCE`; :data:`TOLERANCE_REASONS` gives each
one's reason with what it is measured at, at the model's 0.5 ms, RK4, plan looked up at every
stage (``docs/mujoco-model.md``): on the cases' initial trajectories, on "the five optima" (the
optima the full ``capaman reproduce`` validates: SLSQP's at N_p = 80 under the robot's limits) and
on "every optimum" (those and the rest-accel and calibrated optima of the full run).

Open loop (the analytic torques alone): the max crank drift from the plan is reported, not held.
The mechanism driven by torques alone is unstable (its drift grows e-fold within a fraction of a
second, ``docs/mujoco-model.md`` gives the measured drifts): no fixed tolerance holds for every
duration. ``tests/test_replay.py`` holds that torques 1 % off drift far more on short motions.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from types import MappingProxyType

import numpy as np

from capaman_sim.energy import energies
from capaman_sim.errors import CapamanError
from capaman_sim.simulation.plan import plan_motion, simulation_times
from capaman_sim.simulation.replay import ReplaySet
from capaman_sim.simulation.servo import servo_poles, start_window, trajectory_poses
from capaman_sim.simulation.settings import ReplaySettings

from .metrics import ENERGY_FLOOR, TORQUE_FLOOR, max_rel, power_balance, relative, rms, rms_rel, torque_metrics

TOLERANCES = {
    "inverse_max_rel": 1e-13,
    "feedback_rms_rel": 1e-2,
    "feedback_energy_rel": 1e-2,
    "feedback_tracking": 1e-3,
    "feedback_loop_violation": 1e-6,
    "feedback_power_balance_rel": 1e-2,
    "feedforward_rms_rel": 1e-3,
    "feedforward_energy_rel": 1e-3,
}
PINOCCHIO_TOLERANCE = 1e-13  # held as pinocchio_max_rel when Pinocchio is installed
TOLERANCE_REASONS = {  # measured with every metric of judge() (module docstring, "Tolerances")
    # "the five optima": the validated optima of `capaman reproduce` (SLSQP, N_p = 80, under the
    # robot's limits); "every optimum": the sixteen it replays (those, rest accel, calibrated table)
    "inverse_max_rel": "the same physics evaluated twice (MuJoCo's inverse dynamics at the assembled states, split "
    "by the loop Jacobian): round-off only; measured 6.3e-16 to 9.1e-16 on the cases, 1.4e-15 "
    "to 2.1e-15 on the five optima, at most 2.3e-15 on every optimum and 1.1e-15 on the tests' "
    "model variants (the loop forces from the passive rows by batched normal equations; a "
    "null-space basis by SVD per sample left 4.1e-15 to 8.5e-15): about 40 times that",
    "pinocchio_max_rel": "the same inertial parameters through an independent recursion (Pinocchio's RNEA of the "
    "open tree, loop forces removed by virtual power): round-off only; measured 3.4e-16 to "
    "6.8e-16 on the cases, 1.4e-15 to 1.6e-15 on the five optima, at most 1.6e-15 on every "
    "optimum and 7.9e-16 on the tests' model variants: about 60 times that",
    "feedback_rms_rel": "a PD servo makes these torques from the planned angles alone, and 1 % bounds its lag: "
    "measured after the start window 9.8e-5 to 1.2e-3 on the cases, 3.5e-3 to 7.6e-3 on the "
    "five optima, at most 8.0e-3 on every optimum (the optimisers' servo bound holds a plan to "
    "what this servo follows; without it, --limits none, SLSQP's optima reach 1.2e-2 to "
    "1.6e-2 and fail it)",
    "feedback_energy_rel": "the servo's torques do the plan's absolute work but for its lag, 1 %: measured 1.3e-5 "
    "to 1.0e-3 on the cases, 1.3e-5 to 1.9e-3 on the five optima, at most 1.9e-3 on every "
    "optimum",
    "feedback_tracking": "the servo's lag, tau / kp (rad): measured after the start window 4.3e-5 to 8.7e-5 on the "
    "cases, 2.4e-4 to 2.9e-4 on the five optima, at most 2.9e-4 on every optimum",
    "feedback_loop_violation": "the soft loops' lag at the model's 2 ms time constant (m): measured 1.4e-8 to 2.2e-8 "
    "on the cases, 4.5e-8 to 5.4e-8 on the five optima (20 times that), at most 5.4e-8 "
    "on every optimum",
    "feedback_power_balance_rel": "energy conservation of the simulation, 1 % as the replay is required to hold it: "
    "measured 1.4e-5 to 2.3e-4 on the cases, 7.2e-5 to 4.1e-4 on the five optima, at "
    "most 4.5e-4 on every optimum",
    "feedforward_rms_rel": "with the analytic torque fed forward the PD corrects only the integration error: measured "
    "3.0e-6 to 2.3e-5 on the cases, 3.9e-5 to 5.3e-5 on the five optima (20 times that), at "
    "most 5.3e-5 on every optimum",
    "feedforward_energy_rel": "the same integration error in the absolute work: measured 2.4e-6 to 3.1e-5 on the "
    "cases, 1.3e-5 to 3.6e-5 on the five optima (30 times that), at most 4.2e-5 on every "
    "optimum",
}
WINDOW_LEVEL = 0.1  # the start window ends when the servo's answer is this fraction of what feedback_rms_rel tolerates


@dataclass(frozen=True)
class Verdict:
    """Every metric of one trajectory's replays (SI units) and the tolerances it is held to
    (``{key: value}`` each, read-only). Immutable: a metric is added by :meth:`with_metric`, which
    returns a new verdict. Its JSON (:meth:`to_json`) keeps the metrics under ``figures``."""

    metrics: Mapping
    tolerances: Mapping

    def __post_init__(self):
        object.__setattr__(self, "metrics", MappingProxyType(dict(self.metrics)))
        object.__setattr__(self, "tolerances", MappingProxyType(dict(self.tolerances)))

    @property
    def passed(self) -> dict:
        """Per held metric: within its tolerance at the replay's timestep."""
        return {key: bool(self.metrics[key] <= limit) for key, limit in self.tolerances.items()}

    @property
    def all_passed(self) -> bool:
        return all(self.passed.values())

    def with_metric(self, key: str, value: float, tolerance: float | None = None) -> Verdict:
        """This verdict with one more metric (held to ``tolerance`` if given)."""
        tolerances = dict(self.tolerances)
        if tolerance is not None:
            tolerances[key] = tolerance
        return replace(self, metrics={**self.metrics, key: value}, tolerances=tolerances)

    def to_json(self) -> dict:
        return {
            "figures": dict(self.metrics),
            "tolerances": dict(self.tolerances),
            "passed": self.passed,
            "all_passed": self.all_passed,
        }


def feedback_start_window(params, trajectory, tau, gains, imposed: float | None = None) -> float:
    """The start window t_w (s) the feedback-alone torque and tracking metrics leave out:
    ``imposed`` (s) if given (the replay settings' ``transient``), else the window of
    :func:`capaman_sim.simulation.servo.start_window` for a feedback-alone servo with ``gains``,
    until its answer to the start has decayed to :data:`WINDOW_LEVEL` of what feedback_rms_rel
    tolerates, WINDOW_LEVEL x 1 % x max(RMS tau, TORQUE_FLOOR tau_ref) N m, where ``tau``
    (steps, 3) N m are the plan's torques (RMS 0 for no steps)."""
    if imposed is not None:
        return float(imposed)
    rms_tau = rms(tau) if len(tau) else 0.0
    level = WINDOW_LEVEL * TOLERANCES["feedback_rms_rel"] * max(rms_tau, TORQUE_FLOOR * params.torque_scale)
    return start_window(params, trajectory, gains, level)


def after_window(t, window: float, duration: float, imposed: bool = False) -> np.ndarray:
    """The samples of times ``t`` (s) at or after the feedback-alone start window ``window`` (s).
    A motion of ``duration`` (s) that ends before the window closes has no such sample: the
    metrics after the window are undefined, and it is refused in one line (a metric over no
    samples would be NaN or an error, never a verdict). ``imposed``: the window was set by the
    replay settings, not derived."""
    after = np.asarray(t) >= window
    if not np.any(after):
        what = (
            "the start window of {:.1f} ms the replay settings impose"
            if imposed
            else "the feedback servo's start window of {:.1f} ms (the time its answer to the step in planned "
            "acceleration at the start takes to decay)"
        ).format(1e3 * window)
        raise CapamanError(
            f"the motion (T = {1e3 * duration:g} ms) ends before {what}, so the feedback-alone "
            "figures after that window are undefined: use a longer T, or --rest accel (zero end "
            "accelerations: no start window)"
        )
    return after


def check_outlasts_window(model, params, trajectory, settings: ReplaySettings | None = None) -> None:
    """Refuse, before anything is simulated, a motion that :func:`summarise` would refuse: one
    that ends before the feedback-alone start window of its replay under ``settings`` (default
    :class:`~capaman_sim.simulation.settings.ReplaySettings`) on ``model``, ``params``
    (:func:`after_window`; the window from the plan's torques on the replay's own step grid)."""
    settings = (settings or ReplaySettings()).resolved(model)
    t = simulation_times(float(trajectory.duration), settings.dt)
    window = settings.transient
    if window is None:
        tau = plan_motion(params, trajectory, t).tau
        window = feedback_start_window(params, trajectory, tau, settings.gains["feedback"])
    after_window(t, float(window), float(trajectory.duration), settings.transient is not None)


def summarise(replays: ReplaySet) -> Verdict:
    """Every metric of the replays of one trajectory, held to :data:`TOLERANCES`; a motion that
    ends before its start window is refused (:func:`after_window`)."""
    plan, fb, ff, params = replays.plan, replays.feedback, replays.feedforward, replays.params
    tau_ref = params.torque_scale
    torque_floor, energy_floor = TORQUE_FLOOR * tau_ref, ENERGY_FLOOR * tau_ref
    imposed = replays.settings.transient
    window = feedback_start_window(params, plan.trajectory, plan.tau, fb.gains, imposed)
    after = after_window(plan.t, window, float(plan.trajectory.duration), imposed is not None)
    tau = plan.tau
    analytic_energy = energies(plan.t, tau, plan.alpha_dot)
    fb_energy = energies(fb.t, fb.tau, fb.alpha_dot)
    ff_energy = energies(ff.t, ff.tau, ff.alpha_dot)
    fastest, slowest = servo_poles(params, trajectory_poses(plan.trajectory), fb.gains)
    metrics = {
        **torque_metrics(tau, fb.tau, replays.inverse.tau, after, tau_ref),
        "inverse_loop_violation": float(np.max(replays.inverse.loop_violation)),
        "feedback_energy_rel": relative(fb_energy["absolute"], analytic_energy["absolute"], energy_floor),
        "feedback_tracking": float(np.max(np.abs(fb.alpha[after] - plan.alpha[after]))),
        "feedback_tracking_whole_motion": float(np.max(np.abs(fb.alpha - plan.alpha))),
        "feedback_loop_violation": float(np.max(fb.loop_violation)),
        "feedback_power_balance_rel": power_balance(fb, energy_floor),
        "feedforward_rms_rel": rms_rel(ff.tau, tau, floor=torque_floor),
        "feedforward_energy_rel": relative(ff_energy["absolute"], analytic_energy["absolute"], energy_floor),
        "feedforward_tracking": float(np.max(np.abs(ff.alpha - plan.alpha))),
        "energy_analytic": {k: float(v) for k, v in analytic_energy.items()},
        "energy_feedback": {k: float(v) for k, v in fb_energy.items()},
        "energy_feedforward": {k: float(v) for k, v in ff_energy.items()},
        "rms_tau_analytic": rms(tau),
        "torque_scale": tau_ref,
        "timestep": fb.timestep,
        "start_window": window,
        "servo_lambda_h": fastest * fb.timestep,
        "servo_slowest_decay": slowest,
        # what limit of the model acted in each run, in words (the cause failure_lines names)
        "limits_acted": {
            run.mode: acted
            for run in (fb, ff, replays.open_loop)
            if run is not None and (acted := run.limits_acted(params)) is not None
        },
    }
    if replays.open_loop is not None:
        drift = np.abs(replays.open_loop.alpha - plan.alpha[: len(replays.open_loop.t)])
        metrics["open_loop_max_drift"] = float(np.max(drift))
        metrics["open_loop_final_drift"] = float(np.max(drift[-1]))
    tolerances = {k: v for k, v in TOLERANCES.items() if k in metrics}
    return Verdict(metrics=metrics, tolerances=tolerances)


def add_pinocchio_metric(verdict: Verdict, model_path, replays: ReplaySet) -> Verdict:
    """``verdict`` with Pinocchio's third opinion (``validate.pinocchio_check``) when the ``pin``
    package is installed and the model is a file: max |tau_pinocchio - tau_analytic| /
    max(max |tau_analytic|, tau_ref) on the plan's grid, held to :data:`PINOCCHIO_TOLERANCE`."""
    from .pinocchio_check import available, pinocchio_torques

    if model_path is None or not available():
        return verdict
    plan = replays.plan
    tau = pinocchio_torques(model_path, replays.params, plan)
    return verdict.with_metric(
        "pinocchio_max_rel", max_rel(tau, plan.tau, replays.params.torque_scale), PINOCCHIO_TOLERANCE
    )


def judge(replays: ReplaySet, model_path=None) -> Verdict:
    """The verdict on one trajectory's replays: :func:`summarise`, and Pinocchio's opinion of
    the model file ``model_path`` where it can be had. What ``capaman replay``, ``validate`` and
    ``reproduce`` report."""
    return add_pinocchio_metric(summarise(replays), model_path, replays)
