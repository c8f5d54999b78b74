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


def _group(item) -> str | None:
    """The ``xdist_group`` a test file gave ``item``, if any."""
    mark = item.get_closest_marker("xdist_group")
    return None if mark is None else str(mark.args[0] if mark.args else mark.kwargs.get("name", "default"))


def _module_fixture(item) -> bool:
    """Whether ``item`` takes a module-scoped fixture of its own file (made once per worker that
    runs any of its users)."""
    definitions = item._fixtureinfo.name2fixturedefs  # pytest's per-item fixture closure
    return any(
        defs and defs[-1].scope == "module" and defs[-1].baseid == item.nodeid.split("::")[0]
        for defs in (definitions.get(name) for name in item.fixturenames)
    )


def pytest_collection_modifyitems(config, items):
    """Units of work for pytest-xdist's loadgroup (pyproject's addopts): the users of a test
    file's module-scoped fixture join one group (named by the file), so that the fixture is made
    once and not once per worker; then the groups a test file names (those sharing one expensive
    run, such as ``capaman reproduce``), largest first, then the other groups, then the single
    tests, so that the longest units start at once. xdist keeps this order
    (``--no-loadscope-reorder``)."""
    for item in items:
        if _group(item) is None and _module_fixture(item):
            item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::")[0]))
    sizes = {}
    for item in items:
        if _group(item) is not None:
            sizes[_group(item)] = sizes.get(_group(item), 0) + 1

    def rank(item):
        group = _group(item)
        if group is None:
            return (2, 0)
        return (1, 0) if group.endswith(".py") else (0, -sizes[group])

    items.sort(key=rank)  # stable: the order within a group, and of the rest, stays
