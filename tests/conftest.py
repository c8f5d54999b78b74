import numpy as np
import pytest

from capaman_sim.cases import all_cases
from capaman_sim.model import RobotParameters, load_model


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
