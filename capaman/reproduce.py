"""``capaman reproduce``: the paper's section 6 end to end, and a report a researcher would read.

For each of the five cases: optimise (the time-scaling baseline, the faithful GA, SLSQP and
CMA-ES, each under the robot's limits: ``optimize.limits``), replay the best optimum whatever its
method and basis (:func:`validated_optimum`) in MuJoCo and cross-validate it against the analytic
torques, optimise it once more by SLSQP without the limits (``limits="none"``, the paper's
problem) to show what the limits cost in f,
log that replay to MCAP, render it to MP4, and plot the crank angles, the platform path and the
torques; then optimise again with zero end accelerations as well (``rest="accel"``: SLSQP and
CMA-ES) and cross-validate that optimum too, reported beside the paper-faithful one (f, T, peak
torque and the feedback-alone figure over the whole motion, which needs no start window). Then
trace the energy-time fronts of the three distinct motions (cases 1/4, 2/5, 3) and write
``report.md`` with the comparison with the paper's table, the validation figures, every case's
angle, path and torque figures and the fronts inline, links to every log and video, each measured
time beside the machine it was measured on, and the settings and versions used. The report names no
path of the machine that ran it: the model by its path in the repository (or, outside it, relative
to the report).

Then the paper's table again, on the model calibrated to the paper's own numbers
(:mod:`capaman_sim.calibration`, ``paper``): time scaling, the faithful GA (seed 0, and over ten
seeds in the full run), SLSQP and CMA-ES per case, and case 3 with its directions fitted to the
paper's E0 beside the literal one; the best calibrated optimum of each case is replayed and
cross-validated too, and the report explains the gap between our table and the paper's.

The whole pipeline runs on the calibration it is given (``calibration``, default ``nominal``);
results, logs and the report record it.

``quick`` keeps the pipeline and shrinks the budgets (a few hundred evaluations for SLSQP and
CMA-ES, a five-point front, the GA over one seed; the GA keeps GAOT's 200 x 200) so that the whole
run takes about two minutes.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from capaman_sim.cases import all_cases
from capaman_sim.model import default_model_path

from .pool import Ahead, pipeline_workers
from .run import ReproduceRun, Settings

FULL: Settings = {
    "budgets": {"timescale": None, "ga": 40_000, "slsqp": 20_000, "cmaes": 20_000},
    "pareto_durations": tuple(np.round(np.geomspace(0.15, 1.5, 16), 4)),
    "nsga_generations": 100,
    "video_size": (640, 480),
    "ga_seeds": 10,
    "ga_initial_seeds": 3,
}
# the GA runs GAOT's own 200 x 200 in the quick run too: evaluating only what a generation changed,
# it costs about 1.5 s of CPU a run (seed 0, and seed 0 seeded with the initial trajectory); CMA-ES gets 3,000
# evaluations, at which it beats the paper's f on every calibrated case (at 800, not on case 3)
QUICK: Settings = {
    "budgets": {"timescale": None, "ga": 40_000, "slsqp": 1_500, "cmaes": 3_000},
    "pareto_durations": (0.2, 0.3, 0.45, 0.7, 1.0),
    "nsga_generations": 5,
    "video_size": (320, 240),
    "ga_seeds": 1,
    "ga_initial_seeds": 1,
}
OUT_ENTRIES = ("results", "logs", "videos", "figures", "reproduce.json", "report.md")  # what a run writes


def reproduce(
    out_dir, quick: bool = False, model_path=None, progress=None, cases=None, calibration: str = "nominal"
) -> dict:
    """Run the whole pipeline into ``out_dir`` for ``cases`` (default the paper's five) on the
    model under ``calibration``, then the paper's table on the ``paper`` calibration; returns the
    report's data (``all_passed`` inside). ``progress(done, total, text)``, if given, is called as
    each step starts. The run is written into a fresh sibling folder that replaces ``out_dir``
    only once complete (:func:`capaman_sim.fileio.staged_folder`): ``out_dir`` always holds one
    whole run, and its report links only that run's files."""
    from capaman_sim.fileio import staged_folder

    with staged_folder(out_dir, OUT_ENTRIES) as stage:
        return _reproduce_into(stage, quick, model_path, progress, cases, calibration)


def _reproduce_into(out_dir, quick, model_path, progress, cases, calibration) -> dict:
    """:func:`reproduce`, written into ``out_dir`` (the stage), its independent jobs on a pool of
    :func:`~capaman.pool.pipeline_workers` processes (stopped at once on a failure or Ctrl-C)."""
    pool = Ahead(pipeline_workers())
    try:
        run = ReproduceRun(
            Path(out_dir),
            QUICK if quick else FULL,
            Path(model_path) if model_path else default_model_path(),
            calibration,
            list(cases) if cases is not None else all_cases(),
            quick=quick,
            progress=progress,
            pool=pool,
        )
        data = run.run()
    except BaseException:
        pool.close(failed=True)
        raise
    pool.close()
    return data
