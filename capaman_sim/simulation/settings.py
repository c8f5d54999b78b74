"""What decides a replay besides the model and the trajectory: the modes, the servo gains of
each, the settling time, the timestep and the loops' time constant (:class:`ReplaySettings`),
and the integrators a replay is defined for (:func:`check_integrator`). The choice of the gains
and of the settling time is explained in ``docs/mujoco-model.md`` ("Servo modes of the replay")."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import mujoco

from ..errors import CapamanError
from ..limits import check_limit

MODES = ("feedback", "feedforward", "open_loop")
DEFAULT_SETTLE = 0.05  # s of holding the start pose before the motion (capaman_sim.simulation.dynamic)
DIVERGENCE_VIOLATION = 1e-3  # m: a loop opened this far means the simulation has failed
CONTROL_RULE = "set at every integrator stage from the plan on the half-step grid"


@dataclass(frozen=True)
class ServoGains:
    kp: float  # N m / rad
    kv: float  # N m s / rad


DEFAULT_GAINS = {
    "feedback": ServoGains(10000.0, 9.5),
    "feedforward": ServoGains(500.0, 3.5),
    "open_loop": ServoGains(0.0, 0.0),
}

UNSUPPORTED_INTEGRATORS = {
    mujoco.mjtIntegrator.mjINT_IMPLICIT: "implicit",
    mujoco.mjtIntegrator.mjINT_IMPLICITFAST: "implicitfast",
}


def check_integrator(model: mujoco.MjModel) -> None:
    """Refuse, before anything is simulated, an integrator the replay is not defined for: the
    implicit ones apply velocity derivatives through M + h D after the constraint solve, which
    breaks this closed chain's loops under a stiff servo (``models/capaman.xml``; they diverge
    within 13 steps on case 1). RK4 (the model's) and Euler are accepted."""
    name = UNSUPPORTED_INTEGRATORS.get(int(model.opt.integrator))
    if name is not None:
        raise CapamanError(
            f'the model\'s integrator="{name}" cannot replay this closed chain (it breaks the loop '
            'constraints under a stiff servo and diverges): use integrator="RK4", as '
            "models/capaman.xml does, or Euler"
        )


@dataclass(frozen=True)
class ReplaySettings:
    """Everything that decides a replay besides the model and the trajectory. ``timestep`` (s)
    None means the model's own; ``settle`` (s) is how long the servo holds the start pose before
    the motion (not recorded); ``loop_timeconst`` (s) None keeps the model's loop solref;
    ``divergence`` (m) is the loop opening at which a simulation has failed; ``transient`` (s)
    None lets the verdict derive the feedback-alone start window from the servo's bandwidth
    (``validate.verdict``), a number imposes one; ``gains`` maps each mode of :data:`MODES` to its
    :class:`ServoGains`."""

    timestep: float | None = None
    settle: float = DEFAULT_SETTLE
    transient: float | None = None
    loop_timeconst: float | None = None
    divergence: float = DIVERGENCE_VIOLATION
    gains: dict[str, ServoGains] = field(default_factory=lambda: dict(DEFAULT_GAINS))

    def resolved(self, model: mujoco.MjModel) -> ReplaySettings:
        """These settings with the timestep filled in from ``model``, checked; raises
        :class:`CapamanError` for an integrator the replay refuses (:func:`check_integrator`) or
        a timestep, settling time or start window outside its limit."""
        check_integrator(model)
        timestep = float(model.opt.timestep if self.timestep is None else self.timestep)
        if not timestep > 0:
            raise CapamanError(f"timestep must be positive, got {timestep}")
        check_limit("dt", timestep, "the timestep")
        check_limit("settle", self.settle, "the settling time")
        if self.transient is not None:  # None: the verdict derives the start window
            check_limit("transient", self.transient, "the start window")
        return replace(self, timestep=timestep)

    @property
    def dt(self) -> float:
        """The timestep (s) of settings that are :meth:`resolved`; raises :class:`CapamanError` on
        settings that are not."""
        if self.timestep is None:
            raise CapamanError("replay settings used before they were resolved against a model")
        return self.timestep

    def run_record(self, model: mujoco.MjModel, mode: str) -> dict:
        """The flat record of the settings a ``mode`` simulation on ``model`` runs with (what a
        :class:`~capaman_sim.simulation.dynamic.DynamicReplay` carries into result files)."""
        resolved = self.resolved(model)
        solref = model.eq_solref[0].tolist() if model.neq else []
        if self.loop_timeconst is not None and solref:
            solref[0] = float(self.loop_timeconst)
        gains = self.gains[mode]
        return {
            "mode": mode,
            "timestep": resolved.timestep,
            "kp": gains.kp,
            "kv": gains.kv,
            "settle": self.settle,
            "integrator": mujoco.mjtIntegrator(model.opt.integrator).name,
            "control": CONTROL_RULE,
            "loop_solref": solref,
            "loop_solimp": model.eq_solimp[0].tolist() if model.neq else [],
        }

    def describe(self, model: mujoco.MjModel, mode: str) -> dict:
        """The flat record of what a ``mode`` run on ``model`` uses (logs, result files): the
        :meth:`run_record` and, where it is imposed, the start window ``transient``."""
        record = self.run_record(model, mode)
        if self.transient is not None:
            record["transient"] = self.transient
        return record
