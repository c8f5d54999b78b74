"""Pinocchio's dynamics of the same MJCF against the Newton-Euler torques (a third opinion)."""

import numpy as np
import pytest

from capaman_sim.cases import all_cases
from capaman_sim.dynamics import rnea
from capaman_sim.model import DEFAULT_MODEL_PATH

pytest.importorskip("pinocchio")

from validate.pinocchio_check import pinocchio_model, pinocchio_torques  # noqa: E402


def test_pinocchio_reads_the_whole_machine(model, params):
    theirs = pinocchio_model(DEFAULT_MODEL_PATH)
    assert (theirs.nq, theirs.nv) == (model.nq, model.nv) == (19, 18)
    masses = [theirs.inertias[i].mass for i in range(theirs.njoints)]
    assert sum(masses) == pytest.approx(model.body_mass.sum(), rel=1e-12)
    assert masses[-1] == pytest.approx(params.platform_mass, rel=1e-12)


@pytest.mark.parametrize("case", all_cases(), ids=lambda c: c.name)
def test_pinocchio_torques_equal_newton_euler(params, case):
    # the same inertial parameters through an independent recursion (Pinocchio's RNEA on the open
    # tree, loop forces removed by virtual power): only round-off may differ, measured <= 2.2e-15
    # of the peak torque; held at 1e-12, as the verdict holds it
    trajectory = case.initial_trajectory()
    t = np.linspace(0.0, case.T0, 61)
    ours = rnea(params, *(trajectory(t, d) for d in range(3))).tau
    theirs = pinocchio_torques(DEFAULT_MODEL_PATH, params, trajectory, t)
    assert np.max(np.abs(theirs - ours)) <= 1e-12 * max(np.max(np.abs(ours)), params.torque_scale)


def test_pinocchio_runs_at_the_calibrated_gravity():
    # the paper calibration changes only <option gravity>, which Pinocchio ignores: the check sets
    # the run's own gravity on its model (without it: 0.7 of the peak torque off at g = 1.2 m/s^2)
    from capaman_sim.calibration import calibrated_parameters

    _, calibrated, _ = calibrated_parameters(None, "paper")
    case = all_cases()[1]
    trajectory = case.initial_trajectory()
    t = np.linspace(0.0, case.T0, 31)
    ours = rnea(calibrated, *(trajectory(t, d) for d in range(3))).tau
    theirs = pinocchio_torques(DEFAULT_MODEL_PATH, calibrated, trajectory, t)
    assert np.max(np.abs(theirs - ours)) <= 1e-12 * max(np.max(np.abs(ours)), calibrated.torque_scale)
