"""The compiled batch kernel (optimize.kernel, numba) against the one implementation of the physics
(capaman_sim.evaluation), on several models, every measure, serial and parallel."""

import numpy as np
import pytest

from capaman_sim.errors import CapamanError
from capaman_sim.evaluation import energy_and_validity, finite_energy
from capaman_sim.model import RobotParameters
from optimize import kernel

from model_variants import VARIANT_EDITS, edited_model

needs_numba = pytest.mark.skipif(not kernel.available(),
                                 reason="numba is an optional extra (pip install 'capaman-sim[kernel]')")

MODELS = ("nominal", "tilted strongly", "CoM off axis", "armature", "all combined")


@pytest.fixture(scope="module")
def models(params):
    out = {"nominal": params}
    for name in MODELS[1:]:
        out[name] = RobotParameters.from_model(edited_model(*VARIANT_EDITS[name]))
    return out


@pytest.fixture(scope="module")
def population(cases):
    """Per case: the initial trajectory and 59 smooth random perturbations of it, two of which
    leave the workspace, at durations of 0.25-1 s."""
    rng = np.random.default_rng(5)
    out = []
    for case in cases:
        base = case.initial_trajectory().control_points
        wave = np.sin(np.linspace(0.0, 1.0, 82) * np.pi * rng.integers(1, 6, (59, 3, 1)))
        control = np.concatenate([base[None], base + rng.normal(0.0, 0.15, (59, 3, 1)) * wave])
        control[1, 0, 35:45] = 3.0  # beyond the crank range (160 deg)
        control[2, 0, 30:50], control[2, 1:, 30:50] = 0.4, 2.72  # 23 and 156 deg: a slider beyond its range
        out.append((control, np.concatenate([[case.T0], rng.uniform(0.25, 1.0, 59)])))
    return out


@needs_numba
@pytest.mark.parametrize("name", MODELS)
def test_kernel_equals_the_one_implementation(models, population, name):
    # measured <= 3e-14 relative against the same 4-tap sampling (5e-13 against the dense
    # product: summation order, with (N_p - 1)^2 weights in alpha_ddot); 1e-12. The models change
    # gravity's direction (the slider's weight along u_k), the platform's centre of mass (its
    # structure), the slides' armature (inertia without weight) and all of them at once (only
    # tilt and armature together tell m_s,body (g . u_k) from m_s (g . u_k))
    params = models[name]
    worst, infeasible = 0.0, 0
    for control, T in population:
        for measure in ("absolute", "signed", "positive", "copper"):
            reference = finite_energy(*energy_and_validity(params, control, T, 201, measure, taps=True))
            finite = np.isfinite(reference)
            infeasible += int(np.sum(~finite))
            scale = np.max(np.abs(reference[finite]))
            for parallel in (False, True):
                ours = kernel.energy(params, control, T, 201, measure, parallel=parallel)
                np.testing.assert_array_equal(np.isfinite(ours), finite)
                worst = max(worst, np.max(np.abs(ours[finite] - reference[finite])) / scale)
    print(f"{name}: {worst:.1e}, {infeasible} infeasible")
    assert worst < 1e-12, worst
    assert infeasible > 0  # inf in the same places, not only finite values


@needs_numba
def test_kernel_keeps_the_batch_shape_and_refuses_an_unknown_measure(params, population):
    control, T = population[2]
    out = kernel.energy(params, control.reshape(6, 10, 3, 82), T.reshape(6, 10), 201)
    assert out.shape == (6, 10)
    with pytest.raises(CapamanError, match="unknown energy measure"):
        kernel.energy(params, control, T, 201, "heat")


def test_missing_numba_is_one_clear_line(monkeypatch):
    import sys

    import optimize

    monkeypatch.setitem(sys.modules, "numba", None)  # import numba now raises ImportError
    monkeypatch.delitem(sys.modules, "optimize.kernel_numba", raising=False)
    monkeypatch.delattr(optimize, "kernel_numba", raising=False)
    with pytest.raises(CapamanError, match=r"needs numba: pip install 'capaman-sim\[kernel\]'"):
        kernel.energy(None, np.zeros((1, 3, 82)), np.ones(1), 201)
    assert not kernel.available()
