"""The tests' fixtures (the model, its parameters, the cases, the model variants, a seeded
generator). Helpers the tests import live in plain modules beside it (``model_variants.py``,
``cli_run.py``, ``mcap_craft.py``): a conftest is pytest's to load, not a module to import."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # offscreen rendering in the tests; before mujoco is imported

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from capaman_sim.cases import all_cases  # noqa: E402
from capaman_sim.model import RobotParameters, load_model  # noqa: E402
from model_variants import VARIANT_EDITS, edited_model  # noqa: E402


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
SMALL_REPRODUCE = {
    "budgets": {"timescale": None, "ga": 400, "slsqp": 300, "cmaes": 300},
    "pareto_durations": (0.3, 0.6),
    "nsga_generations": 2,
    "video_size": (160, 120),
    "ga_seeds": 1,
}


@pytest.fixture
def small_reproduce():
    """``capaman reproduce --quick`` on :data:`SMALL_REPRODUCE` for the test that takes it (its own
    patch, which a test's ``monkeypatch.undo()`` leaves in place)."""
    import capaman.reproduce

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(capaman.reproduce, "QUICK", SMALL_REPRODUCE)
        yield SMALL_REPRODUCE
