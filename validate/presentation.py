"""How a verdict reads: each metric's label, its value as shown, the table ``capaman replay``
prints and the one line per failing metric that says what a user can try. The words printed
("figure", "all figures within tolerance") are the command's output and stay as they are."""

from __future__ import annotations

from .verdict import Verdict

METRIC_LABELS = [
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
    """``keys`` with those in :data:`METRIC_LABELS` first, in its order, then the rest as given."""
    order = {key: i for i, (key, _, _) in enumerate(METRIC_LABELS)}
    return sorted(keys, key=lambda key: order.get(key, len(order)))


def failed_metrics(verdict: Verdict) -> list[str]:
    """Every held metric of ``verdict`` beyond its tolerance: those with a label in
    :data:`METRIC_LABELS` order, then any other in the order it was held (a metric without a
    label still fails)."""
    passed = verdict.passed
    return [key for key in _in_label_order(verdict.tolerances) if not passed[key]]


def shown_metrics(verdicts) -> list[tuple[str, str, str]]:
    """(key, run, label) of every metric a table of ``verdicts`` shows: each labelled metric one
    of them has, in :data:`METRIC_LABELS` order, then each metric one of them holds that has no
    label (run '', label its key), so that a held metric is never left out of a table."""
    labels = {key: (run, label) for key, run, label in METRIC_LABELS}
    present = {key for verdict in verdicts for key in verdict.metrics if key in labels}
    held = {key: None for verdict in verdicts for key in verdict.tolerances}
    return [(key, run, label) for key, run, label in METRIC_LABELS if key in present] + [
        (key, "", key) for key in held if key not in labels
    ]


# for a plan that already starts without a step in acceleration (no start window, e.g. --rest accel)
AT_REST_HINTS = {
    key: "the servo cannot follow the plan closely enough, although it starts and stops without a step "
    "in acceleration: a smoother, slower trajectory (optimised under the robot's servo bound, "
    "capaman optimize without --limits none, or with a smaller --max-accel or --servo-error)"
    for key in ("feedback_rms_rel", "feedback_energy_rel", "feedback_tracking")
}


# a run in which a motor saturated or a joint limit engaged: the metric fails because of the limit
LIMIT_HINT = (
    "a limit of the model acted in the {run} run: {acted}; the plan asks for more than the robot as "
    "written allows (capaman evaluate shows the plan against every limit)"
)


def shown_value(value: float, limit: float | None = None, passed: bool | None = None) -> str:
    """``value`` in three significant digits, or as many more as it takes for a failing metric
    not to read as its tolerance (1.0004e-02 against 1e-02, not 1.00e-02)."""
    for digits in range(2, 16):
        text = f"{value:.{digits}e}"
        if passed is not False or limit is None or float(text) > limit:
            return text
    return repr(value)


def failure_lines(verdict: Verdict) -> list[str]:
    """One line per failing metric: its name, value and tolerance, and what a user can try."""
    labels = {key: f" ({run}: {label})" for key, run, label in METRIC_LABELS}
    hints = {**FAILURE_HINTS, **(AT_REST_HINTS if verdict.metrics.get("start_window", 1.0) == 0 else {})}
    for mode, acted in (verdict.metrics.get("limits_acted") or {}).items():  # a limit acted: that is the cause
        hints.update(
            {
                key: LIMIT_HINT.format(run=mode.replace("_", " "), acted=acted)
                for key in hints
                if key.startswith(mode + "_")
            }
        )
    return [
        f"figure '{key}'{labels.get(key, '')} = {shown_value(verdict.metrics[key], verdict.tolerances[key], False)}"
        f" exceeds its tolerance {verdict.tolerances[key]:.0e}: {hints.get(key, 'see validate/verdict.py')}"
        for key in failed_metrics(verdict)
    ]


def format_verdict(title: str, verdict: Verdict) -> str:
    """The table ``capaman replay`` prints."""
    metrics, tolerances, passed = verdict.metrics, verdict.tolerances, verdict.passed
    lines = [title, f"  {'run':<15}{'figure':<48}{'value':>10}  {'tolerance':>9}  ok"]
    for key, run, label in shown_metrics([verdict]):
        limit = f"{tolerances[key]:.0e}" if key in tolerances else ""
        ok = ("yes" if passed[key] else "NO") if key in passed else ""
        value = shown_value(metrics[key], tolerances.get(key), passed.get(key))
        lines.append(f"  {run:<15}{label:<48}{value:>10}  {limit:>9}  {ok}")
    e_an, e_fb = metrics["energy_analytic"], metrics["energy_feedback"]
    lines.append(
        f"  absolute energy: analytic {e_an['absolute']:.6g} J, simulated {e_fb['absolute']:.6g} J; "
        f"signed: {e_an['signed']:.4g} J vs {e_fb['signed']:.4g} J"
    )
    lines.append("  all figures within tolerance" if verdict.all_passed else "  SOME FIGURES EXCEED THEIR TOLERANCE")
    return "\n".join(lines)
