"""Every replay of one planned trajectory in MuJoCo, to check the analytic torques two
independent ways (:func:`replay_trajectory`, a :class:`ReplaySet`):

* the **inverse replay** (:mod:`capaman_sim.simulation.inverse`): no integration, the crank
  torques MuJoCo's dynamics imply at the planned states;
* the **dynamic replays** (:mod:`capaman_sim.simulation.dynamic`): forward simulations in which
  the cranks follow the plan feedback alone, with the analytic torques fed forward, and (optionally)
  open loop.

The plan is sampled once on the simulation's grid (:mod:`capaman_sim.simulation.plan`) and handed
to every replay of it; the settings are checked once, before anything runs
(:mod:`capaman_sim.simulation.settings`).
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass

import mujoco

from ..limits import check_steps
from ..model import RobotParameters
from ..trajectory import CubicBSplineTrajectory
from .dynamic import DynamicReplay, checked_settings, simulate
from .inverse import InverseReplay, inverse_replay
from .plan import PlannedMotion, plan_simulation
from .settings import MODES, ReplaySettings


@dataclass
class ReplaySet:
    """Every replay of one trajectory: the plan (sampled once), the inverse replay and the
    feedback-alone, feed-forward and (optionally) open-loop simulations, with their settings and
    the parameters of the model they ran on."""

    plan: PlannedMotion
    inverse: InverseReplay
    feedback: DynamicReplay
    feedforward: DynamicReplay
    open_loop: DynamicReplay | None
    settings: ReplaySettings
    params: RobotParameters


def replay_trajectory(
    model: mujoco.MjModel,
    params: RobotParameters,
    trajectory: CubicBSplineTrajectory,
    settings: ReplaySettings | None = None,
    open_loop: bool = True,
    progress=None,
    recorder=None,
) -> ReplaySet:
    """Inverse replay, feedback, feed-forward and (optionally) open-loop runs of ``trajectory``
    under ``settings`` (default :class:`ReplaySettings`).

    Everything is checked before anything runs: the settings, the step count and the timestep
    against every mode's servo (:class:`~capaman_sim.errors.CapamanError`). ``progress(mode,
    fraction)``, optional, follows the runs. ``recorder``, optional, records the feedback-alone run
    while it goes: called as ``recorder(plan, inverse)`` it returns a context manager whose value
    is the run's ``on_block`` callback (for instance
    :meth:`capaman_sim.recording.logs.ReplayLog.recording`); it is exited as soon as that run
    ends, however it ends. Raises :class:`~capaman_sim.simulation.dynamic.SimulationDiverged`
    from the run that diverged.
    """
    settings = (settings or ReplaySettings()).resolved(model)
    check_steps(float(trajectory.duration), settings.dt, settings.settle, "the replay")
    modes = MODES if open_loop else MODES[:2]
    for mode in modes:  # refuse a timestep too large for any servo before anything runs
        checked_settings(model, params, trajectory, mode, settings)
    plan = plan_simulation(params, trajectory, settings.dt)
    inverse = inverse_replay(model, params, plan)
    runs = {}
    for i, mode in enumerate(modes):
        report = None if progress is None else (lambda f, i=i, mode=mode: progress(mode, (i + f) / len(modes)))
        recording = (
            recorder(plan, inverse) if (mode == "feedback" and recorder is not None) else contextlib.nullcontext(None)
        )
        with recording as on_block:
            runs[mode] = simulate(model, params, plan, mode, settings, progress=report, on_block=on_block)
    return ReplaySet(
        plan=plan,
        inverse=inverse,
        feedback=runs["feedback"],
        feedforward=runs["feedforward"],
        open_loop=runs.get("open_loop"),
        settings=settings,
        params=params,
    )
