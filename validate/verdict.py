"""The analytic torques and energies against the MuJoCo replays: figures, tolerances, a verdict.

:func:`judge` reduces a :class:`~capaman_sim.simulation.replay.ReplaySet` to the figures below,
each held to the tolerance it is given (the others are reported, not held), in one immutable
:class:`Verdict` whose ``passed`` and ``all_passed`` are derived from them. ``capaman replay``,
``capaman validate`` and ``capaman reproduce`` all call it: one implementation, one verdict, and
every figure is taken at the replay's own timestep (a convergence study may show at which
timestep a figure would pass, in its own table, but never changes a verdict).

Scales. tau_ref = m_moving |g| b (N m, :attr:`~capaman_sim.model.RobotParameters.torque_scale`,
1.95 N m here) is the weight of everything that moves at the crank's length. Where a trajectory
demands almost no torque (holding still, |tau| ~ 1e-17 N m) a relative figure would divide
round-off by round-off, so every denominator has an absolute floor: max |tau| >= tau_ref for the
round-off figures, RMS tau >= 0.01 tau_ref (0.02 N m) and energies >= 0.01 tau_ref x 1 rad
(0.02 J) for the others.

Figures. Inverse replay and Pinocchio's third opinion, max |d tau| / max(max |tau|, tau_ref):
the same physics evaluated by other code, so only round-off may differ. Feedback alone (a PD servo
on the plan, no analytic input): RMS d tau / RMS tau, the absolute-energy difference, crank
tracking, loop violation, and the power balance (actuator work, trapezoid of tau alpha_dot at the
step states, minus the change of MuJoCo's mechanical energy, over the absolute work). The torque and
tracking figures leave out the start window in which the servo answers the step in planned
acceleration at t = 0,

    t_w = max(0, ln(|d tau_0| / (0.1 x 1 % x RMS tau))) / sigma_min

(:func:`capaman_sim.simulation.servo.start_window`: until its answer has decayed to a tenth of what
the figure tolerates; zero for a trajectory with zero end accelerations), and report the whole
motion beside them; the energy figure keeps the whole motion. A motion that ends before its window
is refused (:func:`after_window`). Feed-forward (the analytic torque plus a soft PD), whole motion:
RMS d tau / RMS tau and the energy difference, the integration error alone.

Tolerances. :data:`TOLERANCES` and :data:`PINOCCHIO_TOLERANCE`; :data:`TOLERANCE_REASONS` gives each
one's reason with what it is measured at, at the model's 0.5 ms, RK4, plan looked up at every
stage (``docs/mujoco-model.md``): on the cases' initial trajectories, on "the five optima" (the
optima the full ``capaman reproduce`` validates: SLSQP's at N_p = 80 under the robot's limits) and
on "every optimum" (those and the rest-accel and calibrated optima of the full run).

Open loop (the analytic torques alone): the max crank drift from the plan is reported, not held.
The mechanism driven by torques alone is unstable here (its drift grows e-fold every 0.09 s): with
the exact torques it drifts by 1.1e-5 to 7.3e-5 rad on the five optima (T 0.25-0.34 s) and 2.3e-7
to 8.1e-7 rad on the initial trajectories of cases 1-3 (0.3 s), but 6.1e-4 and 1.4e-3 rad on those
of cases 4 and 5 (1 s) and 0.67 rad on the path of cases 1 and 4 in 2 s: no fixed tolerance holds
for every duration. Torques 1 % off drift by 0.09 rad and more within 0.3 s (``tests/test_replay.py``
holds that on short motions).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from types import MappingProxyType

import numpy as np

from capaman_sim.energy import energies
from capaman_sim.errors import CapamanError
from capaman_sim.simulation.replay import DynamicReplay, ReplaySet, ReplaySettings, plan_motion, simulation_times
from capaman_sim.simulation.servo import servo_poles, start_window, trajectory_poses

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
TOLERANCE_REASONS = {  # measured with every figure of judge() (module docstring, "Tolerances")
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
TORQUE_FLOOR = 0.01  # of tau_ref: the smallest RMS torque a relative torque figure divides by
ENERGY_FLOOR = 0.01  # of tau_ref x 1 rad: the smallest work an energy figure divides by
WINDOW_LEVEL = 0.1  # the start window ends when the servo's answer is this fraction of what feedback_rms_rel tolerates


@dataclass(frozen=True)
class Verdict:
    """Every figure of one trajectory's replays (SI units) and the tolerances it is held to.
    Immutable: a figure is added by :meth:`with_figure`, which returns a new verdict."""

    figures: MappingProxyType
    tolerances: MappingProxyType

    def __post_init__(self):
        object.__setattr__(self, "figures", MappingProxyType(dict(self.figures)))
        object.__setattr__(self, "tolerances", MappingProxyType(dict(self.tolerances)))

    @property
    def passed(self) -> dict:
        """Per held figure: within its tolerance at the replay's timestep."""
        return {key: bool(self.figures[key] <= limit) for key, limit in self.tolerances.items()}

    @property
    def all_passed(self) -> bool:
        return all(self.passed.values())

    @property
    def failed(self) -> list[str]:
        """Every held figure beyond its tolerance: those with a label in :data:`FIGURE_LABELS`
        order, then any other in the order it was held (a figure without a label still fails)."""
        passed = self.passed
        return [key for key in _in_label_order(self.tolerances) if not passed[key]]

    def with_figure(self, key: str, value: float, tolerance: float | None = None) -> Verdict:
        """This verdict with one more figure (held to ``tolerance`` if given)."""
        tolerances = dict(self.tolerances)
        if tolerance is not None:
            tolerances[key] = tolerance
        return replace(self, figures={**self.figures, key: value}, tolerances=tolerances)

    def to_json(self) -> dict:
        return {
            "figures": dict(self.figures),
            "tolerances": dict(self.tolerances),
            "passed": self.passed,
            "all_passed": self.all_passed,
        }


def rms(x) -> float:
    """Root mean square of all entries."""
    return float(np.sqrt(np.mean(np.square(x))))


def rms_rel(tau_sim, tau, mask=slice(None), floor: float = 0.0) -> float:
    """RMS of the torque difference over max(RMS torque, ``floor`` N m), on the samples ``mask``
    selects."""
    return rms(tau_sim[mask] - tau[mask]) / max(rms(tau[mask]), floor)


def max_rel(tau_other, tau, tau_ref: float) -> float:
    """max |tau_other - tau| / max(max |tau|, ``tau_ref``): a round-off figure of two torque
    series (N m) that should be one."""
    return float(np.max(np.abs(tau_other - tau)) / max(np.max(np.abs(tau)), tau_ref))


def torque_figures(tau, tau_sim, tau_inverse, after, tau_ref: float) -> dict:
    """The torque figures of a feedback-alone run against the plan's analytic torques ``tau``
    (steps, 3) N m, with the floors of :data:`TORQUE_FLOOR` x ``tau_ref`` and ``tau_ref`` (N m):
    ``inverse_max_rel`` (:func:`max_rel` of the inverse replay's ``tau_inverse``),
    ``feedback_rms_rel`` (of ``tau_sim`` on the steps ``after`` selects, after the start window;
    None when it selects none) and ``feedback_rms_rel_whole_motion``. :func:`summarise` and the
    playback of a log (:func:`recorded_torque_agreement`) both take them from here."""
    floor = TORQUE_FLOOR * tau_ref
    return {
        "inverse_max_rel": max_rel(tau_inverse, tau, tau_ref),
        "feedback_rms_rel": rms_rel(tau_sim, tau, after, floor) if np.any(after) else None,
        "feedback_rms_rel_whole_motion": rms_rel(tau_sim, tau, floor=floor),
    }


def power_balance(run: DynamicReplay, floor: float = 0.0) -> float:
    """Actuator work minus the change of MuJoCo's mechanical energy, over max(absolute work,
    ``floor`` J)."""
    power = np.sum(run.tau * run.alpha_dot, axis=1)
    work = np.trapezoid(np.abs(run.tau * run.alpha_dot).sum(axis=1), run.t)
    return float(abs(np.trapezoid(power, run.t) - (run.energy[-1] - run.energy[0])) / max(work, floor))


def _relative(a, b, floor: float) -> float:
    return float(abs(a - b) / max(abs(b), floor))


def derived_window(params, trajectory, rms_tau: float, gains) -> float:
    """t_w (s) of :func:`capaman_sim.simulation.servo.start_window` for a feedback-alone servo
    with ``gains``: until its answer to the start has decayed to :data:`WINDOW_LEVEL` of what
    feedback_rms_rel tolerates, WINDOW_LEVEL x 1 % x max(RMS tau, TORQUE_FLOOR tau_ref) N m
    (``rms_tau``, N m, the plan's RMS torque)."""
    level = WINDOW_LEVEL * TOLERANCES["feedback_rms_rel"] * max(rms_tau, TORQUE_FLOOR * params.torque_scale)
    return start_window(params, trajectory, gains, level)


def feedback_window(replays: ReplaySet) -> float:
    """The start window (s) the feedback-alone torque and tracking figures leave out: the one
    the replay settings impose, else :func:`derived_window`."""
    if replays.settings.transient is not None:
        return float(replays.settings.transient)
    return derived_window(replays.params, replays.plan.trajectory, rms(replays.plan.tau), replays.feedback.gains)


def after_window(t, window: float, duration: float, imposed: bool = False) -> np.ndarray:
    """The samples of times ``t`` (s) at or after the feedback-alone start window ``window`` (s).
    A motion of ``duration`` (s) that ends before the window closes has no such sample: the
    figures after the window are undefined, and it is refused in one line (a figure over no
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
    :class:`~capaman_sim.simulation.replay.ReplaySettings`) on ``model``, ``params``
    (:func:`after_window`; the window from the plan's torques on the replay's own step grid)."""
    settings = (settings or ReplaySettings()).resolved(model)
    t = simulation_times(float(trajectory.duration), settings.timestep)
    window = settings.transient
    if window is None:
        tau = plan_motion(params, trajectory, t).tau
        window = derived_window(params, trajectory, rms(tau), settings.gains["feedback"])
    after_window(t, float(window), float(trajectory.duration), settings.transient is not None)


def summarise(replays: ReplaySet) -> Verdict:
    """Every figure of the replays of one trajectory, held to :data:`TOLERANCES`; a motion that
    ends before its start window is refused (:func:`after_window`)."""
    plan, fb, ff, params = replays.plan, replays.feedback, replays.feedforward, replays.params
    tau_ref = params.torque_scale
    torque_floor, energy_floor = TORQUE_FLOOR * tau_ref, ENERGY_FLOOR * tau_ref
    window = feedback_window(replays)
    after = after_window(plan.t, window, float(plan.trajectory.duration), replays.settings.transient is not None)
    tau = plan.tau
    analytic_energy = energies(plan.t, tau, plan.alpha_dot)
    fb_energy = energies(fb.t, fb.tau, fb.alpha_dot)
    ff_energy = energies(ff.t, ff.tau, ff.alpha_dot)
    fastest, slowest = servo_poles(params, trajectory_poses(plan.trajectory), fb.gains)
    figures = {
        **torque_figures(tau, fb.tau, replays.inverse.tau, after, tau_ref),
        "inverse_loop_violation": float(np.max(replays.inverse.loop_violation)),
        "feedback_energy_rel": _relative(fb_energy["absolute"], analytic_energy["absolute"], energy_floor),
        "feedback_tracking": float(np.max(np.abs(fb.alpha[after] - plan.alpha[after]))),
        "feedback_tracking_whole_motion": float(np.max(np.abs(fb.alpha - plan.alpha))),
        "feedback_loop_violation": float(np.max(fb.loop_violation)),
        "feedback_power_balance_rel": power_balance(fb, energy_floor),
        "feedforward_rms_rel": rms_rel(ff.tau, tau, floor=torque_floor),
        "feedforward_energy_rel": _relative(ff_energy["absolute"], analytic_energy["absolute"], energy_floor),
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
        figures["open_loop_max_drift"] = float(np.max(drift))
        figures["open_loop_final_drift"] = float(np.max(drift[-1]))
    tolerances = {k: v for k, v in TOLERANCES.items() if k in figures}
    return Verdict(figures=figures, tolerances=tolerances)


def add_pinocchio_figure(verdict: Verdict, model_path, replays: ReplaySet) -> Verdict:
    """``verdict`` with Pinocchio's third opinion (``validate.pinocchio_check``) when the ``pin``
    package is installed and the model is a file: max |tau_pinocchio - tau_analytic| /
    max(max |tau_analytic|, tau_ref) on the plan's grid, held to :data:`PINOCCHIO_TOLERANCE`."""
    from .pinocchio_check import available, pinocchio_torques

    if model_path is None or not available():
        return verdict
    plan = replays.plan
    tau = pinocchio_torques(model_path, replays.params, plan.trajectory, plan.t)
    return verdict.with_figure(
        "pinocchio_max_rel", max_rel(tau, plan.tau, replays.params.torque_scale), PINOCCHIO_TOLERANCE
    )


def judge(replays: ReplaySet, model_path=None) -> Verdict:
    """The verdict on one trajectory's replays: :func:`summarise`, and Pinocchio's opinion of
    the model file ``model_path`` where it can be had. What ``capaman replay``, ``validate`` and
    ``reproduce`` report."""
    return add_pinocchio_figure(summarise(replays), model_path, replays)


FIGURE_LABELS = [
    ("inverse_max_rel", "inverse replay", "max |d tau| / max |tau|"),
    ("inverse_loop_violation", "inverse replay", "loop residual of assembled states (m)"),
    ("pinocchio_max_rel", "Pinocchio", "max |d tau| / max |tau| (third opinion)"),
    ("feedback_rms_rel", "feedback alone", "RMS d tau / RMS tau (after start window)"),
    ("feedback_rms_rel_whole_motion", "feedback alone", "RMS d tau / RMS tau (whole motion)"),
    ("feedback_energy_rel", "feedback alone", "absolute energy difference (relative)"),
    ("feedback_tracking", "feedback alone", "crank tracking error (rad, after start window)"),
    ("feedback_tracking_whole_motion", "feedback alone", "crank tracking error (rad, whole motion)"),
    ("feedback_loop_violation", "feedback alone", "loop violation (m)"),
    ("feedback_power_balance_rel", "feedback alone", "work - change of mechanical energy (rel.)"),
    ("feedforward_rms_rel", "feed-forward", "RMS d tau / RMS tau (whole motion)"),
    ("feedforward_energy_rel", "feed-forward", "absolute energy difference (relative)"),
    ("open_loop_max_drift", "open loop", "max crank drift from the plan (rad)"),
]

FAILURE_HINTS = {
    "inverse_max_rel": "the analytic model and MuJoCo disagree on this model: something in it that the model "
    "reader let through is not described by the analytic dynamics (please report it)",
    "pinocchio_max_rel": "Pinocchio and the analytic model disagree on this model (please report it)",
    "feedback_rms_rel": "the servo cannot follow the plan closely enough: plan with zero end accelerations "
    "(--rest accel) or a smoother, slower trajectory",
    "feedback_energy_rel": "the servo's torques do other work than the plan's: plan with --rest accel or a "
    "smoother, slower trajectory",
    "feedback_tracking": "the servo lags the plan: a smoother or slower trajectory, or --rest accel",
    "feedback_loop_violation": "the loops open under this motion: stiffer loop constraints (a smaller solref "
    "time constant in the model) or a smaller --dt",
    "feedback_power_balance_rel": "the simulation does not conserve energy at this timestep: a smaller --dt, "
    "or the model's RK4 integrator if it was changed",
    "feedforward_rms_rel": "numerical error of the simulation at this timestep: a smaller --dt, or the "
    "model's RK4 integrator if it was changed (capaman validate's convergence table "
    "shows where the figure would pass)",
    "feedforward_energy_rel": "numerical error of the simulation at this timestep: a smaller --dt",
}


def _in_label_order(keys) -> list[str]:
    """``keys`` with those in :data:`FIGURE_LABELS` first, in its order, then the rest as given."""
    order = {key: i for i, (key, _, _) in enumerate(FIGURE_LABELS)}
    return sorted(keys, key=lambda key: order.get(key, len(order)))


def shown_figures(verdicts) -> list[tuple[str, str, str]]:
    """(key, run, label) of every figure a table of ``verdicts`` shows: each labelled figure one
    of them has, in :data:`FIGURE_LABELS` order, then each figure one of them holds that has no
    label (run '', label its key), so that a held figure is never left out of a table."""
    labels = {key: (run, label) for key, run, label in FIGURE_LABELS}
    present = {key for verdict in verdicts for key in verdict.figures if key in labels}
    held = {key: None for verdict in verdicts for key in verdict.tolerances}
    return [(key, run, label) for key, run, label in FIGURE_LABELS if key in present] + [
        (key, "", key) for key in held if key not in labels
    ]


# for a plan that already starts without a step in acceleration (no start window, e.g. --rest accel)
AT_REST_HINTS = {
    key: "the servo cannot follow the plan closely enough, although it starts and stops without a step "
    "in acceleration: a smoother, slower trajectory (optimised under the robot's servo bound, "
    "capaman optimize without --limits none, or with a smaller --max-accel or --servo-error)"
    for key in ("feedback_rms_rel", "feedback_energy_rel", "feedback_tracking")
}


# a run in which a motor saturated or a joint limit engaged: the figure fails because of the limit
LIMIT_HINT = (
    "a limit of the model acted in the {run} run: {acted}; the plan asks for more than the robot as "
    "written allows (capaman evaluate shows the plan against every limit)"
)


def shown_value(value: float, limit: float | None = None, passed: bool | None = None) -> str:
    """``value`` in three significant digits, or as many more as it takes for a failing figure
    not to read as its tolerance (1.0004e-02 against 1e-02, not 1.00e-02)."""
    for digits in range(2, 16):
        text = f"{value:.{digits}e}"
        if passed is not False or limit is None or float(text) > limit:
            return text
    return repr(value)


def failure_lines(verdict: Verdict) -> list[str]:
    """One line per failing figure: its name, value and tolerance, and what a user can try."""
    labels = {key: f" ({run}: {label})" for key, run, label in FIGURE_LABELS}
    hints = {**FAILURE_HINTS, **(AT_REST_HINTS if verdict.figures.get("start_window", 1.0) == 0 else {})}
    for mode, acted in (verdict.figures.get("limits_acted") or {}).items():  # a limit acted: that is the cause
        hints.update(
            {
                key: LIMIT_HINT.format(run=mode.replace("_", " "), acted=acted)
                for key in hints
                if key.startswith(mode + "_")
            }
        )
    return [
        f"figure '{key}'{labels.get(key, '')} = {shown_value(verdict.figures[key], verdict.tolerances[key], False)}"
        f" exceeds its tolerance {verdict.tolerances[key]:.0e}: {hints.get(key, 'see validate/verdict.py')}"
        for key in verdict.failed
    ]


def format_verdict(title: str, verdict: Verdict) -> str:
    """The table ``capaman replay`` prints."""
    figures, tolerances, passed = verdict.figures, verdict.tolerances, verdict.passed
    lines = [title, f"  {'run':<15}{'figure':<48}{'value':>10}  {'tolerance':>9}  ok"]
    for key, run, label in shown_figures([verdict]):
        limit = f"{tolerances[key]:.0e}" if key in tolerances else ""
        ok = ("yes" if passed[key] else "NO") if key in passed else ""
        value = shown_value(figures[key], tolerances.get(key), passed.get(key))
        lines.append(f"  {run:<15}{label:<48}{value:>10}  {limit:>9}  {ok}")
    e_an, e_fb = figures["energy_analytic"], figures["energy_feedback"]
    lines.append(
        f"  absolute energy: analytic {e_an['absolute']:.6g} J, simulated {e_fb['absolute']:.6g} J; "
        f"signed: {e_an['signed']:.4g} J vs {e_fb['signed']:.4g} J"
    )
    lines.append("  all figures within tolerance" if verdict.all_passed else "  SOME FIGURES EXCEED THEIR TOLERANCE")
    return "\n".join(lines)


def replay_document(replays: ReplaySet, verdict: Verdict) -> dict:
    """The document ``capaman replay --json`` writes (per-sample records and the verdict)."""
    plan, fb, ff = replays.plan, replays.feedback, replays.feedforward
    rows = [
        {
            "t": float(plan.t[i]),
            "tau_analytic": plan.tau[i].tolist(),
            "tau_inverse": replays.inverse.tau[i].tolist(),
            "tau_sim": fb.tau[i].tolist(),
            "tau_sim_ff": ff.tau[i].tolist(),
            "alpha_plan": plan.alpha[i].tolist(),
            "alpha_sim": fb.alpha[i].tolist(),
            "alpha_sim_ff": ff.alpha[i].tolist(),
            "energy_sim": float(fb.energy[i]),
            "loop_violation": float(fb.loop_violation[i]),
        }
        for i in range(len(plan.t))
    ]
    settings = {"feedback": fb.settings, "feedforward": ff.settings, "start_window": verdict.figures["start_window"]}
    return {"summary": verdict.to_json(), "settings": settings, "samples": rows}


def partial_document(replay: DynamicReplay, message: str) -> dict:
    """What a diverged run recorded up to its failure."""
    return {
        "error": message,
        "mode": replay.mode,
        "settings": replay.settings,
        "samples": [
            {
                "t": float(replay.t[i]),
                "alpha_sim": replay.alpha[i].tolist(),
                "tau_sim": replay.tau[i].tolist(),
                "loop_violation": float(replay.loop_violation[i]),
            }
            for i in range(len(replay.t))
        ],
    }


def log_start_window(log) -> float:
    """The feedback-alone start window (s) of a recorded replay log, from its own model,
    trajectory and servo gains (or the window its settings imposed)."""
    from capaman_sim.recording.playback import recorded_gains, recorded_transient, trajectory_from_log

    transient = recorded_transient(log)  # the log's metadata, checked like command-line input
    if transient is not None:
        return transient
    gains = recorded_gains(log)
    if gains is None:
        return 0.0
    tau = np.array([m["tau_analytic"] for _, m in log.messages.get("/capaman/joints", [])])
    return derived_window(_log_parameters(log), trajectory_from_log(log), rms(tau) if len(tau) else 0.0, gains)


def _log_parameters(log):
    """The analytic parameters of the model a log carries."""
    from capaman_sim.model import RobotParameters
    from capaman_sim.recording.playback import model_from_log

    return RobotParameters.from_model(model_from_log(log))


def recorded_torque_agreement(log, transient: float) -> dict | None:
    """The torque figures of a replay log (``/capaman/joints``), computed as :func:`summarise`
    computes them for the run (:func:`torque_figures`, the same floors, tau_ref of the log's own
    model): the simulated against the analytic torque after ``transient`` seconds (None when no
    step lies after it) and over the whole run, the inverse replay against the analytic torque,
    and the largest loop violation (m); None without joint messages."""
    from capaman_sim.recording.log_format import LOOP_FIELD, NM_PER_M

    joints = [m for _, m in log.messages.get("/capaman/joints", [])]
    if not joints:
        return None
    t = log.times("/capaman/joints")  # simulation time; log times are wall-clock
    tau_sim, tau, tau_inverse = (
        np.array([m[name] for m in joints]) for name in ("tau_sim", "tau_analytic", "tau_inverse")
    )
    figures = torque_figures(tau, tau_sim, tau_inverse, t >= transient, _log_parameters(log).torque_scale)
    return {
        "rms_rel_sim_vs_analytic": figures["feedback_rms_rel"],
        "rms_rel_sim_vs_analytic_whole": figures["feedback_rms_rel_whole_motion"],
        "max_rel_inverse_vs_analytic": figures["inverse_max_rel"],
        "max_loop_violation": float(max(m[LOOP_FIELD] for m in joints)) / NM_PER_M,
    }
