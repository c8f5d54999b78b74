"""The metrics that compare the analytic torques and energies with the MuJoCo replays: functions
of sampled series, with the absolute floors that keep a relative metric finite.

Scales. tau_ref = m_moving |g| b (N m, :attr:`~capaman_sim.model.RobotParameters.torque_scale`,
1.95 N m here) is the weight of everything that moves at the crank's length. Where a trajectory
demands almost no torque (holding still, |tau| ~ 1e-17 N m) a relative metric would divide
round-off by round-off, so every denominator has an absolute floor: max |tau| >= tau_ref for the
round-off metrics, RMS tau >= :data:`TORQUE_FLOOR` tau_ref (0.02 N m) and energies >=
:data:`ENERGY_FLOOR` tau_ref x 1 rad (0.02 J) for the others.

Metrics. Inverse replay and Pinocchio's third opinion, max |d tau| / max(max |tau|, tau_ref)
(:func:`max_rel`): the same physics evaluated by other code, so only round-off may differ.
Feedback alone (a PD servo on the plan, no analytic input): RMS d tau / RMS tau (:func:`rms_rel`),
the absolute-energy difference (:func:`relative`), crank tracking, loop violation, and the power
balance (:func:`power_balance`). Feed-forward (the analytic torque plus a soft PD), whole motion:
RMS d tau / RMS tau and the energy difference, the integration error alone. Which of them a
verdict holds, and to what, is ``validate.verdict``'s.
"""

from __future__ import annotations

import numpy as np

from capaman_sim.simulation.replay import DynamicReplay

TORQUE_FLOOR = 0.01  # of tau_ref: the smallest RMS torque a relative torque metric divides by
ENERGY_FLOOR = 0.01  # of tau_ref x 1 rad: the smallest work an energy metric divides by


def rms(x) -> float:
    """Root mean square of all entries."""
    return float(np.sqrt(np.mean(np.square(x))))


def rms_rel(tau_sim, tau, mask=slice(None), floor: float = 0.0) -> float:
    """RMS of the torque difference over max(RMS torque, ``floor`` N m), on the samples ``mask``
    selects."""
    return rms(tau_sim[mask] - tau[mask]) / max(rms(tau[mask]), floor)


def max_rel(tau_other, tau, tau_ref: float) -> float:
    """max |tau_other - tau| / max(max |tau|, ``tau_ref``): a round-off metric of two torque
    series (N m) that should be one."""
    return float(np.max(np.abs(tau_other - tau)) / max(np.max(np.abs(tau)), tau_ref))


def relative(a: float, b: float, floor: float) -> float:
    """|a - b| / max(|b|, ``floor``): the difference of two energies (J) relative to the second."""
    return float(abs(a - b) / max(abs(b), floor))


def torque_metrics(tau, tau_sim, tau_inverse, after, tau_ref: float) -> dict:
    """The torque metrics of a feedback-alone run against the plan's analytic torques ``tau``
    (steps, 3) N m, with the floors of :data:`TORQUE_FLOOR` x ``tau_ref`` and ``tau_ref`` (N m):
    ``inverse_max_rel`` (:func:`max_rel` of the inverse replay's ``tau_inverse``),
    ``feedback_rms_rel`` (of ``tau_sim`` on the steps ``after`` selects, after the start window;
    None when it selects none) and ``feedback_rms_rel_whole_motion``. The verdict on a replay
    (:func:`~validate.verdict.summarise`) and on a log
    (:func:`~validate.log_metrics.recorded_torque_agreement`) both take them from here."""
    floor = TORQUE_FLOOR * tau_ref
    return {
        "inverse_max_rel": max_rel(tau_inverse, tau, tau_ref),
        "feedback_rms_rel": rms_rel(tau_sim, tau, after, floor) if np.any(after) else None,
        "feedback_rms_rel_whole_motion": rms_rel(tau_sim, tau, floor=floor),
    }


def power_balance(run: DynamicReplay, floor: float = 0.0) -> float:
    """Actuator work (trapezoid of tau alpha_dot at the step states) minus the change of MuJoCo's
    mechanical energy, over max(absolute work, ``floor`` J)."""
    power = np.sum(run.tau * run.alpha_dot, axis=1)
    work = np.trapezoid(np.abs(run.tau * run.alpha_dot).sum(axis=1), run.t)
    return float(abs(np.trapezoid(power, run.t) - (run.energy[-1] - run.energy[0])) / max(work, floor))
