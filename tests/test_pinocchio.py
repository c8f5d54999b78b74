"""Pinocchio's dynamics of the same MJCF against the Newton-Euler torques (a third opinion)."""

import numpy as np
import pytest

from capaman_sim.cases import all_cases
from capaman_sim.dynamics import rnea
from capaman_sim.model import DEFAULT_MODEL_PATH
from capaman_sim.simulation.plan import plan_motion

pytest.importorskip("pinocchio")

from validate.metrics import max_rel  # noqa: E402
from validate.pinocchio_check import pinocchio_model, pinocchio_torques  # noqa: E402
from validate.verdict import PINOCCHIO_TOLERANCE  # noqa: E402


def pinocchio_at(path, params, trajectory, t):
    """Pinocchio's crank torques at times ``t`` of ``trajectory`` on the MJCF at ``path``: the
    plan's states from the closed-form kinematics, handed over as the verdict hands them."""
    return pinocchio_torques(path, params, plan_motion(params, trajectory, t))


def test_pinocchio_reads_the_whole_machine(model, params):
    theirs = pinocchio_model(DEFAULT_MODEL_PATH)
    assert (theirs.nq, theirs.nv) == (model.nq, model.nv) == (19, 18)
    masses = [theirs.inertias[i].mass for i in range(theirs.njoints)]
    assert sum(masses) == pytest.approx(model.body_mass.sum(), rel=1e-12)
    assert masses[-1] == pytest.approx(params.platform_mass, rel=1e-12)


@pytest.fixture(scope="module")
def pinocchio_figures(params):
    """max |tau_pinocchio - tau| / max(max |tau|, tau_ref) per case, on 61 instants of its initial
    trajectory."""
    figures = {}
    for case in all_cases():
        trajectory = case.initial_trajectory()
        t = np.linspace(0.0, case.T0, 61)
        ours = rnea(params, *(trajectory(t, d) for d in range(3))).tau
        figures[case.name] = max_rel(pinocchio_at(DEFAULT_MODEL_PATH, params, trajectory, t), ours, params.torque_scale)
    return figures


@pytest.mark.parametrize("case", all_cases(), ids=lambda c: c.name)
def test_pinocchio_torques_equal_newton_euler(pinocchio_figures, case):
    # the same inertial parameters through an independent recursion (Pinocchio's RNEA on the open
    # tree, loop forces removed by virtual power): only round-off may differ, held at 1e-13 as
    # the verdict holds it
    assert pinocchio_figures[case.name] <= PINOCCHIO_TOLERANCE


def test_the_pinocchio_tolerance_is_about_a_hundred_times_what_it_measures(pinocchio_figures):
    # measured 3.1e-16 to 6.8e-16 on the cases: a tolerance 300 times beyond would hold nothing
    assert 10 <= PINOCCHIO_TOLERANCE / max(pinocchio_figures.values()) <= 300, pinocchio_figures


def test_pinocchio_torques_equal_newton_euler_on_model_variants(variant, tmp_path):
    # the tests' model variants (tilted gravity, armature, a payload off the axis, densities),
    # written at full precision for Pinocchio to read (measured at most 7.9e-16)
    import mujoco

    name, model, params, edits = variant
    spec = mujoco.MjSpec.from_file(str(DEFAULT_MODEL_PATH))
    for edit in edits:
        edit(spec)
    spec.compiler.savecompiled = False  # numbers at full precision: the very same compiled model
    path = tmp_path / "variant.xml"
    path.write_text(spec.to_xml())
    np.testing.assert_array_equal(mujoco.MjModel.from_xml_path(str(path)).body_inertia, model.body_inertia)
    case = all_cases()[2]
    trajectory = case.initial_trajectory()
    t = np.linspace(0.0, case.T0, 31)
    ours = rnea(params, *(trajectory(t, d) for d in range(3))).tau
    assert max_rel(pinocchio_at(path, params, trajectory, t), ours, params.torque_scale) <= PINOCCHIO_TOLERANCE


def test_pinocchio_runs_at_the_calibrated_gravity():
    # the paper calibration changes only <option gravity>, which Pinocchio ignores: the check sets
    # the run's own gravity on its model (without it: 0.7 of the peak torque off at g = 1.2 m/s^2)
    from capaman_sim.calibration import calibrated_parameters

    _, calibrated, _ = calibrated_parameters(None, "paper")
    case = all_cases()[1]
    trajectory = case.initial_trajectory()
    t = np.linspace(0.0, case.T0, 31)
    ours = rnea(calibrated, *(trajectory(t, d) for d in range(3))).tau
    theirs = pinocchio_at(DEFAULT_MODEL_PATH, calibrated, trajectory, t)
    assert max_rel(theirs, ours, calibrated.torque_scale) <= PINOCCHIO_TOLERANCE


COMPILER = '<compiler angle="radian" autolimits="true" inertiafromgeom="true"/>'
PLATFORM_GEOM = '<geom name="platform" type="cylinder"'


@pytest.mark.parametrize(
    "old,new",
    [
        # an <inertial> MuJoCo ignores under inertiafromgeom="true" (Pinocchio read it: 3.7e-2 off)
        (PLATFORM_GEOM, '<inertial pos="0 0 0.01" mass="2" diaginertia="0.01 0.01 0.02"/>' + PLATFORM_GEOM),
        # every mass rescaled by the compiler to 5 kg in all (Pinocchio read the unscaled ones: 2.2e-1 off)
        (COMPILER, COMPILER.replace('inertiafromgeom="true"', 'inertiafromgeom="true" settotalmass="5"')),
    ],
    ids=["ignored-inertial", "settotalmass"],
)
def test_pinocchio_reads_the_inertias_mujoco_compiled(tmp_path, old, new):
    from capaman_sim.model import RobotParameters, load_model

    text = DEFAULT_MODEL_PATH.read_text()
    assert old in text
    path = tmp_path / "variant.xml"
    path.write_text(text.replace(old, new, 1))
    params = RobotParameters.from_model(load_model(path))
    theirs = pinocchio_model(path)
    assert sum(theirs.inertias[i].mass for i in range(theirs.njoints)) == pytest.approx(
        load_model(path).body_mass.sum(), rel=1e-12
    )
    case = all_cases()[0]
    trajectory = case.initial_trajectory()
    t = np.linspace(0.0, case.T0, 31)
    ours = rnea(params, *(trajectory(t, d) for d in range(3))).tau
    assert max_rel(pinocchio_at(path, params, trajectory, t), ours, params.torque_scale) <= PINOCCHIO_TOLERANCE
