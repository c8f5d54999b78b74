"""The analytic core's hot path is written against the Python Array API standard alone: it runs on
``array_api_strict`` (the standard's reference implementation, which refuses everything the
standard leaves out: numpy-only functions, flat indexing of several axes, mixing with numpy
arrays, boolean indexing, data-dependent shapes) and gives numpy's numbers."""

import numpy as np
import pytest

from capaman_sim.evaluation import energy_and_validity
from capaman_sim.model import RobotParameters
from model_variants import VARIANT_EDITS, edited_model

strict = pytest.importorskip("array_api_strict")


@pytest.fixture(scope="module", autouse=True)
def standard_2024():
    strict.set_array_api_strict_flags(api_version="2024.12", boolean_indexing=False, data_dependent_shapes=False)
    yield
    strict.reset_array_api_strict_flags()


@pytest.mark.parametrize("name", ["nominal", "CoM off axis", "tilted strongly"])
def test_the_hot_path_runs_on_the_standard_alone_and_gives_numpys_numbers(params, cases, name):
    # the centre of mass off P takes the other branch of the platform's equations; the level
    # platform (case 1) and a batch with samples outside the workspace are in the batch
    model_params = params if name == "nominal" else RobotParameters.from_model(edited_model(*VARIANT_EDITS[name]))
    control = np.stack([case.initial_trajectory().control_points for case in cases])
    control[4, 0, 35:45] = 3.0  # beyond the crank range
    T = np.array([0.3, 0.4, 0.5, 0.35, 0.45])
    for measure in ("absolute", "signed", "positive", "copper"):
        for taps in (False, True):
            energy, valid = energy_and_validity(
                model_params, strict.asarray(control), strict.asarray(T), 201, measure, taps=taps
            )
            assert type(energy).__module__.startswith("array_api_strict") and energy.shape == valid.shape == (5,)
            reference, reference_valid = energy_and_validity(model_params, control, T, 201, measure, taps=taps)
            np.testing.assert_array_equal(np.asarray(valid), reference_valid)
            assert reference_valid.tolist() == [True, True, True, True, False]
            np.testing.assert_array_equal(np.asarray(energy), reference)  # the same operations, bit for bit
