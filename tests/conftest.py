import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")  # offscreen rendering in the tests; before mujoco is imported

import numpy as np  # noqa: E402
import pytest  # noqa: E402

import mujoco  # noqa: E402

from capaman_sim.cases import all_cases  # noqa: E402
from capaman_sim.model import DEFAULT_MODEL_PATH, RobotParameters, load_model  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def _tilt(spec):  # a robot on an inclined base
    spec.option.gravity = [0.8, -0.5, -9.7]


def _tilt_strongly(spec):
    spec.option.gravity = [3.0, 4.0, -5.0]


def _armature(spec):  # rotor inertia on every hinge and on the slides
    for k in (1, 2, 3):
        spec.joint(f"crank_{k}").armature = 0.002
        spec.joint(f"follower_{k}").armature = 0.001
        spec.joint(f"coupler_{k}").armature = 0.0007
        spec.joint(f"slider_{k}").armature = 0.05


def _payload_off_axis(spec):  # a steel block bolted to the platform away from P: its CoM leaves the axis
    spec.body("platform").add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.02, 0.015, 0.01],
                                   pos=[0.035, -0.02, 0.03], quat=[0.9, 0.2, 0.1, 0.3], density=7850)


def _densities(spec):  # steel links, light sliders, a plastic platform
    for k in (1, 2, 3):
        for geom in (f"crank_{k}", f"follower_{k}", f"coupler_{k}", f"bar_{k}"):
            spec.geom(geom).density = 7850
        spec.geom(f"slider_{k}").density = 2000
    spec.geom("platform").density = 1500


VARIANT_EDITS = {"tilted": (_tilt,), "tilted strongly": (_tilt_strongly,), "armature": (_armature,),
                 "CoM off axis": (_payload_off_axis,), "densities": (_densities,),
                 "all combined": (_tilt, _armature, _payload_off_axis, _densities)}


def edited_model(*edits) -> mujoco.MjModel:
    """models/capaman.xml edited through MjSpec and compiled directly (never through to_xml, whose
    6 significant digits would move the bodies)."""
    spec = mujoco.MjSpec.from_file(str(DEFAULT_MODEL_PATH))
    for edit in edits:
        edit(spec)
    return spec.compile()


@pytest.fixture(scope="session", params=sorted(VARIANT_EDITS))
def variant(request):
    """(name, model, parameters, edits) of each model variant a user might make of the robot."""
    edits = VARIANT_EDITS[request.param]
    model = edited_model(*edits)
    return request.param, model, RobotParameters.from_model(model), edits


@pytest.fixture(scope="session")
def model():
    return load_model()


@pytest.fixture(scope="session")
def params(model):
    return RobotParameters.from_model(model)


@pytest.fixture(scope="session")
def cases():
    return all_cases()


@pytest.fixture
def rng():
    return np.random.default_rng(20261213)


# The smallest budgets that still run every stage of `capaman reproduce` (each optimiser's
# minimum plus a little, a two-point front of two NSGA-II generations, thumbnail videos): for the
# tests that prove the pipeline runs on an input (a case file, a model), not how good its optima are.
SMALL_REPRODUCE = {"budgets": {"timescale": None, "ga": 400, "slsqp": 300, "cmaes": 300},
                   "pareto_durations": (0.3, 0.6), "nsga_generations": 2, "video_size": (160, 120), "ga_seeds": 1}


@pytest.fixture
def small_reproduce():
    """``capaman reproduce --quick`` on :data:`SMALL_REPRODUCE` for the test that takes it (its own
    patch, which a test's ``monkeypatch.undo()`` leaves in place)."""
    import capaman.reproduce

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(capaman.reproduce, "QUICK", SMALL_REPRODUCE)
        yield SMALL_REPRODUCE
