"""The verdict's metrics taken again from a recorded replay log (MCAP, ``capaman play``): its
start window and its torque agreement, from the log's own model, trajectory and servo gains,
by the same functions as the verdict on the run."""

from __future__ import annotations

import numpy as np

from capaman_sim.model import RobotParameters
from capaman_sim.recording.log_format import LOOP_FIELD, NM_PER_M
from capaman_sim.recording.playback import model_from_log, recorded_gains, recorded_transient, trajectory_from_log

from .metrics import torque_metrics
from .verdict import feedback_start_window


def log_start_window(log) -> float:
    """The feedback-alone start window (s) of a recorded replay log
    (:func:`~validate.verdict.feedback_start_window`), from its own model, trajectory and servo
    gains, or the window its settings imposed; 0 for a log without servo gains."""
    transient = recorded_transient(log)  # the log's metadata, checked like command-line input
    if transient is not None:
        return transient
    gains = recorded_gains(log)
    if gains is None:
        return 0.0
    tau = np.array([m["tau_analytic"] for _, m in log.messages.get("/capaman/joints", [])])
    return feedback_start_window(_log_parameters(log), trajectory_from_log(log), tau, gains)


def _log_parameters(log) -> RobotParameters:
    """The analytic parameters of the model a log carries."""
    return RobotParameters.from_model(model_from_log(log))


def recorded_torque_agreement(log, transient: float) -> dict | None:
    """The torque metrics of a replay log (``/capaman/joints``), computed as
    :func:`~validate.verdict.summarise` computes them for the run
    (:func:`~validate.metrics.torque_metrics`, the same floors, tau_ref of the log's own model):
    the simulated against the analytic torque after ``transient`` seconds (None when no
    step lies after it) and over the whole run, the inverse replay against the analytic torque,
    and the largest loop violation (m); None without joint messages."""
    joints = [m for _, m in log.messages.get("/capaman/joints", [])]
    if not joints:
        return None
    t = log.times("/capaman/joints")  # simulation time; log times are wall-clock
    tau_sim, tau, tau_inverse = (
        np.array([m[name] for m in joints]) for name in ("tau_sim", "tau_analytic", "tau_inverse")
    )
    metrics = torque_metrics(tau, tau_sim, tau_inverse, t >= transient, _log_parameters(log).torque_scale)
    return {
        "rms_rel_sim_vs_analytic": metrics["feedback_rms_rel"],
        "rms_rel_sim_vs_analytic_whole": metrics["feedback_rms_rel_whole_motion"],
        "max_rel_inverse_vs_analytic": metrics["inverse_max_rel"],
        "max_loop_violation": float(max(m[LOOP_FIELD] for m in joints)) / NM_PER_M,
    }
