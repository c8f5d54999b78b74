"""The timestep convergence study of the replays: a table of its own, never part of a verdict.

Each trajectory is replayed at timesteps of 1, 0.5 and 0.25 ms and at two loop time constants
(the model's and twice it), feed-forward and feedback alone, with the verdict's own metrics
(``validate.metrics``, ``validate.verdict``: the feed-forward RMS torque difference over the whole
motion, the feedback-alone one after its start window, the feedback-alone power balance, the loop
violation). The feed-forward difference is numerical: it shrinks with the timestep. The table
shows at which timestep each metric is within its tolerance; a timestep too large for a servo
(:func:`capaman_sim.simulation.servo.check_timestep`) is reported as refused, with the largest
timestep the servo allows.
"""

from __future__ import annotations

import numpy as np

from capaman_sim.errors import CapamanError
from capaman_sim.simulation.dynamic import SimulationDiverged, dynamic_replay
from capaman_sim.simulation.plan import PlannedMotion, plan_simulation
from capaman_sim.simulation.settings import ReplaySettings

from .metrics import ENERGY_FLOOR, TORQUE_FLOOR, power_balance, rms_rel
from .verdict import TOLERANCES, after_window, feedback_start_window

TIMESTEPS = (0.001, 0.0005, 0.00025)
METRICS = {  # per mode, the held metrics of the study (the first is its row's rms_rel)
    "feedforward": ("feedforward_rms_rel",),
    "feedback": ("feedback_rms_rel", "feedback_power_balance_rel", "feedback_loop_violation"),
}


def convergence_study(model, params, trajectory, timesteps=TIMESTEPS, timeconsts=None) -> list[dict]:
    """Rows of replay metrics per (loop time constant, timestep, mode), each with ``passes``:
    which of the verdict's metrics are within their tolerance at that timestep."""
    base = float(model.eq_solref[0, 0])
    timeconsts = timeconsts or (base, 2 * base)
    torque_floor, energy_floor = TORQUE_FLOOR * params.torque_scale, ENERGY_FLOOR * params.torque_scale
    plans: dict[float, PlannedMotion] = {}
    rows = []
    for tc in timeconsts:
        for dt in timesteps:
            for mode in ("feedforward", "feedback"):
                row = {"loop_timeconst": tc, "effective_timeconst": max(tc, 2 * dt), "timestep": dt, "mode": mode}
                try:
                    plan = plans.get(dt) or plans.setdefault(dt, plan_simulation(params, trajectory, dt))
                    settings = ReplaySettings(timestep=dt, loop_timeconst=tc)
                    run = dynamic_replay(model, params, trajectory, mode, settings, plan=plan)
                except SimulationDiverged as exc:
                    rows.append({**row, "diverged": str(exc)})
                    continue
                except CapamanError as exc:
                    rows.append({**row, "refused": str(exc)})
                    continue
                loop = float(np.max(run.loop_violation))
                if mode == "feedforward":
                    metrics = {"feedforward_rms_rel": rms_rel(run.tau, plan.tau, floor=torque_floor)}
                else:
                    window = feedback_start_window(params, trajectory, plan.tau, run.gains)
                    after = after_window(plan.t, window, float(trajectory.duration))
                    metrics = {
                        "feedback_rms_rel": rms_rel(run.tau, plan.tau, after, torque_floor),
                        "feedback_power_balance_rel": power_balance(run, energy_floor),
                        "feedback_loop_violation": loop,
                    }
                row.update(
                    metrics,
                    rms_rel=metrics[METRICS[mode][0]],
                    loop_violation=loop,
                    tracking=float(np.max(np.abs(run.alpha - plan.alpha))),
                    passes={key: bool(metrics[key] <= TOLERANCES[key]) for key in METRICS[mode]},
                )
                rows.append(row)
    return rows


def observed_orders(rows, mode="feedforward", key="rms_rel") -> dict:
    """log2 of the error ratio between successive halvings of the timestep, per time constant."""
    orders = {}
    for tc in sorted({r["loop_timeconst"] for r in rows}):
        series = sorted(
            (r["timestep"], r[key]) for r in rows if r["loop_timeconst"] == tc and r["mode"] == mode and key in r
        )
        orders[tc] = [float(np.log2(b[1] / a[1])) for a, b in zip(series, series[1:], strict=False)]
    return orders


def largest_passing_timestep(rows, key: str, timeconst: float):
    """The largest timestep (s) of the study at which ``key`` is within its tolerance at loop
    time constant ``timeconst``, or None."""
    passing = [r["timestep"] for r in rows if r["loop_timeconst"] == timeconst and r.get("passes", {}).get(key)]
    return max(passing) if passing else None
