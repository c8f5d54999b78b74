"""Replay a planned trajectory in MuJoCo, two independent ways, to check the analytic torques.

**Inverse replay** (no integration): at each time sample the full MJCF state -- qpos, qvel and
qacc of every joint, passive ones included -- is assembled from the closed-form kinematics, and
the crank torques MuJoCo's own dynamics imply are solved for. ``mj_inverse`` alone cannot give
them on a closed chain (``docs/mujoco-model.md``): with the constraints disabled it returns the
generalised force f = M qacc + bias needed to move every joint, and f = B tau + J_eq^T lambda
splits it into actuator torques and loop forces. Projecting on the null space N of the loop
Jacobian J_eq removes lambda: N^T B tau = N^T f, three equations for the three torques.

**Dynamic replay** (forward simulation): from a consistent rest state the cranks follow the plan
under MuJoCo's actuators while the simulation steps, recording per step the crank torques, the
simulated crank angles and rates, the loop violation and MuJoCo's mechanical energy. Modes:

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

Before the motion the servo holds the start pose for ``settle`` seconds (default 0.05 s) so that
the loops and the servo reach equilibrium; that settling is not recorded (0.05 s is 27 time
constants of the feedback servo's slowest mode, 9 of the feed-forward one's and 25 of the loops':
on cases 1-3 the torques differ from those after a 0.2 s settle by at most 1e-11 N m in feedback,
2.1e-9 N m in feed-forward and not at all in open loop, measured).

**Integration: RK4, with the plan looked up at every stage.** The model's integrator (RK4 in
``models/capaman.xml``, the measurements beside it) integrates the closed chain at the model's
timestep h. A control written before ``mj_step`` would be held over the whole step while the plan
moves on: under RK4 the held position reference lags by h/2 on average, kp alpha_dot h/2 up to
19 N m on the optima (peak crank rates 5.6-7.4 rad/s). Instead the controls are set at each
stage by a control callback (:mod:`capaman_sim.simulation.control`) from a table computed once
on the stage grid j h/2, j = 0 .. 2 n: RK4's stages at t_n, t_n + h/2, t_n + h/2, t_n + h read rows
2n, 2n + 1, 2n + 1, 2n + 2 (the row from the stage's offset in half steps from the step's start, so
round-off in the simulation time never moves a row). Everything recorded for step n belongs to the
state at t_n: qpos and qvel before the step, the energy and the loop residuals copied by the
callback at the step's first stage (``mj_step`` starts with a forward pass at that state; after an
RK4 step these fields hold stage-4 values), and the torque is the actuator's law at that state and
control, gain ctrl + b0 + b1 q + b2 q_dot, exactly what MuJoCo applied at that stage. Under Euler
the callback runs once per step, at t_n: a zero-order hold, as before.

Gains. The reduced crank inertia of this model lies between 0.0042 and 0.0087 kg m^2 (the
eigenvalues of MuJoCo's mass matrix projected on the crank coordinates, along the optima). The
feedback-alone servo, kp = 10000 N m/rad and kv = 9.5 N m s/rad, has natural frequencies of
1070-1550 rad/s, damping ratios 0.51-0.74 and a slowest decay rate of 545 1/s; its fastest pole
gives |lambda| h = 0.77 at 0.5 ms, inside the range where RK4 keeps a stiff servo accurate
(:mod:`capaman_sim.simulation.servo`, which refuses a timestep outside it). Against kp = 5000,
kv = 11 (zeta 0.83-1.2, |lambda| h = 1.03: refused at 0.5 ms) it halves the tracking error
(tau / kp: 2.7e-4 rad at worst instead of 5.2e-4), and it keeps the worst feedback-alone figure
of the five optima at 6.1e-3 instead of 8.2e-3 of the 1 % tolerance and the power balance at
3.4e-4 instead of 6.9e-4 (measured). A step
in the planned acceleration at the start (a rest-to-rest spline starts with alpha_ddot != 0)
cannot be followed by feedback alone: the servo's answer decays as exp(-sigma_min t), and the
verdict leaves that start window out of the feedback-alone figures
(:func:`capaman_sim.simulation.servo.start_window`). Feed-forward needs no window.

The planned motion is sampled once on the simulation's grid (:class:`PlannedMotion`: angles,
platform motion, analytic torques and the MJCF states) and handed to every replay of it;
:func:`replay_trajectory` runs all of them with one set of :class:`ReplaySettings`.
"""

from __future__ import annotations

import contextlib
import copy
from dataclasses import dataclass, field, replace

import mujoco
import numpy as np

from ..dynamics import gravity_torques, rnea
from ..errors import CapamanError
from ..kinematics import PlatformMotion, platform_motion
from ..limits import check_limit, check_steps
from ..model import RobotParameters
from ..trajectory import CubicBSplineTrajectory
from .assembly import _connect_sites, mjcf_acceleration, mjcf_state
from .control import stage_control
from .servo import check_timestep

MODES = ("feedback", "feedforward", "open_loop")
DEFAULT_SETTLE = 0.05  # s of holding the start pose before the motion (module docstring)
DIVERGENCE_VIOLATION = 1e-3  # m: a loop opened this far means the simulation has failed
INVERSE_BLOCK = 1024  # samples the inverse replay batches at once (its arrays stay in the cache)


class SimulationDiverged(CapamanError):
    """The simulation produced NaN or opened a loop; ``replay`` holds what was recorded before."""

    def __init__(self, message: str, replay: DynamicReplay):
        super().__init__(message)
        self.replay = replay


@dataclass(frozen=True)
class ServoGains:
    kp: float  # N m / rad
    kv: float  # N m s / rad


DEFAULT_GAINS = {
    "feedback": ServoGains(10000.0, 9.5),
    "feedforward": ServoGains(500.0, 3.5),
    "open_loop": ServoGains(0.0, 0.0),
}


@dataclass(frozen=True)
class ReplaySettings:
    """Everything that decides a replay besides the model and the trajectory. ``timestep`` (s)
    None means the model's own; ``loop_timeconst`` (s) None keeps the model's loop solref;
    ``transient`` (s) None lets the verdict derive the feedback-alone start window from the
    servo's bandwidth (``validate.verdict``), a number imposes one."""

    timestep: float | None = None
    settle: float = DEFAULT_SETTLE  # s of holding the start pose before the motion
    transient: float | None = None
    loop_timeconst: float | None = None
    divergence: float = DIVERGENCE_VIOLATION  # m
    gains: dict = field(default_factory=lambda: dict(DEFAULT_GAINS))

    def resolved(self, model: mujoco.MjModel) -> ReplaySettings:
        """These settings with the timestep filled in from ``model``, checked."""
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

    def describe(self, model: mujoco.MjModel, mode: str) -> dict:
        """The flat record of what a ``mode`` run on ``model`` uses (logs, result files)."""
        resolved = self.resolved(model)
        solref = model.eq_solref[0].tolist() if model.neq else []
        if self.loop_timeconst is not None and solref:
            solref[0] = float(self.loop_timeconst)
        gains = self.gains[mode]
        record = {
            "mode": mode,
            "timestep": resolved.timestep,
            "kp": gains.kp,
            "kv": gains.kv,
            "settle": self.settle,
            "integrator": mujoco.mjtIntegrator(model.opt.integrator).name,
            "control": "set at every integrator stage from the plan on the half-step grid",
            "loop_solref": solref,
            "loop_solimp": model.eq_solimp[0].tolist() if model.neq else [],
        }
        if self.transient is not None:
            record["transient"] = self.transient
        return record


def simulation_times(duration: float, timestep: float) -> np.ndarray:
    """The recorded step times n h, n = 0, 1, ..., up to and including ``duration`` but never
    beyond it: past T the plan is at rest, and a step there would compare the servo against a
    plan that has already stopped (a jump in acceleration, not a torque error)."""
    return np.arange(int(np.floor(duration / timestep + 1e-9)) + 1) * timestep


@dataclass(frozen=True)
class PlannedMotion:
    """A trajectory sampled once at times ``t`` (n,) s: crank angles, rates and accelerations
    (n, 3) rad, rad/s, rad/s^2, the platform motion, the analytic (Newton-Euler) torques tau
    (n, 3) N m, and the MJCF states qpos (n, nq), qvel (n, nv), qacc (n, nv).

    A plan for a simulation (:func:`plan_simulation`) is sampled on its step grid t_n = n h and
    also holds the plan on the stage grid j h/2, j = 0 .. 2 n, that the integrator's stages read
    (``timestep`` h; ``stage_alpha``, ``stage_alpha_dot`` and ``stage_tau``, (2 n + 1, 3); even rows
    are the step samples, the last one is t_n + h, where the plan may already rest at its end)."""

    trajectory: CubicBSplineTrajectory
    t: np.ndarray
    alpha: np.ndarray
    alpha_dot: np.ndarray
    alpha_ddot: np.ndarray
    motion: PlatformMotion
    tau: np.ndarray
    qpos: np.ndarray
    qvel: np.ndarray
    qacc: np.ndarray
    timestep: float | None = None
    stage_alpha: np.ndarray | None = None
    stage_alpha_dot: np.ndarray | None = None
    stage_tau: np.ndarray | None = None

    def stage_controls(self, mode: str, gains: ServoGains) -> np.ndarray:
        """The ``mode`` run's controls (2 n + 1, 3) on the stage grid (:func:`_controls`)."""
        if self.stage_tau is None:
            raise CapamanError("the planned motion was sampled without its stage grid (use plan_simulation)")
        tau_ff = np.zeros_like(self.stage_tau) if mode == "feedback" else self.stage_tau
        return np.ascontiguousarray(_controls(mode, gains, self.stage_alpha, self.stage_alpha_dot, tau_ff))


def plan_motion(params: RobotParameters, trajectory: CubicBSplineTrajectory, t) -> PlannedMotion:
    """Sample ``trajectory`` at times ``t`` (s) with everything the inverse replay needs."""
    t = np.asarray(t, dtype=float)
    alpha, alpha_dot, alpha_ddot = (trajectory(t, d) for d in range(3))
    dynamics = rnea(params, alpha, alpha_dot, alpha_ddot)
    motion = dynamics.motion
    qpos, qvel = mjcf_state(params, alpha, alpha_dot, motion)
    qacc = mjcf_acceleration(params, alpha, alpha_ddot, motion)
    return PlannedMotion(
        trajectory=trajectory,
        t=t,
        alpha=alpha,
        alpha_dot=alpha_dot,
        alpha_ddot=alpha_ddot,
        motion=motion,
        tau=dynamics.tau,
        qpos=qpos,
        qvel=qvel,
        qacc=qacc,
    )


def plan_simulation(params: RobotParameters, trajectory: CubicBSplineTrajectory, timestep: float) -> PlannedMotion:
    """The plan of a simulation at ``timestep`` h (s): sampled on its step times
    (:func:`simulation_times`) and, between them, at every t_n + h/2 and at the last t_n + h,
    which completes the stage grid (each time sampled once)."""
    t = simulation_times(float(trajectory.duration), timestep)
    plan = plan_motion(params, trajectory, t)
    between = np.append(t + 0.5 * timestep, t[-1] + timestep)
    alpha, rate, accel = (trajectory(between, d) for d in range(3))
    tau = rnea(params, alpha, rate, accel).tau
    stages = []
    for on_steps, off_steps in ((plan.alpha, alpha), (plan.alpha_dot, rate), (plan.tau, tau)):
        grid = np.empty((2 * len(t) + 1, 3))
        grid[0:-1:2], grid[1::2], grid[-1] = on_steps, off_steps[:-1], off_steps[-1]
        stages.append(grid)
    return replace(
        plan, timestep=float(timestep), stage_alpha=stages[0], stage_alpha_dot=stages[1], stage_tau=stages[2]
    )


@dataclass
class InverseReplay:
    """Crank torques MuJoCo's dynamics imply along the plan (shapes (S,) and (S, 3))."""

    t: np.ndarray  # s
    tau: np.ndarray  # N m
    loop_violation: np.ndarray  # m, of each assembled state


def actuator_matrix(model: mujoco.MjModel, params: RobotParameters) -> np.ndarray:
    """B (nv, 3): generalised force per unit crank-motor control (joint transmission, gear)."""
    B = np.zeros((model.nv, 3))
    for k, actuator in enumerate(params.layout.actuators):
        B[params.layout.crank_dof[k], k] = model.actuator_gear[actuator, 0]
    return B


def inverse_replay(model: mujoco.MjModel, params: RobotParameters, plan: PlannedMotion) -> InverseReplay:
    """Crank torques from MuJoCo's inverse dynamics at the planned states.

    Per sample, MuJoCo alone runs (``mj_inverse`` with the constraints disabled, which also leaves
    the kinematics, the motion axes ``cdof`` and the subtree centres of mass); what it leaves is
    copied out and everything else is batched over the samples: each connect's Jacobian
    J = J_site1 - J_site2 by MuJoCo's own formula (:func:`loop_jacobians`), and the split
    f = B tau + J^T lambda solved by the crank and passive rows (:func:`_split_forces`).
    Raises :class:`~capaman_sim.errors.CapamanError` at a sample where the loops leave the
    cranks other than 3 degrees of freedom (a singular pose).
    """
    free = copy.deepcopy(model)
    free.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONSTRAINT  # no soft loop forces in f
    data = mujoco.MjData(free)
    S, block = len(plan.t), INVERSE_BLOCK
    pairs = _connect_pairs(model)
    ends = np.array(pairs, dtype=int).reshape(-1, 2)
    B = actuator_matrix(model, params)
    force = np.empty((block, model.nv))
    cdof = np.empty((block, model.nv, 6))
    subtree_com = np.empty((block, model.nbody, 3))
    site_xpos = np.empty((block, model.nsite, 3))
    tau, violation = np.empty((S, 3)), np.zeros(S)
    q, v, a, f, axes, com, points = (
        data.qpos,
        data.qvel,
        data.qacc,
        data.qfrc_inverse,
        data.cdof,
        data.subtree_com,
        data.site_xpos,
    )  # views of data's buffers
    for start in range(0, S, block):  # blocks that stay in the cache
        stop = min(start + block, S)
        qpos, qvel, qacc = plan.qpos[start:stop], plan.qvel[start:stop], plan.qacc[start:stop]
        for i in range(stop - start):  # MuJoCo's calls and copies only: no Python arithmetic per sample
            q[:], v[:], a[:] = qpos[i], qvel[i], qacc[i]
            mujoco.mj_inverse(free, data)
            force[i], cdof[i], subtree_com[i], site_xpos[i] = f, axes, com, points
        n = stop - start
        if len(pairs):
            residual = site_xpos[:n, ends[:, 0]] - site_xpos[:n, ends[:, 1]]  # (n, pairs, 3)
            violation[start:stop] = np.max(np.linalg.norm(residual, axis=-1), axis=-1)
        jac = loop_jacobians(model, pairs, cdof[:n], subtree_com[:n], site_xpos[:n])
        tau[start:stop] = _split_forces(jac, B, force[:n], params.layout.crank_dof, plan.t[start:stop])
    return InverseReplay(t=plan.t, tau=tau, loop_violation=violation)


def _connect_pairs(model: mujoco.MjModel) -> list:
    """(site1, site2) of each connect equality, in order (:func:`assembly.loop_constraints`'s)."""
    return _connect_sites(model)


def loop_jacobians(model: mujoco.MjModel, pairs, cdof, subtree_com, site_xpos) -> np.ndarray:
    """The Jacobians (3 n, nv, S) of the ``n`` site ``pairs`` (site1 - site2, the connect
    residuals of :func:`~capaman_sim.simulation.assembly.loop_constraints`) at S states, samples
    last, from what MuJoCo's position pass leaves per state: ``cdof`` (S, nv, 6), ``subtree_com``
    (S, nbody, 3) and ``site_xpos`` (S, nsite, 3). MuJoCo's own formula (``mj_jac``): for each dof
    j on the chain from a site's body to the world, column j of its Jacobian is
    cdof_lin + cdof_ang x (p - c), c the centre of mass of the subtree of the body's root; the
    other columns are zero. Only the columns on a chain are computed."""
    S, nv = cdof.shape[0], model.nv
    axes = np.ascontiguousarray(np.moveaxis(cdof, 0, -1))  # (nv, 6, S)
    com = np.ascontiguousarray(np.moveaxis(subtree_com, 0, -1))  # (nbody, 3, S)
    points = np.ascontiguousarray(np.moveaxis(site_xpos, 0, -1))  # (nsite, 3, S)
    flat = np.zeros((3 * len(pairs) * nv, S))  # row-major (3 n, nv) entries
    for sign, rows, dofs, sites, roots in _jacobian_chains(model, tuple(map(tuple, pairs))):
        offset = points[sites] - com[roots]  # (K, 3, S)
        w, v = axes[dofs, :3], axes[dofs, 3:]  # angular and linear parts (K, 3, S)
        for c in range(3):  # v + w x offset, component c
            a, b = (c + 1) % 3, (c + 2) % 3
            flat[(rows + c) * nv + dofs] += sign * (v[:, c] + w[:, a] * offset[:, b] - w[:, b] * offset[:, a])
    return flat.reshape(3 * len(pairs), nv, S)


def _jacobian_chains(model: mujoco.MjModel, pairs) -> list:
    """Per side of the site ``pairs`` (sign +1 for site1, -1 for site2): the first residual row
    3 n, the dof j, the site and its body's root body of every nonzero column of the pairs'
    Jacobians (the dofs on the chain from each site's body to the world)."""
    chains = []
    for side, sign in ((0, 1.0), (1, -1.0)):
        entries = []  # (row, dof, site) for every dof on the chain from the site to the world
        for n, pair in enumerate(pairs):
            site = pair[side]
            body = model.site_bodyid[site]
            while body > 0:
                for j in range(model.body_dofadr[body], model.body_dofadr[body] + model.body_dofnum[body]):
                    entries.append((3 * n, j, site))
                body = model.body_parentid[body]
        rows, dofs, sites = np.array(entries, dtype=int).reshape(-1, 3).T
        chains.append((sign, rows, dofs, sites, model.body_rootid[model.site_bodyid[sites]]))
    return chains


def _cholesky_solve(gram, rhs):
    """x with gram x = rhs at each of S samples, samples last: ``gram`` (p, p, S) symmetric,
    ``rhs`` (p, k, S); and |L_jj| (p, S), the diagonal of gram's Cholesky factor L (the |R_jj|
    of the QR of the matrix whose Gram matrix it is). Written out over the samples: S small
    factorisations at once cost p^2 / 2 numpy operations instead of S LAPACK calls."""
    p = gram.shape[0]
    L = np.zeros_like(gram)
    for j in range(p):
        pivot = gram[j, j] - np.sum(L[j, :j] ** 2, axis=0)
        L[j, j] = np.sqrt(np.maximum(pivot, 0.0))
        safe = np.where(L[j, j] > 0, L[j, j], 1.0)
        L[j + 1 :, j] = (gram[j + 1 :, j] - np.einsum("iks,ks->is", L[j + 1 :, :j], L[j, :j])) / safe
    diagonal = np.abs(np.diagonal(L, axis1=0, axis2=1).T)  # (p, S)
    safe = np.where(diagonal > 0, diagonal, 1.0)
    y = np.empty_like(rhs)
    for j in range(p):  # L y = rhs
        y[j] = (rhs[j] - np.einsum("ks,kcs->cs", L[j, :j], y[:j])) / safe[j]
    x = np.empty_like(rhs)
    for j in reversed(range(p)):  # L^T x = y
        x[j] = (y[j] - np.einsum("ks,kcs->cs", L[j + 1 :, j], x[j + 1 :])) / safe[j]
    return x, diagonal


def _split_forces(jac, B, force, crank_dof, t) -> np.ndarray:
    """tau (S, 3) with f = B tau + J^T lambda at each of S states: ``jac`` (m, nv, S) samples
    last, ``B`` (nv, 3) acting on the crank dofs only, ``force`` f (S, nv). The passive rows give
    the loop forces, J_p^T lambda = f_p (lambda = J_p (J_p^T J_p)^-1 f_p, the least-norm one: the
    six connects have 18 rows for 15 independent constraints), and the crank rows the torques,
    B_c tau = f_c - J_c^T lambda: the same tau as the projection N^T B tau = N^T f on the null
    space N of J, for N = [I; X] with J_p X = -J_c."""
    crank = np.asarray(crank_dof, dtype=int)
    passive = np.setdiff1d(np.arange(jac.shape[1]), crank)
    J_c, J_p = jac[:, crank], jac[:, passive]  # (m, 3, S), (m, p, S)
    f = force.T  # (nv, S)
    gram = np.einsum("ips,iqs->pqs", J_p, J_p, optimize=True)
    rhs = np.concatenate([np.einsum("ips,ics->pcs", J_p, J_c, optimize=True), f[passive, None]], axis=1)  # (p, 4, S)
    solved, diagonal = _cholesky_solve(gram, rhs)
    # J_p of full rank (by |R_jj|, as an SVD would by its values), and the cranks' columns in
    # its range (else the loops hold the cranks): 3 degrees of freedom left
    regular = np.all(diagonal > 1e-9 * np.max(diagonal, axis=0), axis=0)
    miss = np.einsum("ips,pcs->ics", J_p, solved[:, :3], optimize=True) - J_c
    regular &= np.einsum("ics,ics->s", miss, miss) <= 1e-18 * np.einsum("ijs,ijs->s", jac, jac)
    if not np.all(regular):
        i = int(np.argmin(regular))
        raise CapamanError(
            f"at t = {t[i]:.4f} s the loops do not leave the mechanism's 3 degrees of freedom (a singular pose)"
        )
    loop = np.einsum("ips,ps->is", J_p, solved[:, 3])  # lambda (m, S), least norm
    crank_force = f[crank] - np.einsum("ics,is->cs", J_c, loop)  # (3, S)
    return (np.linalg.inv(B[crank]) @ crank_force).T  # B_c: the gears, diagonal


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
    messages = []
    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(lambda text: messages.append(" ".join(str(text).split())))
    try:
        yield messages
    finally:
        mujoco.set_mju_user_warning(previous)


def _loop_rows(model: mujoco.MjModel) -> list:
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
    if warnings or not np.isfinite(violation):
        said = f" (MuJoCo: {warnings[0]})" if warnings else ""
        return f"simulation diverged {where}: NaN or huge acceleration{said}"
    return f"simulation diverged {where}: a loop opened by {violation:.2e} m > {limit:.0e} m"


def _controls(mode: str, gains: ServoGains, alpha, alpha_dot, tau_ff):
    if mode == "open_loop":
        return tau_ff
    return alpha + gains.kv / gains.kp * alpha_dot + tau_ff / gains.kp


def dynamic_replay(
    model: mujoco.MjModel,
    params: RobotParameters,
    trajectory: CubicBSplineTrajectory,
    mode: str = "feedback",
    timestep: float | None = None,
    gains: ServoGains | None = None,
    settle: float = DEFAULT_SETTLE,
    loop_timeconst: float | None = None,
    divergence: float = DIVERGENCE_VIOLATION,
    plan: PlannedMotion | None = None,
    progress=None,
    on_block=None,
    servo_check: bool = True,
) -> DynamicReplay:
    """Simulate the closed chain following ``trajectory`` in ``mode`` (see module docstring).

    ``timestep`` (s) defaults to the model's; a timestep too large for the mode's servo is refused
    (:func:`~capaman_sim.simulation.servo.check_timestep`) unless ``servo_check`` is False (to
    re-run a recorded simulation as it was). ``loop_timeconst`` (s) overrides the
    loops' solref time constant. ``plan``, if given, is the trajectory already sampled for this
    run (:func:`plan_simulation`), so that it is not sampled again. ``progress``, if given, is
    called with the fraction done; ``on_block``, if given, with ``(t, qpos, qvel, tau, energy,
    loop_violation)`` of each block of steps as soon as it is checked (every 50 steps), so that a
    log can be written while the run goes on. Raises :class:`SimulationDiverged` (holding the
    steps recorded so far) on NaN or a loop opened by more than ``divergence`` metres.
    """
    if mode not in MODES:
        raise CapamanError(f"unknown replay mode '{mode}' (choose from {', '.join(MODES)})")
    if trajectory.batch_shape:
        raise CapamanError("dynamic_replay takes a single trajectory, not a batch")
    timestep = float(model.opt.timestep if timestep is None else timestep)
    if not timestep > 0:
        raise CapamanError(f"timestep must be positive, got {timestep}")
    check_limit("dt", timestep, "the timestep")
    check_limit("settle", settle, "the settling time")
    check_steps(float(trajectory.duration), timestep, settle, f"a {mode.replace('_', ' ')} replay")
    gains = gains or DEFAULT_GAINS[mode]
    if servo_check:
        check_timestep(params, trajectory, gains, timestep, f"{mode.replace('_', ' ')} servo")
    sim = servo_model(model, params, mode, gains, timestep, loop_timeconst)
    data = mujoco.MjData(sim)

    t = simulation_times(float(trajectory.duration), timestep)
    steps = len(t)
    if plan is None:
        plan = plan_simulation(params, trajectory, timestep)
    elif plan.trajectory is not trajectory or plan.timestep != timestep or len(plan.t) != steps:
        raise CapamanError("the planned motion handed to dynamic_replay is not sampled for this run's timestep")
    rows = plan.stage_controls(mode, gains)  # rows 2n, 2n + 1, 2n + 2 serve step n

    zero = np.zeros(3)
    start = plan.alpha[0]
    qpos0, _ = mjcf_state(params, start, zero, platform_motion(params, start, zero, zero))
    data.qpos[:] = qpos0
    hold_ff = zero if mode == "feedback" else gravity_torques(params, start)
    hold = _controls(mode, gains, start, zero, hold_ff)

    layout = params.layout
    actuators = layout.actuators
    gain, bias = sim.actuator_gainprm[actuators, 0], sim.actuator_biasprm[actuators, :3]
    force_low, force_high = params.torque_limit[:, 0], params.torque_limit[:, 1]
    saturated_log = np.zeros((steps, 3), dtype=bool)
    limit_log = np.full(steps, -1)
    limit_type = mujoco.mjtConstraint.mjCNSTR_LIMIT_JOINT
    ne = 3 * len(_loop_rows(sim))
    qpos_log, qvel_log = np.full((steps, sim.nq), np.nan), np.full((steps, sim.nv), np.nan)
    tau_log, energy_log = np.full((steps, 3), np.nan), np.full((steps, 2), np.nan)
    loop_log = np.full((steps, ne), np.nan)
    failure, recorded, written = None, 0, 0
    check_every = 50  # steps between vectorised divergence checks (warnings are checked every step)
    ctrl, energy = data.ctrl, data.energy  # fixed buffers; efc_pos is laid out anew at every forward pass
    two_over_h, last_row = 2.0 / timestep, len(rows) - 1
    step: list = [0, 0.0]  # index and start time of the step being taken

    def set_stage_control(d):
        n, start_time = step
        stage = int((d.time - start_time) * two_over_h + 0.5)  # 0, 1 or 2 half steps into the step
        ctrl[:] = rows[min(2 * n + stage, last_row)]
        if stage == 0:  # the step's first forward pass: the state at t_n
            energy_log[n] = energy
            loop_log[n] = d.efc_pos[:ne]
            if d.nefc > ne:  # more rows than the loops': a joint within its margin of a limit
                rows_ = np.flatnonzero(d.efc_type == limit_type)
                if len(rows_):
                    limit_log[n] = d.efc_id[rows_[0]]

    with _captured_mujoco_warnings() as warnings:
        for _ in range(int(round(settle / timestep))):  # constant control: no callback needed
            data.ctrl[:] = hold
            mujoco.mj_step(sim, data)
            if warnings or _violation(data.efc_pos[:ne]) > divergence:
                failure = _failure_text(
                    warnings, float(_violation(data.efc_pos[:ne])), divergence, "while settling before the motion"
                )
                break
        data.time = 0.0
        qpos, qvel = data.qpos, data.qvel
        with stage_control(data, set_stage_control):
            for n in range(steps if failure is None else 0):
                qpos_log[n], qvel_log[n] = qpos, qvel
                step[0], step[1] = n, data.time
                mujoco.mj_step(sim, data)
                recorded = n + 1
                if warnings or n % check_every == check_every - 1 or n == steps - 1:
                    block = slice(written, recorded)
                    # the actuator law at the recorded states and controls: what MuJoCo applied
                    law = (
                        gain * rows[2 * written : 2 * recorded : 2]
                        + bias[:, 0]
                        + bias[:, 1] * qpos_log[block][:, layout.crank_qpos]
                        + bias[:, 2] * qvel_log[block][:, layout.crank_dof]
                    )
                    tau_log[block] = np.clip(law, force_low, force_high)  # the motor's limit, as MuJoCo clamps
                    saturated_log[block] = (law < force_low) | (law > force_high)
                    violation = _violation(loop_log[block])
                    bad = ~np.isfinite(violation) | (violation > divergence)
                    if warnings or np.any(bad):
                        first = written + (int(np.argmax(bad)) if np.any(bad) else len(violation) - 1)
                        failure = _failure_text(
                            warnings,
                            float(violation[first - written]),
                            divergence,
                            f"at step {first} (t = {t[first]:.4f} s)",
                        )
                        recorded = first
                        block = slice(written, recorded)
                        violation = violation[: recorded - written]
                    if on_block is not None and recorded > written:
                        on_block(
                            t[block],
                            qpos_log[block],
                            qvel_log[block],
                            tau_log[block],
                            energy_log[block].sum(axis=1),
                            violation,
                        )
                    written = recorded
                    if failure:
                        break
                    if progress is not None:
                        progress(n / steps)
    keep = slice(0, recorded)
    replay = DynamicReplay(
        mode=mode,
        timestep=timestep,
        gains=gains,
        t=t[keep],
        alpha_plan=plan.alpha[keep],
        alpha=qpos_log[keep][:, layout.crank_qpos],
        alpha_dot=qvel_log[keep][:, layout.crank_dof],
        tau=tau_log[keep],
        loop_violation=_violation(loop_log[keep]),
        energy=energy_log[keep].sum(axis=1),
        qpos=qpos_log[keep],
        qvel=qvel_log[keep],
        complete=failure is None,
        saturated=saturated_log[keep],
        limit_joint=limit_log[keep],
        limit_names=tuple(mujoco.mj_id2name(sim, mujoco.mjtObj.mjOBJ_JOINT, j) or f"#{j}" for j in range(sim.njnt)),
        settings={
            "mode": mode,
            "timestep": timestep,
            "kp": gains.kp,
            "kv": gains.kv,
            "settle": settle,
            "integrator": mujoco.mjtIntegrator(sim.opt.integrator).name,
            "control": "set at every integrator stage from the plan on the half-step grid",
            "loop_solref": sim.eq_solref[0].tolist(),
            "loop_solimp": sim.eq_solimp[0].tolist(),
        },
    )
    if failure is not None:
        acted = replay.limits_acted(params)
        raise SimulationDiverged(failure + (f"; a limit of the model acted: {acted}" if acted else ""), replay)
    if progress is not None:
        progress(1.0)
    return replay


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
    """Inverse replay, feedback, feed-forward and (optionally) open-loop runs of ``trajectory``.

    ``progress(mode, fraction)``, optional, follows the runs. ``recorder``, optional, records the
    feedback-alone run while it goes: called as ``recorder(plan, inverse)`` it returns a context
    manager whose value is the run's ``on_block`` callback (for instance
    :meth:`capaman_sim.recording.logs.ReplayLog.recording`); it is exited as soon as that run
    ends, however it ends.
    """
    settings = (settings or ReplaySettings()).resolved(model)
    check_steps(float(trajectory.duration), settings.dt, settings.settle, "the replay")
    modes = MODES if open_loop else MODES[:2]
    for mode in modes:  # refuse a timestep too large for any servo before anything runs
        check_timestep(params, trajectory, settings.gains[mode], settings.dt, f"{mode.replace('_', ' ')} servo")
    plan = plan_simulation(params, trajectory, settings.dt)
    inverse = inverse_replay(model, params, plan)
    runs = {}
    for i, mode in enumerate(modes):
        report = None if progress is None else (lambda f, i=i, mode=mode: progress(mode, (i + f) / len(modes)))
        recording = (
            recorder(plan, inverse) if (mode == "feedback" and recorder is not None) else contextlib.nullcontext(None)
        )
        with recording as on_block:
            runs[mode] = dynamic_replay(
                model,
                params,
                trajectory,
                mode=mode,
                timestep=settings.timestep,
                gains=settings.gains[mode],
                settle=settings.settle,
                loop_timeconst=settings.loop_timeconst,
                divergence=settings.divergence,
                plan=plan,
                progress=report,
                on_block=on_block,
            )
    return ReplaySet(
        plan=plan,
        inverse=inverse,
        feedback=runs["feedback"],
        feedforward=runs["feedforward"],
        open_loop=runs.get("open_loop"),
        settings=settings,
        params=params,
    )
