"""The smallest budgets that still run every stage of ``capaman reproduce``, for the tests that
prove the pipeline (what it writes, links, logs, renders and judges), not how good its optima
are: those are proved on the quick run's own budgets, run by run (``tests/test_reproduce.py``), and
on the optimisers' own (``tests/test_optimize.py``). Shared by the tests as a plain module."""

import contextlib

import pytest

from capaman.reproduce import QUICK

# each optimiser's minimum plus a little, a two-point front of two NSGA-II generations, thumbnail
# videos, the GA over one seed and once seeded with the initial trajectory (so the calibrated
# table's GA statistics have a row to show): for the tests that prove the pipeline takes an input
# (a case file, a model); the quick run's own budgets are capaman.reproduce.QUICK
SMALL_REPRODUCE = {
    "budgets": {"timescale": None, "ga": 400, "slsqp": 300, "cmaes": 300},
    "pareto_durations": (0.3, 0.6),
    "nsga_generations": 2,
    "video_size": (160, 120),
    "ga_seeds": 1,
    "ga_initial_seeds": 1,
}
# the same with SLSQP on the quick run's own budget, for the tests that compare its optima (SLSQP
# without the limits is never worse than the best run under them, and beats the paper's f on the
# calibrated model): it converges within that budget (525 evaluations on case 3), and at 300 it
# does not (case 1 came out 2e-4 worse without the limits than CMA-ES under them)
SMALL_REPRODUCE_SLSQP_CONVERGED = {
    **SMALL_REPRODUCE,
    "budgets": {**SMALL_REPRODUCE["budgets"], "slsqp": QUICK["budgets"]["slsqp"]},
}


@contextlib.contextmanager
def small_quick(settings=SMALL_REPRODUCE):
    """``capaman reproduce --quick`` on ``settings`` (:data:`SMALL_REPRODUCE` or
    :data:`SMALL_REPRODUCE_SLSQP_CONVERGED`) within the block (its own patch, which a test's
    ``monkeypatch.undo()`` leaves in place); yields them."""
    import capaman.reproduce

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(capaman.reproduce, "QUICK", settings)
        yield settings
