"""The tests' fixtures (the model, its parameters, the cases, the model variants, a seeded
generator). Helpers the tests import live in plain modules beside it (``model_variants.py``,
``cli_run.py``, ``mcap_craft.py``, ``small_budgets.py``): a conftest is pytest's to load, not a module to import."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # offscreen rendering in the tests; before mujoco is imported

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from capaman_sim.cases import all_cases  # noqa: E402
from capaman_sim.model import RobotParameters, load_model  # noqa: E402
from model_variants import VARIANT_EDITS, edited_model  # noqa: E402
from small_budgets import small_quick  # noqa: E402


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


@pytest.fixture
def small_reproduce():
    """``capaman reproduce --quick`` on :data:`small_budgets.SMALL_REPRODUCE` for the test that
    takes it."""
    with small_quick() as settings:
        yield settings


def pytest_collection_modifyitems(config, items):
    """The tests of an ``xdist_group`` (those sharing one expensive run) first, the largest group
    first: pytest-xdist's loadgroup sends a group to one worker whole, so that the longest unit
    of work starts at once while the other worker takes the single tests (pyproject's addopts)."""
    sizes = {}
    for item in items:
        group = item.get_closest_marker("xdist_group")
        if group is not None:
            sizes[group.args[0]] = sizes.get(group.args[0], 0) + 1

    def rank(item):
        group = item.get_closest_marker("xdist_group")
        return -sizes[group.args[0]] if group is not None else 0

    items.sort(key=rank)  # stable: the order within a group, and of the rest, stays
