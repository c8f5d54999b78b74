"""The inverse replay: the crank torques MuJoCo's own dynamics imply along a plan, with no
integration (``docs/mujoco-model.md``, "Actuator torques on a closed chain").

At each sample the full MJCF state -- qpos, qvel and qacc of every joint, passive ones included --
is assembled from the closed-form kinematics (the :class:`~capaman_sim.simulation.plan.PlannedMotion`)
and the crank torques MuJoCo's dynamics imply are solved for. ``mj_inverse`` alone cannot give
them on a closed chain: with the constraints disabled it returns the generalised force
f = M qacc + bias needed to move every joint, and f = B tau + J_eq^T lambda splits it into
actuator torques and loop forces. Projecting on the null space N of the loop Jacobian J_eq
removes lambda: N^T B tau = N^T f, three equations for the three torques.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import mujoco
import numpy as np

from ..errors import CapamanError
from ..model import RobotParameters
from .assembly import connect_sites
from .plan import PlannedMotion

INVERSE_BLOCK = 1024  # samples the inverse replay batches at once (its arrays stay in the cache)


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
    copied out (:func:`_mujoco_pass`) and everything else is batched over blocks of
    :data:`INVERSE_BLOCK` samples: each connect's Jacobian J = J_site1 - J_site2 by MuJoCo's own
    formula (:func:`loop_jacobians`), and the split f = B tau + J^T lambda solved by the crank
    and passive rows (:func:`_split_forces`). Raises :class:`~capaman_sim.errors.CapamanError` at
    a sample where the loops leave the cranks other than 3 degrees of freedom (a singular pose).
    """
    free = copy.deepcopy(model)
    free.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONSTRAINT  # no soft loop forces in f
    data = mujoco.MjData(free)
    S, block = len(plan.t), INVERSE_BLOCK
    chains = LoopChains.of(model, connect_sites(model))
    B = actuator_matrix(model, params)
    force = np.empty((block, model.nv))
    cdof = np.empty((block, model.nv, 6))
    subtree_com = np.empty((block, model.nbody, 3))
    site_xpos = np.empty((block, model.nsite, 3))
    tau, violation = np.empty((S, 3)), np.zeros(S)
    for start in range(0, S, block):  # blocks that stay in the cache
        stop = min(start + block, S)
        n = stop - start
        states = plan.qpos[start:stop], plan.qvel[start:stop], plan.qacc[start:stop]
        _mujoco_pass(free, data, states, (force[:n], cdof[:n], subtree_com[:n], site_xpos[:n]))
        if len(chains.ends):
            residual = site_xpos[:n, chains.ends[:, 0]] - site_xpos[:n, chains.ends[:, 1]]  # (n, pairs, 3)
            violation[start:stop] = np.max(np.linalg.norm(residual, axis=-1), axis=-1)
        jac = loop_jacobians(chains, cdof[:n], subtree_com[:n], site_xpos[:n])
        tau[start:stop] = _split_forces(jac, B, force[:n], params.layout.crank_dof, plan.t[start:stop])
    return InverseReplay(t=plan.t, tau=tau, loop_violation=violation)


def _mujoco_pass(model: mujoco.MjModel, data: mujoco.MjData, states, out) -> None:
    """``mj_inverse`` at each of the states ``(qpos, qvel, qacc)`` (rows of (S, nq), (S, nv),
    (S, nv)), copying ``qfrc_inverse``, ``cdof``, ``subtree_com`` and ``site_xpos`` into the rows of
    the four arrays of ``out``: MuJoCo's calls and copies only, no Python arithmetic per sample."""
    q, v, a = data.qpos, data.qvel, data.qacc  # views of data's buffers
    f, axes, com, points = data.qfrc_inverse, data.cdof, data.subtree_com, data.site_xpos
    inverse = mujoco.mj_inverse
    for qpos, qvel, qacc, force, cdof, subtree_com, site_xpos in zip(*states, *out, strict=True):
        q[:], v[:], a[:] = qpos, qvel, qacc
        inverse(model, data)
        force[:], cdof[:], subtree_com[:], site_xpos[:] = f, axes, com, points


@dataclass(frozen=True)
class LoopChains:
    """Where the nonzero entries of the loop Jacobians lie, found once per model: per side of the
    site pairs (sign +1 for site1, -1 for site2), the flat index row * nv + dof of each entry
    (3 components per (pair, dof) on the chain from the site's body to the world), its dof, its
    site and the root body of the site's body; and the pairs ``ends`` (n, 2) themselves."""

    ends: np.ndarray
    nv: int
    sides: tuple

    @classmethod
    def of(cls, model: mujoco.MjModel, pairs) -> LoopChains:
        """The chains of the (site1, site2) ``pairs`` of ``model``
        (:func:`~capaman_sim.simulation.assembly.connect_sites`)."""
        nv, sides = model.nv, []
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
            flat = np.stack([(rows + c) * nv + dofs for c in range(3)])  # (3, K): component c of each entry
            sides.append((sign, flat, dofs, sites, model.body_rootid[model.site_bodyid[sites]]))
        return cls(ends=np.array(pairs, dtype=int).reshape(-1, 2), nv=nv, sides=tuple(sides))


def loop_jacobians(chains: LoopChains, cdof, subtree_com, site_xpos) -> np.ndarray:
    """The Jacobians (3 n, nv, S) of the ``n`` site pairs of ``chains`` (site1 - site2, the connect
    residuals of :func:`~capaman_sim.simulation.assembly.loop_constraints`) at S states, samples
    last, from what MuJoCo's position pass leaves per state: ``cdof`` (S, nv, 6), ``subtree_com``
    (S, nbody, 3) and ``site_xpos`` (S, nsite, 3). MuJoCo's own formula (``mj_jac``): for each dof
    j on the chain from a site's body to the world, column j of its Jacobian is
    cdof_lin + cdof_ang x (p - c), c the centre of mass of the subtree of the body's root; the
    other columns are zero. Only the columns on a chain are computed."""
    S, nv = cdof.shape[0], chains.nv
    flat = np.zeros((3 * len(chains.ends) * nv, S))  # row-major (3 n, nv) entries
    for sign, index, dofs, sites, roots in chains.sides:
        offset = (site_xpos[:, sites] - subtree_com[:, roots]).T  # (3, K, S)
        axes = cdof[:, dofs].T  # (6, K, S): angular, then linear parts
        w, v = axes[:3], axes[3:]
        for c in range(3):  # v + w x offset, component c
            a, b = (c + 1) % 3, (c + 2) % 3
            flat[index[c]] += sign * (v[c] + w[a] * offset[b] - w[b] * offset[a])
    return flat.reshape(3 * len(chains.ends), nv, S)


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
